"""Property-based: the nodes' callbacks fed random and extreme messages (issue 36).

policy_node (lockstep, so every consistent input pair asks for a command) and localization_node
get odometry, humans and goals with any float (NaN, inf, huge, tiny), any frame and stamp, called
in-process through the same callbacks the subscriptions call. The nodes must stay alive, never
publish a non-finite command, and never latch: after the random burst, a valid goal, robot state
and humans still give a command, and the localization node still forwards a valid pose.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
hypothesis = pytest.importorskip("hypothesis")

from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from crowdnav_dsrnn.nodes.localization_node import LocalizationNode  # noqa: E402
from crowdnav_dsrnn.nodes.policy_node import PolicyNode  # noqa: E402
from crowdnav_dsrnn.rl.checkpoint import save_checkpoint  # noqa: E402
from test_nodes import SHORT_FOV360, goal, humans, robot_state  # noqa: E402

pytestmark = pytest.mark.ros

ANY_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                      st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e300, 3.4e38, 1e6]))
STAMP_NS = st.one_of(st.integers(0, 2**62), st.sampled_from([0, 1, 10**9, 10**18]))
FRAME = st.sampled_from(["odom", "map", "", "odom ", "x" * 300])


@st.composite
def odometry(draw):
    msg = robot_state(draw(STAMP_NS), (draw(ANY_FLOAT), draw(ANY_FLOAT)), 0.0, (draw(ANY_FLOAT), draw(ANY_FLOAT)),
                      draw(FRAME))
    msg.pose.pose.orientation.z = draw(ANY_FLOAT)
    msg.pose.pose.orientation.w = draw(ANY_FLOAT)
    msg.twist.twist.angular.z = draw(ANY_FLOAT)
    msg.pose.covariance[0] = draw(ANY_FLOAT)
    return msg


@st.composite
def crowd(draw):
    n = draw(st.integers(0, 12))
    positions = [(draw(ANY_FLOAT), draw(ANY_FLOAT)) for _ in range(n)]
    ids = draw(st.lists(st.integers(-2**31, 2**31 - 1), min_size=n, max_size=n))
    msg = humans(draw(STAMP_NS), positions, draw(FRAME), ids)
    for marker in msg.markers[1:]:
        marker.scale.x = draw(ANY_FLOAT)
    return msg


MESSAGES = st.lists(st.one_of(st.tuples(st.just("odom"), odometry()), st.tuples(st.just("humans"), crowd()),
                              st.tuples(st.just("goal"), st.builds(goal, STAMP_NS, ANY_FLOAT, ANY_FLOAT, FRAME))),
                    min_size=1, max_size=12)


@pytest.fixture(scope="module")
def model_path(tmp_path_factory, tiny_network):
    return save_checkpoint(tmp_path_factory.mktemp("model") / "tiny.pt", tiny_network(), SHORT_FOV360, kind="model")


def _twist_values(msg) -> list[float]:
    twist = getattr(msg, "twist", msg)
    return [twist.linear.x, twist.linear.y, twist.linear.z, twist.angular.x, twist.angular.y, twist.angular.z]


def test_policy_node_survives_any_input_and_never_commands_a_non_finite_number(ros, model_path):
    make, _ = ros
    node = make(PolicyNode, parameter_overrides=[Parameter("model", value=str(model_path)),
                                                 Parameter("lockstep", value=True)])
    sent = []
    publish = node._cmd_pub.publish
    node._cmd_pub.publish = lambda msg: (sent.append(_twist_values(msg)), publish(msg))

    @settings(max_examples=60, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(MESSAGES)
    def burst(messages):
        for kind, msg in messages:
            {"odom": node._on_robot_state, "humans": node._on_humans, "goal": node._on_goal}[kind](msg)
        assert all(math.isfinite(v) for values in sent for v in values)

    burst()
    # Not latched: a valid goal and one consistent state later, the node commands again, finite.
    before = len(sent)
    stamp = 4 * 10**18
    node._on_goal(goal(stamp, 3.0, 4.0))
    for k in range(1, 4):
        node._on_robot_state(robot_state(stamp + k * 250_000_000, (0.1 * k, 0.0)))
        node._on_humans(humans(stamp + k * 250_000_000, [(2.0, 2.0)]))
    assert len(sent) > before and all(math.isfinite(v) for values in sent[before:] for v in values)
    assert np.any(np.abs(np.array(sent[-1])) > 0.0)  # it drives, not a held stop


def test_localization_node_survives_any_odometry_and_still_forwards_a_valid_pose(ros):
    make, _ = ros
    node = make(LocalizationNode, parameter_overrides=[Parameter("zero_on_start", value=False)])
    forwarded = []
    publish = node._pub.publish
    node._pub.publish = lambda msg: (forwarded.append(msg), publish(msg))

    @settings(max_examples=60, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(st.lists(odometry(), min_size=1, max_size=12))
    def burst(messages):
        for msg in messages:
            node._on_odometry(msg)
        for out in forwarded:
            p, v = out.pose.pose.position, out.twist.twist.linear
            assert all(math.isfinite(x) for x in (p.x, p.y, v.x, v.y))

    burst()
    before = len(forwarded)
    stamp = 4 * 10**18
    for k in range(1, 6):  # enough agreeing messages for any clock jump to be taken
        node._on_odometry(robot_state(stamp + k * 100_000_000, (0.05 * k, 0.0), 0.0, (0.5, 0.0), "odom"))
    assert len(forwarded) > before
