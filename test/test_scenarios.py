"""Scenario generation and human motion of CrowdSim (``BatchCrowdSim`` state after reset/step).

- antipodal circles of 8-20 ORCA humans: nobody ever overlaps and everyone arrives;
- FoV env (fov90) and Group env (group10/15/20) start states follow REFERENCE.md;
- generation is a pure function of the episode seed;
- ``num_humans_range`` draws the number of humans and pads the other slots.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from crowdnav_dsrnn.sim.batch import BatchCrowdSim, SimState
from crowdnav_dsrnn.sim.config import SimConfig, from_dict, load_sim_config

SEEDS = list(range(300))


def reset_batch(experiment: str | SimConfig, seeds) -> BatchCrowdSim:
    cfg = experiment if isinstance(experiment, SimConfig) else load_sim_config(experiment)
    sim = BatchCrowdSim(cfg, len(seeds))
    sim.reset(seeds=seeds)
    return sim


def surface_distances(pos_a, rad_a, pos_b, rad_b):
    """(A, B) centre distance minus both radii."""
    return np.linalg.norm(pos_a[:, None] - pos_b[None], axis=-1) - rad_a[:, None] - rad_b[None]


def state_arrays(state: SimState) -> dict[str, np.ndarray]:
    return {f.name: getattr(state, f.name).copy() for f in dataclasses.fields(state)}


# ---------------------------------------------------------------------------------------
# Antipodal circles


def antipodal_scenes(rng: np.random.Generator, count: int):
    """(n, start positions) on circles of radius 4-6 m, evenly spaced with angular and radial
    jitter, starts at least 1 m apart. The jitter breaks the perfect symmetry in which ORCA
    agents form a jammed ring (RVO2's examples perturb the preferred velocity for the same reason)."""
    scenes = []
    for k in range(count):
        n = (8, 12, 16, 20)[k % 4]
        radius = (4.0, 5.0, 6.0)[k % 3] if n < 20 else (5.0, 6.0)[k % 2]
        while True:
            angle = 2 * np.pi * (np.arange(n) + rng.uniform(-0.25, 0.25, n)) / n
            r = radius + rng.uniform(-0.2, 0.2, n)
            start = r[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
            d = np.linalg.norm(start[:, None] - start[None], axis=-1)
            np.fill_diagonal(d, np.inf)
            if d.min() >= 1.0:
                break
        scenes.append((n, start))
    return scenes


def test_antipodal_circles_never_overlap_and_all_arrive():
    n_slots, human_radius = 20, 0.3
    cfg = from_dict(SimConfig, {
        "scenario": "fov", "time_limit": 100.0,
        "humans": {"num_humans": n_slots, "randomize_attributes": False, "radius": human_radius,
                   "v_pref": 1.0, "goal_change_chance": 0.0, "end_goal_change_chance": 0.0},
    })
    scenes = antipodal_scenes(np.random.default_rng(1), 24)
    sim = BatchCrowdSim(cfg, len(scenes))
    sim.reset(seeds=list(range(len(scenes))))
    s = sim.state
    for b, (n, start) in enumerate(scenes):
        s.human_present[b] = np.arange(n_slots) < n
        s.human_static[b] = False
        s.human_pos[b] = 0.0
        s.human_pos[b, :n] = start
        s.human_goal[b] = -s.human_pos[b]
        s.human_vel[b] = 0.0
        s.human_radius[b] = human_radius
        s.human_v_pref[b] = 1.0
        # The robot is invisible to the humans; park it far away.
        s.robot_pos[b] = (100.0, 100.0)
        s.robot_goal[b] = (100.0, 110.0)

    present = s.human_present
    pair = present[:, :, None] & present[:, None, :] & ~np.eye(n_slots, dtype=bool)
    arrived_at = np.full(len(scenes), -1)
    for step in range(400):
        sim.step(np.zeros((len(scenes), 2)))
        centre = np.linalg.norm(s.human_pos[:, :, None] - s.human_pos[:, None], axis=-1)
        gap = np.where(pair, centre - 2 * human_radius, np.inf)
        assert gap.min() >= 0.0, f"humans overlap at step {step}: surface gap {gap.min():.4f} m"
        speed = np.linalg.norm(s.human_vel, axis=-1)
        assert speed.max() <= 1.0 + 1e-9
        at_goal = (np.linalg.norm(s.human_goal - s.human_pos, axis=-1) < human_radius) | ~present
        arrived_at[(arrived_at < 0) & at_goal.all(axis=1)] = step
        if (arrived_at >= 0).all():
            break
    assert (arrived_at >= 0).all(), f"scenes not finished in 100 s: {np.flatnonzero(arrived_at < 0)}"


# ---------------------------------------------------------------------------------------
# FoV environment


def test_fov_env_start_states():
    cfg = load_sim_config("fov90")
    sim = reset_batch(cfg, SEEDS)
    s = sim.state
    disc = cfg.reward.discomfort_dist
    w = cfg.arena_half_width
    assert np.all(np.abs(s.robot_pos) <= w) and np.all(np.abs(s.robot_goal) <= w)
    assert np.all(np.linalg.norm(s.robot_goal - s.robot_pos, axis=1) >= cfg.robot_goal_min_dist)
    np.testing.assert_array_equal(s.robot_theta, cfg.robot.initial_heading)
    np.testing.assert_array_equal(s.robot_vel, 0.0)
    np.testing.assert_array_equal(s.num_humans, 5)
    assert s.human_present.all() and not s.human_static.any()
    np.testing.assert_array_equal(s.human_vel, 0.0)

    lo_r, hi_r = cfg.humans.radius_range
    lo_v, hi_v = cfg.humans.v_pref_range
    assert np.all((s.human_radius >= lo_r) & (s.human_radius <= hi_r))
    assert np.all((s.human_v_pref >= lo_v) & (s.human_v_pref <= hi_v))
    # Attributes are really drawn, not constant.
    assert s.human_radius.std() > 0.03 and s.human_v_pref.std() > 0.2

    # On the circle plus U(-noise, noise) * v_pref per axis, aiming at the opposite point.
    off_circle = np.abs(np.linalg.norm(s.human_pos, axis=-1) - cfg.circle_radius)
    assert np.all(off_circle <= cfg.humans.start_noise * s.human_v_pref * math.sqrt(2) + 1e-12)
    np.testing.assert_array_equal(s.human_goal, -s.human_pos)

    for i in range(len(SEEDS)):
        pos, goal, rad = s.human_pos[i], s.human_goal[i], s.human_radius[i]
        for a, b in ((pos, pos), (goal, goal)):
            gap = surface_distances(a, rad, b, rad)
            np.fill_diagonal(gap, np.inf)
            assert gap.min() >= disc - 1e-12, f"seed {SEEDS[i]}: humans closer than the discomfort distance"
        for robot_point in (s.robot_pos[i], s.robot_goal[i]):
            for human_point in (pos, goal):
                gap = np.linalg.norm(human_point - robot_point, axis=1) - rad - cfg.robot.radius
                assert gap.min() >= disc - 1e-12, f"seed {SEEDS[i]}: human too close to robot start/goal"


def test_unicycle_env_keeps_humans_half_a_circle_away_from_the_robot():
    cfg = load_sim_config("fov360_unicycle")
    s = reset_batch(cfg, SEEDS[:100]).state
    for robot_point in (s.robot_pos, s.robot_goal):
        for human_point in (s.human_pos, s.human_goal):
            d = np.linalg.norm(human_point - robot_point[:, None], axis=-1)
            assert d.min() >= cfg.circle_radius / 2 - 1e-12


# ---------------------------------------------------------------------------------------
# Group environment


def static_groups(pos: np.ndarray, link: float = 0.7) -> list[np.ndarray]:
    """Connected components of static members (neighbours on a group circle are < link apart)."""
    n = len(pos)
    label = -np.ones(n, int)
    adj = np.linalg.norm(pos[:, None] - pos[None], axis=-1) < link
    for seed in range(n):
        if label[seed] >= 0:
            continue
        label[seed] = seed
        stack = [seed]
        while stack:
            k = stack.pop()
            for j in np.flatnonzero(adj[k] & (label < 0)):
                label[j] = seed
                stack.append(j)
    return [np.flatnonzero(label == g) for g in np.unique(label)]


@pytest.mark.parametrize("experiment", ["group10", "group15", "group20"])
def test_group_env_start_states(experiment):
    cfg = load_sim_config(experiment)
    seeds = SEEDS[:100]
    sim = reset_batch(cfg, seeds)
    s = sim.state
    disc = cfg.reward.discomfort_dist
    member_r = cfg.group_member_radius
    n_total = cfg.humans.num_humans
    sizes_seen = set()
    for i in range(len(seeds)):
        present, static = s.human_present[i], s.human_static[i]
        assert present.sum() == n_total
        moving = present & ~static
        assert moving.sum() <= cfg.max_moving_in_group_env
        members = s.human_pos[i][static]
        np.testing.assert_array_equal(s.human_v_pref[i][static], 0.0)
        np.testing.assert_array_equal(s.human_radius[i][static], member_r)
        groups = static_groups(members)
        sizes = [len(g) for g in groups]
        assert sum(sizes) == static.sum()
        # Groups are formed while more than 4 humans are unassigned: what is left is 0..4.
        assert n_total - sum(sizes) <= cfg.max_moving_in_group_env
        for g in groups:
            size = len(g)
            assert cfg.group_min_size <= size <= cfg.group_max_size - 1, f"{experiment} seed {i}: group of {size}"
            sizes_seen.add(size)
            centre = members[g].mean(axis=0)
            # Members are evenly spread on a circle of circumference 2 * member radius * size.
            np.testing.assert_allclose(np.linalg.norm(members[g] - centre, axis=1),
                                       member_r * 2 * size / (2 * np.pi), atol=1e-9)
            assert np.all(np.abs(centre) <= cfg.group_center_range + 1e-9)
        # Robot start and goal: opposite points of the 5.5 m circle, clear of every group member.
        np.testing.assert_allclose(np.linalg.norm(s.robot_pos[i]), cfg.group_robot_circle_radius, atol=1e-12)
        np.testing.assert_allclose(s.robot_goal[i], -s.robot_pos[i], atol=1e-12)
        for point in (s.robot_pos[i], s.robot_goal[i]):
            gap = np.linalg.norm(members - point, axis=1) - member_r - cfg.robot.radius
            assert gap.min() >= disc - 1e-9, f"{experiment} seed {i}: robot start/goal inside a group"
        # Moving humans keep the discomfort distance to everyone, groups to each other. Members of
        # one group stand shoulder to shoulder (a circle of circumference 2 r n, as in the
        # reference: neighbours overlap by up to 6 cm) and are exempt.
        idx = np.flatnonzero(present)
        pos, rad = s.human_pos[i][idx], s.human_radius[i][idx]
        gap = surface_distances(pos, rad, pos, rad)
        group_of = np.full(len(idx), -1)
        group_of[np.flatnonzero(static[idx])[np.concatenate(groups)]] = np.repeat(np.arange(len(groups)), sizes)
        same_group = (group_of[:, None] == group_of[None]) & (group_of[:, None] >= 0)
        gap[same_group | np.eye(len(idx), dtype=bool)] = np.inf
        assert gap.min() >= disc - 1e-9, f"{experiment} seed {i}: humans start too close"
        walkers = moving[idx]
        for point in (s.robot_pos[i], s.robot_goal[i]):
            robot_gap = np.linalg.norm(pos[walkers] - point, axis=1) - rad[walkers] - cfg.robot.radius
            assert np.all(robot_gap >= disc - 1e-9), f"{experiment} seed {i}: human at the robot start/goal"
    assert len(sizes_seen) >= 3, f"group sizes never vary: {sizes_seen}"


def test_group_members_never_move():
    cfg = load_sim_config("group20")
    sim = reset_batch(cfg, SEEDS[:20])
    s = sim.state
    static = s.human_static.copy()
    assert static.any()
    start = s.human_pos.copy()
    moving_start = s.human_pos[~static & s.human_present].copy()
    for _ in range(50):
        sim.step(np.zeros((len(SEEDS[:20]), 2)))
        np.testing.assert_array_equal(s.human_pos[static], start[static])
        np.testing.assert_array_equal(s.human_vel[static], 0.0)
    # The moving humans did move (the check above is not vacuous).
    moved = np.linalg.norm(s.human_pos[~static & s.human_present] - moving_start, axis=-1)
    assert np.median(moved) > 1.0


# ---------------------------------------------------------------------------------------
# Determinism and number of humans


@pytest.mark.parametrize("experiment", ["fov90", "group15", "group10_20"])
def test_generation_is_a_function_of_the_seed(experiment):
    seeds = [3, 17, 123456789]
    a = state_arrays(reset_batch(experiment, seeds).state)
    b = state_arrays(reset_batch(experiment, seeds).state)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    other = state_arrays(reset_batch(experiment, [4, 18, 123456790]).state)
    for name in ("human_pos", "robot_pos", "rng"):
        for row in range(len(seeds)):
            assert not np.array_equal(a[name][row], other[name][row]), f"{name} equal for different seeds"
    # Each row depends on its own seed only, not on the other rows of the batch.
    single = state_arrays(reset_batch(experiment, [seeds[1]]).state)
    for name in a:
        np.testing.assert_array_equal(a[name][1], single[name][0], err_msg=name)


def test_num_humans_range_draws_and_pads():
    cfg = load_sim_config("group10_20")
    lo, hi = cfg.humans.num_humans_range
    assert (lo, hi) == (10, 20) and cfg.humans.max_humans == 20
    sim = reset_batch(cfg, SEEDS)
    s = sim.state
    n = s.num_humans
    assert n.min() == lo and n.max() == hi, "both ends of the range must be drawn in 300 episodes"
    assert len(np.unique(n)) == hi - lo + 1
    slots = np.arange(hi)
    np.testing.assert_array_equal(s.human_present, slots[None] < n[:, None])
    obs = sim.observation
    padded = ~s.human_present
    np.testing.assert_array_equal(obs["num_humans"][:, 0], n)
    assert np.all(obs["spatial_mask"][padded] == 0.0) and np.all(obs["visible"][padded] == 0.0)
    np.testing.assert_array_equal(obs["spatial_mask"][~padded], 1.0)  # FoV 360: all seen at once
    dummy = np.asarray(cfg.dummy_position) - s.robot_pos
    np.testing.assert_allclose(obs["spatial_edges"][padded],
                               np.broadcast_to(dummy[:, None], (len(SEEDS), hi, 2))[padded], atol=1e-5)
    # Padded slots stay absent while the episode runs.
    for _ in range(5):
        obs, *_ = sim.step(np.zeros((len(SEEDS), 2)))
        np.testing.assert_array_equal(s.human_present, slots[None] < n[:, None])
        assert np.all(obs["spatial_mask"][padded] == 0.0)


@pytest.mark.parametrize("preferred_speed", ["unit", "v_pref"])
def test_preferred_speed_of_a_lone_human(preferred_speed):
    # The reference's ORCA prefers a unit vector to the goal: alone, a human walks at 1 m/s (or
    # its v_pref if slower); the "v_pref" option makes it walk at its own v_pref.
    base = load_sim_config("fov360")
    humans = dataclasses.replace(base.humans, num_humans=1, v_pref_range=(0.5, 2.0),
                                 preferred_speed=preferred_speed)
    sim = reset_batch(dataclasses.replace(base, humans=humans), SEEDS[:100])
    s = sim.state
    vpref = s.human_v_pref[:, 0].copy()
    assert vpref.min() < 0.9 and vpref.max() > 1.5
    sim.step(np.zeros((100, 2)))
    far = np.linalg.norm(s.human_goal[:, 0] - s.human_pos[:, 0], axis=-1) > 2.0
    assert far.sum() > 90
    speed = np.linalg.norm(s.human_vel[far, 0], axis=-1)
    expected = np.minimum(1.0, vpref[far]) if preferred_speed == "unit" else vpref[far]
    np.testing.assert_allclose(speed, expected, rtol=1e-6)


def test_preferred_speed_is_checked():
    with pytest.raises(ValueError, match="preferred_speed"):
        from_dict(SimConfig, {"humans": {"preferred_speed": "fast"}})


def test_overtakers_start_behind_the_robot_and_walk_past_its_goal():
    # Our option humans.overtakers: human 0 starts 2-5 m behind the robot's start, within 0.5 m
    # of its line, aims 0.5-2 m past its goal and walks at 1.3-2.0 m/s; the others cross the circle.
    cfg = load_sim_config("fov360_overtakers")
    assert cfg.humans.overtakers == 1
    sim = reset_batch(cfg, SEEDS)
    s = sim.state
    line = s.robot_goal - s.robot_pos
    u = line / np.linalg.norm(line, axis=1, keepdims=True)
    n = np.stack([-u[:, 1], u[:, 0]], axis=1)

    def along(point, origin):
        rel = point - origin
        return (rel * u).sum(axis=1), (rel * n).sum(axis=1)

    behind, side = along(s.human_pos[:, 0], s.robot_pos)
    assert np.all((behind >= -5.0) & (behind <= -2.0)) and np.all(np.abs(side) <= 0.5)
    past, side = along(s.human_goal[:, 0], s.robot_goal)
    assert np.all((past >= 0.5) & (past <= 2.0)) and np.all(np.abs(side) <= 0.5)
    assert np.all((s.human_v_pref[:, 0] >= 1.3) & (s.human_v_pref[:, 0] <= 2.0))
    np.testing.assert_array_equal(s.human_goal[:, 1:], -s.human_pos[:, 1:])  # crossers
    # Alone, an overtaker walks at its own v_pref, faster than the robot.
    alone = dataclasses.replace(cfg, humans=dataclasses.replace(cfg.humans, num_humans=1))
    sim = reset_batch(alone, SEEDS[:50])
    vpref = sim.state.human_v_pref[:, 0].copy()
    sim.step(np.zeros((50, 2)))
    np.testing.assert_allclose(np.linalg.norm(sim.state.human_vel[:, 0], axis=-1), vpref, rtol=1e-6)


def test_overtakers_are_checked_and_off_by_default():
    assert load_sim_config("fov360").humans.overtakers == 0
    assert load_sim_config("fov360_fast_humans").humans.overtakers == 0
    with pytest.raises(ValueError, match="needs humans.preferred_speed 'v_pref'"):
        from_dict(SimConfig, {"humans": {"overtakers": 1}})
    with pytest.raises(ValueError, match=r"humans.overtakers must be in \[0, 5\]"):
        from_dict(SimConfig, {"humans": {"overtakers": 6, "preferred_speed": "v_pref"}})
