"""The localizer's pose jumps: an odometry reset or a relocalisation is detected, handled and said once.

The localizer's other tests (extrinsic, lever arm, re-zero, reorders, clock jumps) are in
test_control.py.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from crowdnav_dsrnn.control.localization import (
    HEADING_JUMP, MAX_POSITION, CameraOdometry, LocalizationConfig, Localizer,
)
from crowdnav_dsrnn.frames import rotate, wrap_angle, yaw_to_quaternion


def odometry(stamp, xy, yaw, velocity=(0.0, 0.0), yaw_rate=0.0) -> CameraOdometry:
    """A T265 at the base origin: pose in its odometry frame, twist in its body frame."""
    body = rotate(np.asarray(velocity, dtype=float), -yaw)
    return CameraOdometry(stamp, np.array([xy[0], xy[1], 0.0]), np.array(yaw_to_quaternion(yaw)),
                          np.array([body[0], body[1], 0.0]), np.array([0.0, 0.0, yaw_rate]), 0.01)


def kinds(result) -> list[str]:
    return [kind for kind, _ in result.warnings]


def drive(localizer, stamps, start_xy, yaw, velocity, yaw_rate=0.0, offset=(0.0, 0.0, 0.0)):
    """Feed a base moving at constant ``velocity`` (odometry frame ``offset`` = (x, y, yaw) of the
    frame's origin in the world) and return the results."""
    results = []
    for t in stamps:
        world_xy = np.asarray(start_xy) + np.asarray(velocity) * t
        world_yaw = yaw + yaw_rate * t
        ox, oy, oth = offset
        odom_xy = rotate(world_xy - np.array([ox, oy]), -oth)
        odom_v = rotate(np.asarray(velocity, dtype=float), -oth)
        results.append(localizer.update(odometry(t, odom_xy, world_yaw - oth, odom_v, yaw_rate)))
    return results


def test_an_odometry_reset_keeps_the_navigation_frame_continuous_and_is_said_once():
    """The odometry driver restarts at t = 1.0: its frame's origin (and heading) is now where the
    robot stands. The navigation frame is re-anchored, so the robot state goes on as if nothing
    happened (a goal in the navigation frame stays where it was), with one "jump" warning."""
    localizer = Localizer(LocalizationConfig())  # zero_on_start: the robot starts at (0, 0, 0)
    velocity, yaw = (0.5 * math.cos(0.3), 0.5 * math.sin(0.3)), 0.3
    before = drive(localizer, [0.1 * k for k in range(11)], (2.0, 1.0), yaw, velocity)
    assert all(r.warnings == [] for r in before)
    # The reset: the new odometry frame's origin is the robot's world pose at t = 1.0.
    reset_at = (2.0 + velocity[0] * 1.0, 1.0 + velocity[1] * 1.0, yaw)
    after = drive(localizer, [1.0 + 0.1 * k for k in range(1, 11)], (2.0, 1.0), yaw, velocity, offset=reset_at)
    assert kinds(after[0]) == ["jump"] and "re-anchored" in after[0].warnings[0][1]
    assert all(r.warnings == [] for r in after[1:])
    assert localizer.pose_jumps == 1
    # The navigation frame's truth: the world pose minus the start pose (2, 1) (yaw 0.3 -> 0).
    for r in before + after:
        expected = rotate(np.asarray(velocity) * r.state.stamp, -yaw)
        np.testing.assert_allclose(r.state.position, expected, atol=1e-9)
        assert r.state.theta == pytest.approx(0.0, abs=1e-9)
        np.testing.assert_allclose(r.state.velocity, rotate(np.asarray(velocity), -yaw), atol=1e-9)


def test_a_heading_reset_alone_is_a_jump_too():
    """Standing still at the odometry origin, the driver restarts with its heading at 0: the
    position does not move, the heading does, and the navigation frame keeps the old heading."""
    localizer = Localizer(LocalizationConfig(zero_on_start=True, initial_pose=(1.0, 1.0, 0.5)))
    drive(localizer, [0.0, 0.1, 0.2], (0.0, 0.0), 1.2, (0.0, 0.0))
    result = localizer.update(odometry(0.3, (0.0, 0.0), 0.0))
    assert kinds(result) == ["jump"] and "heading" in result.warnings[0][1]
    assert result.state.theta == pytest.approx(0.5) and tuple(result.state.position) == pytest.approx((1.0, 1.0))
    assert localizer.update(odometry(0.4, (0.0, 0.0), 0.0)).warnings == []


def test_one_outlier_never_reaches_the_robot_state():
    """A single pose 1 km off (a relocalisation gone wrong) is a jump away and, at the next valid
    pose, a jump back: no published state leaves the robot's path."""
    localizer = Localizer(LocalizationConfig())
    velocity = (0.4, 0.0)
    states = [r.state for r in drive(localizer, [0.1 * k for k in range(10)], (0.0, 0.0), 0.0, velocity)]
    # Its pose is wrong, its twist (measured on the body: forward) is not.
    outlier = localizer.update(odometry(1.0, (1000.0, -300.0), 2.0, rotate(np.asarray(velocity), 2.0)))
    rest = drive(localizer, [1.0 + 0.1 * k for k in range(1, 6)], (0.0, 0.0), 0.0, velocity)
    assert kinds(outlier) == ["jump"] and kinds(rest[0]) == ["jump"] and all(r.warnings == [] for r in rest[1:])
    assert localizer.pose_jumps == 2
    for state in states + [outlier.state] + [r.state for r in rest]:
        assert abs(state.position[0] - 0.4 * state.stamp) < 1e-9 and abs(state.position[1]) < 1e-9
        assert abs(state.theta) < 1e-9


def test_without_zero_on_start_a_jump_is_taken_as_it_comes():
    """The sim bridge's odometry frame is its world frame: the robot does jump to the next
    episode's start, and the goal and the humans are in that frame. The pose is published as given."""
    localizer = Localizer(LocalizationConfig(zero_on_start=False))
    drive(localizer, [0.0, 0.25, 0.5], (0.0, -4.0), math.pi / 2, (0.0, 1.0))
    result = localizer.update(odometry(0.75, (3.0, 2.0), -1.0))
    assert kinds(result) == ["jump"] and "taken as it comes" in result.warnings[0][1]
    assert tuple(result.state.position) == pytest.approx((3.0, 2.0)) and result.state.theta == pytest.approx(-1.0)
    assert localizer.update(odometry(1.0, (3.0, 2.0), -1.0)).warnings == []


def test_a_position_that_cannot_be_true_is_dropped_without_disturbing_the_stream():
    localizer = Localizer(LocalizationConfig())
    drive(localizer, [0.0, 0.1], (0.0, 0.0), 0.0, (0.5, 0.0))
    for position in (1e12, -2.0 * MAX_POSITION):
        # Stamped far in the future too: the stamp is not taken, so no clock jump follows.
        result = localizer.update(odometry(1e6, (position, 0.0), 0.0))
        assert result.state is None and kinds(result) == ["invalid"] and "cannot be true" in result.warnings[0][1]
    after = drive(localizer, [0.2, 0.3], (0.0, 0.0), 0.0, (0.5, 0.0))
    assert [r.warnings for r in after] == [[], []]
    assert after[-1].state.position[0] == pytest.approx(0.15) and localizer.pose_jumps == 0


def test_fast_turns_and_noise_are_no_jump():
    """A diff-drive robot at 1 m/s turning at 3 rad/s one way then the other, 4 Hz (0.75 rad a
    step; each message's yaw rate is the one over the step before it, as the sim bridge's), with
    centimetre noise on the position: every pose is believed, none is a jump."""
    rng = np.random.default_rng(0)
    localizer = Localizer(LocalizationConfig(max_speed=1.5))
    position, yaw, yaw_rate, dt = np.zeros(2), 0.0, 0.0, 0.25
    for k in range(200):
        velocity = np.array([math.cos(yaw), math.sin(yaw)])
        result = localizer.update(odometry(k * dt, position + rng.normal(0.0, 0.01, 2), yaw, velocity, yaw_rate))
        assert result.warnings == [], (k, result.warnings)
        yaw_rate = 3.0 if (k // 20) % 2 == 0 else -3.0
        position, yaw = position + velocity * dt, wrap_angle(yaw + yaw_rate * dt)
    assert localizer.pose_jumps == 0
    assert 2 * 3.0 * dt > HEADING_JUMP  # a turn the other way, were it not in the yaw rate, would be a jump


def test_sim_bridge_episodes_jump_at_their_start_only():
    """The odometry the sim bridge publishes, through the localization node's conversion: a
    holonomic robot whose heading follows its velocity turns by up to pi in one step, which the
    reported yaw rate explains; only the start of a next episode is a jump."""
    pytest.importorskip("nav_msgs")
    from crowdnav_dsrnn import ros_interface as ri
    from crowdnav_dsrnn.sim.config import load_sim_config
    from sim_bridge.episodes import EpisodeRunner
    from sim_bridge.messages import sim_frame_to_camera_odometry

    rng = np.random.default_rng(1)
    runner = EpisodeRunner(load_sim_config("fov360"), seeds=list(range(1000, 1006)))
    localizer = Localizer(LocalizationConfig(zero_on_start=False))
    starts, jumps_at, step = [], [], 0
    while runner.start_next():
        starts.append(step)
        for _ in range(30):
            result = localizer.update(ri.odometry_to_camera(sim_frame_to_camera_odometry(runner.frame())))
            if result.warnings:
                assert kinds(result) == ["jump"], result.warnings
                jumps_at.append(step)
            step += 1
            # Abrupt holonomic commands, mostly toward the goal: the heading turns anywhere each step.
            if runner.step(rng.uniform((-1.0, -0.3), (1.0, 1.0))) is not None:
                break
    assert jumps_at and set(jumps_at) <= set(starts[1:]), (jumps_at, starts)
    assert localizer.pose_jumps == len(jumps_at)


# -- low-confidence poses (the pose covariance) ------------------------------------------------------
KOBUKI_VARIANCE = 0.1
"""m^2: kobuki_node's fixed var x = var y of its wheel odometry."""


def t265_variance(confidence: int) -> float:
    """realsense-ros's T265 pose variance at tracker confidence 0 (failed) .. 3 (high)."""
    return 0.01 * 10.0 ** (3 - confidence)


@pytest.mark.parametrize("variance, kind", [
    (0.0, None),  # a driver that leaves the covariance empty
    (t265_variance(3), None), (t265_variance(2), None), (KOBUKI_VARIANCE, None),
    (t265_variance(1), "confidence"), (t265_variance(0), "confidence"), (math.inf, "confidence"),
    (math.nan, "invalid"), (-1.0, "invalid"),
])
def test_the_default_rule_takes_the_usual_sources_and_drops_lost_tracking(variance, kind):
    localizer = Localizer(LocalizationConfig())
    assert localizer.config.max_position_std == 0.5
    result = localizer.update(dataclasses.replace(odometry(0.0, (1.0, 2.0), 0.3), position_variance=variance))
    if kind is None:
        assert result.state is not None and result.warnings == []
    else:
        assert result.state is None and kinds(result) == [kind]
        assert ("pose dropped" if kind == "confidence" else "message dropped") in result.warnings[0][1]
    assert localizer.low_confidence == (kind == "confidence")


def test_low_confidence_poses_leave_the_state_as_it_was():
    """A T265 loses tracking for a while (low confidence, and its pose drifts away) and finds it
    again: nothing of the lost stretch reaches the robot state, not even its stamps (a far-future
    one is no clock jump) or the re-zero asked for meanwhile, which the next trusted pose takes."""
    localizer = Localizer(LocalizationConfig(max_position_std=0.4))
    velocity = (0.5, 0.0)
    drive(localizer, [0.0, 0.1, 0.2], (0.0, 0.0), 0.0, velocity)
    localizer.request_rezero()
    for k, t in enumerate((0.3, 0.4, 1e6)):
        lost = dataclasses.replace(odometry(t, (5.0 + k, -3.0), 1.0), position_variance=t265_variance(1))
        result = localizer.update(lost)
        assert result.state is None and kinds(result) == ["confidence"] and "0.4 m" in result.warnings[0][1]
    assert localizer.low_confidence == 3 and localizer.last.stamp == pytest.approx(0.2)
    found = localizer.update(odometry(0.5, (0.25, 0.0), 0.0, velocity))
    assert found.warnings == [] and found.state.stamp == 0.5
    assert tuple(found.state.position) == pytest.approx((0.0, 0.0))  # re-zeroed here, at initial_pose
    assert localizer.pose_jumps == 0


def test_max_position_std_must_be_positive():
    for bad in (0.0, -0.5, math.nan, math.inf):
        with pytest.raises(ValueError, match="max_position_std"):
            LocalizationConfig(max_position_std=bad)


def test_the_odometry_message_gives_its_largest_position_variance_nan_included():
    pytest.importorskip("nav_msgs")
    import sys

    from nav_msgs.msg import Odometry

    from crowdnav_dsrnn import ros_interface as ri

    msg = Odometry()
    msg.pose.pose.orientation.w = 1.0
    # kobuki_node: x, y 0.1; z, roll, pitch "unused" (DBL_MAX); yaw 0.2.
    msg.pose.covariance[0] = msg.pose.covariance[7] = KOBUKI_VARIANCE
    msg.pose.covariance[14] = msg.pose.covariance[21] = msg.pose.covariance[28] = sys.float_info.max
    msg.pose.covariance[35] = 0.2
    assert ri.odometry_to_camera(msg).position_variance == KOBUKI_VARIANCE
    assert Localizer(LocalizationConfig()).update(ri.odometry_to_camera(msg)).state is not None
    for index in (0, 7):  # a NaN in either place, whatever the other holds
        bad = Odometry()
        bad.pose.covariance[index] = math.nan
        assert math.isnan(ri.odometry_to_camera(bad).position_variance)


@pytest.mark.ros
def test_localization_node_does_not_forward_low_confidence_poses(ros):
    """The node publishes a robot state for each trusted pose only; the dropped ones are counted
    in /diagnostics and said in a (throttled) warning."""
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter

    from crowdnav_dsrnn import ros_interface as ri
    from crowdnav_dsrnn.nodes.localization_node import LocalizationNode
    from ros_helpers import Probe, spin_until
    from test_node_io import Watcher

    make, executor = ros
    make(LocalizationNode, parameter_overrides=[Parameter("reliable_inputs", value=True)])
    watcher = Watcher(make)
    probe = Probe(make)
    odom_pub = probe.publisher(Odometry, ri.CAMERA_ODOM)
    probe.record(Odometry, ri.ROBOT_STATE)
    states = probe.received[ri.ROBOT_STATE]
    spin_until(executor, lambda: odom_pub.get_subscription_count() > 0)

    def message(stamp_ns: int, x: float, variance: float) -> Odometry:
        msg = Odometry()
        msg.header.stamp = ri.ns_to_stamp(stamp_ns)
        msg.pose.pose.position.x = x
        msg.pose.pose.orientation.w = 1.0
        msg.pose.covariance[0] = msg.pose.covariance[7] = variance
        return msg

    odom_pub.publish(message(1_000_000_000, 0.0, KOBUKI_VARIANCE))
    for k in range(1, 4):
        odom_pub.publish(message(1_000_000_000 + 100_000_000 * k, 3.0, t265_variance(0)))
    odom_pub.publish(message(1_400_000_000, 0.1, KOBUKI_VARIANCE))
    spin_until(executor, lambda: len(states) == 2, "the trusted poses' robot states")
    assert [ri.stamp_to_ns(s.header.stamp) for s in states] == [1_000_000_000, 1_400_000_000]
    assert states[1].pose.pose.position.x == pytest.approx(0.1)
    name = "localization_node: odometry"
    spin_until(executor, lambda: name in watcher.statuses
               and watcher.values(name).get("warnings: confidence") == "3", "the count in /diagnostics")
    spin_until(executor, lambda: watcher.logged("localization_node", "low tracking confidence", "pose dropped"))
    assert len(states) == 2
