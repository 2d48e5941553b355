"""The report's figures: outcome bars (paper Fig. 5 / Fig. 6), trajectories on the same test cases
(Fig. 7) and the validation curves of the shipped models.

matplotlib is imported inside the functions (the Agg backend: files only, no display).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from crowdnav_dsrnn.eval.registry import EXPERIMENT_LABELS, METHOD_LABELS, METHODS, MODEL_FILES, Results
from crowdnav_dsrnn.sim.render import pyplot

if TYPE_CHECKING:
    from crowdnav_dsrnn.eval.shipping import ShippedModel
    from crowdnav_dsrnn.sim.config import SimConfig


def save_figure(fig, out_png: Path, dpi: int) -> Path:
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi)
    pyplot().close(fig)
    return out_png


def plot_outcome_bars(results: Results, experiments: tuple[str, ...], out_png: Path, title: str) -> Path:
    """Stacked success / timeout / collision bars, one panel per method (paper Fig. 5 / Fig. 6)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(METHODS), figsize=(2.1 * len(METHODS), 3.2), sharey=True)
    colors = {"success": "tab:green", "timeout": "tab:orange", "collision": "tab:red"}
    x = range(len(experiments))
    for ax, method in zip(axes, METHODS):
        ax.set_title(METHOD_LABELS[method], fontsize=10)
        ax.set_xticks(list(x), [EXPERIMENT_LABELS[e].replace(" humans", "") for e in experiments], fontsize=8)
        ax.set_ylim(0, 100)
        have = [results.get((method, e)) for e in experiments]
        if not all(have):  # the bars alone would not span the experiments' ticks and "not yet" marks
            ax.set_xlim(-0.5, len(experiments) - 0.5)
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
    return save_figure(fig, out_png, 110)


def available_policies(experiment: str, models_dir: Path | None) -> tuple[SimConfig, list[tuple[str, Any]]]:
    """The experiment's config and (label, policy) of every method that can play it now: the
    baselines, and the registered models found in ``models_dir``."""
    from crowdnav_dsrnn.methods import load_method
    from crowdnav_dsrnn.sim.config import load_sim_config

    cfg = load_sim_config(experiment)
    specs = [("orca", "orca"), ("sf", "sf")]
    if models_dir is not None:
        for method in ("rnn_attn", "dsrnn"):
            path = models_dir / MODEL_FILES[(method, experiment)]
            if path.is_file():
                specs.append((method, path))
    return cfg, [(METHOD_LABELS[method], load_method(spec, cfg).policy) for method, spec in specs]


def plot_fig7(experiment: str, cases: list[int], out_png: Path, models_dir: Path | None) -> Path:
    """Trajectories of every available method on the same test cases (paper Fig. 7)."""
    from crowdnav_dsrnn.eval.record import record_episode
    from crowdnav_dsrnn.seeds import case_seed
    from crowdnav_dsrnn.sim.env import CrowdSimEnv
    from crowdnav_dsrnn.sim.render import plot_trajectories

    plt = pyplot()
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
    return save_figure(fig, out_png, 100)


def plot_training_curves(models: list[ShippedModel], out_png: Path) -> Path | None:
    """Validation success and collision rate vs env steps of every shipped model with a training
    curve, the shipped step marked, each named by its file in a legend below the panels; None if
    none has one."""
    from crowdnav_dsrnn.eval.curves import read_progress

    curves = []
    for m in models:
        if m.progress is None:
            continue
        c = read_progress(m.progress)
        pts = [(s / 1e6, v, col) for s, v, col in zip(c["global_step"], c["val_success_rate"], c["val_collision_rate"])
               if not math.isnan(v)]
        if pts:
            curves.append((m, pts))
    if not curves:
        return None
    plt = pyplot()
    ncol = 4
    rows = math.ceil(len(curves) / ncol)
    legend_in = 0.16 * rows + 0.2
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2 + legend_in))
    colors = plt.get_cmap("tab20").colors
    for k, (m, pts) in enumerate(curves):
        steps, succ, coll = zip(*pts)
        # 20 colours x 3 line styles tell up to 60 models apart (the legend names each by its file).
        style = ("-", "--", ":")[(k // len(colors)) % 3]
        color = colors[k % len(colors)]
        label = Path(m.file).stem
        axes[0].plot(steps, succ, style, lw=1.2, color=color, label=label)
        axes[1].plot(steps, coll, style, lw=1.2, color=color)
        if m.validation:
            axes[0].plot(m.global_step / 1e6, m.validation["success_rate"], "*", ms=10, color=color)
            axes[1].plot(m.global_step / 1e6, m.validation["collision_rate"], "*", ms=10, color=color)
    for ax, name in zip(axes, ("validation success rate", "validation collision rate")):
        ax.set_xlabel("environment steps (millions)")
        ax.set_ylabel(name)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=7, frameon=False)
    fig.suptitle("Training: validation (100 episodes, seeds 0..99) of every shipped model; * = shipped checkpoint",
                 fontsize=10)
    height = 4.2 + legend_in
    fig.tight_layout(rect=(0, legend_in / height, 1, 0.96))
    return save_figure(fig, out_png, 110)
