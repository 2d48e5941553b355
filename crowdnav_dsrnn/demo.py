"""``crowdnav demo`` (``make demo``): the README's main job.

1. The whole ROS graph on the simulator: crowdsim_node, localization_node and policy_node as
   three processes over DDS on loopback (isolated domain), the shipped FoV 360° DS-RNN model
   driving the robot through test cases 0..N-1; prints the outcome table, compares it with the
   batched simulator on the same cases, writes ``outputs/demo/results.json`` and a GIF.
2. The batched simulator on all six paper experiments with the ORCA baseline (a quick table),
   and a PNG of one Group-environment episode (paper Fig. 4 style).

Until a trained model is shipped in ``models/``, step 1 says so and drives the graph with the
ORCA baseline instead.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from crowdnav_dsrnn.paths import EXPERIMENTS
from crowdnav_dsrnn.strict_json import write_json


def _shipped_model() -> Path | None:
    from crowdnav_dsrnn.paths import DEFAULT_MODEL, models_dir

    try:
        path = models_dir() / DEFAULT_MODEL
    except FileNotFoundError:
        return None
    return path if path.is_file() else None


def main(args) -> int:
    from crowdnav_dsrnn.eval.evaluate import evaluate, format_summary
    from crowdnav_dsrnn.eval.record import record_episode
    from crowdnav_dsrnn.seeds import case_seed
    from crowdnav_dsrnn.sim import render
    from crowdnav_dsrnn.sim.env import CrowdSimEnv
    from crowdnav_dsrnn.graph import add_graph_arguments, main_graph
    from crowdnav_dsrnn.policies import make_baseline
    from crowdnav_dsrnn.sim.config import load_sim_config

    from crowdnav_dsrnn.outputs import check_output

    out = check_output(args.out, kind="directory")
    out.mkdir(parents=True, exist_ok=True)

    model = _shipped_model()
    if model is None:
        print("NOTE: no trained model is shipped in models/ yet; the ROS graph runs the ORCA baseline.")
    graph_parser = argparse.ArgumentParser()
    add_graph_arguments(graph_parser)
    graph_args = graph_parser.parse_args([
        "--model", str(model) if model else "orca", "--experiment", "fov360", "--episodes", str(args.episodes),
        "--gif", str(out / "graph_case0.gif"), "--out", str(out / "results.json"), "--compare"])
    rc = main_graph(graph_args)
    if rc != 0:
        return rc

    print(f"\nBatched simulator, ORCA baseline, {args.sim_episodes} test cases per experiment")
    table = {}
    for experiment in EXPERIMENTS:
        cfg = load_sim_config(experiment)
        summary = evaluate(make_baseline("orca", cfg), cfg, method="orca", experiment=experiment,
                           episodes=args.sim_episodes, progress=False)
        table[experiment] = {k: v for k, v in summary.items() if k not in ("records", "sim_config")}
        print(format_summary(summary))
    print(f"wrote {write_json(out / 'orca_experiments.json', table)}")

    env = CrowdSimEnv("group20")
    episode = record_episode(env, make_baseline("orca", env.config), seed=case_seed(0))
    title = f"group20 / ORCA / test case 0: {episode.outcome}"
    print(f"wrote {render.save_png(episode.frames, out / 'group20_orca_case0.png', title)}")
    return 0
