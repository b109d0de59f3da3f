#!/usr/bin/env python3
"""Copies a training run's best agents into the repository (issue 13's deliverables).

    .venv/bin/python scripts/ship_policies.py runs/hm-marl-1 assets/policies/hm-marl-1

For every agent folder of RUN with a ``best/<TASK>.safetensors``: the policy and its provenance
JSON go to DEST; its ``curves.csv`` and ``curve.png`` to ``docs/results/<run name>/``, and one
picture with every agent's curve, ``docs/results/<run name>/curves.png``.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import sys
from pathlib import Path

from hmmarl.train.plots import learning_curve


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("dest", type=Path)
    parser.add_argument("--docs", type=Path, default=Path("docs/results"))
    args = parser.parse_args()
    agents = sorted(p.parent.parent for p in args.run.glob("*/best/*.safetensors"))
    if not agents:
        print(f"{args.run}: no best/<TASK>.safetensors under it", file=sys.stderr)
        return 2
    args.dest.mkdir(parents=True, exist_ok=True)
    docs = args.docs / args.run.name
    docs.mkdir(parents=True, exist_ok=True)
    for folder in agents:
        task = folder.name
        shutil.copy(folder / "best" / f"{task}.safetensors", args.dest / f"{task}.safetensors")
        shutil.copy(folder / "best" / f"{task}.json", args.dest / f"{task}.json")
        shutil.copy(folder / "curves.csv", docs / f"{task}.csv")
        shutil.copy(folder / "curve.png", docs / f"{task}.png")
    # The combined picture holds every agent shipped to this docs folder, also those shipped
    # from an earlier run folder (agents are often trained one session at a time).
    curves = []
    for csv_path in sorted(docs.glob("*.csv")):
        with open(csv_path) as f:
            rows = [
                {k: float(v) if v not in ("", "nan") else float("nan") for k, v in r.items()}
                for r in csv.DictReader(f)
            ]
        curves.append((csv_path.stem, rows))
        best = max(r["eval_success_pct"] for r in rows)
        print(f"{csv_path.stem}: {len(rows)} evaluations, best {best:.0f} %")
    learning_curve([], docs / "curves.png", args.run.name, other=curves)
    return 0


if __name__ == "__main__":
    sys.exit(main())
