#!/usr/bin/env python3
"""Production code over size limits: `python3 scripts/sizes.py [--max-file 800] [--max-fn 100] [--max-cli 1500] [--check | --check-files]`.

Prints (1) every production Rust file under `crates/*/src` with more than `--max-file` production
lines, (2) every production function longer than `--max-fn` lines (file:line, name, length), and
(3) the production lines of `crates/mcqr-cli/src` against `--max-cli`. By default it only prints and
exits 0; with `--check` it exits 1 when (1) or (2) is non-empty or (3) is over its limit, with
`--check-files` when (1) or (2) is non-empty (the CLI's count is then only printed).

Production code: files under `crates/*/src` (not `tests/`, `benches/`, `examples/`, also not such a
directory inside src), less test code. Test code is every item under `#[cfg(test)]` (or a `cfg` that
needs `test`, e.g. `cfg(all(test, unix))`) or `#[test]`, at any depth: above all the `#[cfg(test)] mod
tests { ... }` blocks, and the files of `#[cfg(test)] mod tests;` declarations (found by walking each
crate's module tree, as scripts/mutual_imports.py does), which are left out whole. A file's production
lines are its lines (blank and comment lines included) less the lines of its test items, each counted
from its first attribute's line to its last line.

A function's length is the number of lines from the line of its `fn` keyword to the line of the brace
closing its body (doc comments and attributes above it are not counted). Braces are matched on
tokens, so braces in strings, raw strings, char literals such as '{' and comments do not count;
functions without a body (trait declarations) are skipped; a function nested in another is measured
on its own too. Functions inside an `impl` or `trait` are named `Type::name`.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mutual_imports as mi  # noqa: E402  (the Rust lexer and the module tree)

SKIP_DIRS = {"tests", "benches", "examples"}


@dataclass
class FileSize:
    path: Path
    total: int
    production: int


@dataclass
class FnSize:
    path: Path
    line: int
    name: str
    length: int


def production_tokens(text: str) -> tuple[list[mi.Tok], set[int], int]:
    """(tokens outside test items, the lines of test items, the file's line count)."""
    total = text.count("\n") + (1 if text and not text.endswith("\n") else 0)  # as `wc -l`, a last line unended too
    toks = mi.tokenize(text)
    j, _, inner_test = mi.read_attrs(toks, 0, len(toks))
    if inner_test:  # `#![cfg(test)]`: the whole file is test code
        return [], set(range(1, total + 1)), total
    removed: set[int] = set()
    kept: list[mi.Tok] = []
    last = 0
    for a, b in mi.test_spans(toks):
        removed.update(range(toks[a].line, toks[b].line + 1))
        kept.extend(toks[last:a])
        last = b + 1
    kept.extend(toks[last:])
    return kept, removed, total


def _impl_name(toks: list[mi.Tok], i: int, body: int) -> str:
    """The type an `impl`/`trait` header toks[i:body] is about (`impl<T> A for B<T>` → B)."""
    if toks[i].text == "trait":
        return toks[i + 1].text if i + 1 < body else "?"
    header, depth = [], 0
    for t in toks[i + 1 : body]:
        if t.text == "<":
            depth += 1
        elif t.text == ">" and depth:
            depth -= 1
        elif depth == 0:
            if t.text == "where":
                break
            header.append(t)
    fors = [k for k, t in enumerate(header) if t.text == "for"]
    if fors:
        header = header[fors[-1] + 1 :]
    names = [t.text for t in header if t.kind == "id" and t.text not in ("dyn", "mut", "const", "unsafe", "crate",
                                                                          "self", "super")]
    return names[-1] if names else "?"


def _body_start(toks: list[mi.Tok], i: int) -> int | None:
    """Index of the `{` opening the body of the fn/impl/trait whose keyword is at i, or None."""
    depth = 0
    for k in range(i + 1, len(toks)):
        t = toks[k].text
        if toks[k].kind != "p":
            continue
        if t in "([":
            depth += 1
        elif t in ")]":
            depth -= 1
        elif depth == 0 and t == "{":
            return k
        elif depth == 0 and t in ";}":
            return None
    return None


def functions(toks: list[mi.Tok], path: Path) -> list[FnSize]:
    scopes: list[tuple[int, int, str]] = []  # (open, close, type) of impl and trait bodies
    for i, t in enumerate(toks):
        if t.kind == "id" and t.text in ("impl", "trait") and (t.text == "impl" or (
                i + 1 < len(toks) and toks[i + 1].kind == "id")):
            if i and toks[i - 1].text in ("->", ">", "(", ",", "&", ":", "+", "=") and t.text == "impl":
                continue  # `impl Trait` in a type
            b = _body_start(toks, i)
            if b is not None:
                scopes.append((b, mi.match_close(toks, b), _impl_name(toks, i, b)))
    out = []
    for i, t in enumerate(toks):
        if not (t.kind == "id" and t.text == "fn" and i + 1 < len(toks) and toks[i + 1].kind == "id"):
            continue
        b = _body_start(toks, i)
        if b is None:
            continue
        close = mi.match_close(toks, b)
        owner = [s for s in scopes if s[0] < i < s[1]]
        name = toks[i + 1].text
        if owner:
            name = f"{max(owner)[2]}::{name}"
        out.append(FnSize(path, t.line, name, toks[close].line - t.line + 1))
    return out


def production_files(root: Path) -> list[Path]:
    files = []
    for crate in sorted(p for p in (root / "crates").iterdir() if (p / "src").is_dir()):
        tests: set[Path] = set()
        for c in mi.load_crates(crate):
            tests |= {f.resolve() for f in c.test_files}
        for f in sorted((crate / "src").rglob("*.rs")):
            if SKIP_DIRS & set(f.relative_to(crate / "src").parts[:-1]) or f.resolve() in tests:
                continue
            files.append(f)
    return files


def show(p: Path) -> str:
    try:
        return os.path.relpath(p)
    except ValueError:
        return str(p)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--max-file", type=int, default=800, help="production lines per file")
    ap.add_argument("--max-fn", type=int, default=100, help="lines per function")
    ap.add_argument("--max-cli", type=int, default=1500, help="production lines of crates/mcqr-cli/src")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="exit 1 if anything is over its limit")
    mode.add_argument("--check-files", action="store_true", help="exit 1 if a file or a function is over its limit")
    ap.add_argument("--root", type=Path, default=None, help="the workspace (default: the one this script is in)")
    args = ap.parse_args(argv)
    root = args.root or Path(__file__).resolve().parent.parent

    sizes: list[FileSize] = []
    fns: list[FnSize] = []
    for f in production_files(root):
        toks, removed, total = production_tokens(f.read_text(encoding="utf-8"))
        sizes.append(FileSize(f, total, total - len(removed)))
        fns.extend(functions(toks, f))

    big_files = sorted((s for s in sizes if s.production > args.max_file), key=lambda s: (-s.production, str(s.path)))
    long_fns = sorted((f for f in fns if f.length > args.max_fn), key=lambda f: (-f.length, str(f.path), f.line))

    print(f"files over {args.max_file} production lines: {len(big_files)}")
    for s in big_files:
        print(f"  {show(s.path)}: {s.production} production lines ({s.total} in all)")
    print(f"functions over {args.max_fn} lines: {len(long_fns)}")
    for f in long_fns:
        print(f"  {show(f.path)}:{f.line}: {f.name}: {f.length} lines")

    cli = root / "crates" / "mcqr-cli" / "src"
    cli_over = False
    if cli.is_dir():
        mine = [s for s in sizes if cli in s.path.parents]
        prod, total = sum(s.production for s in mine), sum(s.total for s in mine)
        cli_over = prod > args.max_cli
        verdict = "over" if cli_over else "within"
        print(f"{show(cli)}: {prod} production lines ({total} in all, {len(mine)} file(s)): "
              f"{verdict} the limit of {args.max_cli}")
    else:
        print(f"{show(cli)}: not found (no limit checked)")

    if args.check_files:
        return 1 if big_files or long_fns else 0
    failed = bool(big_files or long_fns or cli_over)
    return 1 if args.check and failed else 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BrokenPipeError:
        # The reader went away (`| head`): nothing left to say, and not a failure.
        sys.stderr.close()
        sys.exit(0)
