"""The paper's grid among humans who see the robot (issue 34): ``crowdnav seen``.

Every cell of the paper's grid (ORCA, SF and the shipped models of
:data:`~crowdnav_dsrnn.eval.registry.MODEL_FILES`, :func:`~crowdnav_dsrnn.eval.reference.grid_methods`)
and the models trained for that world (:data:`~crowdnav_dsrnn.eval.registry.SEEN_GRID_MODEL_FILES`) is evaluated on the same 500
test cases as under the paper's protocol, with ``--humans visible`` or ``attentive``
(:data:`~crowdnav_dsrnn.sim.config.HUMAN_AWARENESS`), into
``results/humans/<mode>/<experiment>/<method>.json``. A test case starts from the same state in
both worlds, so every difference from ``results/<experiment>/<method>.json`` is paired. The same
evaluation, one cell at a time: ``crowdnav evaluate --method X | --model M --experiment E
--humans attentive --out F``.

The report's "Humans who see the robot" section (:func:`seen_markdown`) is made from those files:
success and collision beside the invisible world's, then the social cost of being seen
(:mod:`crowdnav_dsrnn.sim.metrics`): humans disturbed per episode, their extra time and path
each, and the closest approach.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from crowdnav_dsrnn.eval.registry import (EXPERIMENT_LABELS, METHOD_LABELS, METHODS, SEEN_DIR, SEEN_GRID_MODEL_FILES,
                                          load_results, seen_dir)
from crowdnav_dsrnn.paths import EXPERIMENTS

SEEN_MODES = ("visible", "attentive")
"""The worlds of this grid (``invisible`` is the paper's, ``results/<experiment>/``)."""

SEEN_METHOD_LABELS = {"dsrnn_attentive": "DS-RNN trained among attentive humans"}
"""Rows of the models of :data:`~crowdnav_dsrnn.eval.registry.SEEN_GRID_MODEL_FILES`, below the
paper's methods (all trained among invisible humans)."""
SEEN_METHODS = (*METHODS, *dict.fromkeys(m for m, _ in SEEN_GRID_MODEL_FILES))


def seen_cells(models_dir: Path | None) -> list[tuple[str, str, str]]:
    """(method, experiment, spec) of every cell: the paper's grid, then the models of
    :data:`~crowdnav_dsrnn.eval.registry.SEEN_GRID_MODEL_FILES` found in ``models_dir``."""
    from crowdnav_dsrnn.eval.reference import grid_methods

    cells = grid_methods(models_dir)
    if models_dir is not None:
        cells += [(m, e, str(models_dir / f)) for (m, e), f in SEEN_GRID_MODEL_FILES.items()
                  if (models_dir / f).is_file()]
    return sorted(cells, key=lambda c: (EXPERIMENTS.index(c[1]), SEEN_METHODS.index(c[0])))


def load_seen(base: Path) -> dict[tuple[str, str], dict[str, Any]]:
    """The summaries (records dropped) of every (method, experiment) of the grid under ``base``."""
    return load_results(base, SEEN_METHODS)


def _label(method: str) -> str:
    return METHOD_LABELS.get(method) or SEEN_METHOD_LABELS[method]


def _outcome_cell(invisible: dict | None, seen: dict | None) -> str:
    from crowdnav_dsrnn.eval.reference import same_cases

    if seen is None:
        return "not yet"
    text = f"{seen['success_rate']:.3f} / {seen['collision_rate']:.3f}"
    if same_cases(invisible, seen):
        text += f" ({seen['success_rate'] - invisible['success_rate']:+.3f})"
    return text


def _cost_cell(seen: dict | None) -> str:
    if seen is None or "humans_disturbed_per_episode" not in seen:
        return "not yet"
    extra = seen["extra_time_per_disturbed_s"]
    return (f"{seen['humans_disturbed_per_episode']:.2f}, {'–' if extra is None else f'{extra:.2f} s'}, "
            f"{seen['extra_path_per_disturbed_m']:.2f} m, {seen['min_dist_m']:.2f} m")


def seen_markdown(results_dir: Path) -> str:
    """The "Humans who see the robot" section ('' without ``results/humans/``)."""
    ours = load_results(results_dir)
    lines: list[str] = []
    for mode in SEEN_MODES:
        seen = load_seen(seen_dir(results_dir, mode)) if seen_dir(results_dir, mode).is_dir() else {}
        if not seen:
            continue
        episodes = next(iter(seen.values()))["episodes"]
        rows = [m for m in SEEN_METHODS if any((m, e) in seen for e in EXPERIMENTS)]
        if not lines:
            lines = ["## Humans who see the robot", ""]
        lines += [f"### Humans: {mode}", "",
                  f"The paper's grid on the same {episodes} test cases among **{mode}** humans (`crowdnav seen "
                  f"--humans {mode}`, `results/{SEEN_DIR}/{mode}/<experiment>/<method>.json`; "
                  "[docs/differences.md](../docs/differences.md)). Every method but the last rows was trained "
                  "among invisible humans. Success / "
                  "collision, and in parentheses the change in success from the invisible humans of the paper's "
                  "protocol on the same cases:", "",
                  "| method | " + " | ".join(EXPERIMENT_LABELS[e] for e in EXPERIMENTS) + " |",
                  "|" + "---|" * (len(EXPERIMENTS) + 1)]
        lines += [f"| {_label(m)} | " + " | ".join(_outcome_cell(ours.get((m, e)), seen.get((m, e)))
                                                   for e in EXPERIMENTS) + " |" for m in rows]
        lines += ["", f"The social cost among {mode} humans (`sim.metrics`): humans disturbed per episode (their "
                  "velocity off their counterfactual, the velocity they would have taken had they ignored the robot, "
                  "by more than 0.1 m/s in some step), then per disturbed human the time lost and the path walked "
                  "off their counterfactual's direction, then the closest robot-human approach (surface to surface) "
                  "over all cases (negative: bodies overlapped, a collision):", "",
                  "| method | " + " | ".join(EXPERIMENT_LABELS[e] for e in EXPERIMENTS) + " |",
                  "|" + "---|" * (len(EXPERIMENTS) + 1)]
        lines += [f"| {_label(m)} | " + " | ".join(_cost_cell(seen.get((m, e))) for e in EXPERIMENTS) + " |"
                  for m in rows]
        lines.append("")
        lines += _real_markdown(results_dir, mode)
    return "\n".join(lines).rstrip()


def _real_markdown(results_dir: Path, mode: str) -> list[str]:
    """The recorded crowds among ``mode`` people (``crowdnav real-crowds --humans MODE``), beside the
    recordings' own people (who ignore the robot) on the same cases; [] without files."""
    from crowdnav_dsrnn.eval.real_crowds import load_real_results, method_label
    from crowdnav_dsrnn.eval.reference import same_cases
    from crowdnav_dsrnn.sim.recordings import SCENES

    seen = load_real_results(seen_dir(results_dir, mode))
    if not seen:
        return []
    ours = load_real_results(results_dir)
    scenes = [s for s in SCENES if any(k[0] == s for k in seen)]
    methods = sorted({m for _, m in seen})
    lines = [f"Recorded crowds among {mode} people (`crowdnav real-crowds --humans {mode}`, "
             f"`results/{SEEN_DIR}/{mode}/real/<scene>/<method>.json`): a person who notices the robot leaves "
             "the recording and rejoins it (`sim.attention`). Success / collision, in parentheses the change in "
             "success from the recording's own people on the same cases, then humans disturbed per episode and "
             "the extra time of each against the recording"
             + ("; *seen*: a scene the model was trained among (other windows of it), the others are held out"
                if any(r.get("trained_among") for r in seen.values()) else "") + ":", "",
             "| method | " + " | ".join(scenes) + " |", "|" + "---|" * (len(scenes) + 1)]
    for m in methods:
        cells = []
        for s in scenes:
            r, o = seen.get((s, m)), ours.get((s, m))
            if r is None:
                cells.append("not yet")
                continue
            text = f"{r['success_rate']:.3f} / {r['collision_rate']:.3f}"
            if same_cases(o, r):
                text += f" ({r['success_rate'] - o['success_rate']:+.3f})"
            if "humans_disturbed_per_episode" in r:
                extra = r["extra_time_per_disturbed_s"]
                text += (f"; {r['humans_disturbed_per_episode']:.2f}, "
                         f"{'–' if extra is None else f'{extra:.2f} s'}")
            if s in (r.get("trained_among") or ()):
                text += " *seen*"
            cells.append(text)
        lines.append(f"| {method_label(m)} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def main_seen(args) -> int:
    """``crowdnav seen``."""
    from crowdnav_dsrnn.eval.reference import _keep, evaluate_grid
    from crowdnav_dsrnn.outputs import check_output
    from crowdnav_dsrnn.paths import models_dir

    check_output(args.results, kind="directory", flag="--results")
    mdir = Path(args.models) if args.models else models_dir()
    if not mdir.is_dir():
        raise SystemExit(f"error: --models {mdir}: no such directory")
    cells = _keep(seen_cells(mdir), 0, args.methods, SEEN_METHODS, "--methods")
    cells = _keep(cells, 1, args.experiments, EXPERIMENTS, "--experiments")
    out = seen_dir(Path(args.results), args.humans)
    written = evaluate_grid(cells, out, args.episodes, humans=args.humans, force=args.force,
                            progress=not args.quiet, tag=args.humans)
    print(f"wrote {len(written)} files under {out}" if written else
          f"every file under {out} is up to date ({len(cells)} cells)")
    return 0


def add_seen_arguments(parser) -> None:
    from crowdnav_dsrnn.argtypes import positive_int

    parser.add_argument("--humans", choices=SEEN_MODES, default="attentive",
                        help="visible (the reference's robot.visible) or attentive (default; our attention model)")
    parser.add_argument("--methods", help=f"comma-separated from {', '.join(SEEN_METHODS)} (default: all with a model)")
    parser.add_argument("--experiments", help=f"comma-separated from {', '.join(EXPERIMENTS)} (default: all)")
    parser.add_argument("--episodes", type=positive_int, default=500, help="test cases (default 500)")
    parser.add_argument("--results", default="results", help="results directory (files go to <results>/humans/<mode>/)")
    parser.add_argument("--models", help="directory of shipped models (default: the package's models/)")
    parser.add_argument("--force", action="store_true", help="evaluate again even where the file is up to date")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
