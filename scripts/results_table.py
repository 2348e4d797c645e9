#!/usr/bin/env python3
"""The first table of RESULTS.md, from the committed runs' claims.json: every claim × run with
its three answers (direction; the paper's size; equivalence at δ).

    python3 scripts/results_table.py [RUN ...]   (default: the committed runs with rows)

Each cell is `direction · size · equivalence`, abbreviated: direction S (supported), C
(contradicted), I (inconclusive), `I₃` (inconclusive: needs ≥ 3 seeds); size `excl` (the
paper's size is excluded by every comparison's interval), `cons` (every one holds it),
`mixed` (some exclude it), `—` (the paper reports no size, or no interval); equivalence `≡`
(no effect as large as δ: every comparison's 90% interval inside ±δ), `≢` (not shown), `—`
(no interval). A claim the run has no comparison of (it evaluates none of its learners, or not
the epochs the claim reads) is
`— · — · —`. Nothing is typed by hand: every cell is read from a committed claims.json,
which `mcqr-cli report DIR` recomputes from the run's rows.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

RUNS = [
    ("quick", "docs/results/quick-ctde"),
    ("meta-question", "docs/results/meta-question"),
    ("paper-table1", "docs/results/paper-table1"),
    ("medium", "docs/results/medium"),
    ("medium (authors)", "docs/results/medium-authors"),
    ("quick, earlier", "docs/results/quick-paper"),
    ("quick, earlier (authors)", "docs/results/quick-authors"),
]


def direction(c: dict) -> str:
    if c.get("equivalence") == "no-comparison":
        return "—"
    v = c.get("verdict", "inconclusive")
    if v == "supported":
        return "**S**"
    if v == "contradicted":
        return "**C**"
    if c.get("size") == "needs-seeds" or c.get("equivalence") == "needs-seeds":
        return "I₃"
    return "I"


def size(c: dict) -> str:
    s = c.get("size")
    return {"excluded": "excl", "consistent": "cons", "mixed": "mixed"}.get(s, "—")


def equivalence(c: dict) -> str:
    e = c.get("equivalence")
    return {"no-effect-as-large-as-delta": "≡", "not-shown": "≢"}.get(e, "—")


def main(argv: list[str]) -> int:
    root = Path(__file__).resolve().parent.parent
    runs = [(a, a) for a in argv] if argv else RUNS
    table: dict[str, dict[str, str]] = {}
    order: list[str] = []
    for name, rel in runs:
        path = root / rel / "claims.json"
        claims = json.loads(path.read_text())
        for c in claims:
            cid = c["id"]
            if cid not in table:
                table[cid] = {}
                order.append(cid)
            table[cid][name] = f"{direction(c)} · {size(c)} · {equivalence(c)}"
    names = [n for n, _ in runs]
    print("| claim | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for cid in order:
        print(f"| `{cid}` | " + " | ".join(table[cid].get(n, "n/a") for n in names) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
