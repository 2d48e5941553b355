"""The observation builder: FoV visibility, memory of humans out of view, dummy positions.

``build_observation`` is shared by the simulator and the robot, so it is tested directly with
hand-made memories, then inside ``BatchCrowdSim`` against the true simulator state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import load_sim_config
from crowdnav_dsrnn.sim.observation import HumanMemory, build_observation, in_fov

DUMMY = np.array([15.0, 15.0])


def at_angle(robot_pos, angle, dist=2.0):
    return np.asarray(robot_pos) + dist * np.array([math.cos(angle), math.sin(angle)])


# ---------------------------------------------------------------------------------------
# in_fov


@pytest.mark.parametrize("fov_deg", [90.0, 180.0, 270.0])
@pytest.mark.parametrize("heading", [0.0, math.pi / 2, -2.5, math.pi])
def test_fov_border_is_visible_and_just_outside_is_not(fov_deg, heading):
    fov = math.radians(fov_deg)
    robot = np.array([1.0, -2.0])
    eps = 1e-6
    angles = [heading + fov / 2, heading - fov / 2,              # on the border
              heading + fov / 2 - eps, heading - fov / 2 + eps,  # just inside
              heading + fov / 2 + eps, heading - fov / 2 - eps,  # just outside
              heading, heading + math.pi]                        # ahead, behind
    humans = np.stack([at_angle(robot, a) for a in angles])
    visible = in_fov(robot, np.asarray(heading), humans, fov)
    np.testing.assert_array_equal(visible, [True, True, True, True, False, False, True, False])


def test_fov_360_sees_behind_and_batches_broadcast():
    robot = np.array([[0.0, 0.0], [3.0, 3.0]])
    heading = np.array([0.0, math.pi / 2])
    humans = np.stack([np.stack([at_angle(r, h + math.pi), at_angle(r, h)]) for r, h in zip(robot, heading)])
    assert in_fov(robot, heading, humans, 2 * math.pi).all()
    assert in_fov(robot, heading, humans, 2 * math.pi).shape == (2, 2)
    # Just short of 360 deg, exactly behind is the one blind direction.
    np.testing.assert_array_equal(in_fov(robot, heading, humans, math.radians(359.0)),
                                  [[False, True], [False, True]])


# ---------------------------------------------------------------------------------------
# Memory and extrapolation (build_observation with hand-made inputs)


def observe(robot_pos, theta, human_pos, human_vel, memory, elapsed, present=None, fov=math.pi / 2,
            radius=0.4):
    n = len(human_pos)
    present = np.ones(n, bool) if present is None else np.asarray(present)
    return build_observation(np.asarray(robot_pos, float), np.zeros(2), np.asarray(theta, float), 0.3, 1.0,
                             np.array([5.0, 5.0]), np.asarray(human_pos, float), np.asarray(human_vel, float),
                             np.full(n, radius), present, fov, memory, elapsed)


def test_human_leaving_the_fov_is_extrapolated_at_its_last_velocity():
    dt = 0.25
    robot = np.array([0.0, 0.0])
    v = np.array([0.0, 1.2])
    start = np.array([1.0, 0.5])
    # Slot 0 walks out of the 90 deg FoV (heading +x) after one step; slot 1 is behind the
    # robot and never seen; slot 2 is an empty slot.
    human_pos = np.array([start, [-3.0, 0.0], [2.0, 0.0]])
    human_vel = np.array([v, [0.0, 0.0], [0.0, 0.0]])
    present = np.array([True, True, False])
    memory = HumanMemory.empty((3,))
    obs, memory = observe(robot, 0.0, human_pos, human_vel, memory, 0.0, present)
    np.testing.assert_array_equal(obs["visible"], [1, 0, 0])
    np.testing.assert_array_equal(obs["spatial_mask"], [1, 0, 0])
    np.testing.assert_allclose(obs["spatial_edges"][0], start)
    np.testing.assert_allclose(obs["spatial_edges"][1:], [DUMMY - robot, DUMMY - robot])
    np.testing.assert_array_equal(obs["human_velocities"][1:], 0.0)
    assert obs["num_humans"][0] == 2
    np.testing.assert_allclose(obs["human_radii"][0], 0.4)

    last_seen, seen_k = start, 0
    for k in range(1, 7):
        human_pos[0] = human_pos[0] + human_vel[0] * dt
        obs, memory = observe(robot, 0.0, human_pos, human_vel, memory, dt, present)
        if obs["visible"][0]:
            last_seen, seen_k = human_pos[0].copy(), k
            np.testing.assert_allclose(obs["spatial_edges"][0], human_pos[0], atol=1e-6)
        else:
            expected = last_seen + v * dt * (k - seen_k)
            np.testing.assert_allclose(obs["spatial_edges"][0], expected - robot, atol=1e-5)
            np.testing.assert_allclose(obs["human_velocities"][0], v, atol=1e-6)
            # Out of view the human turns back; the robot cannot know and keeps extrapolating.
            human_vel[0] = (-1.0, 0.0)
        assert obs["spatial_mask"][0] == 1.0
        np.testing.assert_array_equal(obs["spatial_mask"][1:], [0, 0])
        np.testing.assert_array_equal(obs["visible"][1:], [0, 0])
        np.testing.assert_allclose(obs["spatial_edges"][1], DUMMY - robot)
    assert seen_k == 1, "the walk must leave the FoV at the second step"
    assert not np.allclose(human_pos[0], last_seen + v * dt * 5), "truth and extrapolation must differ"


def test_seen_again_snaps_back_to_the_true_position_and_elapsed_scales():
    robot = np.array([1.0, 1.0])
    memory = HumanMemory(position=np.array([[3.0, 1.0]]), velocity=np.array([[0.5, -0.5]]),
                         radius=np.array([0.45]), seen=np.array([True]))
    # Out of view (behind, heading +x): extrapolated by velocity * elapsed, whatever elapsed is.
    obs, mem = observe(robot, math.pi, [[9.0, 9.0]], [[0.0, 0.0]], memory, 2.0)
    np.testing.assert_allclose(obs["spatial_edges"][0], np.array([4.0, 0.0]) - robot)
    np.testing.assert_allclose(obs["human_radii"][0], 0.45)
    assert obs["visible"][0] == 0 and obs["spatial_mask"][0] == 1
    # In view again: the observation is the truth, the memory is reset to it.
    obs, mem = observe(robot, 0.0, [[9.0, 9.0]], [[0.1, 0.2]], mem, 0.25)
    np.testing.assert_allclose(obs["spatial_edges"][0], np.array([9.0, 9.0]) - robot)
    np.testing.assert_allclose(mem.velocity[0], [0.1, 0.2])
    # A slot whose human left the episode (present False) is forgotten.
    obs, mem = observe(robot, 0.0, [[9.0, 9.0]], [[0.1, 0.2]], mem, 0.25, present=[False])
    assert obs["spatial_mask"][0] == 0 and not mem.seen[0]
    np.testing.assert_allclose(obs["spatial_edges"][0], DUMMY - robot)
    # The input memory is never modified.
    np.testing.assert_array_equal(memory.position, [[3.0, 1.0]])


# ---------------------------------------------------------------------------------------
# Inside the simulator


def test_simulator_observation_matches_the_true_state_and_the_memory():
    cfg = load_sim_config("fov90")
    b = 16
    sim = BatchCrowdSim(cfg, b)
    obs = sim.reset(seeds=list(range(500, 500 + b)))
    rng = np.random.default_rng(0)
    dt = cfg.time_step
    fov = math.radians(cfg.robot.fov_deg)
    prev_reported = prev_vel = prev_known = None
    counts = {"visible": 0, "extrapolated": 0, "never_seen": 0}
    for step in range(40):
        s = sim.state
        visible = in_fov(s.robot_pos, s.robot_theta, s.human_pos, fov) & s.human_present
        np.testing.assert_array_equal(obs["visible"], visible)
        rel_true = s.human_pos - s.robot_pos[:, None]
        np.testing.assert_allclose(obs["spatial_edges"][visible], rel_true[visible], atol=1e-5)
        np.testing.assert_allclose(obs["human_velocities"][visible], s.human_vel[visible], atol=1e-6)
        np.testing.assert_allclose(obs["human_radii"][visible], s.human_radius[visible], atol=1e-6)
        reported = obs["spatial_edges"] + s.robot_pos[:, None]
        known = obs["spatial_mask"] > 0.5
        never = ~known
        np.testing.assert_allclose(reported[never], np.broadcast_to(DUMMY, reported[never].shape), atol=1e-5)
        if prev_reported is not None:
            extrapolated = known & ~visible & prev_known
            np.testing.assert_allclose(reported[extrapolated],
                                       (prev_reported + prev_vel * dt)[extrapolated], atol=1e-4)
            counts["extrapolated"] += int(extrapolated.sum())
            # Once seen, always known for the rest of the episode.
            assert np.all(known[prev_known])
        counts["visible"] += int(visible.sum())
        counts["never_seen"] += int(never.sum())
        np.testing.assert_array_equal(obs["robot_node"][:, 6], s.robot_theta.astype(np.float32))
        prev_reported, prev_vel, prev_known = reported, obs["human_velocities"].astype(float), known
        # Random holonomic actions: the heading follows the velocity and sweeps the FoV around.
        obs, *_ = sim.step(rng.uniform(-1.0, 1.0, (b, 2)))
    assert min(counts.values()) > 20, counts


def test_holonomic_heading_follows_the_last_velocity():
    cfg = load_sim_config("fov90")
    sim = BatchCrowdSim(cfg, 1)
    sim.reset(seeds=[0])
    assert sim.state.robot_theta[0] == pytest.approx(math.pi / 2)
    sim.step(np.array([[0.0, -0.5]]))
    assert sim.state.robot_theta[0] == pytest.approx(-math.pi / 2)
    sim.step(np.array([[0.3, 0.3]]))
    assert sim.state.robot_theta[0] == pytest.approx(math.pi / 4)
    # Standing still keeps the heading.
    obs, *_ = sim.step(np.array([[0.0, 0.0]]))
    assert sim.state.robot_theta[0] == pytest.approx(math.pi / 4)
    assert obs["robot_node"][0, 6] == pytest.approx(math.pi / 4)
