"""The paper's grid under the reference code's rules (issue 16): ``crowdnav reference``.

Every method of the grid that has results under our rules (``results/<experiment>/<method>.json``:
ORCA, SF and the shipped models of :data:`~crowdnav_dsrnn.eval.registry.MODEL_FILES`) is
evaluated again on the same 500 test cases with ``--fidelity reference`` (every switch of
:class:`~crowdnav_dsrnn.sim.config.FidelityConfig` on; a model keeps the heading rule it was
trained with, :func:`~crowdnav_dsrnn.methods.with_model_convention`), into
``results/reference/<experiment>/<method>.json``; with ``--per-flag``, once more with each switch
alone, into ``results/reference/<flag>/<experiment>/<method>.json``, which says how much each
difference moves success and navigation time. The same evaluation, one cell at a time:
``crowdnav evaluate --method X | --model M --experiment E --fidelity reference --out F``.

The report's "Reference protocol" section (:func:`reference_markdown`) is made from those files.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from crowdnav_dsrnn.eval.registry import (EXPERIMENT_LABELS, FOV_EXPERIMENTS, GROUP_EXPERIMENTS, METHOD_LABELS,
                                          METHODS, MODEL_FILES, load_results)
from crowdnav_dsrnn.paths import EXPERIMENTS
from crowdnav_dsrnn.sim.config import FIDELITY_FLAGS

REFERENCE_DIR = "reference"
"""Under the results directory."""
ALL = "reference"
"""The preset with every switch on: ``results/reference/<experiment>/<method>.json``."""


FLAG_SCOPE = {"heading": ("fov90", "fov180"), "group_layout": GROUP_EXPERIMENTS, "first_goals": FOV_EXPERIMENTS}
"""The experiments in which a switch can change anything (:class:`~crowdnav_dsrnn.sim.config.
FidelityConfig`): the heading rule only where the robot's view is narrower than 360 degrees, the
group layout in the Group env, first human goals in the FoV env; the others everywhere."""


def flag_scope(flag: str) -> tuple[str, ...]:
    """:data:`FLAG_SCOPE` of ``flag``, every experiment for the others."""
    return FLAG_SCOPE.get(flag, EXPERIMENTS)


def fidelity_dir(results_dir: Path, fidelity: str) -> Path:
    """Where the results of ``fidelity`` (:data:`ALL` or one flag) go."""
    base = results_dir / REFERENCE_DIR
    return base if fidelity == ALL else base / fidelity


def grid_methods(models_dir: Path | None) -> list[tuple[str, str, str]]:
    """(method, experiment, spec) of every cell of the grid that can be played: ORCA and SF on
    every experiment, each shipped model (found in ``models_dir``) on the experiments it serves."""
    cells = [(m, e, m) for e in EXPERIMENTS for m in ("orca", "sf")]
    if models_dir is not None:
        cells += [(m, e, str(models_dir / f)) for (m, e), f in MODEL_FILES.items() if (models_dir / f).is_file()]
    return sorted(cells, key=lambda c: (EXPERIMENTS.index(c[1]), METHODS.index(c[0])))


def evaluate_reference(cells: list[tuple[str, str, str]], results_dir: Path, fidelities: list[str], episodes: int,
                       force: bool = False, progress: bool = True) -> list[Path]:
    """Evaluate each cell under each fidelity whose file is missing or stale (another model file,
    checkpoint step or number of episodes); returns the files written."""
    written = []
    for fidelity in fidelities:
        written += evaluate_grid(cells, fidelity_dir(results_dir, fidelity), episodes, fidelity=fidelity,
                                 force=force, progress=progress, tag=fidelity,
                                 extra={"fidelity_preset": fidelity})
    return written


def evaluate_grid(cells: list[tuple[str, str, str]], out_dir: Path, episodes: int, *, fidelity: str | None = None,
                  humans: str | None = None, force: bool = False, progress: bool = True, tag: str = "",
                  extra: dict[str, Any] | None = None) -> list[Path]:
    """Evaluate each (method, experiment, spec) cell on test cases 0..episodes-1 with the switches
    ``fidelity`` and the humans ``humans`` (None: the experiment's) into
    ``out_dir/<experiment>/<method>.json``, where that file is missing or stale (another model file,
    checkpoint step or number of episodes); returns the files written. ``tag`` heads each line printed."""
    from crowdnav_dsrnn.eval.evaluate import evaluate, format_summary, write_summary
    from crowdnav_dsrnn.eval.registry import result_path
    from crowdnav_dsrnn.methods import load_method

    written = []
    for method, experiment, spec in cells:
        out = result_path(out_dir, method, experiment)
        resolved = load_method(spec, experiment, None, fidelity, humans)
        step = int(resolved.meta["global_step"]) if resolved.meta is not None else None
        model = f"models/{Path(spec).name}" if step is not None else None
        if out.is_file() and not force:
            old = json.loads(out.read_text(encoding="utf-8"))
            # Two models can stop at the same step count, so the file's model counts too.
            if (old.get("episodes"), old.get("model"), old.get("model_global_step")) == (episodes, model, step):
                continue
        notes: dict[str, Any] = {**resolved.extra, **(extra or {})}
        if step is not None:
            notes.update(model=model, model_global_step=step)
        summary = evaluate(resolved.policy, resolved.sim_config, method=method, experiment=experiment,
                           episodes=episodes, progress=progress, extra=notes)
        print(f"{tag:>18s}  {format_summary(summary)}", flush=True)
        written.append(write_summary(summary, out))
    return written


def same_cases(a: dict | None, b: dict | None) -> bool:
    """Both summaries exist and played the same test cases (first case and number)."""
    return (a is not None and b is not None and a.get("episodes") == b.get("episodes")
            and a.get("first_case", 0) == b.get("first_case", 0))


def _cell(ours: dict | None, ref: dict | None) -> str:
    if ref is None:
        return "not yet"
    nav = ref["nav_time_s"]
    text = f"{ref['success_rate']:.2f}, {'–' if nav is None else f'{nav:.2f}'} s"
    if same_cases(ours, ref):
        text += f" ({ref['success_rate'] - ours['success_rate']:+.2f})"
    return text


def reference_markdown(results_dir: Path) -> str:
    """The "Reference protocol" section ('' without ``results/reference/``): success and navigation
    time under the reference rules, the change from ours, and per flag what it moves."""
    base = results_dir / REFERENCE_DIR
    if not base.is_dir():
        return ""
    ours = load_results(results_dir)
    ref = load_results(base)
    if not ref:
        return ""
    episodes = next(iter(ref.values()))["episodes"]
    lines = ["## Reference protocol", "",
             "The same test cases under the reference code's rules (`--fidelity reference`, every switch of "
             "`FidelityConfig` on; a model keeps the heading rule it was trained with). Success, navigation time, "
             f"and in parentheses the change in success from our rules on the same cases; {episodes} test cases; "
             "`crowdnav reference` writes `results/reference/<experiment>/<method>.json`.", "",
             "| method | " + " | ".join(EXPERIMENT_LABELS[e] for e in EXPERIMENTS) + " |",
             "|" + "---|" * (len(EXPERIMENTS) + 1)]
    for m in METHODS:
        if not any((m, e) in ref for e in EXPERIMENTS):
            continue
        lines.append(f"| {METHOD_LABELS[m]} | " + " | ".join(_cell(ours.get((m, e)), ref.get((m, e)))
                                                          for e in EXPERIMENTS) + " |")
    flags = [f for f in FIDELITY_FLAGS if (base / f).is_dir()]
    if flags:
        lines += ["", "What each difference moves on its own (`crowdnav reference --per-flag`): the change in "
                  "success and in navigation time (s) from our rules, per method, as the mean over the experiments "
                  "the switch applies to (`heading`: FoV 90° and 180°; `group_layout`: the Group env; "
                  "`first_goals`: the FoV env; the others: all), then the largest single change in success. A model "
                  "keeps the heading rule it was trained with, so `heading` moves only ORCA and SF.", "",
                  "| switch | " + " | ".join(METHOD_LABELS[m] for m in METHODS
                                           if any((m, e) in ref for e in EXPERIMENTS)) + " |",
                  "|" + "---|" * (1 + sum(any((m, e) in ref for e in EXPERIMENTS) for m in METHODS))]
        for flag in flags:
            alone = load_results(base / flag)
            cells = []
            for m in METHODS:
                if not any((m, e) in ref for e in EXPERIMENTS):
                    continue
                pairs = [(ours[(m, e)], alone[(m, e)], e) for e in flag_scope(flag)
                         if same_cases(ours.get((m, e)), alone.get((m, e)))]
                cells.append(_mean_delta(pairs))
            lines.append(f"| `{flag}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _mean_delta(pairs: list[tuple[dict, dict, str]]) -> str:
    """Mean change in success and nav time of (ours, switched, experiment) triples, then the
    largest change in success and where."""
    if not pairs:
        return "not yet"
    changes = [(b["success_rate"] - a["success_rate"], e) for a, b, e in pairs]
    ds = sum(d for d, _ in changes) / len(changes)
    navs = [(a["nav_time_s"], b["nav_time_s"]) for a, b, _ in pairs
            if a["nav_time_s"] is not None and b["nav_time_s"] is not None]
    dt = sum(b - a for a, b in navs) / len(navs) if navs else None
    largest, where = max(changes, key=lambda c: abs(c[0]))
    text = f"{ds:+.3f}, {'–' if dt is None else f'{dt:+.2f} s'}"
    return text + (f"; largest {largest:+.3f} ({EXPERIMENT_LABELS[where]})" if largest else "")


def _keep(cells: list[tuple[str, str, str]], column: int, given: str | None, choices: tuple[str, ...],
          option: str) -> list[tuple[str, str, str]]:
    """The cells whose ``column`` is among the comma-separated ``given`` (None: all of them)."""
    if not given:
        return cells
    wanted = set(given.split(","))
    unknown = sorted(wanted - set(choices))
    if unknown:
        raise SystemExit(f"error: unknown {option} {unknown}; choose from {', '.join(choices)}")
    return [c for c in cells if c[column] in wanted]


def main_reference(args) -> int:
    """``crowdnav reference``."""
    from crowdnav_dsrnn.outputs import check_output
    from crowdnav_dsrnn.paths import models_dir

    check_output(args.results, kind="directory", flag="--results")
    if args.models and not Path(args.models).is_dir():
        raise SystemExit(f"error: --models {args.models}: no such directory")
    cells = grid_methods(Path(args.models) if args.models else models_dir())
    cells = _keep(cells, 0, args.methods, METHODS, "--methods")
    cells = _keep(cells, 1, args.experiments, EXPERIMENTS, "--experiments")
    fidelities = [ALL, *FIDELITY_FLAGS] if args.per_flag else [ALL]
    written = evaluate_reference(cells, Path(args.results), fidelities, args.episodes, force=args.force,
                                 progress=not args.quiet)
    print(f"wrote {len(written)} files under {Path(args.results) / REFERENCE_DIR}" if written else
          f"every file under {Path(args.results) / REFERENCE_DIR} is up to date ({len(cells)} cells x "
          f"{len(fidelities)} rule sets)")
    return 0


def add_reference_arguments(parser) -> None:
    from crowdnav_dsrnn.argtypes import positive_int

    parser.add_argument("--per-flag", action="store_true",
                        help=f"also each switch alone ({', '.join(FIDELITY_FLAGS)}): results/reference/<flag>/")
    parser.add_argument("--methods", help=f"comma-separated from {', '.join(METHODS)} (default: all with a model)")
    parser.add_argument("--experiments", help=f"comma-separated from {', '.join(EXPERIMENTS)} (default: all)")
    parser.add_argument("--episodes", type=positive_int, default=500, help="test cases (default 500)")
    parser.add_argument("--results", default="results", help="results directory (files go to <results>/reference/)")
    parser.add_argument("--models", help="directory of shipped models (default: the package's models/)")
    parser.add_argument("--force", action="store_true", help="evaluate again even where the file is up to date")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
