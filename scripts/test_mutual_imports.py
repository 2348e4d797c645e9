#!/usr/bin/env python3
"""Self-test of scripts/mutual_imports.py on planted toy crates: `python3 scripts/test_mutual_imports.py`."""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
import textwrap
import unittest
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mutual_imports as mi  # noqa: E402


def run_on(files: dict[str, str], name: str = "toy", flags: tuple[str, ...] = ("--cycles-only",)) -> tuple[int, str]:
    """Writes the crate (paths relative to its src/) in a temporary directory; runs the check on it."""
    with tempfile.TemporaryDirectory() as tmp:
        crate = Path(tmp) / name
        for rel, text in files.items():
            p = crate / "src" / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(textwrap.dedent(text))
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = mi.main([*flags, str(crate)])
        return rc, buf.getvalue()


class Cycles(unittest.TestCase):
    def assertCycle(self, out: str, cycle: str) -> None:
        self.assertIn(f"toy: {cycle}\n", out)

    def test_a_three_module_cycle(self):
        rc, out = run_on({
            "lib.rs": "pub mod a;\npub mod b;\npub mod c;\n",
            "a.rs": "use crate::b::X;\npub struct Z;\npub fn fa(_: X) {}\n",
            "b.rs": "use crate::c::W;\npub struct X;\npub fn fb(_: W) {}\n",
            "c.rs": "use crate::a::Z;\npub struct W;\npub fn fc(_: Z) {}\n",
        })
        self.assertEqual(rc, 1, out)
        self.assertCycle(out, "a -> b -> c -> a")
        self.assertIn("a -> b: ", out)
        self.assertRegex(out, r"b -> c: \S*b\.rs:1: use crate::c::W")
        self.assertRegex(out, r"c -> a: \S*c\.rs:1: use crate::a::Z")
        self.assertTrue(out.endswith("1 cycle(s) in 1 crate(s)\n"), out)

    def test_b_glob_hidden_pair(self):
        rc, out = run_on({
            "lib.rs": "mod p;\n",
            "p/mod.rs": """\
                mod child;
                pub use child::*;
                pub struct Shared;
            """,
            "p/child.rs": """\
                use super::*;
                pub fn make() -> Shared { Shared }
            """,
        })
        self.assertEqual(rc, 1, out)
        self.assertCycle(out, "p -> p::child -> p")
        self.assertIn("pub use child::*", out)
        self.assertIn("`Shared` via `use super::*` (line 1)", out)

    def test_b_glob_through_parent_reaching_only_std_is_no_edge(self):
        # the child names only what the parent imported from std: no edge back to the parent
        rc, out = run_on({
            "lib.rs": "mod p;\n",
            "p/mod.rs": """\
                use std::collections::HashMap;
                mod child;
                pub use child::*;
                pub fn local() {}
            """,
            "p/child.rs": """\
                use super::*;
                pub fn make() -> HashMap<u8, u8> { HashMap::new() }
            """,
        })
        self.assertEqual(rc, 0, out)

    def test_b_glob_through_parent_to_sibling(self):
        rc, out = run_on({
            "lib.rs": "mod p;\n",
            "p/mod.rs": "mod one;\nmod two;\npub use one::*;\npub use two::*;\n",
            "p/one.rs": "use super::*;\npub fn f() { g() }\n",
            "p/two.rs": "use super::*;\npub fn g() {}\npub fn h() { f() }\n",
        })
        self.assertEqual(rc, 1, out)
        self.assertCycle(out, "p::one -> p::two -> p::one")
        self.assertNotIn("p::one -> p\n", out)

    def test_c_reexport_hidden_edge(self):
        rc, out = run_on({
            "lib.rs": "pub mod a;\npub mod p;\n",
            "a.rs": "pub struct Y;\npub fn fa() -> crate::p::X { crate::p::X }\n",
            "p/mod.rs": "mod q;\npub use q::X;\n",
            "p/q.rs": "pub struct X;\npub fn fq(_: crate::a::Y) {}\n",
        })
        self.assertEqual(rc, 1, out)
        self.assertCycle(out, "a -> p::q -> a")
        self.assertNotIn("a -> p\n", out)
        self.assertNotIn("a -> p: ", out)

    def test_c_reexport_through_glob_and_rename(self):
        rc, out = run_on({
            "lib.rs": "pub mod a;\npub mod p;\npub mod q;\npub use p::Renamed;\n",
            "a.rs": "pub struct Y;\npub fn fa() { let _ = crate::Renamed; }\n",
            "p.rs": "pub use crate::q::*;\npub use crate::q::X as Renamed;\n",
            "q.rs": "use crate::a::Y;\npub struct X;\n",
        })
        self.assertEqual(rc, 1, out)
        self.assertCycle(out, "a -> q -> a")

    def test_d_clean_crate(self):
        rc, out = run_on({
            "lib.rs": "pub mod a;\npub mod b;\npub mod c;\npub use a::A;\n",
            "a.rs": "use crate::b::B;\npub struct A(B);\n",
            "b.rs": "use crate::c::C;\npub struct B(C);\n",
            "c.rs": "pub struct C;\npub fn c() -> crate::c::C { C }\n",
        })
        self.assertEqual(rc, 0, out)
        self.assertEqual(out, "0 cycle(s) in 0 crate(s)\n")

    def test_e_tests_and_comments_make_no_edge(self):
        rc, out = run_on({
            "lib.rs": "pub mod a;\npub mod b;\n",
            "a.rs": "use crate::b::B;\npub struct A;\npub fn fa(_: B) {}\n",
            "b.rs": """\
                //! Doc: [`crate::a::A`] and use crate::a::A;
                // use crate::a::A;
                /* crate::a::A /* nested */ crate::a::A */
                /// crate::a::A
                pub struct B;
                pub const S: &str = "crate::a::A";
                pub const R: &str = r#"use crate::a::A; "quoted" crate::a::fa()"#;
                pub const C: char = '{';
                pub const Q: char = '"';
                pub fn lifetimes<'a>(x: &'a str) -> &'a str { x }
                #[cfg(test)]
                mod tests {
                    use crate::a::A;
                    fn t() { crate::a::fa(crate::b::B); }
                }
                #[cfg(test)]
                mod more_tests;
                #[cfg(all(test, unix))]
                fn helper() -> crate::a::A { crate::a::A }
                #[test]
                fn lone_test() { crate::a::fa(B); }
            """,
            "b/more_tests.rs": "use crate::a::A;\nuse super::*;\n",
        })
        self.assertEqual(rc, 0, out)

    def test_e_cfg_not_test_is_kept(self):
        rc, out = run_on({
            "lib.rs": "pub mod a;\npub mod b;\n",
            "a.rs": "use crate::b::B;\npub struct A;\npub fn fa(_: B) {}\n",
            "b.rs": "pub struct B;\n#[cfg(not(test))]\npub fn f() -> crate::a::A { crate::a::A }\n",
        })
        self.assertEqual(rc, 1, out)
        self.assertCycle(out, "a -> b -> a")

    def test_f_inline_modules(self):
        rc, out = run_on({
            "lib.rs": """\
                pub mod top;
                pub mod outer {
                    pub mod inner {
                        use crate::top::T;
                        pub struct I;
                        pub fn fi(_: T) {}
                    }
                    pub mod deep;
                }
            """,
            "top.rs": "pub struct T;\npub fn ft(_: crate::outer::inner::I) {}\n",
            "outer/deep.rs": "pub fn fd() { super::super::top::ft(super::inner::I) }\n",
        })
        self.assertEqual(rc, 1, out)
        self.assertCycle(out, "outer::inner -> top -> outer::inner")


class Paths(unittest.TestCase):
    def graph(self, files):
        with tempfile.TemporaryDirectory() as tmp:
            crate = Path(tmp) / "toy"
            for rel, text in files.items():
                p = crate / "src" / rel
                p.parent.mkdir(parents=True, exist_ok=True)
                p.write_text(textwrap.dedent(text))
            (c,) = mi.load_crates(crate)
            g = mi.crate_graph(c)
            return {(mi.name_of(a), mi.name_of(b)) for a in g for b in g[a]}

    def test_path_forms(self):
        edges = self.graph({
            "lib.rs": "pub mod a;\npub mod z;\npub fn root_fn() {}\n",
            "a/mod.rs": """\
                mod b;
                mod c;
                mod d;
                mod e;
                use self::b::B;
                use c::{C, self as cc};
                pub use d::*;
                pub struct A;
                fn f() { e::run(); let _ = cc::C; }
            """,
            "a/b.rs": "pub struct B;\npub fn g() { super::super::z::Z::new(); }\n",
            "a/c.rs": "pub struct C;\nuse crate::{z::{self, *}, a::{A}};\n",
            "a/d.rs": "pub fn d() { crate::root_fn() }\n",
            "a/e.rs": "pub fn run() {}\n",
            "z.rs": "pub struct Z;\nimpl Z { pub fn new() -> Self { Z } }\n",
        })
        for e in [("a", "a::b"), ("a", "a::c"), ("a", "a::d"), ("a", "a::e"), ("a::b", "z"), ("a::c", "z"),
                  ("a::c", "a"), ("a::d", "crate")]:
            self.assertIn(e, edges)
        self.assertNotIn(("crate", "a"), edges)  # `mod a;` alone is not an edge
        self.assertNotIn(("a", "a"), edges)

    def test_inline_module_file_child(self):
        edges = self.graph({
            "lib.rs": "pub mod top;\npub mod outer {\n    pub mod inner { pub struct I; }\n    pub mod deep;\n}\n",
            "top.rs": "pub fn ft() {}\n",
            "outer/deep.rs": "pub fn fd() { super::super::top::ft(); let _ = super::inner::I; }\n",
        })
        self.assertIn(("outer::deep", "top"), edges)  # outer/deep.rs was found and read
        self.assertIn(("outer::deep", "outer::inner"), edges)

    def test_module_import_used_and_unused(self):
        edges = self.graph({
            "lib.rs": "pub mod a;\npub mod m;\npub mod n;\n",
            "m/mod.rs": "mod inner;\npub use inner::X;\n",
            "m/inner.rs": "pub struct X;\n",
            "n.rs": "pub struct N;\n",
            "a.rs": "use crate::m;\nuse crate::n;\npub fn f() -> m::X { m::X }\n",
        })
        self.assertIn(("a", "m::inner"), edges)  # through the module import, to the definer
        self.assertNotIn(("a", "m"), edges)
        self.assertIn(("a", "n"), edges)  # an import that nothing resolves through still counts

    def test_textual_macro_scope(self):
        edges = self.graph({
            "main.rs": "#[macro_use]\nmod out;\nmod cmd;\nfn main() { cmd::run() }\n",
            "out.rs": "macro_rules! say { () => { $crate::out::write() }; }\npub fn write() {}\n",
            "cmd.rs": "pub fn run() { say!(); }\n",
        })
        self.assertIn(("cmd", "out"), edges)
        self.assertNotIn(("out", "out"), edges)

    def test_lexer(self):
        toks = mi.tokenize("let s = r##\"a\"#b\"##; let c = '\\''; x::<'a>(b'{', \"}\\\"\"); /* /* */ */ y")
        texts = [t.text for t in toks if t.kind == "id"]
        self.assertEqual(texts, ["let", "s", "let", "c", "x", "y"])
        self.assertEqual([t.kind for t in toks if t.text == "'a"], ["lt"])


class Globs(unittest.TestCase):
    def test_a_glob_of_the_crates_own_modules_is_reported(self):
        rc, out = run_on({
            "lib.rs": "mod p;\n",
            "p/mod.rs": "mod one;\npub use one::*;\n",
            "p/one.rs": "use super::super::q::*;\npub fn f() {}\n",
            "q.rs": "pub fn g() {}\n",
        } | {"lib.rs": "mod p;\nmod q;\n"}, flags=())
        self.assertEqual(rc, 1, out)
        self.assertRegex(out, r"toy: glob import \S*p/mod\.rs:2: use one::\*")
        self.assertRegex(out, r"toy: glob import \S*p/one\.rs:1: use super::super::q::\*")
        self.assertIn("\n2 glob import(s) of a crate's own modules in production code\n", out)

    def test_an_external_prelude_and_a_test_modules_glob_are_not(self):
        rc, out = run_on({
            "lib.rs": "use burn::prelude::*;\npub fn f() {}\n#[cfg(test)]\nmod tests {\n    use super::*;\n}\n",
        }, flags=())
        self.assertEqual(rc, 0, out)
        self.assertIn("0 glob import(s)", out)


LAYERS = """\
[[layer]]
name = "ground"
modules = ["io"]

[[layer]]
name = "stages"
modules = ["stage"]

[[layer]]
name = "top"
modules = ["plan"]
"""


class Layers(unittest.TestCase):
    def test_downward_edges_pass(self):
        rc, out = run_on({
            "../layers.toml": LAYERS,
            "lib.rs": "pub mod io;\npub mod stage;\npub mod plan;\n",
            "io.rs": "pub fn w() {}\n",
            "stage/mod.rs": "mod run;\npub use run::go;\n",
            "stage/run.rs": "pub fn go() { crate::io::w() }\n",
            "plan.rs": "use crate::stage::go;\npub fn p() { go(); crate::io::w() }\n",
        }, flags=())
        self.assertEqual(rc, 0, out)
        self.assertIn("0 layer violation(s) in 1 crate(s) that declare layers", out)

    def test_a_stage_reaching_up_into_the_plan_is_caught_even_in_a_submodule_or_a_glob(self):
        rc, out = run_on({
            "../layers.toml": LAYERS,
            "lib.rs": "pub mod io;\npub mod stage;\npub mod plan;\n",
            "io.rs": "pub fn w() { crate::plan::p() }\n",
            "stage/mod.rs": "mod run;\npub fn s() {}\n",
            "stage/run.rs": "use crate::plan::*;\npub fn go() { p() }\n",
            "plan.rs": "pub fn p() { crate::stage::s() }\n",
        }, flags=("--max-cycles", "5"))
        self.assertEqual(rc, 1, out)
        self.assertRegex(out, r"toy: layer: io \(ground\) -> plan \(top\): \S*io\.rs:1: ")
        self.assertRegex(out, r"toy: layer: stage::run \(stages\) -> plan \(top\): \S*stage/run\.rs:2: ")
        self.assertIn("2 layer violation(s) in 1 crate(s) that declare layers", out)

    def test_a_re_export_cannot_hide_an_upward_edge(self):
        rc, out = run_on({
            "../layers.toml": LAYERS,
            "lib.rs": "pub mod io;\npub mod stage;\npub mod plan;\n",
            "io.rs": "pub fn w() {}\n",
            "stage.rs": "pub use crate::plan::P;\n",
            "plan.rs": "pub struct P;\n",
        }, flags=())
        self.assertEqual(rc, 1, out)
        self.assertRegex(out, r"toy: layer: stage \(stages\) -> plan \(top\): \S*stage\.rs:1: pub use crate::plan::P")

    def test_every_module_is_in_exactly_one_layer_and_every_name_is_a_module(self):
        rc, out = run_on({
            "../layers.toml": LAYERS.replace('["plan"]', '["plan", "io", "gone"]'),
            "lib.rs": "pub mod io;\npub mod stage;\npub mod plan;\npub mod extra;\n",
            "io.rs": "", "stage.rs": "", "plan.rs": "", "extra.rs": "",
        }, flags=())
        self.assertEqual(rc, 1, out)
        self.assertIn("`io` is in layer ground and in layer top", out)
        self.assertIn("module `extra` is in no layer", out)
        self.assertIn("`gone` is no top-level module of toy", out)

    def test_a_malformed_layers_file_is_an_error_naming_it(self):
        for text in ("[[layer]]\nname = 1\nmodules = []\n", "layer = 3\n", "[[layer\n", "other = 1\n"):
            with self.subTest(text=text), self.assertRaises(SystemExit) as e:
                run_on({"../layers.toml": text, "lib.rs": ""}, flags=())
            self.assertIn("layers.toml", str(e.exception.code))

    def test_the_repositorys_own_layers_hold(self):
        crate = Path(__file__).resolve().parent.parent / "crates" / "mcqr-exp"
        (c,) = [c for c in mi.load_crates(crate) if c.layers is not None]
        self.assertEqual(mi.layer_violations(c), [])
        names = [n for n, _ in c.layers]
        self.assertLess(names.index("stages"), names.index("orchestration"))


class ModRs(unittest.TestCase):
    def test_a_mod_rs_with_only_mod_and_use_lines_and_tests_passes(self):
        rc, out = run_on({
            "lib.rs": "pub mod p;\nfn root_code() {}\n",
            "p/mod.rs": "//! Docs.\nmod a;\npub use a::f;\n#[cfg(test)]\nmod tests {\n    fn t() {}\n}\n",
            "p/a.rs": "pub fn f() {}\n",
        }, flags=())
        self.assertEqual(rc, 0, out)
        self.assertIn("0 item(s) of code in a mod.rs", out)

    def test_code_in_a_mod_rs_is_reported_with_its_line(self):
        rc, out = run_on({
            "lib.rs": "pub mod p;\n",
            "p/mod.rs": "mod a;\npub use a::f;\n\npub struct S;\nimpl S {\n    pub fn g() {}\n}\nmod inner {\n    pub fn h() {}\n}\n",
            "p/a.rs": "pub fn f() {}\n",
        }, flags=())
        self.assertEqual(rc, 1, out)
        self.assertRegex(out, r"toy: code in mod\.rs \S*p/mod\.rs:4: struct S\n")
        self.assertRegex(out, r"toy: code in mod\.rs \S*p/mod\.rs:5: impl\n")
        self.assertRegex(out, r"toy: code in mod\.rs \S*p/mod\.rs:9: fn h\n")
        self.assertIn("3 item(s) of code in a mod.rs", out)


if __name__ == "__main__":
    unittest.main()
