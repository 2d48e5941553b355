"""Reward, episode end and the Gymnasium APIs of CrowdSim.

Reward terms are checked on states built by hand (one environment, positions set after reset);
the Gymnasium part covers ``check_env``, registration, seeded determinism, the identity of an
episode across ``CrowdSimEnv``, ``BatchCrowdSim`` and ``CrowdSimVectorEnv``, same-step autoreset,
and the independence of the environments of a batch.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import crowdnav_dsrnn  # noqa: F401  (registers the CrowdNav-* ids)
from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import SimConfig, from_dict, load_sim_config, to_dict
from crowdnav_dsrnn.sim.env import CrowdSimEnv, CrowdSimVectorEnv

STILL = np.zeros((1, 2))


def hand_sim(experiment: str = "fov360", **overrides) -> BatchCrowdSim:
    """One environment with a single human of radius 0.3 that never changes goal."""
    data = to_dict(load_sim_config(experiment))
    data["humans"].update(num_humans=1, randomize_attributes=False, radius=0.3, v_pref=1.0,
                          goal_change_chance=0.0, end_goal_change_chance=0.0)
    for key, value in overrides.items():
        if isinstance(value, dict):
            data[key].update(value)
        else:
            data[key] = value
    sim = BatchCrowdSim(from_dict(SimConfig, data), 1)
    sim.reset(seeds=[0])
    return sim


def place(sim: BatchCrowdSim, robot, goal, human=None, human_goal=None) -> None:
    """Robot at rest at ``robot``; the human (if any) at ``human`` aiming at ``human_goal``
    (default: its own position, so it stands still)."""
    s = sim.state
    s.robot_pos[0] = robot
    s.robot_goal[0] = goal
    s.robot_vel[0] = 0.0
    s.robot_speed[0] = 0.0
    s.prev_goal_dist[0] = np.linalg.norm(np.subtract(goal, robot))
    s.human_present[0, 0] = human is not None
    if human is not None:
        s.human_pos[0, 0] = human
        s.human_goal[0, 0] = human if human_goal is None else human_goal
        s.human_vel[0, 0] = 0.0
        s.human_radius[0, 0] = 0.3


def step(sim: BatchCrowdSim, action):
    obs, reward, terminated, truncated, outcome = sim.step(np.asarray(action, float).reshape(1, 2))
    terms = dict(zip(K.REWARD_TERMS, sim.reward_terms[0]))
    return reward[0], bool(terminated[0]), bool(truncated[0]), K.OUTCOME_NAMES[outcome[0]], terms


def nonzero(terms: dict) -> dict:
    return {k: v for k, v in terms.items() if v != 0.0}


# ---------------------------------------------------------------------------------------
# Reward terms and episode end


def test_collision():
    sim = hand_sim()
    place(sim, robot=(0.0, 0.0), goal=(5.0, 0.0), human=(0.5, 0.0))
    reward, terminated, truncated, outcome, terms = step(sim, STILL)
    assert (reward, terminated, truncated, outcome) == (-20.0, True, False, "collision")
    assert nonzero(terms) == {"collision": -20.0}
    assert sim.min_dist[0] == pytest.approx(-0.1)
    np.testing.assert_array_equal(sim.state.human_pos[0, 0], (0.5, 0.0))  # the human stood still


def test_passing_through_a_human_within_one_step_is_a_collision():
    # dt = 1 s and v_pref 4 m/s: the robot jumps from 1.4 m before to 1.4 m past the human.
    sim = hand_sim(time_step=1.0, robot={"v_pref": 4.0})
    place(sim, robot=(0.0, 0.0), goal=(9.0, 0.0), human=(2.0, 0.0))
    reward, terminated, _, outcome, _ = step(sim, (4.0, 0.0))
    np.testing.assert_allclose(sim.state.robot_pos[0], (4.0, 0.0))
    assert (reward, terminated, outcome) == (-20.0, True, "collision")
    assert sim.min_dist[0] == pytest.approx(-0.6)
    # Passing 0.7 m beside the same human only grazes the discomfort zone: (0.1 - 0.25) * 10 * dt.
    place(sim, robot=(0.0, 0.0), goal=(9.0, 0.0), human=(2.0, 0.7))
    reward, terminated, _, outcome, terms = step(sim, (4.0, 0.0))
    assert (terminated, outcome) == (False, "running")
    assert nonzero(terms) == {"discomfort": pytest.approx(-1.5)}


def test_crossing_a_moving_human_within_one_step_is_a_collision():
    # Relative motion counts: robot 0 -> 3 m, human 2.5 -> 1.5 m (ORCA alone: unit speed to its
    # goal); the centres are 1.5 m apart before and after, but they cross during the step.
    sim = hand_sim(time_step=1.0, robot={"v_pref": 3.0})
    place(sim, robot=(0.0, 0.0), goal=(9.0, 0.0), human=(2.5, 0.0), human_goal=(-10.0, 0.0))
    reward, terminated, _, outcome, _ = step(sim, (3.0, 0.0))
    np.testing.assert_allclose(sim.state.human_pos[0, 0], (1.5, 0.0))
    assert (reward, terminated, outcome) == (-20.0, True, "collision")


def test_discomfort():
    sim = hand_sim()
    place(sim, robot=(0.0, 0.0), goal=(5.0, 0.0), human=(0.7, 0.0))
    reward, terminated, truncated, outcome, terms = step(sim, STILL)
    assert reward == pytest.approx(2.5 * (0.1 - 0.25))
    assert nonzero(terms) == {"discomfort": pytest.approx(-0.375)}
    assert (terminated, truncated, outcome) == (False, False, "running")
    # Touching (d_min = 0) is the worst discomfort, not yet a collision.
    place(sim, robot=(0.0, 0.0), goal=(5.0, 0.0), human=(0.6, 0.0))
    reward, terminated, *_ = step(sim, STILL)
    assert reward == pytest.approx(-0.625) and not terminated
    # Outside the zone: no discomfort, only progress (zero when standing still).
    place(sim, robot=(0.0, 0.0), goal=(5.0, 0.0), human=(0.9, 0.0))
    reward, *_, terms = step(sim, STILL)
    assert reward == 0.0 and nonzero(terms) == {}


def test_goal_reached():
    sim = hand_sim()
    # 0.4 m from the goal, one step of 0.25 m leaves 0.15 m < robot radius 0.3 m; the human in
    # the discomfort zone does not matter then.
    place(sim, robot=(0.0, 0.0), goal=(0.4, 0.0), human=(0.0, 0.75))
    reward, terminated, truncated, outcome, terms = step(sim, (1.0, 0.0))
    assert (reward, terminated, truncated, outcome) == (10.0, True, False, "success")
    assert nonzero(terms) == {"success": 10.0}


def test_progress_shaping_and_action_clipping():
    sim = hand_sim()
    place(sim, robot=(0.0, 0.0), goal=(5.0, 0.0))
    # (3, 4) is norm-clipped to v_pref: (0.6, 0.8) m/s for 0.25 s.
    reward, terminated, truncated, outcome, terms = step(sim, (3.0, 4.0))
    np.testing.assert_allclose(sim.state.robot_pos[0], (0.15, 0.2))
    d1 = math.hypot(4.85, 0.2)
    assert reward == pytest.approx(2.0 * (5.0 - d1))
    assert nonzero(terms) == {"progress": pytest.approx(2.0 * (5.0 - d1))}
    assert (terminated, truncated, outcome) == (False, False, "running")
    # Moving away is penalised by the same potential, from the previous step's distance.
    reward, *_ = step(sim, (-1.0, 0.0))
    assert reward == pytest.approx(2.0 * (d1 - math.hypot(5.1, 0.2)))
    assert reward < 0


def test_time_penalty_is_an_extra_term_on_every_step_and_off_by_default():
    assert load_sim_config("group10").reward.time_penalty == 0.0  # the paper's reward
    sim = hand_sim(reward={"time_penalty": 0.1})
    # Progress: the paper's term, plus the option's -0.1.
    place(sim, robot=(0.0, 0.0), goal=(5.0, 0.0))
    reward, _, _, outcome, terms = step(sim, (1.0, 0.0))
    assert outcome == "running"
    assert nonzero(terms) == {"progress": pytest.approx(0.5), "time": pytest.approx(-0.1)}
    assert reward == pytest.approx(0.4)
    # Discomfort, standing still: the same extra term.
    place(sim, robot=(0.0, 0.0), goal=(5.0, 0.0), human=(0.7, 0.0))
    reward, *_, terms = step(sim, STILL)
    assert nonzero(terms) == {"discomfort": pytest.approx(-0.375), "time": pytest.approx(-0.1)}
    # The last step pays it too, beside the success reward.
    place(sim, robot=(0.0, 0.0), goal=(0.4, 0.0))
    reward, terminated, _, outcome, terms = step(sim, (1.0, 0.0))
    assert (outcome, terminated) == ("success", True)
    assert reward == pytest.approx(9.9)


def test_timeout_truncates_at_the_time_limit():
    sim = hand_sim()
    place(sim, robot=(0.0, 0.0), goal=(5.0, 0.0))
    max_steps = sim.config.max_steps
    assert max_steps == 200
    for k in range(1, max_steps + 1):
        reward, terminated, truncated, outcome, terms = step(sim, STILL)
        if k < max_steps:
            assert (terminated, truncated, outcome) == (False, False, "running"), k
    assert (reward, terminated, truncated, outcome) == (0.0, False, True, "timeout")
    assert sim.state.time[0] == pytest.approx(50.0)
    # Collision on the last step is still a collision (terminated, not truncated).
    sim = hand_sim()
    place(sim, robot=(0.0, 0.0), goal=(5.0, 0.0), human=(0.5, 0.0))
    sim.state.steps[0] = max_steps - 1
    assert step(sim, STILL)[1:4] == (True, False, "collision")


def test_unicycle_kinematics_and_penalties():
    sim = hand_sim("fov360_unicycle")
    dt = sim.config.time_step
    assert dt == pytest.approx(0.1)
    place(sim, robot=(0.0, 0.0), goal=(0.0, 5.0))
    s = sim.state
    theta0 = s.robot_theta[0]
    assert theta0 == pytest.approx(math.pi / 2)
    # dv 0.1, dtheta 0.1: speed 0.1, an exact arc of omega = dtheta / dt.
    reward, _, _, _, terms = step(sim, (0.1, 0.1))
    v, dth = 0.1, 0.1
    expected = (v / (dth / dt) * (math.sin(theta0 + dth) - math.sin(theta0)),
                -v / (dth / dt) * (math.cos(theta0 + dth) - math.cos(theta0)))
    np.testing.assert_allclose(s.robot_pos[0], expected, atol=1e-12)
    assert s.robot_theta[0] == pytest.approx(theta0 + dth)
    assert terms["spin"] == pytest.approx(-2.0 * dth**2)
    assert terms["backward"] == 0.0
    assert reward == pytest.approx(terms["spin"] + terms["progress"])
    # Both action components are clipped to +-0.1 per step.
    _, _, _, _, terms = step(sim, (0.5, -0.7))
    assert s.robot_speed[0] == pytest.approx(0.2)
    assert s.robot_theta[0] == pytest.approx(theta0)
    assert terms["spin"] == pytest.approx(-2.0 * 0.1**2)
    # Braking through zero into reverse: -2 |v| while v < 0, no spin penalty without rotation.
    for expected_speed in (0.1, 0.0, -0.1):
        reward, _, _, _, terms = step(sim, (-0.1, 0.0))
        assert s.robot_speed[0] == pytest.approx(expected_speed, abs=1e-12)
        assert terms["spin"] == 0.0
    assert terms["backward"] == pytest.approx(-2.0 * 0.1)
    assert reward == pytest.approx(terms["backward"] + terms["progress"])
    assert terms["progress"] < 0  # reversing away from the goal


def test_reward_is_the_sum_of_its_terms_in_random_episodes():
    sim = BatchCrowdSim(load_sim_config("fov90"), 32)
    sim.reset(seeds=list(range(32)))
    rng = np.random.default_rng(1)
    exclusive = [K.REWARD_TERMS.index(t) for t in ("success", "collision", "timeout", "discomfort", "progress")]
    seen = set()
    for _ in range(100):
        _, reward, terminated, truncated, outcome = sim.step(rng.uniform(-1, 1, (32, 2)))
        np.testing.assert_allclose(reward, sim.reward_terms.sum(axis=1))
        assert np.all((np.abs(sim.reward_terms[:, exclusive]) > 0).sum(axis=1) <= 1)
        np.testing.assert_array_equal(terminated, np.isin(outcome, (K.SUCCESS, K.COLLISION)))
        np.testing.assert_array_equal(truncated, outcome == K.TIMEOUT)
        np.testing.assert_array_equal(sim.reward_terms[:, 1] != 0, outcome == K.COLLISION)
        seen.update(outcome[terminated].tolist())
        done = terminated | truncated
        if done.any():
            sim.reset(mask=done)
    assert K.COLLISION in seen


# ---------------------------------------------------------------------------------------
# Gymnasium


# Unbounded Box spaces (positions, velocities) are intended; the render-mode check needs a spec.
ACCEPTED_WARNINGS = ("observation space maximum value is infinity", "observation space minimum value is -infinity",
                     "Not able to test alternative render modes")


def test_check_env_passes():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(CrowdSimEnv("fov90"))
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in ACCEPTED_WARNINGS)]
    assert unexpected == []


def test_registered_ids_make_envs():
    env = gym.make("CrowdNav-FoV360-v0")
    obs, info = env.reset(seed=5)
    assert env.observation_space.contains(obs)
    assert isinstance(env.unwrapped, CrowdSimEnv)
    assert env.unwrapped.config.robot.fov_deg == 360.0
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and isinstance(reward, float)
    assert info["outcome"] in K.OUTCOME_NAMES
    env.close()
    for name in ("CrowdNav-FoV90-v0", "CrowdNav-FoV180-v0", "CrowdNav-Group10-v0", "CrowdNav-Group15-v0",
                 "CrowdNav-Group20-v0"):
        assert name in gym.registry


def rollout(env: CrowdSimEnv, seed: int, steps: int, action_seed: int):
    """Observations, rewards, flags and infos of ``steps`` steps with autoreset (seed only first)."""
    actions = np.random.default_rng(action_seed).uniform(-1, 1, (steps, 2)).astype(np.float32)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            obs, _ = env.reset()
            out.append(obs)
    return out


def test_seeded_two_run_determinism():
    a = rollout(CrowdSimEnv("fov90"), seed=7, steps=250, action_seed=3)
    b = rollout(CrowdSimEnv("fov90"), seed=7, steps=250, action_seed=3)
    assert len(a) == len(b) > 251, "at least one episode must end and reset within the rollout"
    np.testing.assert_equal(a, b)
    c = rollout(CrowdSimEnv("fov90"), seed=8, steps=20, action_seed=3)
    assert not np.array_equal(a[0]["spatial_edges"], c[0]["spatial_edges"])


def test_an_episode_is_identified_by_its_seed_everywhere():
    cfg = load_sim_config("fov90")
    seeds = [1000 + k for k in range(6)]
    batch = BatchCrowdSim(cfg, len(seeds))
    batch_obs = batch.reset(seeds=seeds)
    vec = CrowdSimVectorEnv(cfg, num_envs=len(seeds))
    vec_obs, _ = vec.reset(seed=seeds)
    single = CrowdSimEnv(cfg)
    for k, seed in enumerate(seeds):
        obs, _ = single.reset(seed=seed)
        for key, value in obs.items():
            np.testing.assert_array_equal(value, batch_obs[key][k], err_msg=key)
            np.testing.assert_array_equal(value, vec_obs[key][k], err_msg=key)
        for f in dataclasses.fields(single.sim.state):
            np.testing.assert_array_equal(getattr(single.sim.state, f.name)[0], getattr(batch.state, f.name)[k])
    # An int seed s seeds env i with s + i.
    vec_obs_int, _ = vec.reset(seed=1000)
    for key in vec_obs:
        np.testing.assert_array_equal(vec_obs_int[key], batch_obs[key])


def test_vector_env_same_step_autoreset():
    cfg = load_sim_config("fov360")
    vec = CrowdSimVectorEnv(cfg, num_envs=4)
    vec.reset(seed=[11, 12, 13, 14])
    s = vec.sim.state
    # Humans far away (they ignore the robot); env 1's goal 0.4 m ahead, reached by one step at 1 m/s.
    s.human_pos[:] = s.robot_pos[:, None] + 20.0
    s.human_goal[:] = s.human_pos
    s.robot_goal[1] = s.robot_pos[1] + (0.4, 0.0)
    s.prev_goal_dist[1] = 0.4
    goal_1 = s.robot_goal[1].copy()
    actions = np.zeros((4, 2))
    actions[1] = (1.0, 0.0)
    for _ in range(3):  # earlier steps accumulate the return
        obs, reward, terminated, truncated, info = vec.step(np.zeros((4, 2)))
        assert not (terminated | truncated).any()
    assert "final_obs" not in info
    obs, reward, terminated, truncated, info = vec.step(actions)
    np.testing.assert_array_equal(terminated, [False, True, False, False])
    assert reward[1] == 10.0
    np.testing.assert_array_equal(info["_final_obs"], [False, True, False, False])
    final = info["final_obs"]
    # The final observation is the terminal one: the robot within its radius of the goal.
    final_pos = final["robot_node"][1, :2]
    assert np.linalg.norm(final_pos - goal_1) < cfg.robot.radius
    np.testing.assert_allclose(final["robot_node"][1, 3:5], goal_1, atol=1e-6)
    assert info["final_info"]["outcome"][1] == K.SUCCESS
    assert info["final_info"]["episode_time"][1] == pytest.approx(1.0)
    assert info["final_info"]["_outcome"][1] and not info["final_info"]["_outcome"][0]
    assert info["episode_return"][1] == pytest.approx(10.0)
    # The returned observation starts a fresh episode.
    assert s.time[1] == 0.0 and s.steps[1] == 0
    new_pos, new_goal = obs["robot_node"][1, :2], obs["robot_node"][1, 3:5]
    assert np.linalg.norm(new_pos - final_pos) > 0.5
    assert np.linalg.norm(new_goal - new_pos) >= cfg.robot_goal_min_dist - 1e-5
    np.testing.assert_array_equal(obs["temporal_edges"][1], 0.0)
    # Envs that did not finish carry on: their returned and final rows are the same step.
    for key in obs:
        np.testing.assert_array_equal(obs[key][[0, 2, 3]], final[key][[0, 2, 3]])
    assert s.steps[0] == 4
    # Returned arrays are owned by the caller: later steps do not change them.
    kept = {k: v.copy() for k, v in obs.items()}
    vec.step(np.zeros((4, 2)))
    for key in kept:
        np.testing.assert_array_equal(obs[key], kept[key])


def test_batch_of_16_equals_16_single_envs():
    cfg = load_sim_config("fov90")
    n, steps = 16, 80
    seeds = [2000 + 7 * k for k in range(n)]
    actions = np.random.default_rng(5).uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    vec = CrowdSimVectorEnv(cfg, num_envs=n)
    vec_obs, _ = vec.reset(seed=seeds)
    singles = [CrowdSimEnv(cfg) for _ in range(n)]
    single_obs = [env.reset(seed=s)[0] for env, s in zip(singles, seeds)]
    running = np.ones(n, bool)
    finished = 0
    for t in range(steps):
        for k in np.flatnonzero(running):
            for key in vec_obs:
                np.testing.assert_array_equal(single_obs[k][key], vec_obs[key][k], err_msg=f"env {k} t {t} {key}")
        vec_obs, reward, terminated, truncated, info = vec.step(actions[t])
        for k in np.flatnonzero(running):
            obs, r, term, trunc, single_info = singles[k].step(actions[t, k])
            assert (r, term, trunc) == (reward[k], terminated[k], truncated[k]), f"env {k} step {t}"
            assert single_info["min_dist"] == info["min_dist"][k]
            if term or trunc:
                for key in obs:
                    np.testing.assert_array_equal(obs[key], info["final_obs"][key][k])
                running[k] = False
                finished += 1
            single_obs[k] = obs
    assert finished >= 1 and running.sum() >= 1, "compare both finished and running episodes"


@pytest.mark.parametrize("path, value, message", [
    ("time_step", math.nan, r"time_step must be in \(0, inf\)"),
    ("circle_radius", 0.0, r"circle_radius must be in \(0, inf\)"),
    ("arena_half_width", -6.0, r"arena_half_width must be in \(0, inf\)"),
    ("robot_goal_min_dist", 17.0, r"robot_goal_min_dist must be in \[0, 16.97"),  # the square's diagonal
    ("robot.max_delta_v", -0.1, r"robot.max_delta_v must be in \[0, inf\)"),
    ("humans.radius", -0.3, r"humans.radius must be in \(0, inf\)"),
    ("humans.v_pref", -1.0, r"humans.v_pref must be in \(0, inf\)"),
    ("humans.radius_range", (0.5, 0.3), r"humans.radius_range\[1\] must be in \[0.5, inf\)"),
    ("humans.orca.time_horizon", 0.0, r"orca.time_horizon must be in \(0, inf\)"),
    ("reward.time_penalty", -0.1, r"reward.time_penalty must be in \[0, inf\)"),
])
def test_impossible_configs_are_rejected_naming_the_field_and_range(path, value, message):
    data = to_dict(load_sim_config("fov360"))
    *parents, key = path.split(".")
    node = data
    for part in parents:
        node = node[part]
    node[key] = list(value) if isinstance(value, tuple) else value
    with pytest.raises(ValueError, match=message):
        from_dict(SimConfig, data)


def test_a_state_saved_with_fewer_reward_terms_resumes():
    # Resume state written before the "time" term existed holds 7 columns; the new one starts at 0.
    a = BatchCrowdSim(load_sim_config("fov90"), 4)
    a.reset(seeds=[0, 1, 2, 3])
    a.step(np.full((4, 2), 0.5))
    saved = a.state_dict()
    saved["reward_terms"] = saved["reward_terms"][:, :K.T_TIME]
    b = BatchCrowdSim(load_sim_config("fov90"), 4)
    b.load_state_dict(saved)
    assert b.reward_terms.shape == (4, len(K.REWARD_TERMS))
    np.testing.assert_array_equal(b.reward_terms[:, K.T_TIME], 0.0)
    for _ in range(5):
        ra = a.step(np.full((4, 2), 0.5))[1]
        rb = b.step(np.full((4, 2), 0.5))[1]
        np.testing.assert_array_equal(ra, rb)
