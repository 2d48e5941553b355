"""The whole graph across processes: crowdsim_node, localization_node and policy_node over DDS on
loopback in an isolated ROS domain (crowdnav_dsrnn.graph), against the pure-simulator evaluation.

In lockstep the graph steps only when the policy has answered, so it plays exactly the episodes
``run_episodes`` plays with the same policy and seeds: the outcomes must match one to one.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

pytest.importorskip("rclpy")

from crowdnav_dsrnn.eval import evaluate  # noqa: E402
from crowdnav_dsrnn.graph import run_graph  # noqa: E402
from crowdnav_dsrnn.policies import make_baseline  # noqa: E402
from crowdnav_dsrnn.rl.checkpoint import save_checkpoint  # noqa: E402
from crowdnav_dsrnn.rl.networks import NetworkConfig, build_network  # noqa: E402
from crowdnav_dsrnn.rl.rollout import run_episodes  # noqa: E402
from crowdnav_dsrnn.sim.config import load_sim_config  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

EPISODES = 20
TINY = NetworkConfig(edge_rnn_size=16, node_rnn_size=16, output_size=16, head_hidden_size=16, attention_size=8,
                     edge_input_embedding_size=8, edge_embedding_size=8, robot_embedding_size=8)
# The model's experiment, which the graph plays: fov360 with a 15 s time limit keeps the run short.
SHORT_FOV360 = dataclasses.replace(load_sim_config("fov360"), time_limit=15.0)


def tiny_network(seed: int = 0, action_gain: float = 100.0):
    """An untrained tiny DS-RNN with O(1) actions (the initial actor is scaled up)."""
    torch.manual_seed(seed)
    network = build_network(TINY)
    with torch.no_grad():
        network.actor_mean[-1].weight.mul_(action_gain)
    return network.eval()


@pytest.mark.parametrize("method", ["dsrnn", "orca"])
def test_graph_reproduces_the_simulator_evaluation(method, tmp_path):
    seeds = evaluate.case_seeds(0, EPISODES)
    if method == "dsrnn":
        model = str(save_checkpoint(tmp_path / "tiny.pt", tiny_network(), SHORT_FOV360, kind="model"))
        reference = run_episodes(tiny_network(), SHORT_FOV360, seeds, num_envs=1)
    else:
        model = "orca"
        sim_config = load_sim_config("fov360")
        reference = run_episodes(make_baseline("orca", sim_config), sim_config, seeds, num_envs=1)

    summary = run_graph(model, episodes=EPISODES, log_dir=tmp_path / "logs", timeout=240.0)

    got = [(r["seed"], r["outcome"], r["steps"]) for r in summary["records"]]
    assert got == [(r["seed"], r["outcome"], r["steps"]) for r in reference]
    expected = evaluate.summarize(reference)
    assert summary["episodes"] == EPISODES
    for key in ("success_rate", "collision_rate", "timeout_rate"):
        assert summary[key] == expected[key], key
    if summary["nav_time_s"] is not None:
        assert summary["nav_time_s"] == pytest.approx(expected["nav_time_s"], abs=1e-9, nan_ok=True)
    for got_record, want in zip(summary["records"], reference):
        assert got_record["path_length"] == pytest.approx(want["path_length"], abs=1e-4)
    outcomes = {r["outcome"] for r in reference}
    assert len(outcomes) > 1 or method == "orca"  # the tiny model both collides and times out
