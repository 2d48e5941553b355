"""A soak of the simulated graph: the nodes' memory does not grow with the episodes they play.

crowdsim_node -> localization_node -> policy_node (ORCA: no network to load) -> crowdsim_node, in
lockstep on sim time, for many short episodes. The Python memory the project's code holds
(tracemalloc, allocations made in crowdnav_dsrnn/, perception/ and sim_bridge/) is measured
after a warm-up and again after many more episodes; the test waits for episode counts, never for
a time.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import tracemalloc

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from crowdnav_dsrnn import ros_interface as ri  # noqa: E402
from crowdnav_dsrnn.nodes import qos  # noqa: E402
from crowdnav_dsrnn.nodes.localization_node import LocalizationNode  # noqa: E402
from crowdnav_dsrnn.nodes.policy_node import PolicyNode  # noqa: E402
from crowdnav_dsrnn.sim.config import load_sim_config, to_dict  # noqa: E402
from ros_helpers import PATIENT_SIM_BRIDGE, Probe, spin_until  # noqa: E402
from sim_bridge.crowdsim_node import CrowdSimNode  # noqa: E402

pytestmark = pytest.mark.ros

WARM_UP, EPISODES = 15, 60
GROWTH_BOUND = 64 * 1024
"""Bytes the project's code may hold more after EPISODES than after WARM_UP episodes (45 episodes,
about 180 steps, between the two). Measured on two loaded cores: 1-10 kB (what the episode under
way holds). A node that kept each robot state it computed (the localizer's result, once a step)
held 116 kB more: anything kept per step, or more than about a kilobyte per episode, crosses it."""


def _project_bytes(snapshot: tracemalloc.Snapshot) -> int:
    import crowdnav_dsrnn
    import perception
    import sim_bridge

    roots = [m.__path__[0] for m in (crowdnav_dsrnn, perception, sim_bridge)]
    filters = [tracemalloc.Filter(True, f"{root}/*") for root in roots]
    return sum(stat.size for stat in snapshot.filter_traces(filters).statistics("filename"))


def test_the_nodes_memory_does_not_grow_over_episodes(ros, tmp_path):
    make, executor = ros
    short = dataclasses.replace(load_sim_config("fov360"), time_limit=1.0)  # 4 steps an episode
    experiment = tmp_path / "fov360_1s.yaml"
    experiment.write_text(yaml.safe_dump(to_dict(short)))
    sim_time, reliable = Parameter("use_sim_time", value=True), Parameter("reliable_inputs", value=True)
    make(CrowdSimNode, parameter_overrides=[
        *[Parameter(name, value=value) for name, value in PATIENT_SIM_BRIDGE.items()],
        Parameter("experiment", value=str(experiment)), Parameter("num_episodes", value=EPISODES),
        Parameter("real_time_factor", value=0.0)])
    make(LocalizationNode, parameter_overrides=[Parameter("zero_on_start", value=False), sim_time, reliable])
    make(PolicyNode, parameter_overrides=[Parameter("model", value="orca"), Parameter("experiment", value=str(experiment)),
                                          Parameter("lockstep", value=True), sim_time, reliable],
         cli_args=["--ros-args", "-r", f"{ri.HUMANS}:={ri.SIM_HUMANS}"])
    probe = Probe(make)
    probe.record(String, ri.SIM_EPISODE, qos.EPISODE_QOS)
    episodes = probe.received[ri.SIM_EPISODE]

    tracemalloc.start()
    try:
        held = []  # bytes the project's code holds after WARM_UP, then EPISODES episodes
        for count in (WARM_UP, EPISODES):
            spin_until(executor, lambda: len(episodes) >= count, f"{count} episodes")
            gc.collect()
            held.append(_project_bytes(tracemalloc.take_snapshot()))
    finally:
        tracemalloc.stop()
    last = json.loads(episodes[-1].data)
    assert last["episode"] == EPISODES - 1 and last["answer_timeouts"] == 0
    assert held[1] - held[0] < GROWTH_BOUND, f"the project's code holds {held[1] - held[0]:,} bytes more after " \
                                             f"{EPISODES} episodes than after {WARM_UP}"
