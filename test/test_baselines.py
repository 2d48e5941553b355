"""The reactive robot baselines (``make_baseline('orca' | 'sf', cfg)``) on hand-made and simulated
observations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crowdnav_dsrnn.policies import OrcaPolicy, SocialForcePolicy, make_baseline
from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import SimConfig, from_dict, load_sim_config, to_dict


def single_obs(robot_pos, robot_vel, goal, humans, radius=0.3, v_pref=1.0):
    """Observation of one robot; ``humans`` is a list of (position, velocity, radius, known)."""
    robot_pos = np.asarray(robot_pos, float)
    n = len(humans)
    obs = {
        "robot_node": np.array([*robot_pos, radius, *goal, v_pref, 0.0], np.float32),
        "temporal_edges": np.asarray(robot_vel, np.float32),
        "spatial_edges": np.zeros((n, 2), np.float32),
        "spatial_mask": np.zeros(n, np.float32),
        "visible": np.zeros(n, np.float32),
        "num_humans": np.array([n], np.int64),
        "human_velocities": np.zeros((n, 2), np.float32),
        "human_radii": np.zeros(n, np.float32),
    }
    for j, (pos, vel, r, known) in enumerate(humans):
        obs["spatial_edges"][j] = np.asarray(pos) - robot_pos
        obs["human_velocities"][j] = vel
        obs["human_radii"][j] = r
        obs["spatial_mask"][j] = obs["visible"][j] = float(known)
    return obs


def run_until_done(sim: BatchCrowdSim, policy, seeds, max_steps=None):
    """Episodes of ``seeds`` driven by ``policy``; returns the outcome codes and every step's
    (robot position before, action, active mask)."""
    obs = sim.reset(seeds=seeds)
    policy.reset(len(seeds))
    done = np.zeros(len(seeds), bool)
    outcome = np.zeros(len(seeds), np.int64)
    history = []
    for _ in range(max_steps or sim.config.max_steps):
        action = policy.act(obs)
        active = ~done
        history.append((sim.state.robot_pos.copy(), sim.state.robot_goal.copy(), action.copy(), active))
        obs, _, terminated, truncated, out = sim.step(action, active=active)
        finished = active & (terminated | truncated)
        outcome[finished] = out[finished]
        done |= finished
        if done.all():
            break
    return outcome, history


@pytest.mark.parametrize("name", ["orca", "sf"])
def test_single_and_batched_actions_agree(name):
    cfg = load_sim_config("fov90")
    policy = make_baseline(name, cfg)
    sim = BatchCrowdSim(cfg, 8)
    obs = sim.reset(seeds=list(range(40, 48)))
    rng = np.random.default_rng(0)
    unseen = extrapolated = 0
    for _ in range(12):
        batched = policy.act(obs)
        assert batched.shape == (8, 2)
        for i in range(8):
            single = policy.act({k: v[i] for k, v in obs.items()})
            assert single.shape == (2,)
            np.testing.assert_allclose(single, batched[i], rtol=0, atol=1e-12)
        assert np.all(np.linalg.norm(batched, axis=1) <= 1.0 + 1e-9)
        unseen += int((obs["spatial_mask"] == 0).sum())
        extrapolated += int(((obs["spatial_mask"] == 1) & (obs["visible"] == 0)).sum())
        obs, *_ = sim.step(rng.uniform(-1, 1, (8, 2)))
    # Seen, extrapolated and never-seen humans all occurred in the compared observations.
    assert unseen > 0 and extrapolated > 0


def test_social_force_by_hand():
    dt = 0.25
    policy = SocialForcePolicy(time_step=dt)
    assert (policy.params.A, policy.params.B, policy.params.KI) == (2.0, 1.0, 1.0)
    # One known human at (1, 1), r = 0.4; an unknown one (mask 0) right next to the robot is ignored.
    obs = single_obs((0.0, 0.0), (0.2, 0.0), (5.0, 0.0),
                     [((1.0, 1.0), (0.0, 0.0), 0.4, True), ((0.1, 0.0), (0.0, 0.0), 0.3, False)])
    d = math.sqrt(2.0)
    push = 2.0 * math.exp((0.3 + 0.4 - d) / 1.0)   # A exp((r_i + r_j - d_ij) / B)
    n_hat = (-1.0 / d, -1.0 / d)                   # from the human to the robot
    force = (1.0 * (1.0 - 0.2) + push * n_hat[0], 1.0 * (0.0 - 0.0) + push * n_hat[1])
    expected = (0.2 + force[0] * dt, 0.0 + force[1] * dt)
    np.testing.assert_allclose(policy.act(obs), expected, atol=1e-6)
    np.testing.assert_allclose(expected, (0.226909, -0.173091), atol=1e-6)
    # Fast already and pushed from behind: the new velocity is clipped to v_pref, same direction.
    obs = single_obs((0.0, 0.0), (0.95, 0.95), (5.0, 0.0), [((-1.0, -1.0), (0.0, 0.0), 0.4, True)])
    raw = np.array([0.95 + (0.05 - push * n_hat[0]) * dt, 0.95 + (-0.95 - push * n_hat[1]) * dt])
    assert np.linalg.norm(raw) > 1.0
    np.testing.assert_allclose(policy.act(obs), raw / np.linalg.norm(raw), atol=1e-6)


def test_orca_without_humans_goes_straight_to_the_goal_at_v_pref():
    data = to_dict(load_sim_config("fov360"))
    data["humans"]["num_humans"] = 0
    cfg = from_dict(SimConfig, data)
    seeds = list(range(8))
    sim = BatchCrowdSim(cfg, len(seeds))
    outcome, history = run_until_done(sim, make_baseline("orca", cfg), seeds)
    np.testing.assert_array_equal(outcome, K.SUCCESS)
    start = history[0][0]
    for pos, goal, action, active in history:
        to_goal = goal - pos
        dist = np.linalg.norm(to_goal, axis=1)
        speed = np.linalg.norm(action, axis=1)
        a = active
        # Straight at the goal: the action is parallel to it and the robot stays on the start-goal line.
        cross = to_goal[a, 0] * action[a, 1] - to_goal[a, 1] * action[a, 0]
        np.testing.assert_allclose(cross / dist[a], 0.0, atol=1e-5)
        assert np.all(np.sum(to_goal[a] * action[a], axis=1) > 0)
        line = goal - start
        off_line = (pos - start)[:, 0] * line[:, 1] - (pos - start)[:, 1] * line[:, 0]
        np.testing.assert_allclose(off_line / np.linalg.norm(line, axis=1), 0.0, atol=1e-4)
        # Full speed while farther than 1 m (then the preferred velocity is the raw vector).
        far = a & (dist > 1.0)
        np.testing.assert_allclose(speed[far], cfg.robot.v_pref, atol=1e-6)
    # Nothing wasted: full speed, then the last metre.
    steps_taken = np.array([sum(h[3][i] for h in history) for i in range(len(seeds))])
    d0 = np.linalg.norm(history[0][1] - start, axis=1)
    assert np.all(steps_taken <= np.ceil((d0 - 1.0) / (cfg.robot.v_pref * cfg.time_step)) + 6)


def test_orca_succeeds_on_fov360():
    cfg = load_sim_config("fov360")
    seeds = list(range(50))
    outcome, _ = run_until_done(BatchCrowdSim(cfg, len(seeds)), make_baseline("orca", cfg), seeds)
    success = np.mean(outcome == K.SUCCESS)
    assert np.all(outcome != K.RUNNING)
    assert success >= 0.8, f"ORCA success rate {success:.2f} on fov360"


def test_social_force_runs_full_episodes():
    cfg = load_sim_config("fov360")
    seeds = list(range(20))
    outcome, _ = run_until_done(BatchCrowdSim(cfg, len(seeds)), make_baseline("sf", cfg), seeds)
    assert np.all(outcome != K.RUNNING)
    assert np.mean(outcome == K.SUCCESS) >= 0.5


def test_make_baseline_rejects_what_it_cannot_drive():
    with pytest.raises(ValueError, match="unknown baseline"):
        make_baseline("cadrl", load_sim_config("fov360"))
    for name in ("orca", "sf"):
        with pytest.raises(ValueError, match="holonomic"):
            make_baseline(name, load_sim_config("fov360_unicycle"))
    assert isinstance(make_baseline("orca", load_sim_config("fov90")), OrcaPolicy)
