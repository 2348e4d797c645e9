"""The type stubs cover the compiled module: every public name and Model member."""

from __future__ import annotations

import ast
from pathlib import Path

import mcqr_learn
import mcqr_learn._native as native

STUB = Path(mcqr_learn.__file__).with_name("_native.pyi")


def test_stub_names_match_the_module() -> None:
    tree = ast.parse(STUB.read_text())
    names = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    names |= {n.target.id for n in tree.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name) and not n.target.id.startswith("_")}
    public = {n for n in dir(native) if not n.startswith("_")}
    assert public - names == set(), "in the module, not in the stubs"
    assert names - public == set(), "in the stubs, not in the module"
    model = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Model")
    members = {n.name for n in model.body if isinstance(n, ast.FunctionDef)}
    assert {m for m in dir(native.Model) if not m.startswith("_")} <= members


def test_the_package_is_typed() -> None:
    assert STUB.with_name("py.typed").exists()
