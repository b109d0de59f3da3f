#!/usr/bin/env python3
"""The expert feasibility table of nav-env's README (issue 7, acceptance 1).

Runs `hmmarl eval --agents expert --mode hm` on every sub-task and long task for each anatomy
(one process per anatomy, `--jobs` at a time), keeps each anatomy's JSON report under `--out`,
and prints a Markdown matrix of success rates (task x anatomy) plus the pooled per-task table.

    python3 scripts/expert_table.py --episodes 50 --jobs 2 --out results/expert

Needs a release build of the binary (`cargo build --release`); uses only the standard library.
"""

import argparse
import json
import pathlib
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

TASKS = ["A1", "A2R", "A2L", "A3R", "A3L", "A12R", "A23R", "A123R", "A12L", "A23L", "A123L"]
ANATOMIES = [f"patient-{i:02d}" for i in range(1, 11)] + ["phantom"]


def run(binary, anatomy, episodes, seed, out, extra):
    path = out / f"{anatomy}.json"
    cmd = [
        binary,
        "eval",
        "--agents",
        "expert",
        "--mode",
        "hm",
        "--anatomy",
        anatomy,
        "--episodes",
        str(episodes),
        "--seed",
        str(seed),
        "--json",
        "--out",
        str(path),
    ]
    for t in TASKS:
        cmd += ["--task", t]
    cmd += extra
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if done.returncode != 0:
        raise SystemExit(
            f"{anatomy}: hmmarl eval failed ({done.returncode}): {done.stderr.strip()}"
        )
    return anatomy, json.loads(path.read_text())


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--binary", default="target/release/hmmarl")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/expert"))
    ap.add_argument("--anatomy", action="append", help="subset of anatomies (repeatable)")
    ap.add_argument(
        "--no-mouth-search",
        action="store_true",
        help="turn off rod-sim's mouth-wide lumen search (hmmarl eval --no-mouth-search)",
    )
    ap.add_argument(
        "--compliant-walls",
        action="store_true",
        help="the compliant arterial wall (hmmarl eval --compliant-walls)",
    )
    args = ap.parse_args()
    extra = ["--no-mouth-search"] if args.no_mouth_search else []
    extra += ["--compliant-walls"] if args.compliant_walls else []
    args.out.mkdir(parents=True, exist_ok=True)
    anatomies = args.anatomy or ANATOMIES
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        reports = dict(
            pool.map(
                lambda a: run(
                    args.binary,
                    a,
                    args.episodes,
                    args.seed,
                    args.out,
                    extra,
                ),
                anatomies,
            )
        )
    short = [a.replace("patient-", "p") for a in anatomies]
    print("| Task | " + " | ".join(short) + " | all |")
    print("|---|" + "---|" * (len(anatomies) + 1))
    for task in TASKS:
        cells, wins, trials = [], 0, 0
        for a in anatomies:
            s = next(s for s in reports[a]["summaries"] if s["task"] == task)
            wins += s["success"]["successes"]
            trials += s["success"]["trials"]
            cells.append(f"{100.0 * s['success']['rate']:.0f}")
        print(f"| {task} | " + " | ".join(cells) + f" | {100.0 * wins / trials:.0f} |")
    print()
    print("| Task | SR (%) | PT (s) | PR failed (%) | Max force (N) | Loc. agreement (%) |")
    print("|---|---|---|---|---|---|")
    for task in TASKS:
        eps = [e for a in anatomies for e in reports[a]["episodes"] if e["task"] == task]
        ok = [e for e in eps if e["end"] == "success"]
        bad = [e for e in eps if e["end"] != "success"]

        def ms(xs):
            if not xs:
                return "-"
            m = sum(xs) / len(xs)
            sd = (sum((x - m) ** 2 for x in xs) / (len(xs) - 1)) ** 0.5 if len(xs) > 1 else 0.0
            return f"{m:.1f} ± {sd:.1f}"

        print(
            f"| {task} | {100.0 * len(ok) / len(eps):.0f} | "
            f"{ms([e['procedure_time_s'] for e in ok])} | "
            f"{ms([100.0 * e['remaining_path_mm'] / e['initial_path_mm'] for e in bad if e['initial_path_mm'] > 0])} | "
            f"{ms([e['max_wall_force_n'] for e in eps])} | "
            f"{ms([100.0 * e['localisation_agreement'] for e in eps])} |"
        )


if __name__ == "__main__":
    sys.exit(main())
