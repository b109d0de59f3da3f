"""Learning-curve pictures (matplotlib, no display needed)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any


def learning_curve(
    rows: Sequence[dict[str, Any]], path: Path, title: str, other: Sequence[Any] = ()
) -> None:
    """Evaluation success rate (Wilson 95 % band) against environment steps; ``other``: more
    ``(label, rows)`` curves on the same axes (e.g. from scratch vs with demonstrations)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=120)
    for label, data in [("", rows), *other]:
        if not data:
            continue
        x = [r["env_steps"] for r in data]
        y = [r["eval_success_pct"] for r in data]
        lo = [r["eval_success_low_pct"] for r in data]
        hi = [r["eval_success_high_pct"] for r in data]
        line = ax.plot(x, y, marker="o", ms=3, label=label or "evaluation SR")[0]
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
        tr = [r.get("train_success_pct") for r in data]
        if not other and all(v is not None for v in tr):
            ax.plot(x, tr, ls="--", lw=1, color="grey", label="training SR (last 50 episodes)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-2, 102)
    ax.set_title(f"{title}: evaluation targets, Rust evaluator")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
