"""policy_node bounds the work per humans message (issue 14, overload): a message larger than
``max_humans_bytes`` is dropped before rclpy deserialises it, with a throttled warning; smaller
ones go through as before. (What it saves is measured in bench/humans_message_cost.py, not here.)

Lockstep on sim time without a /clock: one command per (robot state, humans) pair with equal
stamps, so a dropped humans message is a state without a command. Waits are for outcomes.
"""

from __future__ import annotations

import math

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped, Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from crowdnav_dsrnn import ros_interface as ri  # noqa: E402
from crowdnav_dsrnn.control.controller import PolicyNodeConfig  # noqa: E402
from crowdnav_dsrnn.nodes import policy_node, qos  # noqa: E402
from crowdnav_dsrnn.nodes.policy_node import PolicyNode  # noqa: E402
from crowdnav_dsrnn.rl.checkpoint import save_checkpoint  # noqa: E402
from ros_helpers import spin_until  # noqa: E402
from test_node_io import Watcher  # noqa: E402
from test_nodes import SHORT_FOV360, goal, humans, robot_state  # noqa: E402

pytestmark = pytest.mark.ros

LIMIT = 4096
"""A limit between the normal message (5 humans, about 1.4 kB) and the crowd (100, about 23 kB)."""


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread(one_torch_thread):
    """Every test here runs with one torch thread (see conftest.one_torch_thread)."""


@pytest.fixture(scope="module")
def model_path(tmp_path_factory, tiny_network):
    return save_checkpoint(tmp_path_factory.mktemp("model") / "tiny.pt", tiny_network(), SHORT_FOV360, kind="model")


def _crowd(stamp_ns: int, n: int) -> MarkerArray:
    return humans(stamp_ns, [(3.0 + 0.05 * k, 1.0 + 0.05 * (k % 7)) for k in range(n)])


def test_an_oversized_humans_message_is_dropped_unread_and_normal_ones_pass(ros, model_path, monkeypatch):
    deserialised = []
    real = policy_node.deserialize_message
    monkeypatch.setattr(policy_node, "deserialize_message",
                        lambda data, msg_type: (deserialised.append(len(data)), real(data, msg_type))[1])
    make, executor = ros
    node = make(PolicyNode, parameter_overrides=[
        Parameter("model", value=str(model_path)), Parameter("lockstep", value=True),
        Parameter("use_sim_time", value=True), Parameter("reliable_inputs", value=True),
        Parameter("max_humans_bytes", value=LIMIT)])
    watcher = Watcher(make)
    state_pub = watcher.publisher(Odometry, ri.ROBOT_STATE)
    humans_pub = watcher.publisher(MarkerArray, ri.HUMANS)
    goal_pub = watcher.publisher(PoseStamped, ri.GOAL, qos.COMMAND_QOS)
    watcher.record(Twist, ri.CMD_VEL, qos.COMMAND_QOS)
    watcher.record(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
    cmds = watcher.received[ri.CMD_VEL]
    spin_until(executor, lambda: all(p.get_subscription_count() for p in (state_pub, humans_pub, goal_pub)))
    humans_input = next(m for m in node._health.inputs if m.topic == "/" + ri.HUMANS)
    goal_pub.publish(goal(1_000_000_000, 4.0, 0.0))
    spin_until(executor, lambda: node._controller.goal is not None)

    def pair(stamp_ns: int, msg: MarkerArray) -> None:
        arrived = humans_input.count
        state_pub.publish(robot_state(stamp_ns))
        humans_pub.publish(msg)
        spin_until(executor, lambda: humans_input.count > arrived, "the humans message")

    normal = _crowd(2_000_000_000, 5)
    assert len(serialize_message(normal)) < LIMIT
    pair(2_000_000_000, normal)
    spin_until(executor, lambda: len(cmds) == 1)
    assert math.hypot(cmds[-1].linear.x, cmds[-1].linear.y) > 0.05 and len(deserialised) == 1

    crowd = _crowd(2_250_000_000, 100)
    size = len(serialize_message(crowd))
    assert size > LIMIT
    pair(2_250_000_000, crowd)
    spin_until(executor, lambda: watcher.logged("policy_node", f"humans message dropped unread: {size} bytes, "
                                                               f"more than max_humans_bytes ({LIMIT})"))
    assert len(deserialised) == 1 and node._commands == 1  # not read; its state has no command
    assert node._controller.humans_stamp == 2.0

    pair(2_500_000_000, _crowd(2_500_000_000, 5))  # normal again: it drives on
    spin_until(executor, lambda: len(cmds) == 2)
    assert math.hypot(cmds[-1].linear.x, cmds[-1].linear.y) > 0.05 and len(deserialised) == 2

    # The limit is a parameter like the others: raised, the crowd goes through (the nearest kept).
    assert node.set_parameters([Parameter("max_humans_bytes", value=PolicyNodeConfig().max_humans_bytes)])[0].successful
    pair(2_750_000_000, _crowd(2_750_000_000, 100))
    spin_until(executor, lambda: len(cmds) == 3)
    assert deserialised[-1] == size and node._controller.humans_dropped == 100 - 4 * SHORT_FOV360.humans.max_humans


def test_max_humans_bytes_is_validated():
    assert PolicyNodeConfig().max_humans_bytes == 524288
    with pytest.raises(ValueError, match="max_humans_bytes must be at least 1024"):
        PolicyNodeConfig(max_humans_bytes=100)
