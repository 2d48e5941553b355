"""The paper's evaluation protocol: a method on an experiment's test cases.

Test case k is the episode of seed ``TEST_SEED_OFFSET + k`` (:mod:`crowdnav_dsrnn.seeds`), so every
method starts from the same state in case k and trajectories can be compared. The summary JSON
holds the paper's metrics (success / collision / timeout rates, navigation time as the mean over
successes) and the reference code's extra ones (path length, time in discomfort, minimum
separation in discomfort, discounted return); ``episodes`` holds one record per test case.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_dsrnn.seeds import case_seeds
from crowdnav_dsrnn.sim.config import SimConfig, load_sim_config, to_dict, with_sensing
from crowdnav_dsrnn.strict_json import json_safe

def _nanmean(values) -> float:
    values = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.mean(values)) if values else math.nan


def summarize(records: list[dict[str, Any]]) -> dict[str, float]:
    """Summary metrics of per-episode records (see :func:`crowdnav_dsrnn.rl.rollout.run_episodes`)."""
    n = len(records)
    outcomes = [r["outcome"] for r in records]
    success = [r for r in records if r["outcome"] == "success"]
    return {
        "success_rate": outcomes.count("success") / n,
        "collision_rate": outcomes.count("collision") / n,
        "timeout_rate": outcomes.count("timeout") / n,
        "nav_time_s": _nanmean(r["time"] for r in success),
        "path_length_m": _nanmean(r["path_length"] for r in success),
        "discomfort_time_fraction": _nanmean(r["time_in_discomfort"] for r in records),
        "min_dist_in_discomfort_m": _nanmean(r["mean_dist_in_discomfort"] for r in records),
        "discounted_return": _nanmean(r["discounted_return"] for r in records),
        "heading_change_rad": _nanmean(r["heading_change"] for r in success),
    }


def evaluate(policy, sim_config: SimConfig, *, method: str, experiment: str, episodes: int = 500,
             first_case: int = 0, num_envs: int = 50, progress: bool = True,
             extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run test cases ``first_case..first_case+episodes-1`` and return the summary dict."""
    from crowdnav_dsrnn.rl.rollout import run_episodes

    seeds = case_seeds(first_case, episodes)
    t0 = time.perf_counter()
    records = run_episodes(policy, sim_config, seeds, num_envs=num_envs, progress=progress)
    wall = time.perf_counter() - t0
    for k, r in enumerate(records):
        r["case"] = first_case + k
    summary = {
        "method": method,
        "experiment": experiment,
        "episodes": episodes,
        "first_case": first_case,
        **summarize(records),
        "wall_time_s": round(wall, 2),
        "sim_config": to_dict(sim_config),
        **(extra or {}),
        "records": records,
    }
    return json_safe(summary)


def write_summary(summary: dict[str, Any], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=1) + "\n")
    return path


def format_summary(summary: dict[str, Any]) -> str:
    """One line: method, experiment, rates, navigation time."""
    nav = summary["nav_time_s"]
    return (f"{summary['method']:>10s} {summary['experiment']:>8s} n={summary['episodes']:<4d} "
            f"success {summary['success_rate']:.3f}  collision {summary['collision_rate']:.3f}  "
            f"timeout {summary['timeout_rate']:.3f}  nav time {'n/a' if nav is None else f'{nav:.2f} s'}")


def check_model_fits(path, trained: SimConfig, target: SimConfig) -> None:
    """A model trained with one robot cannot drive another: same kinematics and dt required
    (a holonomic model may drive a differential-drive robot through
    :class:`~crowdnav_dsrnn.policies.DiffDriveAdapter`)."""
    adaptable = trained.robot.kinematics == "holonomic" and target.robot.kinematics == "diff_drive"
    if trained.robot.kinematics != target.robot.kinematics and not adaptable:
        raise SystemExit(f"error: {path} was trained with {trained.robot.kinematics} kinematics, "
                         f"the experiment uses {target.robot.kinematics}")
    if abs(trained.time_step - target.time_step) > 1e-9:
        raise SystemExit(f"error: {path} was trained with dt = {trained.time_step} s, the experiment uses "
                         f"dt = {target.time_step} s")


def model_policy(network, trained: SimConfig, sim_config: SimConfig):
    """The policy that runs ``network`` (trained on ``trained``) on ``sim_config``'s robot, the
    experiment it then plays, and notes for the summary. A holonomic model on a differential-drive
    robot goes through :class:`~crowdnav_dsrnn.policies.DiffDriveAdapter` and keeps the observation
    frame it was trained with."""
    if trained.robot.kinematics == sim_config.robot.kinematics:
        return network, sim_config, {}
    import dataclasses

    from crowdnav_dsrnn.policies import DiffDriveAdapter
    from crowdnav_dsrnn.rl.rollout import TorchPolicyAdapter

    sim_config = dataclasses.replace(sim_config, observation_frame=trained.observation_frame)
    return (DiffDriveAdapter(TorchPolicyAdapter(network, "cpu", True), sim_config), sim_config,
            {"adapter": "holonomic model on a diff-drive robot (DiffDriveAdapter)"})


def main_evaluate(args) -> int:
    """``crowdnav evaluate``: a baseline (``--method``) or a trained model (``--model``)."""
    from crowdnav_dsrnn.policies import make_baseline

    if (args.method is None) == (args.model is None):
        raise SystemExit("error: give exactly one of --method (orca, sf) or --model PATH")
    extra: dict[str, Any] = {}
    if args.model is not None:
        from crowdnav_dsrnn.rl.checkpoint import load_policy

        network, meta = load_policy(args.model)
        trained = meta["sim_config"]
        if args.experiment:
            experiment = args.experiment
            sim_config = load_sim_config(experiment)
        else:
            experiment = (meta.get("config") or {}).get("experiment") or "model"
            sim_config = trained
        sim_config = with_sensing(sim_config, args.sensing)
        check_model_fits(args.model, trained, sim_config)
        policy, sim_config, adapted = model_policy(network, trained, sim_config)
        extra.update(adapted)
        method = args.label or meta["network_config"].kind
        extra["model"] = str(args.model)
        extra["model_global_step"] = int(meta["global_step"])
    else:
        experiment = args.experiment or "fov360"
        sim_config = with_sensing(load_sim_config(experiment), args.sensing)
        policy = make_baseline(args.method, sim_config)
        method = args.method
    summary = evaluate(policy, sim_config, method=method, experiment=Path(experiment).stem, episodes=args.episodes,
                       first_case=args.first_case, num_envs=args.num_envs, progress=not args.quiet, extra=extra)
    print(format_summary(summary))
    if args.out:
        print(f"wrote {write_summary(summary, args.out)}")
    return 0


def add_evaluate_arguments(parser) -> None:
    parser.add_argument("--method", choices=["orca", "sf"], help="a baseline that needs no model")
    parser.add_argument("--model", type=Path, help="a trained checkpoint (models/*.pt or a run's checkpoint)")
    parser.add_argument("--experiment", help="fov90, fov180, fov360, group10, group15, group20 or a YAML path "
                        "(default: the model's training experiment, else fov360)")
    parser.add_argument("--sensing", help="sensing model: perfect, noisy (fitted to perception_node by "
                        "`crowdnav perception-fit`) or a YAML path (default: the experiment's)")
    parser.add_argument("--episodes", type=int, default=500, help="number of test cases (default 500)")
    parser.add_argument("--first-case", type=int, default=0, help="first test case K (seed 1000 + K)")
    parser.add_argument("--num-envs", type=int, default=50, help="episodes run in parallel")
    parser.add_argument("--label", help="method name in the summary (default: the network kind)")
    parser.add_argument("--out", type=Path, help="write the summary JSON (with per-episode records) here")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
