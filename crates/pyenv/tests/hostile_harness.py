"""The harness of the hostile-call suites of the Python packages (`test_hostile_calls.py` of
`crates/pyenv/tests` and `crates/pylearn/tests`): the hostile values of each argument kind,
the registry's `Arg` and `Entry`, the guarded call (an alarm per call, FIFOs unblocked from
outside, /dev/zero under an address-space limit, a `faulthandler` backstop), the snapshot of
what a case leaves behind, and whether an error names its argument. Each suite adds its
package, its error class, its registry and its defect list.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import re
import resource
import shutil
import signal
import stat
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Set, Tuple

import numpy as np
import pytest

TYPE_ERRORS: Tuple[type, ...] = (TypeError, ValueError, OverflowError)
#: Per-call limit (signal.alarm), and the hard backstop for a call stuck in native code.
CALL_TIMEOUT_S = 20
BACKSTOP_S = 90
#: A call still blocked on a FIFO after this long is unblocked from outside (and fails).
FIFO_UNBLOCK_S = 3.0
#: How much more address space a call reading /dev/zero may take before it is refused.
DEVZERO_EXTRA_BYTES = 2 << 30
PROBE = os.environ.get("MCQR_HOSTILE_PROBE") == "1"


# --- hostile values ---------------------------------------------------------------------


class Boom(Exception):
    """Raised by the hostile callables: it must come out of the call unchanged."""


@dataclass
class WithArgs:
    """A hostile value that needs other arguments of the baseline changed with it (e.g. a
    run directory holding a bad state only matters with ``resume=True``)."""

    value: Any
    extra: Dict[str, Any]


class Case:
    """What a case's factories need: the module's shared inputs and the case's own empty
    directory (everything a case may write goes there)."""

    def __init__(self, ctx: "Ctx", dir: Path) -> None:
        self.ctx = ctx
        self.dir = dir
        self.fifos: List[Path] = []
        self.devzero = False
        self.readonly: List[Path] = []
        #: The case's baseline call, for factories that build on it.
        self.baseline: Tuple[Callable[..., Any], Dict[str, Any]] = (lambda: None, {})

    def path(self, name: str) -> Path:
        return self.dir / name

    def fifo(self, name: str = "fifo") -> Path:
        p = self.dir / name
        os.mkfifo(p)
        self.fifos.append(p)
        return p

    def readonly_dir(self) -> Path:
        """A directory no one can write into, root included (chmod, then chattr +i)."""
        d = self.dir / "readonly"
        d.mkdir()
        d.chmod(0o555)
        probe = d / ".probe"
        try:
            probe.write_bytes(b"")
        except OSError:
            return d
        probe.unlink()
        if shutil.which("chattr") and subprocess.run(["chattr", "+i", str(d)], capture_output=True).returncode == 0:
            self.readonly.append(d)
            return d
        pytest.skip("no read-only directory can be made here (root without chattr)")
        raise AssertionError("unreachable")

    def cleanup(self) -> None:
        for d in self.readonly:
            subprocess.run(["chattr", "-i", str(d)], capture_output=True)
        for d in self.dir.rglob("*"):
            with contextlib.suppress(OSError):
                if d.is_dir() and not d.is_symlink():
                    d.chmod(0o755)


def _basename(base: Any, default: str) -> str:
    return Path(os.fspath(base)).name if isinstance(base, (str, os.PathLike)) else default


def _truncated(case: Case, base: Any) -> Path:
    src = Path(os.fspath(base))
    data = src.read_bytes()
    p = case.path("truncated" + src.suffix)
    p.write_bytes(data[: max(1, len(data) // 2)])
    return p


def _garbage(case: Case, base: Any) -> Path:
    suffix = Path(os.fspath(base)).suffix if isinstance(base, (str, os.PathLike)) else ""
    p = case.path("garbage" + suffix)
    p.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8)))
    return p


def _empty_file(case: Case, base: Any) -> Path:
    suffix = Path(os.fspath(base)).suffix if isinstance(base, (str, os.PathLike)) else ""
    p = case.path("empty" + suffix)
    p.write_bytes(b"")
    return p


def _existing_dir(case: Case, base: Any) -> Path:
    p = case.path(_basename(base, "out"))
    p.mkdir()
    (p / "keep.txt").write_text("not to be touched\n")
    return p


def _missing_parent(case: Case, base: Any) -> Path:
    return case.path("no-such-dir") / _basename(base, "out")


def _in_readonly(case: Case, base: Any) -> Path:
    return case.readonly_dir() / _basename(base, "out")


def _is_file(case: Case, base: Any) -> Path:
    p = case.path(_basename(base, "out"))
    p.write_text("a regular file, not a directory\n")
    return p


def _dir_here(case: Case, base: Any) -> Path:
    p = case.path("a-directory")
    p.mkdir()
    return p


def _devzero(case: Case, base: Any) -> str:
    case.devzero = True
    return "/dev/zero"


def _raises(*args: Any, **kwargs: Any) -> Any:
    raise Boom("raised by the hostile callable")


def _no_args() -> Any:
    return 0


NAN, INF = float("nan"), float("inf")
Factory = Callable[[Case, Any], Any]


def const(v: Any) -> Factory:
    return lambda case, base: v


#: The hostile classes of each kind of argument, with their default values.
NUMBER: Dict[str, Factory] = {
    "nan": const(NAN),
    "pinf": const(INF),
    "ninf": const(-INF),
    "neg1": const(-1),
    "zero": const(0),
    "pow2_64": const(2**64),
    "1e300": const(1e300),
    "str": const("1"),
    "bool": const(True),
}
SEED: Dict[str, Factory] = {
    "seed_neg": const(-1),
    "seed_neg_huge": const(-(2**70)),
    "seed_2_64": const(2**64),
    "seed_huge": const(2**200),
    "seed_max": const(2**64 - 1),
    "nan": const(NAN),
    "float": const(1.5),
    "str": const("7"),
    "bool": const(True),
}
READ_PATH: Dict[str, Factory] = {
    "missing": lambda case, base: case.path("missing" + Path(os.fspath(base)).suffix),
    "dir": _dir_here,
    "fifo": lambda case, base: case.fifo(),
    "devzero": _devzero,
    "empty_file": _empty_file,
    "garbage": _garbage,
    "truncated": _truncated,
    "not_a_path": const(42),
}
WRITE_PATH: Dict[str, Factory] = {
    "out_existing_dir": _existing_dir,
    "out_missing_parent": _missing_parent,
    "out_readonly_dir": _in_readonly,
    "not_a_path": const(42),
}
WRITE_DIR: Dict[str, Factory] = {
    "out_is_file": _is_file,
    "out_missing_parent": _missing_parent,
    "out_readonly_dir": _in_readonly,
    "not_a_path": const(42),
}
CHOICE: Dict[str, Factory] = {
    "empty_str": const(""),
    "nope": const("nope"),
    "str_10k": const("x" * 10_240),
    "nul": const("det\x00"),
    "not_str": const(42),
}
TEXT: Dict[str, Factory] = {
    **CHOICE,
    "truncated_text": lambda case, base: base[: len(base) // 2],
    "deep_nesting": const("[" * 100_000),
}
ARRAY: Dict[str, Factory] = {}  # every array argument gives its own four
ARRAY_CLASSES = ("wrong_shape", "wrong_dtype", "nan_entries", "empty")
CALLABLE: Dict[str, Factory] = {
    "not_callable": const(42),
    "raises": const(_raises),
    "wrong_arity": const(_no_args),
    "bad_return": const(lambda *a, **k: "garbage"),
}
BOOL: Dict[str, Factory] = {"bool_str": const("yes"), "bool_int": const(2), "bool_nan": const(NAN)}
OBJECT: Dict[str, Factory] = {"wrong_type": const(42), "wrong_object": const(object())}
MAPPING: Dict[str, Factory] = {
    "not_dict": const([("a", 1)]),
    "unknown_key": lambda case, base: {**(base or {}), "no_such_key": 1},
    "nonstr_key": lambda case, base: {**(base or {}), 1: 2},
    "empty_dict": const({}),
}
SEQUENCE: Dict[str, Factory] = {"empty_seq": const([]), "not_seq": const(42), "bad_item": const([42])}

KINDS: Dict[str, Dict[str, Factory]] = {
    "count": NUMBER,
    "nonneg": {k: v for k, v in NUMBER.items() if k != "zero"},
    "real": NUMBER,
    "seed": SEED,
    "read_path": READ_PATH,
    "write_path": WRITE_PATH,
    "write_dir": WRITE_DIR,
    "choice": CHOICE,
    "text": TEXT,
    "array": ARRAY,
    "callable": CALLABLE,
    "bool": BOOL,
    "object": OBJECT,
    "mapping": MAPPING,
    "sequence": SEQUENCE,
}
#: Kinds whose argument is a path: an error may name it by the path it holds.
PATH_KINDS = {"read_path", "write_path", "write_dir"}


@dataclass
class Arg:
    """One argument of a registry entry: its name (the keyword), kind, the hostile classes
    whose value is valid for it (``ok``), per-class values of its own (``values``; array
    arguments give all of theirs), extra classes beyond its kind's (``extra``), classes that
    do not apply (``skip``, with why), and other names an error may give it (``aliases``)."""

    name: str
    kind: str
    ok: Set[str] = field(default_factory=set)
    values: Dict[str, Factory] = field(default_factory=dict)
    extra: Dict[str, Factory] = field(default_factory=dict)
    skip: Dict[str, str] = field(default_factory=dict)
    aliases: Set[str] = field(default_factory=set)
    raises: Optional[type] = Boom  # the "raises" callable class: this exception comes out

    def classes(self) -> Dict[str, Factory]:
        out = dict(KINDS[self.kind])
        if self.kind == "array":
            out = {c: self.values[c] for c in ARRAY_CLASSES}
        out.update(self.extra)
        for c, f in self.values.items():
            out[c] = f
        return {c: f for c, f in out.items() if c not in self.skip}


@dataclass
class Entry:
    """A public callable: ``baseline(case)`` gives ``(callable, kwargs)``, a valid call."""

    name: str
    baseline: Callable[[Case], Tuple[Callable[..., Any], Dict[str, Any]]]
    args: List[Arg] = field(default_factory=list)
    #: Parameters of the signature deliberately not listed (with why).
    unlisted: Dict[str, str] = field(default_factory=dict)
    #: A class without a constructor: calling it must be a clean TypeError.
    no_constructor: bool = False


# --- the guarded call -------------------------------------------------------------------


class CallTimeout(BaseException):
    pass


@dataclass
class Outcome:
    exc: Optional[BaseException]
    seconds: float
    fifo_blocked: bool = False
    result: Any = None


def _vm_size() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def guarded_call(fn: Callable[..., Any], kwargs: Dict[str, Any], case: Case) -> Outcome:
    def on_alarm(signum: int, frame: Any) -> None:
        raise CallTimeout(f"the call did not return within {CALL_TIMEOUT_S} s")

    helpers = [
        subprocess.Popen(["sh", "-c", f'sleep {FIFO_UNBLOCK_S}; exec 3>"$1"', "sh", str(p)])
        for p in case.fifos
    ]
    old_handler = signal.signal(signal.SIGALRM, on_alarm)
    old_limit = resource.getrlimit(resource.RLIMIT_AS)
    if case.devzero:
        resource.setrlimit(resource.RLIMIT_AS, (_vm_size() + DEVZERO_EXTRA_BYTES, old_limit[1]))
    faulthandler.dump_traceback_later(BACKSTOP_S, exit=True)
    signal.alarm(CALL_TIMEOUT_S)
    start = time.monotonic()
    exc: Optional[BaseException] = None
    result = None
    try:
        result = fn(**kwargs)
    except BaseException as e:  # noqa: BLE001 - classified by the caller
        exc = e
    finally:
        signal.alarm(0)
        faulthandler.cancel_dump_traceback_later()
        if case.devzero:
            resource.setrlimit(resource.RLIMIT_AS, old_limit)
        signal.signal(signal.SIGALRM, old_handler)
    seconds = time.monotonic() - start
    blocked = False
    for h in helpers:
        if h.poll() is None:
            h.kill()
        elif h.returncode == 0 and seconds >= FIFO_UNBLOCK_S:
            blocked = True
        h.wait()
    return Outcome(exc, seconds, blocked, result)


def snapshot(root: Path) -> Dict[str, Any]:
    """Every path under ``root`` with its type and size (a FIFO is not opened)."""
    out: Dict[str, Any] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            p = os.path.join(dirpath, n)
            st = os.lstat(p)
            out[os.path.relpath(p, root)] = (stat.S_IFMT(st.st_mode), st.st_size if stat.S_ISREG(st.st_mode) else 0)
    return out



def error_text(exc: BaseException) -> str:
    """The message and its notes (pyo3 names a badly typed argument in a note:
    "while processing 'config'")."""
    return "\n".join([str(exc), *map(str, getattr(exc, "__notes__", []) or [])])


def names_the_argument(exc: BaseException, arg: Arg, value: Any, cls: str) -> bool:
    """The error's ``field`` is the argument (or an alias), or its message or notes name it;
    a path argument may be named by the path it holds (``FileError.path``, the message); a
    dict argument by the key at fault (``field`` names the offending field)."""
    names = {arg.name, *arg.aliases}
    if arg.kind == "text":
        names.add("`<string>`")  # a ParseError names a parsed string as its source
    if cls == "wrong_arity":
        names.add(_no_args.__name__)  # Python's own TypeError, naming the user's callable
    f = getattr(exc, "field", None)
    if f is not None and f in names:
        return True
    text = error_text(exc)
    if any(re.search(rf"(?<![A-Za-z0-9_]){re.escape(n)}(?![A-Za-z0-9_])", text) for n in names):
        return True
    if arg.kind in PATH_KINDS and isinstance(value, (str, os.PathLike)):
        shown = os.fspath(value)
        if shown in text or shown == getattr(exc, "path", None):
            return True
    if arg.kind == "mapping" and f is not None:
        return (isinstance(value, Mapping) and f in value) or str(f) in text
    return False


def describe(exc: Optional[BaseException]) -> str:
    if exc is None:
        return "returned normally"
    return f"{type(exc).__module__}.{type(exc).__name__}(field={getattr(exc, 'field', None)!r}): {error_text(exc)[:300]}"
