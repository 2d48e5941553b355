"""``crowdnav export``: turn a training run into a shipped model with its config and training curve.

A shipped model is four files side by side under ``models/``::

    <name>.pt             inference weights + network, simulator and training configs (no optimizer)
    <name>_config.yaml    the training config of the run (what ``crowdnav train --config`` takes)
    <name>_progress.csv   the run's training curve (every update, validation rows included)
    <name>_curve.png      the curve as a figure

The checkpoint picked is the run's ``best.pt`` by default: the one with the best validation
success (100 episodes on seeds 0..99, disjoint from the test cases), never chosen by test results.

With ``--revalidate N`` the pick is made on more episodes: every candidate (``best.pt``, the run's
kept top checkpoints ``checkpoints/top/`` and ``last.pt``) plays N fresh validation episodes on seeds
100..100+N-1 (still disjoint from the test cases 1000.. and the training seeds 2000..), and the
best by success, then collision, then navigation time, then the earlier step is shipped (of the
shipped models, only ``rgl_fov180`` had a tie on success and collision that navigation time broke,
0.974 / 0.026 at 308k steps in 9.94 s against 215k steps in 10.51 s). A maximum over many noisy
100-episode validations is biased upwards; the fresh episodes measure the candidates without that
bias. The comparison is written to ``<name>_selection.json``::

    <name>_selection.json the candidates, their validation and re-validation results, the pick

The shipped models of the registry (:mod:`crowdnav_dsrnn.eval.registry`) are read back as
:class:`ShippedModel` records (:func:`shipped_models`), what the report's models table and
training figure show, and :func:`evaluate_shipped` evaluates those whose results are missing or
stale (``crowdnav report --evaluate``).
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from crowdnav_dsrnn.eval.registry import SHIPPED_MODEL_FILES, result_path, served_experiments
from crowdnav_dsrnn.seeds import MAX_REVALIDATION, REVALIDATION_SEED0
from crowdnav_dsrnn.strict_json import write_json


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


def revalidation_candidates(run_dir: Path, checkpoint: str) -> list[dict[str, Any]]:
    """What ``--revalidate`` compares: with ``best``, ``best.pt``, the kept top checkpoints of the
    run and ``last.pt`` (one entry per step); otherwise the one selected checkpoint."""
    from crowdnav_dsrnn.rl.checkpoint import load_checkpoint
    from crowdnav_dsrnn.rl.checkpoint import read_top_index

    chosen = selected_checkpoint(run_dir, checkpoint)
    candidates = [{"path": chosen, "global_step": int(load_checkpoint(chosen)["global_step"])}]
    if checkpoint != "best":
        return candidates
    top_dir = run_dir / "checkpoints" / "top"
    others = [(top_dir / e["file"], int(e["global_step"])) for e in read_top_index(top_dir)]
    last = run_dir / "checkpoints" / "last.pt"
    if last.is_file():
        others.append((last, int(load_checkpoint(last)["global_step"])))
    for path, step in others:
        if path.is_file() and all(c["global_step"] != step for c in candidates):
            candidates.append({"path": path, "global_step": step})
    return sorted(candidates, key=lambda c: c["global_step"])


def run_crowds(run_dir: str | Path) -> tuple[tuple[str, ...], list[Any]]:
    """The crowds a training run validates among, as (names, simulator configs): the run's own
    simulator config (``sim_config.yaml``, every ``sim.*`` override applied) as "simulated", then
    each recorded scene of its config's ``replay_scenes``.

    Raises FileNotFoundError for a directory without ``sim_config.yaml``."""
    from crowdnav_dsrnn.sim.config import load_sim_config
    from crowdnav_dsrnn.sim.replay import with_recorded_crowds

    run_dir = Path(run_dir)
    sim_path, cfg_path = run_dir / "sim_config.yaml", run_dir / "config.yaml"
    if not sim_path.is_file():
        raise FileNotFoundError(f"{sim_path} not found: --run-crowds needs a run directory written by crowdnav train")
    cfg = (yaml.safe_load(cfg_path.read_text()) or {}) if cfg_path.is_file() else {}
    scenes = tuple(cfg.get("replay_scenes") or ())
    return ("simulated",) + scenes, with_recorded_crowds(load_sim_config(sim_path), scenes)


def revalidate(candidates: list[dict[str, Any]], episodes: int, num_envs: int = 50,
               progress: bool = True,
               crowds: tuple[tuple[str, ...], list[Any]] | None = None) -> list[dict[str, Any]]:
    """Play ``episodes`` deterministic episodes (seeds 100..) with every candidate, in each crowd
    the run trained among (its experiment, and the recorded scenes of ``replay_scenes``, pooled;
    ``crowds`` given, as (names, simulator configs): in those, the same for every candidate, to
    put a model trained elsewhere beside a run, :func:`run_crowds`);
    adds "revalidation" (success / collision / timeout rates, nav time) to each, and with
    recorded scenes "revalidation_by_crowd" (the same per crowd: "simulated", then each scene, so
    that runs whose simulated crowds differ compare on the scenes they share), and returns them
    best first (:func:`revalidation_rank`)."""
    from tqdm import tqdm

    from crowdnav_dsrnn.methods import load_method
    from crowdnav_dsrnn.rl.checkpoint import training_scenes
    from crowdnav_dsrnn.rl.rollout import run_episodes, summarize_episodes
    from crowdnav_dsrnn.sim.replay import with_recorded_crowds

    if not 1 <= episodes <= MAX_REVALIDATION:
        raise ValueError(f"--revalidate takes 1..{MAX_REVALIDATION} episodes (seeds {REVALIDATION_SEED0}.."
                         f"{REVALIDATION_SEED0 + MAX_REVALIDATION - 1}, below the test seeds), got {episodes}")
    seeds = range(REVALIDATION_SEED0, REVALIDATION_SEED0 + episodes)
    for cand in tqdm(candidates, desc=f"re-validating on {episodes} episodes", unit="checkpoint", disable=not progress):
        # The one resolver, so that a value network plays with its planner as in the evaluation.
        episodes_played, by_crowd = [], {}
        if crowds is None:
            method = load_method(cand["path"])
            scenes = training_scenes(method.meta)
            names, configs = ("simulated",) + scenes, with_recorded_crowds(method.sim_config, scenes)
            plays = [(method.policy, config) for config in configs]
        else:
            names, plays = crowds[0], []
            for config in crowds[1]:
                # Through the resolver, so the model keeps its own observation convention in each crowd.
                method = load_method(cand["path"], config)
                plays.append((method.policy, method.sim_config))
        for name, (policy, config) in zip(names, plays):
            played = run_episodes(policy, config, seeds, num_envs=num_envs, deterministic=True)
            by_crowd[name] = summarize_episodes(played)
            episodes_played += played
        cand["revalidation"] = summarize_episodes(episodes_played)
        if len(names) > 1:
            cand["revalidation_by_crowd"] = by_crowd
    return sorted(candidates, key=revalidation_rank)


def revalidation_rank(candidate: dict[str, Any]) -> tuple[float, float, float, int]:
    """Sort key of a re-validated candidate, best first: higher success, then lower collision, then
    the shorter navigation time (no successful episode: last), then the earlier step."""
    r = candidate["revalidation"]
    nav_time = float(r["nav_time"])
    return (-float(r["success_rate"]), float(r["collision_rate"]), math.inf if math.isnan(nav_time) else nav_time,
            int(candidate["global_step"]))


def _json_number(x: float) -> float | None:
    return None if isinstance(x, float) and math.isnan(x) else x


def export_run(run_dir: str | Path, out: str | Path, checkpoint: str = "best", revalidate_episodes: int = 0,
               num_envs: int = 50, progress: bool = False, experiment: str | None = None,
               on_run_crowds: bool = False) -> dict[str, Any]:
    """Write ``out`` (.pt) and its config / curve files from ``run_dir``; returns what was written.

    ``revalidate_episodes`` > 0 picks among the run's candidates on that many fresh validation
    episodes (see the module docstring) and writes ``<name>_selection.json``; ``experiment`` or
    ``on_run_crowds`` (the run's own crowds, :func:`run_crowds`) play them elsewhere than in each
    checkpoint's training crowds."""
    from crowdnav_dsrnn.eval.curves import plot_training_curve
    from crowdnav_dsrnn.rl.checkpoint import export_model, load_policy

    run_dir, out = Path(run_dir), Path(out)
    if out.suffix != ".pt":
        raise ValueError(f"{out}: the model file must end in .pt")
    if experiment is not None and on_run_crowds:
        raise ValueError("--experiment and --run-crowds each choose where to re-validate: give one")
    ckpt = selected_checkpoint(run_dir, checkpoint)
    ranked = None
    if revalidate_episodes:
        from crowdnav_dsrnn.sim.config import load_sim_config

        crowds = (run_crowds(run_dir) if on_run_crowds
                  else (("simulated",), [load_sim_config(experiment)]) if experiment is not None else None)
        ranked = revalidate(revalidation_candidates(run_dir, checkpoint), revalidate_episodes, num_envs, progress,
                            crowds)
        ckpt = ranked[0]["path"]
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
    if ranked is not None:
        val_rows = {}
        if progress_path := written.get("progress"):
            val_rows = {c["global_step"]: validation_at(progress_path, c["global_step"]) for c in ranked}
        selection = {
            "episodes": revalidate_episodes,
            "seeds": [REVALIDATION_SEED0, REVALIDATION_SEED0 + revalidate_episodes - 1],
            "picked_global_step": int(meta["global_step"]),
            **({"experiment": experiment} if experiment is not None else {}),
            **({"crowds": f"the run's ({run_dir})"} if on_run_crowds else {}),
            "rule": "highest re-validation success, then lowest collision, then shortest navigation time, "
                    "then the earlier step",
            "candidates": [{"global_step": c["global_step"], "checkpoint": str(c["path"]),
                            "validation": {k: _json_number(v) for k, v in val_rows.get(c["global_step"], {}).items()},
                            "revalidation": {k: _json_number(v) for k, v in c["revalidation"].items()}}
                           | ({"revalidation_by_crowd": {crowd: {k: _json_number(v) for k, v in r.items()}
                                                         for crowd, r in c["revalidation_by_crowd"].items()}}
                              if "revalidation_by_crowd" in c else {})
                           for c in ranked],
        }
        sel_path = out.with_name(f"{out.stem}_selection.json")
        write_json(sel_path, selection)
        written["selection"] = sel_path
        written["revalidation"] = ranked[0]["revalidation"]
        written["candidates"] = ranked
    return written


@dataclass(frozen=True)
class ShippedModel:
    """A model file under ``models/``: what it is and how it was trained, read from the file itself
    (stored configs, step count) and the files shipped beside it."""

    file: str
    """File name under ``models/`` (one of :data:`~crowdnav_dsrnn.eval.registry.SHIPPED_MODEL_FILES`)."""
    path: Path
    kind: str
    """Network kind: ``dsrnn``, ``rnn_attn``, or a value network's (``cadrl``, ``om_sarl``, ``rgl``)."""
    parameters: int
    train_experiment: str
    """The experiment it was trained on ("?" if the file has no training config)."""
    global_step: int
    """Env steps of the shipped checkpoint."""
    lr: float | None
    num_envs: int | None
    progress: Path | None
    """``<name>_progress.csv``, the training curve, if shipped."""
    validation: dict[str, float]
    """The curve's validation row at ``global_step`` (rates, ``wall_time_s``); empty without one."""
    selection: dict[str, Any] | None
    """``<name>_selection.json`` (``crowdnav export --revalidate``), if shipped."""
    experiments: tuple[str, ...]
    """The paper experiments it plays (none for a deployment or real-crowd model)."""
    training_scenes: tuple[str, ...] = ()
    """The recorded scenes it was trained among (``replay_scenes``; none for most models)."""
    training: str = ""
    """How it was trained, in a few words (experiment, algorithm, its main settings)."""
    init_from: str | None = None
    """The model file it was fine-tuned from (its config's ``init_from``), if any."""

    @property
    def stem(self) -> str:
        return Path(self.file).stem


def read_shipped_model(path: Path) -> ShippedModel:
    """The :class:`ShippedModel` record of the model file ``path``."""
    from crowdnav_dsrnn.rl.checkpoint import load_policy, training_scenes

    network, meta = load_policy(path)
    cfg = meta["config"] or {}
    experiment = where = cfg.get("experiment", "?")
    if cfg.get("sim"):
        from crowdnav_dsrnn.config import flatten

        where += " (" + ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
                                  for k, v in flatten(cfg["sim"]).items()) + ")"
    if "il_episodes" in cfg:  # crowdnav train-dvl
        training = (f"{where}, Deep V-Learning: imitation of {cfg['il_episodes']:,} ORCA episodes, then "
                    f"RL (up to {cfg['rl_episodes']:,} episodes, {cfg['num_envs']} envs, lr {cfg['rl_lr']:g})")
    elif cfg.get("lr"):
        training = f"{where}, PPO, {cfg.get('num_envs')} envs, lr {cfg['lr']:g}"
        if cfg.get("replay_scenes"):
            training += (f", {cfg['replay_num_envs']} of them among the recorded crowds of "
                         f"{', '.join(cfg['replay_scenes'])}")
    else:
        training = where
    if getattr(meta["network_config"], "human_velocity", False):
        training += ", spatial edges with the people's velocities (network.human_velocity)"
    if cfg.get("init_from"):
        training += f", warm start from {cfg['init_from']}"
    progress = path.with_name(f"{path.stem}_progress.csv")
    selection = path.with_name(f"{path.stem}_selection.json")
    return ShippedModel(
        file=path.name, path=path, kind=meta["network_config"].kind,
        parameters=sum(p.numel() for p in network.parameters()),
        train_experiment=experiment, global_step=int(meta["global_step"]),
        lr=cfg.get("lr"), num_envs=cfg.get("num_envs"),
        progress=progress if progress.is_file() else None,
        validation=validation_at(progress, meta["global_step"]) if progress.is_file() else {},
        selection=json.loads(selection.read_text(encoding="utf-8")) if selection.is_file() else None,
        experiments=served_experiments(path.name), training_scenes=training_scenes(meta), training=training,
        init_from=cfg.get("init_from"))


def shipped_models(models_dir: Path | None) -> list[ShippedModel]:
    """The record of every registered model file found in ``models_dir`` (none without one)."""
    if models_dir is None:
        return []
    return [read_shipped_model(models_dir / name) for name in SHIPPED_MODEL_FILES if (models_dir / name).is_file()]


def evaluate_shipped(models: list[ShippedModel], results_dir: Path, episodes: int = 500,
                     force: bool = False, progress: bool = True) -> list[Path]:
    """Evaluate every shipped model on each experiment it serves whose result file is missing or
    stale (written from a different checkpoint: its ``model_global_step`` differs, or with another
    number of episodes); returns the files written. Same protocol and resolver as
    ``crowdnav evaluate --model M --experiment E --episodes N``."""
    from crowdnav_dsrnn.eval.evaluate import evaluate, format_summary, write_summary
    from crowdnav_dsrnn.methods import load_method

    written = []
    for m in models:
        for experiment in m.experiments:
            out = result_path(results_dir, m.kind, experiment)
            if out.is_file() and not force:
                old = json.loads(out.read_text())
                if old.get("model_global_step") == m.global_step and old.get("episodes") == episodes:
                    continue
            resolved = load_method(m.path, experiment)
            summary = evaluate(resolved.policy, resolved.sim_config, method=m.kind, experiment=experiment,
                               episodes=episodes, progress=progress,
                               extra={**resolved.extra, "model": f"models/{m.file}", "model_global_step": m.global_step})
            print(format_summary(summary))
            written.append(write_summary(summary, out))
    return written


def main_export(args) -> int:
    from crowdnav_dsrnn.outputs import check_output

    check_output(args.out, kind="checkpoint", inputs=[args.checkpoint, Path(args.run) / "config.yaml"])
    try:
        w = export_run(args.run, args.out, args.checkpoint, revalidate_episodes=args.revalidate,
                       num_envs=args.num_envs, progress=not args.no_progress, experiment=args.experiment,
                       on_run_crowds=args.run_crowds)
    except (FileNotFoundError, ValueError) as exc:
        print(f"crowdnav export: {exc}")
        return 2
    for c in w.get("candidates", []):
        r = c["revalidation"]
        print(f"  {c['global_step']:>10,} steps: re-validation success {r['success_rate']:.3f} collision "
              f"{r['collision_rate']:.3f} timeout {r['timeout_rate']:.3f}  ({c['path']})")
    val = w.get("validation") or {}
    print(f"wrote {w['model']} from {w['checkpoint']} ({w['global_step']:,} env steps"
          + (f", validation success {val['success_rate']:.2f} collision {val['collision_rate']:.2f}" if val else "")
          + ")")
    if "revalidation" in w:
        r = w["revalidation"]
        print(f"picked by re-validation on {args.revalidate} episodes: success {r['success_rate']:.3f} "
              f"collision {r['collision_rate']:.3f}")
    for key in ("config", "progress", "curve", "selection"):
        if key in w:
            print(f"wrote {w[key]}")
    return 0


def add_export_arguments(parser) -> None:
    parser.add_argument("run", help="training run directory (crowdnav train --run-dir)")
    parser.add_argument("--out", required=True, help="model file to write, e.g. models/dsrnn_fov90.pt")
    parser.add_argument("--checkpoint", default="best",
                        help="best (best validation success, default), last, or a checkpoint path")
    from crowdnav_dsrnn.argtypes import nonnegative_int, positive_int

    parser.add_argument("--revalidate", type=nonnegative_int, default=0, metavar="N",
                        help="with best: pick among best.pt, the run's top checkpoints (checkpoints/top/) and last.pt by N "
                        f"fresh validation episodes (seeds {REVALIDATION_SEED0}..; e.g. 500); with last or a path: "
                        "only measure it. Writes <name>_selection.json. 0 = off (default)")
    parser.add_argument("--num-envs", type=positive_int, default=50,
                        help="environments stepped together while re-validating")
    parser.add_argument("--experiment", help="re-validate in this experiment (name or YAML) instead of the "
                        "checkpoints' training crowds, e.g. to measure a model from another run on this run's "
                        "validation episodes (with --checkpoint PATH)")
    parser.add_argument("--run-crowds", action="store_true",
                        help="re-validate in the run's own crowds (its sim_config.yaml and recorded scenes) "
                        "instead of the checkpoints' training crowds: a model from another run beside this "
                        "run's candidates on the same episodes (with --checkpoint PATH)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
