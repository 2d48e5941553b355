"""The localizer's pose jumps: an odometry reset or a relocalisation is detected, handled and said once.

The localizer's other tests (extrinsic, lever arm, re-zero, reorders, clock jumps) are in
test_control.py.
"""

from __future__ import annotations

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
