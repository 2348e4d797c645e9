"""The .pyi stubs match the compiled module (mypy.stubtest), and the package type-checks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import mcqr_env

pytest.importorskip("mypy")


def test_stubtest() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "mcqr_env"], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_py_typed_is_installed() -> None:
    pkg = Path(mcqr_env.__file__).parent
    assert (pkg / "py.typed").exists() and (pkg / "_native.pyi").exists()
