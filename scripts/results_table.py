#!/usr/bin/env python3
"""The study's in-silico table (HM-MARL-1 / SA-RL-1 on patient-01) beside ours, for
docs/results.md, from `hmmarl eval --json` reports.

    python3 scripts/results_table.py --hm results/hm-marl-1.json [--sa results/sa-rl-1.json]

Prints Markdown: per long task SR / PT / PR (mean ± sd over episodes) of ours and the paper's
(Table "in silico evaluation on a single patient vasculature").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

TASKS = ["A12R", "A23R", "A123R", "A12L", "A23L", "A123L"]
# The paper's table, one row per task: HM-MARL-1 SR (%), PT (s), PR (%), then SA-RL-1's.
PAPER_ROWS = """
A12R  | 100 ± 0 | 40.1 ± 33.8 | -       | 98 ± 14 | 33.2 ± 18.3  | 47 ± 14
A23R  | 100 ± 0 | 22.3 ± 9.9  | -       | 78 ± 42 | 50.1 ± 43.6  | 22 ± 13
A123R | 100 ± 0 | 44.3 ± 31.1 | -       | 0 ± 0   | -            | 18 ± 21
A12L  | 100 ± 0 | 45.9 ± 29.6 | -       | 18 ± 39 | 106.0 ± 41.9 | 66 ± 21
A23L  | 94 ± 24 | 42.8 ± 31.0 | 70 ± 16 | 70 ± 46 | 37.5 ± 28.4  | 28 ± 27
A123L | 84 ± 37 | 60.1 ± 23.0 | 75 ± 22 | 0 ± 0   | -            | 20 ± 28
"""
PAPER = {
    cells[0]: cells[1:]
    for cells in ([c.strip() for c in line.split("|")] for line in PAPER_ROWS.strip().splitlines())
}


def cell(m: dict, digits: int) -> str:
    if not m or m.get("n", 0) == 0:
        return "-"
    if m.get("sd") is None:
        return f"{m['mean']:.{digits}f}"
    return f"{m['mean']:.{digits}f} ± {m['sd']:.{digits}f}"


def ours(path: Path | None) -> dict[str, tuple[str, str, str]]:
    if path is None:
        return {}
    report = json.loads(path.read_text())
    out = {}
    for s in report["summaries"]:
        out[s["task"]] = (
            cell(s["success_pct"], 0),
            cell(s["procedure_time_s"], 1),
            cell(s["path_ratio_pct"], 0),
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--hm", type=Path, required=True)
    parser.add_argument("--sa", type=Path)
    args = parser.parse_args()
    hm, sa = ours(args.hm), ours(args.sa)
    print(
        "| Task | HM-MARL-1 SR (%) | PT (s) | PR (%) | paper SR | paper PT | paper PR |"
        " SA-RL-1 SR (%) | PT (s) | PR (%) | paper SR | paper PT | paper PR |"
    )
    print("|---" * 13 + "|")
    for t in TASKS:
        h = hm.get(t, ("not run",) * 3)
        s = sa.get(t, ("not run",) * 3)
        p = PAPER[t]
        print(f"| {t} | " + " | ".join([*h, *p[:3], *s, *p[3:]]) + " |")


if __name__ == "__main__":
    main()
