"""``crowdnav export``: turn a training run into a shipped model with its config and training curve.

A shipped model is four files side by side under ``models/``::

    <name>.pt             inference weights + network, simulator and training configs (no optimizer)
    <name>_config.yaml    the training config of the run (what ``crowdnav train --config`` takes)
    <name>_progress.csv   the run's training curve (every update, validation rows included)
    <name>_curve.png      the curve as a figure

The checkpoint picked is the run's ``best.pt`` by default: the one with the best validation
success (100 episodes on seeds 0..99, disjoint from the test cases), never chosen by test results.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

import yaml


def selected_checkpoint(run_dir: Path, which: str) -> Path:
    """``best`` / ``last`` inside ``run_dir/checkpoints``, or an explicit checkpoint path."""
    path = run_dir / "checkpoints" / f"{which}.pt" if which in ("best", "last") else Path(which)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint (has the run validated yet? best.pt is "
                                "written at the first validation)")
    return path


def validation_at(progress_csv: Path, global_step: int) -> dict[str, float]:
    """The validation row of ``progress_csv`` at ``global_step`` (empty dict if there is none)."""
    from crowdnav_dsrnn.eval.curves import read_progress

    cols = read_progress(progress_csv)
    for k, step in enumerate(cols["global_step"]):
        if int(step) == int(global_step) and not math.isnan(cols["val_success_rate"][k]):
            out = {key[4:]: cols[key][k] for key in cols if key.startswith("val_")}
            out["wall_time_s"] = cols["wall_time_s"][k]
            return out
    return {}


def export_run(run_dir: str | Path, out: str | Path, checkpoint: str = "best") -> dict[str, Any]:
    """Write ``out`` (.pt) and its config / curve files from ``run_dir``; returns what was written."""
    from crowdnav_dsrnn.eval.curves import plot_training_curve
    from crowdnav_dsrnn.rl.checkpoint import export_model, load_policy

    run_dir, out = Path(run_dir), Path(out)
    if out.suffix != ".pt":
        raise ValueError(f"{out}: the model file must end in .pt")
    ckpt = selected_checkpoint(run_dir, checkpoint)
    out.parent.mkdir(parents=True, exist_ok=True)
    export_model(ckpt, out)
    _, meta = load_policy(out)
    written: dict[str, Any] = {"model": out, "checkpoint": ckpt, "global_step": int(meta["global_step"])}
    if meta["config"] is not None:
        cfg_path = out.with_name(f"{out.stem}_config.yaml")
        cfg_path.write_text(f"# training config of {out.name} (from {run_dir}/config.yaml; "
                            f"crowdnav train --config {cfg_path.name} reproduces the run)\n"
                            + yaml.safe_dump(meta["config"], sort_keys=False))
        written["config"] = cfg_path
    progress = run_dir / "progress.csv"
    if progress.is_file():
        csv_path = out.with_name(f"{out.stem}_progress.csv")
        shutil.copyfile(progress, csv_path)
        written["progress"] = csv_path
        written["curve"] = plot_training_curve(csv_path, out.with_name(f"{out.stem}_curve.png"),
                                               title=f"{out.stem} (shipped: {meta['global_step'] / 1e6:.2f}M steps)")
        written["validation"] = validation_at(csv_path, meta["global_step"])
    return written


def main_export(args) -> int:
    try:
        w = export_run(args.run, args.out, args.checkpoint)
    except (FileNotFoundError, ValueError) as exc:
        print(f"crowdnav export: {exc}")
        return 2
    val = w.get("validation") or {}
    print(f"wrote {w['model']} from {w['checkpoint']} ({w['global_step']:,} env steps"
          + (f", validation success {val['success_rate']:.2f} collision {val['collision_rate']:.2f}" if val else "")
          + ")")
    for key in ("config", "progress", "curve"):
        if key in w:
            print(f"wrote {w[key]}")
    return 0


def add_export_arguments(parser) -> None:
    parser.add_argument("run", help="training run directory (crowdnav train --run-dir)")
    parser.add_argument("--out", required=True, help="model file to write, e.g. models/dsrnn_fov90.pt")
    parser.add_argument("--checkpoint", default="best",
                        help="best (best validation success, default), last, or a checkpoint path")
