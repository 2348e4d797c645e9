#!/usr/bin/env python3
"""Self-test of scripts/sizes.py on a toy workspace: `python3 scripts/test_sizes.py`."""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
import unittest
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import sizes  # noqa: E402


def fn_of(name: str, lines: int, tricky: bool = False) -> str:
    """A function of exactly `lines` lines (from `fn` to its closing brace)."""
    body = [f"    let x{k} = {k};" for k in range(lines - 2)]
    if tricky:  # unbalanced braces where only a token-aware count gets them right
        body[:6] = [
            '    let s = "{{{ not a block";',
            "    let c = '{';",
            "    // a comment with { an open brace",
            '    let r = r#"}"# ; let q = \'"\'; let e = \'\\\'\';',
            "    /* { /* nested { */ } */",
            "    let b = b'{'; let t = \"\\\"{\";",
        ]
    return "\n".join([f"pub fn {name}() {{", *body, "}"]) + "\n"


def toy_workspace(tmp: Path) -> Path:
    src = tmp / "crates" / "toy" / "src"
    src.mkdir(parents=True)
    lib = (
        "//! A toy crate.\n"
        "#[cfg(test)]\nmod more;\n"
        + fn_of("long101", 101)
        + fn_of("ok100", 100, tricky=True)
        + "pub struct Foo;\nimpl Foo {\n" + fn_of("method", 102).replace("pub fn", "    pub fn") + "}\n"
        + "pub trait T { fn declared(&self); }\n"
        + "#[cfg(test)]\nmod tests {\n" + fn_of("long_test", 150) + "}\n"
        + "#[test]\n" + fn_of("lone_test", 120)
    )
    (src / "lib.rs").write_text(lib)
    (src / "more.rs").write_text(fn_of("in_test_file", 900))  # a test module's file
    (src / "tests").mkdir()
    (src / "tests" / "helper.rs").write_text(fn_of("under_tests_dir", 200))
    cli = tmp / "crates" / "mcqr-cli" / "src"
    cli.mkdir(parents=True)
    (cli / "main.rs").write_text(fn_of("main", 30) + "#[cfg(test)]\nmod tests {\n" + fn_of("t", 50) + "}\n")
    return tmp


def run(tmp: Path, *args: str) -> tuple[int, str]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = sizes.main(["--root", str(tmp), *args])
    return rc, buf.getvalue()


class Sizes(unittest.TestCase):
    def setUp(self):
        self._tmp = tempfile.TemporaryDirectory()
        self.root = toy_workspace(Path(self._tmp.name))

    def tearDown(self):
        self._tmp.cleanup()

    def test_function_lengths(self):
        rc, out = run(self.root)
        self.assertEqual(rc, 0, out)
        self.assertRegex(out, r"lib\.rs:4: long101: 101 lines")
        self.assertNotIn("ok100", out)  # exactly at the limit, braces in literals and comments not counted
        self.assertRegex(out, r"lib\.rs:\d+: Foo::method: 102 lines")
        for hidden in ("long_test", "lone_test", "in_test_file", "under_tests_dir", "declared"):
            self.assertNotIn(hidden, out)
        self.assertIn("functions over 100 lines: 2\n", out)

    def test_exact_lengths(self):
        toks, _, _ = sizes.production_tokens(fn_of("ok100", 100, tricky=True) + fn_of("after", 7))
        got = {f.name: f.length for f in sizes.functions(toks, Path("x.rs"))}
        self.assertEqual(got, {"ok100": 100, "after": 7})

    def test_file_lines_exclude_test_module(self):
        text = (self.root / "crates/toy/src/lib.rs").read_text()
        total = text.count("\n")
        test_lines = 2 + 2 + 150 + 1 + 1 + 120  # `#[cfg(test)] mod more;`, the tests block, `#[test]` fn
        _, removed, counted = sizes.production_tokens(text)
        self.assertEqual(counted, total)
        self.assertEqual(len(removed), test_lines)
        rc, out = run(self.root, "--max-file", str(total - test_lines - 1))
        self.assertIn(f"lib.rs: {total - test_lines} production lines ({total} in all)", out)
        self.assertNotIn("more.rs", out)  # 900 lines, but a test module's file
        rc, out = run(self.root, "--max-file", str(total - test_lines))
        self.assertIn("files over", out)
        self.assertNotIn("lib.rs:", out.split("functions over")[0])

    def test_check_and_cli_limit(self):
        rc, out = run(self.root, "--check")
        self.assertEqual(rc, 1, out)  # the long functions
        self.assertIn("crates/mcqr-cli/src: 30 production lines (83 in all, 1 file(s)): within the limit of 1500", out)
        rc, out = run(self.root, "--check", "--max-fn", "200")
        self.assertEqual(rc, 0, out)
        rc, out = run(self.root, "--check", "--max-fn", "200", "--max-cli", "29")
        self.assertEqual(rc, 1, out)
        self.assertIn("over the limit of 29", out)
        rc, out = run(self.root, "--max-fn", "200", "--max-cli", "29")
        self.assertEqual(rc, 0, out)  # without --check it only prints
        # --check-files: the files and functions only; the CLI's count is printed.
        rc, out = run(self.root, "--check-files", "--max-fn", "200", "--max-cli", "29")
        self.assertEqual(rc, 0, out)
        self.assertIn("over the limit of 29", out)
        rc, out = run(self.root, "--check-files", "--max-cli", "29")
        self.assertEqual(rc, 1, out)  # the long functions


if __name__ == "__main__":
    unittest.main()
