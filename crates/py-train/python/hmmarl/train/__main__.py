"""``python -m hmmarl.train CONFIG --out runs/NAME [--agent A2R ...] [--resume] [--ray [ADDR]]``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from .config import ConfigError, load
from .trainer import CHECKPOINT, train


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="hmmarl-train",
        description="Train the agents of an experiment file (recurrent SAC on the hmmarl "
        "environments); one folder per agent under --out.",
    )
    parser.add_argument(
        "config", type=Path, help="experiment TOML (e.g. assets/train/hm-marl-1.toml)"
    )
    parser.add_argument("--out", type=Path, help="run folder (default runs/<name>)")
    parser.add_argument(
        "--resume",
        type=Path,
        metavar="RUN",
        help="continue the run in this folder from each agent's last checkpoint",
    )
    parser.add_argument(
        "--agent", action="append", default=[], help="train only this agent (repeatable)"
    )
    parser.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="rollout workers as Ray actors (local by default, or the cluster at ADDRESS)",
    )
    parser.add_argument(
        "--time-limit",
        type=float,
        metavar="MINUTES",
        help="stop at the first checkpoint after this many minutes (resume later with --resume)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        metavar="N",
        help="the experiment's seed instead of the file's (a repeat of the same recipe; "
        "recorded in the run's experiment.json, give it again with --resume)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        exp = load(args.config)
    except ConfigError as err:
        print(f"hmmarl-train: {err}", file=sys.stderr)
        return 2
    if args.seed is not None:
        if args.seed < 0:
            print(f"hmmarl-train: --seed {args.seed}: expected an integer >= 0", file=sys.stderr)
            return 2
        exp = dataclasses.replace(exp, seed=args.seed)
    unknown = [a for a in args.agent if a not in [s.task for s in exp.agents]]
    if unknown:
        print(f"hmmarl-train: --agent {unknown}: not in {args.config}", file=sys.stderr)
        return 2
    # Only the agents this call trains: another agent of the same run may be done already.
    selected = [a for a in exp.agents if not args.agent or a.task in args.agent]
    if args.resume is not None:
        out = args.resume
        # A sitting that ended in its demonstration phase left only its finished phases.
        if not any(
            (out / a.task / CHECKPOINT).exists() or any((out / a.task).glob("demos-*.pt"))
            for a in exp.agents
        ):
            print(
                f"hmmarl-train: --resume {out}: no checkpoint or demonstrations there",
                file=sys.stderr,
            )
            return 2
    else:
        out = args.out or Path("runs") / exp.name
        existing = [a.task for a in selected if (out / a.task / CHECKPOINT).exists()]
        if existing:
            print(
                f"hmmarl-train: {out} already holds checkpoints of {existing}; "
                f"continue with --resume {out} or choose another --out",
                file=sys.stderr,
            )
            return 2
    results = train(
        exp,
        out,
        agents=args.agent or None,
        use_ray=args.ray is not None,
        ray_address=args.ray or None,
        quiet=args.quiet,
        time_limit_s=None if args.time_limit is None else 60.0 * args.time_limit,
    )
    print(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
