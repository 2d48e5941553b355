"""The whole graph across processes: crowdsim_node, localization_node and policy_node over DDS on
loopback in an isolated ROS domain (crowdnav_dsrnn.graph), against the pure-simulator evaluation.

In lockstep the graph steps only when the policy has answered, so it plays exactly the episodes
``run_episodes`` plays with the same policy and seeds: the outcomes must match one to one. With
perception_node in the loop (the simulator's synthetic camera) the outcomes differ, but lockstep
still holds.
"""

from __future__ import annotations

import dataclasses

import pytest

pytest.importorskip("rclpy")

from crowdnav_dsrnn.eval import evaluate  # noqa: E402
from crowdnav_dsrnn.graph import run_graph  # noqa: E402
from crowdnav_dsrnn.policies import make_baseline  # noqa: E402
from crowdnav_dsrnn.rl.checkpoint import save_checkpoint  # noqa: E402
from crowdnav_dsrnn.rl.rollout import run_episodes  # noqa: E402
from crowdnav_dsrnn.seeds import case_seeds  # noqa: E402
from crowdnav_dsrnn.sim.config import load_sim_config  # noqa: E402
from ros_helpers import HANG_BOUND_S, PATIENT_SIM_BRIDGE  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

EPISODES = 20
# The model's experiment, which the graph plays: fov360 with a 15 s time limit keeps the run short.
SHORT_FOV360 = dataclasses.replace(load_sim_config("fov360"), time_limit=15.0)


@pytest.mark.parametrize("method", ["dsrnn", "orca"])
def test_graph_reproduces_the_simulator_evaluation(method, tmp_path, tiny_network):
    seeds = case_seeds(0, EPISODES)
    if method == "dsrnn":
        model = str(save_checkpoint(tmp_path / "tiny.pt", tiny_network(), SHORT_FOV360, kind="model"))
        reference = run_episodes(tiny_network(), SHORT_FOV360, seeds, num_envs=1)
    else:
        model = "orca"
        sim_config = load_sim_config("fov360")
        reference = run_episodes(make_baseline("orca", sim_config), sim_config, seeds, num_envs=1)

    summary = run_graph(model, episodes=EPISODES, log_dir=tmp_path / "logs", timeout=HANG_BOUND_S,
                        overrides={"crowdsim_node": PATIENT_SIM_BRIDGE})

    got = [(r["seed"], r["outcome"], r["steps"]) for r in summary["records"]]
    assert all(r["answer_timeouts"] == 0 for r in summary["records"])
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


def test_graph_with_perception_in_the_loop(tmp_path, yolo_files):
    """crowdsim_node's synthetic camera -> perception_node (the real yolov3-tiny) -> policy_node:
    lockstep holds end to end (every state's frame is processed and answered, no timeout) and
    the perceived humans lie where the ground-truth humans are."""
    summary = run_graph("orca", episodes=3, perception=True, log_dir=tmp_path / "logs", timeout=HANG_BOUND_S,
                        overrides={"crowdsim_node": PATIENT_SIM_BRIDGE})

    records = summary["records"]
    assert summary["humans"] == "perception" and summary["episodes"] == 3
    assert [r["case"] for r in records] == [0, 1, 2]
    assert all(r["outcome"] in ("success", "collision", "timeout") for r in records)
    assert all(r["answer_timeouts"] == 0 for r in records)
    node, accuracy = summary["perception"]["node"], summary["perception"]["accuracy"]
    states = sum(r["steps"] for r in records)  # every step but an episode's last publishes a state
    assert node["frames"] == states and not node["skipped"]
    # The monitor (a separate observer) compares the frames it received: it may miss some while it
    # connects, more on loaded cores; the node's own count above is the exact check.
    assert states // 2 <= accuracy["frames"] <= states
    assert node["totals"]["published"] > 0 and accuracy["perceived_per_frame"] > 0.0
    assert accuracy["precision"] > 0.8 and accuracy["error_median_m"] < 0.3


def test_graph_with_the_lidar_in_the_loop(tmp_path):
    """crowdsim_node's simulated RPLIDAR A2 -> lidar_people_node (the shipped leg detector and the
    ground-plane tracker) -> policy_node, in lockstep: every state is answered (the lidar node
    publishes each pose's humans once its scans are in), every scan is processed, and the
    perceived humans lie where the ground-truth humans are, all around the robot."""
    summary = run_graph("orca", experiment="turtlebot_lidar", episodes=2, lidar=True, log_dir=tmp_path / "logs",
                        timeout=HANG_BOUND_S, overrides={"crowdsim_node": PATIENT_SIM_BRIDGE})
    records = summary["records"]
    assert summary["humans"] == "lidar" and [r["case"] for r in records] == [0, 1]
    assert all(r["answer_timeouts"] == 0 and r["scored"] for r in records)
    node, accuracy = summary["perception"]["node"], summary["perception"]["accuracy"]
    # Scans every 0.1 s from each episode's first state to its last published one (0.25 s steps).
    scans = sum(int(round((r["steps"] - 1) * 0.25 / 0.1)) + 1 for r in records)
    assert abs(node["frames"] - scans) <= len(records) and not node["skipped"]
    assert accuracy["precision"] > 0.9 and accuracy["recall_in_view"] > 0.7 and accuracy["error_median_m"] < 0.15


def test_the_lidar_graph_in_real_time(tmp_path):
    """The same graph on the wall clock (the simulator steps with the latest cmd_vel, the nodes at
    their own rates): two episodes end with an outcome each, scored, with humans perceived."""
    summary = run_graph("orca", experiment="turtlebot_lidar", episodes=2, lidar=True, realtime=True,
                        log_dir=tmp_path / "logs", timeout=HANG_BOUND_S)
    records = summary["records"]
    assert [r["case"] for r in records] == [0, 1] and all(r["outcome"] in ("success", "collision", "timeout")
                                                           for r in records)
    assert summary["perception"]["accuracy"]["perceived_per_frame"] > 1.0
