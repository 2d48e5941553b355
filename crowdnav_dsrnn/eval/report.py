"""``crowdnav report``: the paper's Fig. 5, Fig. 6, Table I and Fig. 7, the shipped models and the
deployment sections, written from committed evaluation files.

Inputs are ``results/<experiment>/<method>.json`` written by ``crowdnav evaluate`` (the grid and
its files: :mod:`crowdnav_dsrnn.eval.registry`) and the shipped models
(:mod:`crowdnav_dsrnn.eval.shipping`, which also evaluates the stale ones with ``--evaluate``).
Outputs: ``results/fig5_fov.png``, ``results/fig6_group.png``, ``results/fig7_*.png``,
``results/training_curves.png``, the sensing-fit figure, ``results/table1.md``,
``results/README.md`` and the generated blocks of the repository's README.

The tables come from :mod:`~crowdnav_dsrnn.eval.tables`, the figures from
:mod:`~crowdnav_dsrnn.eval.figures` and the documents from :mod:`~crowdnav_dsrnn.eval.readme`;
this module writes them, and refuses (:class:`ReportRefused`) where a file it would overwrite
holds a measured cell that would become "not yet" or vanish.
"""

from __future__ import annotations

from pathlib import Path

from crowdnav_dsrnn.eval.figures import plot_fig7, plot_outcome_bars, plot_training_curves
from crowdnav_dsrnn.eval.readme import (MODELS_DOC, NOTES_FILE, block, models_doc_block, readme_blocks, report_markdown,
                                        update_models_doc, update_readme_table)
from crowdnav_dsrnn.eval.registry import FOV_EXPERIMENTS, GROUP_EXPERIMENTS, Results, load_results
from crowdnav_dsrnn.eval.shipping import ShippedModel, evaluate_shipped, shipped_models
from crowdnav_dsrnn.eval.tables import lost_cells, table1_markdown
from crowdnav_dsrnn.paths import EXPERIMENTS

FIG7_EXPERIMENTS = ("group20", "fov90")
"""The experiments whose test cases Fig. 7 shows (the densest crowd, the narrowest view)."""


class ReportRefused(ValueError):
    """``crowdnav report`` would lose measured results (a missing or empty results directory, or a
    table cell that is measured now and would become "not yet")."""


def _results_readme(results_dir: Path, results: Results, models: list[ShippedModel], figures: list[Path],
                    curves: Path | None) -> str:
    """The text of ``results_dir/README.md``, with the deployment sections and the notes found there."""
    from crowdnav_dsrnn.eval.deploy import (FIT_FIGURE, LIDAR_FIT, LIDAR_FIT_FIGURE, deploy_markdown,
                                            perception_fit_markdown)
    from crowdnav_dsrnn.eval.real_crowds import FIGURE as REAL_FIGURE, real_crowds_markdown
    from crowdnav_dsrnn.eval.reference import reference_markdown
    from crowdnav_dsrnn.eval.lidar_detector import lidar_markdown
    from crowdnav_dsrnn.eval.seen import seen_markdown

    def present(path: Path) -> Path | None:
        return path if path.is_file() else None

    sections = [text + "\n" for text in (deploy_markdown(results_dir),
                                         perception_fit_markdown(results_dir, present(results_dir / FIT_FIGURE)),
                                         perception_fit_markdown(results_dir, present(results_dir / LIDAR_FIT_FIGURE),
                                                                 LIDAR_FIT),
                                         real_crowds_markdown(results_dir, present(results_dir / REAL_FIGURE)),
                                         reference_markdown(results_dir), seen_markdown(results_dir),
                                         lidar_markdown(results_dir))
                if text]
    notes = results_dir / NOTES_FILE
    return report_markdown(results, models, figures, curves, sections,
                           notes.read_text(encoding="utf-8") if notes.is_file() else None)


def build_report(results_dir: Path, models_dir: Path | None, fig7_cases: list[int],
                 models: list[ShippedModel] | None = None) -> Path:
    """Write every figure, the tables and ``results/README.md``; returns the README path.

    ``models``: the shipped models of ``models_dir`` if already read (:func:`shipped_models`)."""
    from crowdnav_dsrnn.eval.deploy import LIDAR_FIT, LIDAR_FIT_FIGURE, plot_perception_fit
    from crowdnav_dsrnn.eval.real_crowds import plot_real_trajectories

    results = load_results(results_dir)
    fig5 = plot_outcome_bars(results, FOV_EXPERIMENTS, results_dir / "fig5_fov.png",
                             "Success, timeout and collision rates w.r.t. the FoV (FoV env, 5 humans)")
    fig6 = plot_outcome_bars(results, GROUP_EXPERIMENTS, results_dir / "fig6_group.png",
                             "Success, timeout and collision rates w.r.t. the number of humans (Group env)")
    fig7 = [plot_fig7(e, fig7_cases, results_dir / f"fig7_{e}.png", models_dir) for e in FIG7_EXPERIMENTS]
    models = shipped_models(models_dir) if models is None else models
    curves = plot_training_curves(models, results_dir / "training_curves.png")
    plot_perception_fit(results_dir)
    plot_perception_fit(results_dir, LIDAR_FIT, LIDAR_FIT_FIGURE)
    plot_real_trajectories(results_dir, models_dir)
    (results_dir / "table1.md").write_text(table1_markdown(results) + "\n")
    readme = results_dir / "README.md"
    readme.write_text(_results_readme(results_dir, results, models, [fig5, fig6, *fig7], curves))
    return readme


def check_no_losses(results_dir: Path, readme: Path, results: Results, models: list[ShippedModel]) -> None:
    """Raise :class:`ReportRefused` when the report would turn a measured cell of ``results/table1.md``,
    ``results/README.md`` or the generated blocks of ``readme`` into "not yet" or drop it."""
    targets = [(results_dir / "table1.md", None, table1_markdown(results)),
               (results_dir / "README.md", None,
                _results_readme(results_dir, results, models, [Path("fig5"), Path("fig6")], None))]
    targets += [(readme, (start, end), body) for start, end, body in readme_blocks(results, models)]
    start, end, body = models_doc_block(results, models)
    targets.append((readme.parent / MODELS_DOC, (start, end), body))
    for path, markers, new in targets:
        if not path.is_file():
            continue
        old = path.read_text(encoding="utf-8")
        lost = lost_cells(block(old, *markers) if markers else old, new)
        if lost:
            raise ReportRefused(f"{path}: {len(lost)} measured cells would become 'not yet' or vanish (first: "
                                f"{lost[0]}); nothing written (check --results and --models; --force writes anyway)")


def main_report(args) -> int:
    from crowdnav_dsrnn.paths import models_dir

    try:
        mdir = Path(args.models) if args.models else models_dir()
    except FileNotFoundError:
        mdir = None
    if args.models and not mdir.is_dir():
        raise ReportRefused(f"--models {mdir}: no such directory")
    from crowdnav_dsrnn.outputs import check_output

    check_output(args.readme, kind="markdown", flag="--readme")
    check_output(args.results, kind="directory", flag="--results")
    results_dir = Path(args.results)
    if not results_dir.is_dir():
        raise ReportRefused(f"--results {results_dir}: no such directory; nothing written")
    if args.evaluate:
        for path in evaluate_shipped(shipped_models(mdir), results_dir, episodes=args.episodes):
            print(f"wrote {path}")
    results = load_results(results_dir)
    if not results:
        raise ReportRefused(f"--results {results_dir}: no <experiment>/<method>.json file (experiments "
                            f"{', '.join(EXPERIMENTS)}); nothing written")
    models = shipped_models(mdir)
    top = Path(args.readme)
    if not args.force:
        # Every file checked before any is written: a refusal leaves all of them as they were.
        check_no_losses(results_dir, top, results, models)
    readme = build_report(results_dir, mdir, args.fig7_cases, models)
    print(f"wrote {readme} and the figures beside it")
    if update_readme_table(top, results, models):
        print(f"updated the results table in {top}")
    if update_models_doc(top.parent / MODELS_DOC, results, models):
        print(f"updated the models table in {top.parent / MODELS_DOC}")
    return 0


def add_report_arguments(parser) -> None:
    parser.add_argument("--results", default="results", help="directory of <experiment>/<method>.json files")
    parser.add_argument("--models", help="directory of trained models (default: the package's models/)")
    parser.add_argument("--readme", default="README.md", help="README whose marked results block is regenerated")
    parser.add_argument("--evaluate", action="store_true",
                        help="first evaluate every shipped model whose results are missing or from another checkpoint")
    from crowdnav_dsrnn.argtypes import nonnegative_int, positive_int

    def cases(text: str) -> list[int]:
        return [nonnegative_int(c) for c in text.split(",")]

    parser.add_argument("--episodes", type=positive_int, default=500, help="test cases per evaluation with --evaluate")
    parser.add_argument("--fig7-cases", type=cases, default=[0, 1, 2],
                        help="test cases shown in Fig. 7 (comma-separated integers >= 0)")
    parser.add_argument("--force", action="store_true",
                        help="write even where measured table cells would become 'not yet' or vanish")
