"""``crowdnav report``: the paper's Fig. 5, Fig. 6, Table I and Fig. 7 from committed evaluation files.

Inputs are ``results/<experiment>/<method>.json`` written by ``crowdnav evaluate``; a method
without a file is shown as "not yet", never with invented numbers. Fig. 7 replays a few test
cases with every method that can run (baselines, and models found under ``models/``).
Outputs: ``results/fig5_fov.png``, ``results/fig6_group.png``, ``results/fig7_*.png``,
``results/table1.md`` and ``results/README.md``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

FOV_EXPERIMENTS = ("fov90", "fov180", "fov360")
GROUP_EXPERIMENTS = ("group10", "group15", "group20")
METHODS = ("orca", "sf", "cadrl", "om_sarl", "rgl", "rnn_attn", "dsrnn")
METHOD_LABELS = {"orca": "ORCA", "sf": "SF", "cadrl": "CADRL", "om_sarl": "OM-SARL", "rgl": "RGL",
                 "rnn_attn": "RNN+Attn", "dsrnn": "DS-RNN"}
EXPERIMENT_LABELS = {"fov90": "FoV 90°", "fov180": "FoV 180°", "fov360": "FoV 360°",
                     "group10": "10 humans", "group15": "15 humans", "group20": "20 humans"}

# Paper Table I (navigation time, s), from shared/REFERENCE.md.
PAPER_NAV_TIME = {
    "orca": (9.12, 9.96, 10.40, 15.94, 19.09, 19.66),
    "sf": (20.86, 24.28, 23.96, 24.60, 30.26, 31.12),
    "cadrl": (30.84, 27.54, 33.46, 32.62, 36.81, 41.75),
    "om_sarl": (18.32, 13.70, 21.04, 27.25, 23.79, 29.24),
    "rgl": (9.54, 9.48, 9.59, 13.22, 14.75, 16.44),
    "rnn_attn": (16.57, 14.00, 10.96, 16.01, 21.31, 25.55),
    "dsrnn": (11.83, 10.99, 11.79, 13.51, 15.64, 15.52),
}

# Models used for each (method, experiment); the Group experiments share one model trained with
# 10-20 humans per episode.
MODEL_FILES = {
    ("dsrnn", "fov90"): "dsrnn_fov90.pt", ("dsrnn", "fov180"): "dsrnn_fov180.pt",
    ("dsrnn", "fov360"): "dsrnn_fov360.pt", ("rnn_attn", "fov90"): "rnn_attn_fov90.pt",
    ("rnn_attn", "fov180"): "rnn_attn_fov180.pt", ("rnn_attn", "fov360"): "rnn_attn_fov360.pt",
    **{("dsrnn", g): "dsrnn_group10_20.pt" for g in GROUP_EXPERIMENTS},
    **{("rnn_attn", g): "rnn_attn_group10_20.pt" for g in GROUP_EXPERIMENTS},
}


def load_results(results_dir: Path) -> dict[tuple[str, str], dict[str, Any]]:
    """(method, experiment) -> summary dict (records dropped) for every file present."""
    out = {}
    for experiment in FOV_EXPERIMENTS + GROUP_EXPERIMENTS:
        for method in METHODS:
            path = results_dir / experiment / f"{method}.json"
            if path.is_file():
                try:
                    data = json.loads(path.read_text())
                except json.JSONDecodeError as exc:
                    raise ReportRefused(f"{path}: not a summary JSON ({exc})") from None
                data.pop("records", None)
                out[(method, experiment)] = data
    return out


def _fmt(value, digits=2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:.{digits}f}"


def table1_markdown(results) -> str:
    """Table I: navigation time (s), ours with the paper's in parentheses; 'not yet' without results."""
    experiments = FOV_EXPERIMENTS + GROUP_EXPERIMENTS
    header = "| method | " + " | ".join(EXPERIMENT_LABELS[e] for e in experiments) + " |"
    lines = [header, "|" + "---|" * (len(experiments) + 1)]
    for method in METHODS:
        cells = []
        for k, e in enumerate(experiments):
            r = results.get((method, e))
            paper = PAPER_NAV_TIME[method][k]
            cells.append(f"{_fmt(r['nav_time_s'])} ({paper:.2f})" if r else f"not yet ({paper:.2f})")
        lines.append(f"| {METHOD_LABELS[method]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def outcomes_markdown(results) -> str:
    """Success / collision / timeout rates per method and experiment."""
    experiments = FOV_EXPERIMENTS + GROUP_EXPERIMENTS
    lines = ["| method | " + " | ".join(EXPERIMENT_LABELS[e] for e in experiments) + " |",
             "|" + "---|" * (len(experiments) + 1)]
    for method in METHODS:
        cells = []
        for e in experiments:
            r = results.get((method, e))
            cells.append(f"{r['success_rate']:.2f} / {r['collision_rate']:.2f} / {r['timeout_rate']:.2f}"
                         if r else "not yet")
        lines.append(f"| {METHOD_LABELS[method]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_outcome_bars(results, experiments, out_png: Path, title: str) -> Path:
    """Stacked success / timeout / collision bars, one panel per method (paper Fig. 5 / Fig. 6)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(METHODS), figsize=(2.1 * len(METHODS), 3.2), sharey=True)
    colors = {"success": "tab:green", "timeout": "tab:orange", "collision": "tab:red"}
    x = range(len(experiments))
    for ax, method in zip(axes, METHODS):
        ax.set_title(METHOD_LABELS[method], fontsize=10)
        ax.set_xticks(list(x), [EXPERIMENT_LABELS[e].replace(" humans", "") for e in experiments], fontsize=8)
        ax.set_ylim(0, 100)
        have = [results.get((method, e)) for e in experiments]
        if not any(have):
            ax.text(0.5, 0.5, "not yet", ha="center", va="center", transform=ax.transAxes, color="0.5")
            continue
        for i, r in enumerate(have):
            if r is None:
                ax.text(i, 50, "not\nyet", ha="center", va="center", fontsize=7, color="0.5")
                continue
            bottom = 0.0
            for key in ("success", "timeout", "collision"):
                h = 100.0 * r[f"{key}_rate"]
                ax.bar(i, h, bottom=bottom, color=colors[key], width=0.7,
                       label=key if (i == 0 and method == METHODS[0]) else None)
                if h >= 6:
                    ax.text(i, bottom + h / 2, f"{h:.0f}", ha="center", va="center", fontsize=7, color="white")
                bottom += h
    axes[0].set_ylabel("% of 500 test cases")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colors.values()]
    fig.legend(handles, list(colors), loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.07, 1, 0.95))
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def available_policies(experiment: str, models_dir: Path | None):
    """(label, policy) for every method that can run on ``experiment`` now."""
    from crowdnav_dsrnn.policies import make_baseline
    from crowdnav_dsrnn.sim.config import load_sim_config

    cfg = load_sim_config(experiment)
    out = [(METHOD_LABELS[m], make_baseline(m, cfg)) for m in ("orca", "sf")]
    if models_dir is not None:
        from crowdnav_dsrnn.methods import load_method

        for method in ("rnn_attn", "dsrnn"):
            path = models_dir / MODEL_FILES[(method, experiment)]
            if path.is_file():
                out.append((METHOD_LABELS[method], load_method(path, cfg).policy))
    return cfg, out


def plot_fig7(experiment: str, cases: list[int], out_png: Path, models_dir: Path | None) -> Path:
    """Trajectories of every available method on the same test cases (paper Fig. 7)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from crowdnav_dsrnn.eval.record import record_episode
    from crowdnav_dsrnn.seeds import case_seed
    from crowdnav_dsrnn.sim.env import CrowdSimEnv
    from crowdnav_dsrnn.sim.render import plot_trajectories

    cfg, policies = available_policies(experiment, models_dir)
    env = CrowdSimEnv(cfg)
    fig, axes = plt.subplots(1, len(cases), figsize=(5 * len(cases), 5))
    axes = [axes] if len(cases) == 1 else list(axes)
    for ax, case in zip(axes, cases):
        episodes = {}
        for label, policy in policies:
            ep = record_episode(env, policy, case_seed(case))
            episodes[f"{label}: {ep.outcome}"] = ep.frames
        plot_trajectories(ax, episodes, f"{EXPERIMENT_LABELS[experiment]}, test case {case}")
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
    return out_png


DEPLOYMENT_MODEL_FILES = ("dsrnn_turtlebot.pt", "dsrnn_turtlebot_perfect.pt")
"""Shipped models of the deployment experiment (not a paper experiment: their results are the
deployment table's, :mod:`crowdnav_dsrnn.eval.deploy`)."""


def shipped_models(models_dir: Path | None) -> list[dict[str, Any]]:
    """One dict per model file of MODEL_FILES found in ``models_dir``: what it is and how it was trained.

    Everything comes from the model file itself (stored configs, step count) and the training curve
    shipped beside it (``<name>_progress.csv``: validation at the selected step, wall time).
    """
    from crowdnav_dsrnn.eval.shipping import validation_at
    from crowdnav_dsrnn.rl.checkpoint import load_policy

    if models_dir is None:
        return []
    out = []
    for name in [*dict.fromkeys(MODEL_FILES.values()), *DEPLOYMENT_MODEL_FILES]:
        path = models_dir / name
        if not path.is_file():
            continue
        network, meta = load_policy(path)
        cfg = meta["config"] or {}
        progress = path.with_name(f"{path.stem}_progress.csv")
        selection = path.with_name(f"{path.stem}_selection.json")
        out.append({
            "file": name, "path": path, "kind": meta["network_config"].kind,
            "parameters": sum(p.numel() for p in network.parameters()),
            "train_experiment": cfg.get("experiment", "?"), "global_step": int(meta["global_step"]),
            "lr": cfg.get("lr"), "num_envs": cfg.get("num_envs"),
            "progress": progress if progress.is_file() else None,
            "validation": validation_at(progress, meta["global_step"]) if progress.is_file() else {},
            "selection": json.loads(selection.read_text(encoding="utf-8")) if selection.is_file() else None,
            "experiments": sorted((e for (m, e), f in MODEL_FILES.items() if f == name),
                                  key=(FOV_EXPERIMENTS + GROUP_EXPERIMENTS).index),
        })
    return out


def models_markdown(models: list[dict[str, Any]], results, link_prefix: str = "../") -> str:
    """The shipped models: network, training, the checkpoint picked, and its test results."""
    if not models:
        return "No trained model shipped yet."
    lines = ["| model | network | trained on | checkpoint (by validation success) | test cases: success / collision / "
             "timeout, nav time |", "|---|---|---|---|---|"]
    for m in models:
        val = m["validation"]
        picked = f"{m['global_step'] / 1e6:.2f}M env steps"
        if val:
            picked += (f", validation {val['success_rate']:.2f} / {val['collision_rate']:.2f} / "
                       f"{val['timeout_rate']:.2f}, after {val['wall_time_s'] / 3600:.1f} h")
        sel = m.get("selection")
        if sel:
            r = next(c["revalidation"] for c in sel["candidates"] if c["global_step"] == sel["picked_global_step"])
            picked += (f"; re-validation {r['success_rate']:.3f} / {r['collision_rate']:.3f} / "
                       f"{r['timeout_rate']:.3f} ({sel['episodes']} episodes, seeds {sel['seeds'][0]}.."
                       f"{sel['seeds'][1]}, best of {len(sel['candidates'])} checkpoints, "
                       f"[selection]({link_prefix}models/{Path(m['file']).stem}_selection.json))")
        if m["progress"] is not None:
            stem = Path(m["file"]).stem
            picked += (f"; [curve]({link_prefix}models/{stem}_curve.png), "
                       f"[CSV]({link_prefix}models/{stem}_progress.csv)")
        tests = []
        for e in m["experiments"]:
            r = results.get((m["kind"], e))
            tests.append(f"{EXPERIMENT_LABELS[e]}: " + (
                f"{r['success_rate']:.3f} / {r['collision_rate']:.3f} / {r['timeout_rate']:.3f}, "
                f"{_fmt(r['nav_time_s'])} s" if r else "not evaluated yet"))
        if not m["experiments"]:
            tests.append(f"[deployment table]({link_prefix}results/README.md"
                         "#deployment-the-turtlebot-experiment-three-ways-of-sensing)")
        training = f"{m['train_experiment']}, PPO, {m['num_envs']} envs, lr {m['lr']:g}" if m["lr"] else m["train_experiment"]
        lines.append(f"| `models/{m['file']}` | {METHOD_LABELS[m['kind']]} ({m['parameters']:,} parameters) | "
                     f"{training} | {picked} | {'<br>'.join(tests)} |")
    return "\n".join(lines)


def plot_training_curves(models: list[dict[str, Any]], out_png: Path) -> Path | None:
    """Validation success and collision rate vs env steps of every shipped model; the picked step marked."""
    from crowdnav_dsrnn.eval.curves import read_progress

    runs = [m for m in models if m["progress"] is not None]
    if not runs:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for m in runs:
        c = read_progress(m["progress"])
        pts = [(s / 1e6, v, col) for s, v, col in zip(c["global_step"], c["val_success_rate"], c["val_collision_rate"])
               if not math.isnan(v)]
        if not pts:
            continue
        steps, succ, coll = zip(*pts)
        style = "-" if m["kind"] == "dsrnn" else "--"
        label = f"{METHOD_LABELS[m['kind']]} {m['train_experiment']}"
        line, = axes[0].plot(steps, succ, style, lw=1.3, label=label)
        axes[1].plot(steps, coll, style, lw=1.3, color=line.get_color(), label=label)
        val = m["validation"]
        if val:
            axes[0].plot(m["global_step"] / 1e6, val["success_rate"], "*", ms=11, color=line.get_color())
            axes[1].plot(m["global_step"] / 1e6, val["collision_rate"], "*", ms=11, color=line.get_color())
    for ax, name in zip(axes, ("validation success rate", "validation collision rate")):
        ax.set_xlabel("environment steps (millions)")
        ax.set_ylabel(name)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower right")
    fig.suptitle("Training: validation (100 episodes, seeds 0..99) of every shipped model; * = shipped checkpoint",
                 fontsize=10)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def evaluate_shipped(models: list[dict[str, Any]], results_dir: Path, episodes: int = 500,
                     force: bool = False, progress: bool = True) -> list[Path]:
    """Evaluate every shipped model on each experiment it serves whose result file is missing or
    stale (written from a different checkpoint: its ``model_global_step`` differs); returns the
    files written. Same protocol as ``crowdnav evaluate --model M --experiment E --episodes N``."""
    from crowdnav_dsrnn.eval.evaluate import evaluate, format_summary, write_summary
    from crowdnav_dsrnn.methods import check_model_fits
    from crowdnav_dsrnn.rl.checkpoint import load_policy
    from crowdnav_dsrnn.sim.config import load_sim_config

    written = []
    for m in models:
        network = None
        for experiment in m["experiments"]:
            out = results_dir / experiment / f"{m['kind']}.json"
            if out.is_file() and not force:
                old = json.loads(out.read_text())
                if old.get("model_global_step") == m["global_step"] and old.get("episodes") == episodes:
                    continue
            if network is None:
                network, meta = load_policy(m["path"])
            sim_config = load_sim_config(experiment)
            check_model_fits(m["path"], meta["sim_config"], sim_config)
            summary = evaluate(network, sim_config, method=m["kind"], experiment=experiment, episodes=episodes,
                               progress=progress, extra={"model": f"models/{m['file']}",
                                                         "model_global_step": m["global_step"]})
            print(format_summary(summary))
            written.append(write_summary(summary, out))
    return written


# The goal for DS-RNN in every experiment (success, collision bounds; nav time vs the paper).
GOAL_SUCCESS, GOAL_COLLISION = 0.95, 0.03


def findings_markdown(results) -> str:
    """The goal and the paper's qualitative findings, checked on the committed results."""
    experiments = FOV_EXPERIMENTS + GROUP_EXPERIMENTS
    lines = [f"DS-RNN goal: success >= {GOAL_SUCCESS:.2f}, collision <= {GOAL_COLLISION:.2f}, navigation time "
             "at or below the paper's.", "",
             "| experiment | success | collision | nav time (paper) | goal met |", "|---|---|---|---|---|"]
    for k, e in enumerate(experiments):
        r = results.get(("dsrnn", e))
        if r is None:
            lines.append(f"| {EXPERIMENT_LABELS[e]} | not yet | | | |")
            continue
        paper = PAPER_NAV_TIME["dsrnn"][k]
        checks = {"success": r["success_rate"] >= GOAL_SUCCESS, "collision": r["collision_rate"] <= GOAL_COLLISION,
                  "nav time": r["nav_time_s"] is not None and not math.isnan(r["nav_time_s"])
                  and r["nav_time_s"] <= paper}
        met = "yes" if all(checks.values()) else "no (" + ", ".join(k2 for k2, ok in checks.items() if not ok) + ")"
        lines.append(f"| {EXPERIMENT_LABELS[e]} | {r['success_rate']:.3f} | {r['collision_rate']:.3f} | "
                     f"{_fmt(r['nav_time_s'])} ({paper:.2f}) | {met} |")
    lines += ["", "The paper's qualitative findings:", ""]
    for method in ("orca", "sf"):
        rates = [results.get((method, e)) for e in GROUP_EXPERIMENTS]
        if all(rates):
            t = [r["timeout_rate"] for r in rates]
            verdict = "holds" if t[0] < t[1] < t[2] else "does not hold"
            lines.append(f"- {METHOD_LABELS[method]} times out (freezes) more as the Group env gets denser: "
                         f"{verdict} (timeout {t[0]:.2f} / {t[1]:.2f} / {t[2]:.2f} at 10 / 15 / 20 humans).")
    pairs = [(e, results[("rnn_attn", e)], results[("dsrnn", e)]) for e in experiments
             if ("rnn_attn", e) in results and ("dsrnn", e) in results]
    if pairs:
        below = [e for e, a, d in pairs if a["success_rate"] < d["success_rate"]]
        detail = ", ".join(f"{EXPERIMENT_LABELS[e]} {a['success_rate']:.2f} vs {d['success_rate']:.2f}"
                           for e, a, d in pairs)
        lines.append(f"- RNN+Attn below DS-RNN (success): {len(below)} of {len(pairs)} experiments ({detail}).")
    else:
        lines.append("- RNN+Attn below DS-RNN: not yet (needs both models on the same experiment).")
    return "\n".join(lines)


NOTES_FILE = "NOTES.md"
"""Hand-written notes (what was tried, with the commands that measure it) that the report includes."""


def build_report(results_dir: Path, models_dir: Path | None, fig7_cases: list[int]) -> Path:
    """Write every figure, the tables and ``results/README.md``; returns the README path."""
    results = load_results(results_dir)
    fig5 = plot_outcome_bars(results, FOV_EXPERIMENTS, results_dir / "fig5_fov.png",
                             "Success, timeout and collision rates w.r.t. the FoV (FoV env, 5 humans)")
    fig6 = plot_outcome_bars(results, GROUP_EXPERIMENTS, results_dir / "fig6_group.png",
                             "Success, timeout and collision rates w.r.t. the number of humans (Group env)")
    fig7 = [plot_fig7(e, fig7_cases, results_dir / f"fig7_{e}.png", models_dir) for e in ("group20", "fov90")]
    models = shipped_models(models_dir)
    curves = plot_training_curves(models, results_dir / "training_curves.png")
    from crowdnav_dsrnn.eval.deploy import plot_perception_fit

    plot_perception_fit(results_dir)
    (results_dir / "table1.md").write_text(table1_markdown(results) + "\n")
    readme = results_dir / "README.md"
    readme.write_text(report_markdown(results_dir, results, models, [fig5, fig6, *fig7], curves))
    return readme


def _deploy_sections(results_dir: Path) -> list[str]:
    """The TurtleBot deployment table and the sensing-model fit (:mod:`crowdnav_dsrnn.eval.deploy`)."""
    from crowdnav_dsrnn.eval.deploy import FIT_FIGURE, deploy_markdown, perception_fit_markdown

    figure = results_dir / FIT_FIGURE
    figure = figure if figure.is_file() else None
    return [text + "\n" for text in (deploy_markdown(results_dir), perception_fit_markdown(results_dir, figure)) if text]


def report_markdown(results_dir: Path, results, models: list[dict[str, Any]], figures: list[Path],
                    curves: Path | None) -> str:
    """The text of ``results/README.md``; ``figures`` = Fig. 5, Fig. 6 and the Fig. 7 files."""
    fig5, fig6, *fig7 = figures
    table = table1_markdown(results)
    missing = [f"{METHOD_LABELS[m]} / {e}" for m in METHODS for e in FOV_EXPERIMENTS + GROUP_EXPERIMENTS
               if (m, e) not in results]
    episodes = sorted({r["episodes"] for r in results.values()})
    notes = results_dir / NOTES_FILE
    text = [
        "# Results: the paper's evaluation, reproduced",
        "",
        "Generated by `crowdnav report` from the evaluation files `results/<experiment>/<method>.json`",
        "(each written by `crowdnav evaluate ... --episodes 500 --out results/<experiment>/<method>.json`,",
        "test cases 0..499 = seeds 1000..1499). Do not edit by hand.",
        "",
        f"Episodes per result: {', '.join(map(str, episodes)) if episodes else 'none yet'}.",
        "",
        "## Table I: navigation time (s) of successful episodes — ours (paper)",
        "",
        table,
        "",
        "## Success / collision / timeout rates",
        "",
        outcomes_markdown(results),
        "",
        "## Fig. 5: outcomes w.r.t. the FoV",
        "",
        f"![Fig. 5]({fig5.name})",
        "",
        "## Fig. 6: outcomes w.r.t. the number of humans",
        "",
        f"![Fig. 6]({fig6.name})",
        "",
        "## Fig. 7: trajectories of the methods on the same test cases",
        "",
        *[f"![Fig. 7]({p.name})" for p in fig7],
        "",
        "Humans ignore the robot, so they move identically for every method on a given test case.",
        "",
        "## Goal and findings",
        "",
        findings_markdown(results),
        "",
        "## Trained models",
        "",
        models_markdown(models, results),
        "",
        *([f"![Training curves]({curves.name})", ""] if curves else []),
        *_deploy_sections(results_dir),
        *([f"## What we tried and noticed (hand-written: [{NOTES_FILE}]({NOTES_FILE}))", "",
           notes.read_text(encoding="utf-8").strip(), ""] if notes.is_file() else []),
        "## Not yet evaluated",
        "",
        ", ".join(missing) if missing else "nothing: every method has every experiment.",
        "",
    ]
    return "\n".join(text)


README_START = "<!-- results-table:start (generated by crowdnav report; do not edit) -->"
README_END = "<!-- results-table:end -->"


MODELS_START = "<!-- models-table:start (generated by crowdnav report; do not edit) -->"
MODELS_END = "<!-- models-table:end -->"


def _replace_block(text: str, start: str, end: str, body: str) -> str | None:
    if start not in text or end not in text:
        return None
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    return head + "\n".join([start, "", body, "", end]) + tail


def update_readme_table(readme: Path, results, models: list[dict[str, Any]] | None = None) -> bool:
    """Replace the results block (and the models block, if ``models`` is given and the README has
    its markers) between the README markers with the generated tables; False if no results markers."""
    if not readme.is_file():
        return False
    text = _replace_block(readme.read_text(), README_START, README_END, "\n".join([
        "Success / collision / timeout rates on 500 test cases:", "", outcomes_markdown(results), "",
        "Navigation time (s) of successful episodes, ours (paper Table I):", "", table1_markdown(results),
    ]))
    if text is None:
        return False
    if models is not None:
        text = _replace_block(text, MODELS_START, MODELS_END, models_markdown(models, results, link_prefix="")) or text
    readme.write_text(text)
    return True


class ReportRefused(ValueError):
    """``crowdnav report`` would lose measured results (a missing or empty results directory, or a
    table cell that is measured now and would become "not yet")."""


def _table_cells(text: str) -> dict[tuple, str]:
    """Every body cell of the markdown tables in ``text``, keyed by (table header, occurrence of that
    header, row label, column label)."""
    cells: dict[tuple, str] = {}
    seen: dict[tuple, int] = {}
    header: tuple | None = None
    for line in text.splitlines():
        line = line.strip()
        if not line.startswith("|"):
            header = None
            continue
        row = tuple(c.strip() for c in line.strip("|").split("|"))
        if header is None:
            header = row
            seen[header] = seen.get(header, 0) + 1
        elif not all(set(c) <= set("-: ") for c in row):
            for col, cell in zip(header[1:], row[1:]):
                cells[(header, seen[header], row[0], col)] = cell
    return cells


def _absent(cell: str) -> int:
    return cell.count("not yet") + cell.count("not evaluated yet")


def lost_cells(old: str, new: str) -> list[str]:
    """'row / column' of every table cell of ``old`` that holds a measurement and that ``new`` drops
    or turns into "not yet" (the cells of a table that ``new`` has no longer count too)."""
    before, after = _table_cells(old), _table_cells(new)
    lost = []
    for key, cell in before.items():
        if cell in ("", "–"):
            continue
        if key not in after or _absent(after[key]) > _absent(cell):
            lost.append(f"{key[2]} / {key[3]}")
    return lost


def _refuse_losses(path: Path, old: str, new: str) -> None:
    lost = lost_cells(old, new)
    if lost:
        raise ReportRefused(f"{path}: {len(lost)} measured cells would become 'not yet' or vanish (first: "
                            f"{lost[0]}); nothing written (check --results and --models; --force writes anyway)")


def _block(text: str, start: str, end: str) -> str:
    return text.split(start, 1)[1].split(end, 1)[0] if start in text and end in text else ""


def check_no_losses(results_dir: Path, readme: Path, results, models: list[dict[str, Any]]) -> None:
    """Raise :class:`ReportRefused` when the report would turn a measured cell of ``results/table1.md``,
    ``results/README.md`` or the marked blocks of ``readme`` into "not yet" or drop it."""
    table = table1_markdown(results)
    targets = [(results_dir / "table1.md", lambda old: old, table),
               (results_dir / "README.md", lambda old: old,
                report_markdown(results_dir, results, models, [Path("fig5"), Path("fig6")], None))]
    blocks = [(README_START, README_END, outcomes_markdown(results) + "\n\n" + table),
              (MODELS_START, MODELS_END, models_markdown(models, results, link_prefix=""))]
    for start, end, body in blocks:
        targets.append((readme, lambda old, start=start, end=end: _block(old, start, end), body))
    for path, part, new in targets:
        if path.is_file():
            _refuse_losses(path, part(path.read_text(encoding="utf-8")), new)


def main_report(args) -> int:
    from crowdnav_dsrnn.paths import models_dir

    try:
        mdir = Path(args.models) if args.models else models_dir()
    except FileNotFoundError:
        mdir = None
    if args.models and not mdir.is_dir():
        raise ReportRefused(f"--models {mdir}: no such directory")
    results_dir = Path(args.results)
    if not results_dir.is_dir():
        raise ReportRefused(f"--results {results_dir}: no such directory; nothing written")
    if args.evaluate:
        for path in evaluate_shipped(shipped_models(mdir), results_dir, episodes=args.episodes):
            print(f"wrote {path}")
    results = load_results(results_dir)
    if not results:
        raise ReportRefused(f"--results {results_dir}: no <experiment>/<method>.json file (experiments "
                            f"{', '.join(FOV_EXPERIMENTS + GROUP_EXPERIMENTS)}); nothing written")
    top = Path(args.readme)
    if not args.force:
        # Every file checked before any is written: a refusal leaves all of them as they were.
        check_no_losses(results_dir, top, results, shipped_models(mdir))
    readme = build_report(results_dir, mdir, args.fig7_cases)
    print(f"wrote {readme} and the figures beside it")
    if update_readme_table(top, results, shipped_models(mdir)):
        print(f"updated the results table in {top}")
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
