"""Training curves: a PNG of a run's ``progress.csv`` (success / collision / timeout, return, validation)."""

from __future__ import annotations

import csv
import math
from pathlib import Path


def _number(value: str | None) -> float:
    return float(value) if value not in ("", None) else math.nan


def read_progress(path: str | Path) -> dict[str, list]:
    """Columns of a ``progress.csv``: numeric columns as float lists (empty cells become NaN), text
    columns (a Deep V-Learning run's ``phase``: ``il`` / ``rl``) as string lists."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{path}: no rows")
    cols: dict[str, list] = {}
    for key in rows[0]:
        raw = [row.get(key, "") for row in rows]
        try:
            cols[key] = [_number(v) for v in raw]
        except ValueError:
            cols[key] = raw
    return cols


def plot_training_curve(progress_csv: str | Path, out_png: str | Path, title: str | None = None) -> Path:
    """Write a two-panel PNG: outcome rates (training, last 100 episodes; validation markers) and return."""
    from crowdnav_dsrnn.sim.render import pyplot

    plt = pyplot()

    c = read_progress(progress_csv)
    steps = [s / 1e6 for s in c["global_step"]]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for key, color in (("success_rate", "tab:green"), ("collision_rate", "tab:red"), ("timeout_rate", "tab:orange")):
        ax1.plot(steps, c[key], color=color, lw=1.2, label=f"train {key.split('_')[0]}")
        val = [(s, v) for s, v in zip(steps, c[f"val_{key}"]) if not math.isnan(v)]
        if val:
            ax1.plot(*zip(*val), "o--", color=color, ms=4, lw=0.8, label=f"validation {key.split('_')[0]}")
    if "phase" in c and "il" in c["phase"]:
        # Deep V-Learning: imitation learning first (no env steps of its own), then RL.
        il_end = max(s for s, phase in zip(steps, c["phase"]) if phase == "il")
        ax1.axvline(il_end, color="grey", lw=0.8, ls=":", label="imitation learning ends")
    ax1.set_ylim(0, 1)
    ax1.set_ylabel("rate")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=7, ncol=2, loc="center right")
    ax2.plot(steps, c["mean_return"], color="tab:blue", lw=1.2)
    ax2.set_ylabel("mean return (last 100 episodes)")
    ax2.set_xlabel("environment steps (millions)")
    ax2.grid(alpha=0.3)
    fig.suptitle(title or Path(progress_csv).parent.name)
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png
