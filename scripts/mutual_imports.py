#!/usr/bin/env python3
"""Import cycles between the modules of a crate: `python3 scripts/mutual_imports.py [CRATE_DIR ...]`.

With no argument every crate under `crates/` is checked. Prints every cycle of module dependencies,
of any length, as `crate: a -> b -> c -> a`, each edge with the file:line that creates it, then
`N cycle(s) in M crate(s)`; exits 1 if there is a cycle, 0 if there is none.

The module tree. Each crate root (`src/lib.rs`, `src/main.rs`, `src/bin/*.rs`) is walked through its
`mod x;` declarations (`x.rs` or `x/mod.rs` in the module's directory, `#[path = ...]` honoured) and
inline `mod x { ... }` blocks; files that no root declares are not part of the crate and are not read.
The root is the module `crate`. The source is lexed (comments, nested block comments, strings, raw
strings, byte strings, char literals and lifetimes are told apart), so a path in a comment or a string
is never read. Items that exist only in tests are left out: anything under `#[cfg(test)]` (or a
`cfg` that needs `test`, such as `cfg(all(test, ...))`) or `#[test]`, at any depth, including
`#[cfg(test)] mod tests;` whose file is then not read at all.

What a module defines: the names of its item-level `fn struct enum trait type const static union mod
macro_rules!` declarations (with their visibility: `pub(crate)`, `pub(super)` and the like count as
public; `#[macro_export]` macros are also at the crate root, and a bare `m!` also finds a macro of an
ancestor or of a `#[macro_use]` module).
What it imports: every `use` tree (grouped `{...}` trees, `self`, `as` renames, globs), both item-level
ones (which others can reach, e.g. as re-exports) and ones inside function bodies (which only that
module's own code sees).

Edges. Module A depends on module B when A's code names an item of B through any path: the leaves of
its `use` trees (`crate::`, `self::`, `super::super::`, relative `child::` and other 2018 paths,
`pub use` re-exports included) and the paths in its code (`crate::b::f()`, `super::f()`,
`child::T::new`, `$crate::...` in macros, paths in types and attributes). A path is resolved the way
rustc resolves it, as far as a lexer can: through the crate root's and every module's namespace,
following re-exports (`pub use q::X`, `pub use q::*`, chains of them, renames) to the module that
*defines* the item, so that a re-export cannot hide an edge and cannot invent one either
(`crate::Error` re-exported from `error` is an edge to `error`, not to the root). A path stops at the
first item (`crate::b::T::new` names `b`); a name that the check cannot find inside a module of the
crate (made by a macro, say) counts as that module (the longest module the path names); a path that
leaves the crate (std, other crates) is no edge.

Globs and module imports. `use x::*` and `use some::module;` are counted through what the module uses
them for: every identifier of A's code that is not A's own and reaches a name through the glob
(`use super::*` in child C reaching an item defined in parent P: an edge C -> P; reaching, through P's
`pub use sibling::*`, an item of a sibling: an edge C -> sibling) makes an edge to the module that
defines that name, at the line of the identifier, with the glob's line named. Private names are only
reached where Rust would let them be (a parent's glob over a child sees the child's public names only;
a child's `use super::*` sees all of the parent's). A glob or module import that nothing in A can be
shown to use, and every *public* one (`pub use child::*` re-exports all of it), is an edge to the
module it names, at its line. This is the conservative reading: an identifier that is in fact a local
variable with the name of a parent's item makes an edge too (single identifiers resolving to a module
are ignored: a module is not a value), and the report names the identifier so that it can be judged.

A parent's `mod child;` is not an edge (every module sits below its parent), nor is an edge of a
module to itself (a path that comes back through re-exports). Cycles are the strongly connected
components of more than one module; every elementary cycle of a component is printed (at most
`--max-cycles` per component, default 50; the rest are counted, not printed), with, per edge, the first
place that creates it and how many more there are. The summary's N counts elementary cycles (a group of
modules that import each other round can hold several), M the crates that have one.

Layers. A crate may declare its layers, bottom first, in `layers.toml` beside its `Cargo.toml`:

    [[layer]]
    name = "ground"
    modules = ["io", "setting"]

Each top-level module of the library (a child of the crate root; its submodules go with it) must be in
exactly one layer, and a module may depend only on modules of its own layer or of a layer below it. An
edge from a layer to one above it is printed as `crate: layer: a (stages) -> b (orchestration): file:line:
...`, as is a top-level module that no layer names, a name a layer gives that is no top-level module,
and a module named twice. The edges are the ones above, so a re-export in a lower module of an upper one's
item is itself the upward edge. A binary crate (`main.rs` beside a `lib.rs`) is not checked against them.

A `mod.rs` holds only `mod` and `use` lines (and its tests): every other production item in one (a `fn`,
a type, an `impl`, a `const`, a macro, also inside an inline `mod x { ... }`) is printed as `crate: code in
mod.rs file:line: fn name`.

Unlike the check this replaces (which only saw pairs, read `crate::`/`super::` text with comments and
strings in it, and dropped every edge from a module to one above it), a child naming its parent's items
counts: `use super::X` in `p::c` and `pub use c::Y` in `p` are a cycle.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

# ---------------------------------------------------------------------------------------------
# Lexer


class Tok(NamedTuple):
    kind: str  # 'id' identifier or keyword ($name for macro variables), 'p' punctuation, 'lit', 'lt'
    text: str
    line: int


_RAW_STR = re.compile(r'(?:br|cr|r)(#*)"')


def tokenize(text: str) -> list[Tok]:
    """Rust tokens with their line numbers; comments dropped, literals kept as one `lit` token."""
    toks: list[Tok] = []
    i, n, line = 0, len(text), 1

    def ident_char(ch: str) -> bool:
        return ch.isalnum() or ch == "_"

    def scan_quoted(j: int, quote: str) -> int:
        """Index just past the closing quote of a literal whose opening quote is at j."""
        j += 1
        while j < n and text[j] != quote:
            j += 2 if text[j] == "\\" else 1
        return min(j + 1, n)

    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
            i += 1
            continue
        if c.isspace():
            i += 1
            continue
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        if text.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif text.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            line += text.count("\n", i, j)
            i = j
            continue
        start = i
        if c in "rbc":
            m = _RAW_STR.match(text, i)
            if m:
                close = '"' + m.group(1)
                j = text.find(close, m.end())
                end = n if j < 0 else j + len(close)
                toks.append(Tok("lit", text[i:end], line))
                line += text.count("\n", i, end)
                i = end
                continue
            if c in "bc" and i + 1 < n and text[i + 1] == '"':
                end = scan_quoted(i + 1, '"')
                toks.append(Tok("lit", text[i:end], line))
                line += text.count("\n", i, end)
                i = end
                continue
            if c == "b" and i + 1 < n and text[i + 1] == "'":
                end = scan_quoted(i + 1, "'")
                toks.append(Tok("lit", text[i:end], line))
                i = end
                continue
            if c == "r" and text.startswith("r#", i) and i + 2 < n and ident_char(text[i + 2]):
                j = i + 2
                while j < n and ident_char(text[j]):
                    j += 1
                toks.append(Tok("id", text[i + 2 : j], line))
                i = j
                continue
        if c == '"':
            end = scan_quoted(i, '"')
            toks.append(Tok("lit", text[i:end], line))
            line += text.count("\n", i, end)
            i = end
            continue
        if c == "'":
            if i + 1 < n and text[i + 1] == "\\":
                j = text.find("'", i + 3)
                end = n if j < 0 else j + 1
                toks.append(Tok("lit", text[i:end], line))
                i = end
                continue
            if i + 2 < n and text[i + 2] == "'" and text[i + 1] != "\n":
                toks.append(Tok("lit", text[i : i + 3], line))
                i += 3
                continue
            j = i + 1
            while j < n and ident_char(text[j]):
                j += 1
            toks.append(Tok("lt", text[i:j], line))
            i = j
            continue
        if c.isalpha() or c == "_" or (c == "$" and i + 1 < n and (text[i + 1].isalpha() or text[i + 1] == "_")):
            j = i + 1
            while j < n and ident_char(text[j]):
                j += 1
            toks.append(Tok("id", text[i:j], line))
            i = j
            continue
        if c.isdigit():
            j = i + 1
            while j < n and ident_char(text[j]):
                j += 1
            if j + 1 < n and text[j] == "." and text[j + 1].isdigit():
                j += 1
                while j < n and ident_char(text[j]):
                    j += 1
            toks.append(Tok("lit", text[i:j], line))
            i = j
            continue
        if text.startswith("::", i):
            toks.append(Tok("p", "::", line))
            i += 2
            continue
        toks.append(Tok("p", c, line))
        i = start + 1
    return toks


# ---------------------------------------------------------------------------------------------
# Item boundaries and test-only items

_OPEN, _CLOSE = "([{", ")]}"
ITEM_KW = {"fn", "struct", "enum", "trait", "impl", "mod", "union", "macro_rules", "use", "const",
           "static", "type", "crate", "let"}
_SEMI_KW = {"use", "const", "static", "type", "crate", "let"}
DEF_KW = {"fn", "struct", "enum", "trait", "type", "const", "static", "union", "mod"}


def match_close(toks: list[Tok], i: int) -> int:
    """Index of the bracket closing the one at i (or the last token)."""
    depth = 0
    for j in range(i, len(toks)):
        t = toks[j]
        if t.kind != "p":
            continue
        if t.text in _OPEN:
            depth += 1
        elif t.text in _CLOSE:
            depth -= 1
            if depth == 0:
                return j
    return len(toks) - 1


def item_keyword(toks: list[Tok], i: int) -> tuple[int, bool]:
    """(index of the item's keyword, whether it is `pub`) past visibility and qualifiers at i."""
    k, n, public = i, len(toks), False
    while k < n:
        t = toks[k].text
        if t == "pub" and toks[k].kind == "id":
            public = True
            k += 1
            if k < n and toks[k].text == "(":
                k = match_close(toks, k) + 1
            continue
        if t in ("unsafe", "async", "default", "safe"):
            k += 1
            continue
        if t == "extern":
            k += 1
            if k < n and toks[k].kind == "lit":
                k += 1
            continue
        if t == "const" and k + 1 < n and toks[k + 1].text in ("fn", "unsafe", "async", "extern"):
            k += 1
            continue
        break
    return min(k, n - 1), public


def item_end(toks: list[Tok], i: int) -> int:
    """Index of the last token of the item (or field, statement) that starts at i."""
    k, _ = item_keyword(toks, i)
    kw = toks[k].text
    braced = (kw in ITEM_KW and kw not in _SEMI_KW) or kw == "{" or (k + 1 < len(toks) and toks[k + 1].text == "!")
    semi_only = kw in _SEMI_KW
    depth = 0
    for m in range(i, len(toks)):
        t = toks[m]
        if t.kind != "p":
            continue
        if t.text in _OPEN:
            depth += 1
        elif t.text in _CLOSE:
            depth -= 1
            if depth < 0:
                return m - 1
            if depth == 0 and t.text == "}" and not semi_only and braced:
                return m
        elif depth == 0 and (t.text == ";" or (t.text == "," and not braced and not semi_only)):
            return m
    return len(toks) - 1


def _cfg_needs_test(toks: list[Tok], i: int, j: int) -> bool:
    """Whether the cfg predicate toks[i:j] can only hold in a test build."""
    if i >= j:
        return False
    head = toks[i].text
    if head == "test" and j == i + 1:
        return True
    if head in ("all", "any", "not") and i + 1 < j and toks[i + 1].text == "(":
        close = match_close(toks, i + 1)
        args, depth, start = [], 0, i + 2
        for m in range(i + 2, close):
            t = toks[m].text
            if t in _OPEN:
                depth += 1
            elif t in _CLOSE:
                depth -= 1
            elif t == "," and depth == 0:
                args.append((start, m))
                start = m + 1
        if start < close:
            args.append((start, close))
        if head == "all":
            return any(_cfg_needs_test(toks, a, b) for a, b in args)
        if head == "any":
            return bool(args) and all(_cfg_needs_test(toks, a, b) for a, b in args)
        return False
    return False


def attr_is_test_only(toks: list[Tok], i: int, j: int) -> bool:
    """Whether the attribute whose contents are toks[i:j] (inside `#[...]`) marks a test-only item."""
    if i >= j:
        return False
    if toks[i].text == "cfg" and i + 1 < j and toks[i + 1].text == "(":
        close = match_close(toks, i + 1)
        return _cfg_needs_test(toks, i + 2, close)
    path = [t.text for t in toks[i:j] if t.text != "::"]
    return all(t.kind == "id" or t.text == "::" for t in toks[i:j]) and path[-1] in ("test", "bench")


def read_attrs(toks: list[Tok], i: int, end: int) -> tuple[int, list[tuple[int, int]], bool]:
    """Outer attributes at i: (index past them, their (start, stop) contents, any inner `#![..]`)."""
    attrs, inner = [], False
    while i + 1 < end and toks[i].text == "#" and toks[i].kind == "p":
        bang = toks[i + 1].text == "!"
        b = i + 2 if bang else i + 1
        if b >= end or toks[b].text != "[":
            break
        close = match_close(toks, b)
        if bang:
            inner = inner or attr_is_test_only(toks, b + 1, close)
        else:
            attrs.append((b + 1, close))
        i = close + 1
    return i, attrs, inner


def test_spans(toks: list[Tok]) -> list[tuple[int, int]]:
    """(first, last) token indices of every test-only item, at any depth (outermost ones only)."""
    spans, i, n = [], 0, len(toks)
    while i < n:
        if toks[i].text == "#" and toks[i].kind == "p":
            j, attrs, _ = read_attrs(toks, i, n)
            if j > i and any(attr_is_test_only(toks, a, b) for a, b in attrs) and j < n:
                e = item_end(toks, j)
                spans.append((i, e))
                i = e + 1
                continue
            if j > i:
                i = j
                continue
        i += 1
    return spans


def strip_tests(toks: list[Tok]) -> list[Tok]:
    out, last = [], 0
    for a, b in test_spans(toks):
        out.extend(toks[last:a])
        last = b + 1
    out.extend(toks[last:])
    return out


# ---------------------------------------------------------------------------------------------
# Modules


@dataclass(eq=False)
class Use:
    segs: list[str]
    glob: bool
    alias: str | None
    line: int
    vis: str  # 'pub' | 'priv' (item-level) | 'local' (inside a body: only this module's code)
    module: "Module"
    used: bool = False

    @property
    def text(self) -> str:
        p = "::".join(self.segs) + ("::*" if self.glob else "")
        if self.alias and not self.glob and (not self.segs or self.alias != self.segs[-1]):
            p += f" as {self.alias}"
        return ("pub use " if self.vis == "pub" else "use ") + p


@dataclass(eq=False)
class Module:
    path: tuple[str, ...]
    file: Path
    dir: Path
    parent: "Module | None"
    inline: bool = False
    children: dict[str, tuple["Module", str]] = field(default_factory=dict)
    items: dict[str, tuple[tuple[str, ...], str]] = field(default_factory=dict)
    imports: dict[str, list[Use]] = field(default_factory=dict)
    globs: list[Use] = field(default_factory=list)
    uses: list[Use] = field(default_factory=list)  # every use leaf, in order
    code: list[Tok] = field(default_factory=list)  # tokens outside `use` and `mod x;`
    macros: dict[str, tuple[str, ...]] = field(default_factory=dict)  # macro_rules! in textual scope here
    code_items: list[tuple[int, str]] = field(default_factory=list)  # production items but `mod`, `use`: (line, what)

    @property
    def name(self) -> str:
        return "::".join(self.path) if self.path else "crate"


@dataclass
class Crate:
    label: str
    root: Module
    modules: dict[tuple[str, ...], Module] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    test_files: set[Path] = field(default_factory=set)
    warnings: list[str] = field(default_factory=list)
    layers: list[tuple[str, list[str]]] | None = None  # (name, top-level modules), bottom first
    layers_file: Path | None = None


def parse_use_tree(toks: list[Tok], i: int, end: int, prefix: list[str], out: list) -> int:
    """Appends (segs, glob, alias, line) for each leaf of the use tree at toks[i:end]; returns the index past it."""
    segs = list(prefix)
    if i < end and toks[i].text == "::" and not segs:
        segs.append("::")  # a leading `::`: an external crate
        i += 1
    while i < end:
        t = toks[i]
        if t.text == "{":
            close = match_close(toks, i)
            j = i + 1
            while j < close:
                if toks[j].text == ",":
                    j += 1
                    continue
                j = parse_use_tree(toks, j, close, segs, out)
            return close + 1
        if t.text == "*":
            out.append((segs, True, None, t.line))
            return i + 1
        if t.kind == "id":
            segs = segs + [t.text]
            i += 1
            if i < end and toks[i].text == "::":
                i += 1
                continue
            alias = segs[-1]
            if i + 1 < end and toks[i].text == "as":
                alias = toks[i + 1].text
                i += 2
            if segs[-1] == "self":
                segs = segs[:-1]
                if alias == "self":
                    alias = segs[-1] if segs else None
            out.append((segs, False, alias, t.line))
            return i
        return i + 1
    return i


def add_use(mod: Module, toks: list[Tok], i: int, end: int, vis: str) -> None:
    leaves: list = []
    parse_use_tree(toks, i, end, [], leaves)
    for segs, glob, alias, line in leaves:
        if not segs:
            continue
        u = Use(segs, glob, alias, line, vis, mod)
        mod.uses.append(u)
        if glob:
            mod.globs.append(u)
        elif alias and alias != "_":
            mod.imports.setdefault(alias, []).append(u)


def take_local_uses(mod: Module, toks: list[Tok]) -> list[Tok]:
    """Registers the `use` statements inside bodies as local imports; returns the other tokens."""
    out, i, n = [], 0, len(toks)
    while i < n:
        t = toks[i]
        if t.kind == "id" and t.text == "use" and i + 1 < n and toks[i + 1].text != "<":
            e = i
            while e < n and toks[e].text != ";":
                e += 1
            add_use(mod, toks, i + 1, e, "local")
            i = e + 1
            continue
        out.append(t)
        i += 1
    return out


def load_file(path: Path, crate: Crate) -> list[Tok] | None:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        crate.warnings.append(f"{path}: {e.strerror}")
        return None
    crate.files.append(path)
    return tokenize(text)


def path_attr(toks: list[Tok], attrs: list[tuple[int, int]]) -> str | None:
    for a, b in attrs:
        if b - a == 3 and toks[a].text == "path" and toks[a + 1].text == "=" and toks[a + 2].kind == "lit":
            return toks[a + 2].text.strip('"')
    return None


def child_file(mod: Module, name: str, attr: str | None) -> tuple[Path, Path]:
    """(file, directory for its own children) of `mod name;` declared in mod."""
    if attr is not None:
        base = mod.dir if mod.inline else mod.file.parent
        f = base / attr
        return f, f.parent
    d = mod.dir / name
    f = mod.dir / f"{name}.rs"
    if not f.exists() and (d / "mod.rs").exists():
        f = d / "mod.rs"
    return f, d


def parse_body(mod: Module, toks: list[Tok], i: int, end: int, crate: Crate) -> None:
    while i < end:
        j, attrs, inner_test = read_attrs(toks, i, end)
        if inner_test:  # `#![cfg(test)]`: the whole module is a test module
            mod.code.clear()
            return
        if j >= end:
            break
        test = any(attr_is_test_only(toks, a, b) for a, b in attrs)
        e = min(item_end(toks, j), end - 1)
        k, public = item_keyword(toks, j)
        kw = toks[k].text
        vis = "pub" if public else "priv"
        nxt = toks[k + 1] if k + 1 < end else None
        if kw == "mod" and nxt is not None and nxt.kind == "id":
            semi = k + 2 < end and toks[k + 2].text == ";"
            if test:
                if semi:
                    f, d = child_file(mod, nxt.text, path_attr(toks, attrs))
                    crate.test_files.add(f)
                    if f.name == "mod.rs" or d.is_dir():
                        crate.test_files.update(p for p in d.rglob("*.rs"))
                i = e + 1
                continue
            if semi:
                f, d = child_file(mod, nxt.text, path_attr(toks, attrs))
                child = Module(mod.path + (nxt.text,), f, d, mod)
                mod.children[nxt.text] = (child, vis)
                crate.modules[child.path] = child
                ctoks = load_file(f, crate)
                if ctoks is not None:
                    parse_body(child, ctoks, 0, len(ctoks), crate)
                if any(toks[a].text == "macro_use" for a, b in attrs):
                    mod.macros.update(child.macros)
            elif k + 2 < end and toks[k + 2].text == "{":
                close = match_close(toks, k + 2)
                child = Module(mod.path + (nxt.text,), mod.file, mod.dir / nxt.text, mod, inline=True)
                mod.children[nxt.text] = (child, vis)
                crate.modules[child.path] = child
                parse_body(child, toks, k + 3, close, crate)
                if any(toks[a].text == "macro_use" for a, b in attrs):
                    mod.macros.update(child.macros)
            i = e + 1
            continue
        if test:
            i = e + 1
            continue
        if kw == "use":
            add_use(mod, toks, k + 1, e, vis)
            i = e + 1
            continue
        if kw == "extern" or (kw == "crate" and k > j and toks[k - 1].text == "extern"):
            i = e + 1
            continue
        if kw in DEF_KW and nxt is not None and nxt.kind == "id" and nxt.text != "_":
            mod.items.setdefault(nxt.text, (mod.path, vis))
        elif kw == "union" and nxt is not None and nxt.kind == "id":
            mod.items.setdefault(nxt.text, (mod.path, vis))
        elif kw == "macro_rules" and nxt is not None and nxt.text == "!" and k + 2 < end:
            name = toks[k + 2].text
            mod.items.setdefault(name, (mod.path, vis))
            mod.macros.setdefault(name, mod.path)
            if any(toks[a].text == "macro_export" for a, b in attrs):
                crate.root.items.setdefault(name, (mod.path, "pub"))
        what = f"{kw} {nxt.text}" if kw in DEF_KW | {"union"} and nxt is not None else kw
        mod.code_items.append((toks[j].line, what))
        body = strip_tests(toks[i : e + 1])
        mod.code.extend(take_local_uses(mod, body))
        i = e + 1


def load_crates(crate_dir: Path) -> list[Crate]:
    src = crate_dir / "src"
    roots = [p for p in (src / "lib.rs", src / "main.rs") if p.exists()]
    roots += sorted((src / "bin").glob("*.rs")) if (src / "bin").is_dir() else []
    crates = []
    for r in roots:
        if r.name == "lib.rs" or len(roots) == 1:
            label = crate_dir.name
        elif r.name == "main.rs":
            label = f"{crate_dir.name} (bin)"
        else:
            label = f"{crate_dir.name} (bin {r.stem})"
        root = Module((), r, r.parent if r.parent.name != "bin" else r.parent, None)
        crate = Crate(label, root)
        crate.modules[()] = root
        toks = load_file(r, crate)
        if toks is not None:
            parse_body(root, toks, 0, len(toks), crate)
        if r.name == "lib.rs" and (crate_dir / "layers.toml").is_file():
            crate.layers_file = crate_dir / "layers.toml"
            crate.layers = read_layers(crate.layers_file)
        crates.append(crate)
    return crates


def read_layers(path: Path) -> list[tuple[str, list[str]]]:
    """The `[[layer]]` tables of a layers file, bottom first; a malformed file is an error naming it."""
    import tomllib

    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise SystemExit(f"error: {path}: {e}")
    layers = doc.get("layer")
    unknown = sorted(set(doc) - {"layer"})
    if unknown or not isinstance(layers, list) or not layers:
        raise SystemExit(f"error: {path}: expected one or more [[layer]] tables and nothing else")
    out = []
    for k, t in enumerate(layers):
        name, mods = t.get("name"), t.get("modules")
        if (not isinstance(name, str) or not isinstance(mods, list) or set(t) - {"name", "modules"}
                or not all(isinstance(m, str) for m in mods)):
            raise SystemExit(f"error: {path}: layer {k + 1}: expected `name` (a string) and `modules` "
                             "(a list of module names), nothing else")
        out.append((name, list(mods)))
    return out


# ---------------------------------------------------------------------------------------------
# Name resolution


class Binding(NamedTuple):
    kind: str  # 'mod' (the path is that module), 'item' (defined in mod), 'in' (an unknown name in mod), 'ext'
    mod: tuple[str, ...]


EXT = Binding("ext", ())


def is_within(inner: tuple[str, ...], outer: tuple[str, ...]) -> bool:
    return inner[: len(outer)] == outer


class Resolver:
    def __init__(self, crate: Crate):
        self.crate = crate
        self.mods = crate.modules

    def visible(self, vis: str, owner: Module, viewer: Module) -> bool:
        if vis == "pub":
            return True
        if vis == "local":
            return viewer is owner
        return is_within(viewer.path, owner.path)

    def lookup(self, m: Module, name: str, viewer: Module, more: bool, seen: set, trace: list | None = None):
        key = (m.path, name, viewer.path)
        if key in seen:
            return None
        seen.add(key)
        try:
            def child():
                c = m.children.get(name)
                if c and self.visible(c[1], m, viewer):
                    return Binding("mod", c[0].path)
                return None

            def item():
                it = m.items.get(name)
                if it and self.visible(it[1], m, viewer):
                    return Binding("item", it[0])
                return None

            for f in (child, item) if more else (item, child):
                b = f()
                if b:
                    return b
            for u in m.imports.get(name, []):
                if not self.visible(u.vis, m, viewer):
                    continue
                b = self.resolve(m, u.segs, seen) or EXT  # a head the crate does not have: another crate
                if b:
                    if trace is not None:
                        trace.append(u)
                    return b
            for g in m.globs:
                if not self.visible(g.vis, m, viewer):
                    continue
                src = self.resolve(m, g.segs, seen)
                if src and src.kind == "mod":
                    b = self.lookup(self.mods[src.mod], name, m, more, seen)
                    if b:
                        if trace is not None:
                            trace.append(g)
                        return b
            return None
        finally:
            seen.discard(key)

    def resolve(self, ctx: Module, segs: list[str], seen: set | None = None, trace: list | None = None):
        """What the path segs, written in module ctx, names (None: outside the crate, or unknown)."""
        seen = set() if seen is None else seen
        if not segs or segs[0] == "::":
            return EXT
        h, i = segs[0], 1
        if h in ("crate", "$crate"):
            cur = self.crate.root
        elif h == "self":
            cur = ctx
        elif h == "super":
            cur = ctx.parent
            while cur is not None and i < len(segs) and segs[i] == "super":
                cur, i = cur.parent, i + 1
            if cur is None:
                return None
        else:
            b = self.lookup(ctx, h, ctx, len(segs) > 1, seen, trace)
            if b is None or b.kind != "mod":
                return b
            cur = self.mods[b.mod]
        while i < len(segs):
            b = self.lookup(cur, segs[i], ctx, i < len(segs) - 1, seen)
            if b is None:
                return Binding("in", cur.path)
            if b.kind != "mod":
                return b
            cur, i = self.mods[b.mod], i + 1
        return Binding("mod", cur.path)


# ---------------------------------------------------------------------------------------------
# Edges

KEYWORDS = set("""as async await break const continue dyn else enum extern false fn for if impl in let loop
match mod move mut pub ref return static struct trait true type unsafe use where while yield box Self
bool char str i8 i16 i32 i64 i128 isize u8 u16 u32 u64 u128 usize f32 f64""".split())
_DECL_BEFORE = {"fn", "struct", "enum", "trait", "type", "static", "mod", "union", "let", "ref", "extern",
                "crate"}


def _declared(toks: list[Tok], i: int) -> bool:
    """Whether the identifier at i is being declared or bound (`fn f`, `let x`, `let mut x`), not used."""
    if i == 0:
        return False
    prev = toks[i - 1]
    if prev.kind != "id":
        return prev.text == "!" and i >= 2 and toks[i - 2].text == "macro_rules"
    if prev.text in _DECL_BEFORE:
        return True
    if prev.text in ("mut", "const"):  # `let mut x`, `const X` vs `&mut T`, `*const T`
        return not (i >= 2 and toks[i - 2].text in ("&", "*"))
    return False


@dataclass
class Evidence:
    file: Path
    line: int
    what: str


def code_paths(toks: list[Tok]):
    """(segments, line, is_macro) of every path in the tokens, visibility groups (`pub(in ...)`) aside."""
    i, n = 0, len(toks)
    while i < n:
        t = toks[i]
        if t.kind == "id" and t.text == "pub" and i + 1 < n and toks[i + 1].text == "(":
            i = match_close(toks, i + 1) + 1
            continue
        if t.kind != "id" or (t.text.startswith("$") and t.text != "$crate"):
            i += 1
            continue
        if (i and toks[i - 1].text in ("::", ".")) or _declared(toks, i):
            i += 1
            continue
        segs, j = [t.text], i + 1
        while j + 1 < n and toks[j].text == "::" and toks[j + 1].kind == "id":
            segs.append(toks[j + 1].text)
            j += 2
        line = toks[j - 1].line
        macro = j < n and toks[j].text == "!" and not (j + 1 < n and toks[j + 1].text == "=")
        field_name = j < n and toks[j].text == ":"
        if not field_name and segs[0] not in KEYWORDS:
            yield segs, line, macro
        i = j


def module_edges(res: Resolver, a: Module, add) -> None:
    deferred: list[Use] = []
    for u in a.uses:
        b = res.resolve(a, u.segs)
        if b is None or b.kind == "ext":
            continue
        if b.kind == "mod" and u.vis != "pub":
            deferred.append(u)  # a glob or a module: counted through what it is used for
        else:
            add(a, b.mod, Evidence(a.file, u.line, u.text))
    for segs, line, macro in code_paths(a.code):
        if segs[0] in ("crate", "super", "$crate") and len(segs) == 1:
            continue
        trace: list[Use] = []
        b = res.resolve(a, segs, trace=trace)
        for u in trace:
            u.used = True
        what = "::".join(segs) + ("!" if macro else "")
        if b is None:
            if macro and len(segs) == 1:  # a macro_rules! in textual scope (an ancestor's, or `#[macro_use]`)
                p = a.parent
                while p is not None:
                    if segs[0] in p.macros:
                        add(a, p.macros[segs[0]], Evidence(a.file, line, what))
                        break
                    p = p.parent
            continue
        if b.kind == "ext" or (b.kind == "mod" and len(segs) == 1 and not macro):
            continue
        via = next((u for u in trace if u.glob or u in deferred), None)
        if via is not None:
            what = f"`{what}` via `{via.text}` (line {via.line})"
        add(a, b.mod, Evidence(a.file, line, what))
    for u in deferred:
        if not u.used:
            b = res.resolve(a, u.segs)
            add(a, b.mod, Evidence(a.file, u.line, u.text + " (no use of it resolved)"))


def crate_graph(crate: Crate) -> dict[tuple[str, ...], dict[tuple[str, ...], list[Evidence]]]:
    res = Resolver(crate)
    graph: dict = {p: {} for p in crate.modules}

    def add(a: Module, b: tuple[str, ...], ev: Evidence) -> None:
        if b != a.path and b in crate.modules:
            graph[a.path].setdefault(b, []).append(ev)

    for m in crate.modules.values():
        module_edges(res, m, add)
    return graph


# ---------------------------------------------------------------------------------------------
# Cycles


def sccs(graph: dict) -> list[list]:
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            out.append(sorted(comp))

    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted((c for c in out if len(c) > 1), key=lambda c: c[0])


def elementary_cycles(graph: dict, comp: list, limit: int, cap: int = 100_000) -> tuple[list[list], int]:
    """Elementary cycles within comp, each from its smallest module: the first `limit`, and how many (counting
    stops at `cap`)."""
    order = {v: k for k, v in enumerate(comp)}
    found, total = [], 0
    for s in comp:
        allowed = {v for v in comp if order[v] >= order[s]}
        path, onpath = [s], {s}

        def dfs(v):
            nonlocal total
            for w in sorted(graph[v]):
                if total >= cap:
                    return
                if w == s:
                    total += 1
                    if len(found) < limit:
                        found.append(path + [s])
                elif w in allowed and w not in onpath:
                    path.append(w)
                    onpath.add(w)
                    dfs(w)
                    path.pop()
                    onpath.discard(w)

        dfs(s)
    found.sort(key=lambda c: (len(c), c))
    return found, total


def name_of(p: tuple[str, ...]) -> str:
    return "::".join(p) if p else "crate"


def show(p: Path) -> str:
    try:
        return os.path.relpath(p)
    except ValueError:
        return str(p)


def report(crates: list[Crate], max_cycles: int, out=None) -> tuple[int, int]:
    out = sys.stdout if out is None else out
    cycles, with_cycles = 0, 0
    for crate in crates:
        for w in crate.warnings:
            print(f"warning: {crate.label}: {w}", file=sys.stderr)
        graph = crate_graph(crate)
        comps = sccs(graph)
        if comps:
            with_cycles += 1
        for comp in comps:
            found, total = elementary_cycles(graph, comp, max_cycles)
            cycles += total
            print(f"{crate.label}: strongly connected, {len(comp)} modules, {total} cycle(s): "
                  + ", ".join(name_of(v) for v in comp), file=out)
            for cyc in found:
                print(f"{crate.label}: " + " -> ".join(name_of(v) for v in cyc), file=out)
                for a, b in zip(cyc, cyc[1:]):
                    evs = sorted(graph[a][b], key=lambda e: e.line)
                    more = f" (+{len(evs) - 1} more)" if len(evs) > 1 else ""
                    e = evs[0]
                    print(f"    {name_of(a)} -> {name_of(b)}: {show(e.file)}:{e.line}: {e.what}{more}", file=out)
            if total > len(found):
                print(f"    ... and {total - len(found)} more cycle(s) among these modules (--max-cycles)", file=out)
    print(f"{cycles} cycle(s) in {with_cycles} crate(s)", file=out)
    return cycles, with_cycles


def layer_violations(crate: Crate) -> list[str]:
    """What breaks the crate's declared layers: upward edges, modules in no layer or in two, names of
    no module. Empty when the crate declares none."""
    if crate.layers is None:
        return []
    where = show(crate.layers_file)
    found, rank, layer_of = [], {}, {}
    for k, (name, mods) in enumerate(crate.layers):
        for m in mods:
            if m in layer_of:
                found.append(f"{where}: `{m}` is in layer {layer_of[m]} and in layer {name}")
            rank[m], layer_of[m] = k, name
    tops = {p[0] for p in crate.modules if p}
    for m in sorted(tops - set(layer_of)):
        found.append(f"{where}: module `{m}` is in no layer; add it to the layer it belongs to")
    for m in sorted(set(layer_of) - tops):
        found.append(f"{where}: `{m}` is no top-level module of {crate.label}")
    graph = crate_graph(crate)
    for a in sorted(graph):
        for b in sorted(graph[a]):
            if a and b and a[0] in rank and b[0] in rank and rank[b[0]] > rank[a[0]]:
                e = min(graph[a][b], key=lambda e: e.line)
                found.append(f"{name_of(a)} ({layer_of[a[0]]}) -> {name_of(b)} ({layer_of[b[0]]}): "
                             f"{show(e.file)}:{e.line}: {e.what}")
    return found


def report_each(crates: list[Crate], found_of, summary: str, out=None) -> int:
    """Prints `crate: line` for each line `found_of(crate)` gives, then `summary` with the count; returns it."""
    out = sys.stdout if out is None else out
    n = 0
    for crate in crates:
        for line in found_of(crate):
            n += 1
            print(f"{crate.label}: {line}", file=out)
    print(summary.format(n=n), file=out)
    return n


def report_layers(crates: list[Crate], out=None) -> int:
    checked = sum(c.layers is not None for c in crates)
    return report_each(crates, lambda c: (f"layer: {v}" for v in layer_violations(c)),
                       f"{{n}} layer violation(s) in {checked} crate(s) that declare layers", out)


def code_in_mod_rs(crate: Crate) -> list[str]:
    """The production items of each `mod.rs` that are not `mod` or `use` lines: such a file names its
    children and re-exports what they define, and the code lives in them."""
    found = []
    for m in sorted(crate.modules.values(), key=lambda m: str(m.file)):
        if m.file.name == "mod.rs":  # an inline `mod x { ... }` in it too
            found += [f"code in mod.rs {show(m.file)}:{line}: {what}" for line, what in m.code_items]
    return found


def report_mod_rs(crates: list[Crate], out=None) -> int:
    return report_each(crates, code_in_mod_rs, "{n} item(s) of code in a mod.rs (it holds only `mod` and `use` lines)", out)


def internal_globs(crate: Crate) -> list[Use]:
    """The production glob imports of a crate's own modules (`use super::*`, `pub use child::*`,
    `use crate::x::*`): each hides which names a module takes from which. A glob over another
    crate (`burn::prelude::*`) is that crate's prelude and not counted."""
    found = []
    for m in crate.modules.values():
        for g in m.globs:
            head = g.segs[0] if g.segs else "self"
            if head in ("crate", "super", "self") or head in m.children:
                found.append(g)
    return sorted(found, key=lambda g: (str(g.module.file), g.line))


def report_globs(crates: list[Crate], out=None) -> int:
    return report_each(
        crates,
        lambda c: (f"glob import {show(g.module.file)}:{g.line}: use {'::'.join(g.segs)}::*" for g in internal_globs(c)),
        "{n} glob import(s) of a crate's own modules in production code", out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("crates", nargs="*", type=Path, help="crate directories (default: every crate under crates/)")
    ap.add_argument("--max-cycles", type=int, default=50, help="cycles printed per strongly connected group")
    ap.add_argument("--cycles-only", action="store_true", help="check cycles only, not glob imports, layers or mod.rs files")
    args = ap.parse_args(argv)
    dirs = args.crates
    if not dirs:
        base = Path("crates")
        if not base.is_dir():
            base = Path(__file__).resolve().parent.parent / "crates"
        dirs = sorted(p for p in base.iterdir() if (p / "src").is_dir())
    crates = [c for d in dirs for c in load_crates(d)]
    cycles, _ = report(crates, args.max_cycles)
    globs = 0 if args.cycles_only else report_globs(crates)
    layers = 0 if args.cycles_only else report_layers(crates)
    mod_rs = 0 if args.cycles_only else report_mod_rs(crates)
    return 1 if cycles or globs or layers or mod_rs else 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BrokenPipeError:
        # The reader went away (`| head`): nothing left to say, and not a failure.
        sys.stderr.close()
        sys.exit(0)
