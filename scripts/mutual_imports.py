#!/usr/bin/env python3
"""Pairs of modules of a crate that name each other: `python3 scripts/mutual_imports.py [CRATE_DIR ...]`.

A module's dependencies are the `crate::…` and `super::…` paths in its code (comments and `#[cfg(test)] mod tests`
aside), resolved to the longest module of the crate they name. Prints one line per pair of modules where each names
the other (a direct import circle) and exits 1 if there is one; a crate's root (`lib`) is left out, as every module
sits below it.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path


def modules(src: Path) -> dict[str, str]:
    """Module path (`maml::run`) → its code, without comments and test modules."""
    out = {}
    for f in sorted(src.rglob("*.rs")):
        parts = list(f.relative_to(src).with_suffix("").parts)
        if parts[-1] in ("mod", "lib", "main"):
            parts = parts[:-1]
        text = re.split(r"#\[cfg\(test\)\]\s*mod tests", f.read_text())[0]
        code = "\n".join(l for l in text.splitlines() if not l.strip().startswith("//"))
        out["::".join(parts)] = code
    return out


def resolve(path: list[str], known: set[str]) -> str | None:
    for n in range(len(path), 0, -1):
        m = "::".join(path[:n])
        if m in known:
            return m
    return None


def deps(name: str, code: str, known: set[str]) -> set[str]:
    found = set()
    me = name.split("::") if name else []
    for m in re.finditer(r"\b(crate|super)::((?:\w+::)*\w+)", code):
        path = m.group(2).split("::")
        if m.group(1) == "super":
            path = me[:-1] + path
        target = resolve(path, known)
        if target and target != name and not name.startswith(target + "::"):
            found.add(target)
    for m in re.finditer(r"use crate::\{([^}]*)\}", code, re.S):
        for item in m.group(1).split(","):
            target = resolve(item.strip().split("::"), known)
            if target and target != name:
                found.add(target)
    return found


def main() -> int:
    crates = [Path(a) for a in sys.argv[1:]] or sorted(Path("crates").glob("*"))
    circles = 0
    for crate in crates:
        mods = modules(crate / "src")
        known = set(mods) - {""}
        graph = {n: deps(n, c, known) for n, c in mods.items() if n}
        for a in sorted(graph):
            for b in sorted(graph[a]):
                if a < b and a in graph.get(b, set()):
                    print(f"{crate.name}: {a} <-> {b}")
                    circles += 1
    print(f"{circles} mutual import(s)")
    return 1 if circles else 0


if __name__ == "__main__":
    sys.exit(main())
