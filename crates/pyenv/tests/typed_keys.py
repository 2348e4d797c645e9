"""The keys of the stub's TypedDicts (`mcqr_env/_native.pyi`), read with `ast`: the tests
check the compiled module's dicts against the stub, so a key is declared once, in the stub,
and a key the stub lacks (or lists in vain) fails a test."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Set

import mcqr_env


def typed_dict_keys(name: str) -> Set[str]:
    """The keys of the TypedDict `name` of the stub, its bases' included."""
    stub = Path(mcqr_env.__file__).parent / "_native.pyi"
    for node in ast.parse(stub.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.ClassDef) and node.name == name:
            own = {s.target.id for s in node.body if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name)}
            bases = [b.id for b in node.bases if isinstance(b, ast.Name) and b.id != "TypedDict"]
            return own.union(*(typed_dict_keys(b) for b in bases))
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == name for t in node.targets):
            # The functional form, `_X = TypedDict("_X", {"key": type, ...})`.
            call = node.value
            assert isinstance(call, ast.Call) and isinstance(call.args[1], ast.Dict), name
            return {k.value for k in call.args[1].keys if isinstance(k, ast.Constant)}
    raise KeyError(f"{name}: no TypedDict of that name in {stub}")
