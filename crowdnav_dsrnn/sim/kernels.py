"""Compiled hot loop of CrowdSim: per-environment RNG, scenario generation and one step.

Every environment of a batch is a row of arrays (see :class:`crowdnav_dsrnn.sim.batch.SimState`);
the kernels loop over rows in numba, so no Python object exists per environment or per human.
Randomness comes from one xoshiro256** stream per environment (``rng`` (B, 4) uint64), seeded
from the episode seed on the Python side, which makes every episode reproducible by its seed and
independent of the batch it runs in.

Parameters reach the kernels as one float64 vector; :func:`pack_params` builds it from a
:class:`~crowdnav_dsrnn.sim.config.SimConfig` and the ``P_*`` constants index it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from crowdnav_dsrnn.sim.config import SimConfig
from crowdnav_dsrnn.sim.orca import compute_new_velocity

# Indices into the parameter vector.
(P_DT, P_MAX_STEPS, P_CIRCLE_R, P_ARENA_W, P_ROBOT_GOAL_MIN, P_GROUP_ROBOT_R, P_GROUP_ROT_STEP,
 P_GROUP_CENTER_RANGE, P_GROUP_MIN, P_GROUP_MAX, P_GROUP_MEMBER_R, P_MAX_MOVING_GROUP, P_SCENARIO,
 P_KINEMATICS, P_ROBOT_R, P_ROBOT_VPREF, P_INIT_HEADING, P_MAX_DV, P_MAX_DTH, P_NH_LO, P_NH_HI,
 P_H_RADIUS, P_H_VPREF, P_RANDOMIZE, P_R_LO, P_R_HI, P_V_LO, P_V_HI, P_START_NOISE,
 P_GC_INTERVAL_STEPS, P_GC_CHANCE, P_END_GC_CHANCE, P_ORCA_NEIGHBOR_DIST, P_ORCA_MAX_NB,
 P_ORCA_TH, P_ORCA_INFLATE, P_ORCA_RESP, P_RW_SUCCESS, P_RW_COLLISION, P_RW_TIMEOUT,
 P_RW_DISC_DIST, P_RW_DISC_FACTOR, P_RW_POT, P_RW_SPIN, P_RW_BACK, P_MIN_SPEED, P_MAX_OMEGA,
 P_ACC_V, P_ACC_OMEGA, P_GOAL_R, P_FID_GROUP, P_FID_FIRST_GOALS, P_FID_REDRAWS, P_FID_TIMEOUT,
 P_FID_SAMPLED, P_H_PREF_VPREF, P_RW_TIME, P_OVERTAKERS, P_OT_V_LO, P_OT_V_HI, P_OT_GAP_LO, P_OT_GAP_HI,
 P_AWARENESS, NUM_PARAMS) = range(64)

SCENARIO_FOV = 0
SCENARIO_GROUP = 1
SCENARIO_REPLAY = 2
SCENARIO_CODES = {"fov": SCENARIO_FOV, "group": SCENARIO_GROUP, "replay": SCENARIO_REPLAY}
KIN_HOLONOMIC = 0
KIN_UNICYCLE = 1
KIN_DIFF_DRIVE = 2
KINEMATICS_CODES = {"holonomic": KIN_HOLONOMIC, "unicycle": KIN_UNICYCLE, "diff_drive": KIN_DIFF_DRIVE}
AWARE_INVISIBLE = 0
AWARE_VISIBLE = 1
AWARE_ATTENTIVE = 2
AWARENESS_CODES = {"invisible": AWARE_INVISIBLE, "visible": AWARE_VISIBLE, "attentive": AWARE_ATTENTIVE}

# Outcome codes.
RUNNING = 0
SUCCESS = 1
COLLISION = 2
TIMEOUT = 3
OUTCOME_NAMES = ("running", "success", "collision", "timeout")

# Reward terms (columns of the per-step reward-term array); they sum to the reward.
REWARD_TERMS = ("success", "collision", "timeout", "discomfort", "progress", "spin", "backward", "time")
T_SUCCESS, T_COLLISION, T_TIMEOUT, T_DISCOMFORT, T_PROGRESS, T_SPIN, T_BACK, T_TIME = range(8)

_MAX_TRIES = 1000


def pack_params(cfg: SimConfig) -> np.ndarray:
    """The kernels' parameter vector for ``cfg``."""
    p = np.zeros(NUM_PARAMS)
    h, r, rw, o = cfg.humans, cfg.robot, cfg.reward, cfg.humans.orca
    lo, hi = h.num_humans_range if h.num_humans_range is not None else (h.num_humans, h.num_humans)
    p[P_DT] = cfg.time_step
    p[P_MAX_STEPS] = cfg.max_steps
    p[P_CIRCLE_R] = cfg.circle_radius
    p[P_ARENA_W] = cfg.arena_half_width
    p[P_ROBOT_GOAL_MIN] = cfg.robot_goal_min_dist
    p[P_GROUP_ROBOT_R] = cfg.group_robot_circle_radius
    p[P_GROUP_ROT_STEP] = cfg.group_rotation_step
    p[P_GROUP_CENTER_RANGE] = cfg.group_center_range
    p[P_GROUP_MIN] = cfg.group_min_size
    p[P_GROUP_MAX] = cfg.group_max_size
    p[P_GROUP_MEMBER_R] = cfg.group_member_radius
    p[P_MAX_MOVING_GROUP] = cfg.max_moving_in_group_env
    p[P_SCENARIO] = SCENARIO_CODES[cfg.scenario]
    p[P_KINEMATICS] = KINEMATICS_CODES[r.kinematics]
    p[P_ROBOT_R] = r.radius
    p[P_ROBOT_VPREF] = r.v_pref
    p[P_INIT_HEADING] = r.initial_heading
    p[P_MAX_DV] = r.max_delta_v
    p[P_MAX_DTH] = r.max_delta_theta
    p[P_NH_LO] = lo
    p[P_NH_HI] = hi
    p[P_H_RADIUS] = h.radius
    p[P_H_VPREF] = h.v_pref
    p[P_RANDOMIZE] = 1.0 if h.randomize_attributes else 0.0
    p[P_R_LO], p[P_R_HI] = h.radius_range
    p[P_V_LO], p[P_V_HI] = h.v_pref_range
    p[P_START_NOISE] = h.start_noise
    p[P_GC_INTERVAL_STEPS] = max(1, int(round(h.goal_change_interval / cfg.time_step)))
    p[P_GC_CHANCE] = h.goal_change_chance
    p[P_END_GC_CHANCE] = h.end_goal_change_chance
    p[P_ORCA_NEIGHBOR_DIST] = o.neighbor_dist
    p[P_ORCA_MAX_NB] = o.max_neighbors
    p[P_ORCA_TH] = o.time_horizon
    p[P_ORCA_INFLATE] = o.radius_margin + o.safety_space
    p[P_ORCA_RESP] = o.responsibility
    p[P_RW_SUCCESS] = rw.success
    p[P_RW_COLLISION] = rw.collision
    p[P_RW_TIMEOUT] = rw.timeout
    p[P_RW_DISC_DIST] = rw.discomfort_dist
    p[P_RW_DISC_FACTOR] = rw.discomfort_penalty_factor
    p[P_RW_POT] = rw.potential_factor
    p[P_RW_SPIN] = rw.spin_penalty_factor
    p[P_RW_BACK] = rw.back_penalty_factor
    p[P_RW_TIME] = rw.time_penalty
    p[P_MIN_SPEED] = r.min_speed
    p[P_MAX_OMEGA] = r.max_angular_speed
    p[P_ACC_V] = r.max_linear_accel
    p[P_ACC_OMEGA] = r.max_angular_accel
    p[P_GOAL_R] = r.goal_radius if r.goal_radius > 0.0 else r.radius
    f = cfg.fidelity
    p[P_FID_GROUP] = 1.0 if f.group_layout else 0.0
    p[P_FID_FIRST_GOALS] = 1.0 if f.first_goals else 0.0
    p[P_FID_REDRAWS] = 1.0 if f.goal_redraws else 0.0
    p[P_FID_TIMEOUT] = 1.0 if f.timeout else 0.0
    p[P_FID_SAMPLED] = 1.0 if f.sampled_collisions else 0.0
    p[P_H_PREF_VPREF] = 1.0 if h.preferred_speed == "v_pref" else 0.0
    p[P_OVERTAKERS] = h.overtakers
    p[P_OT_V_LO], p[P_OT_V_HI] = h.overtaker_speed_range
    p[P_OT_GAP_LO], p[P_OT_GAP_HI] = h.overtaker_gap_range
    p[P_AWARENESS] = AWARENESS_CODES[h.awareness]
    return p


def seed_state(seed: int) -> np.ndarray:
    """xoshiro256** state (4,) uint64 for an episode seed (SeedSequence-mixed, never all zero)."""
    state = np.random.SeedSequence(int(seed)).generate_state(4, dtype=np.uint64)
    if not state.any():
        state[0] = np.uint64(0x9E3779B97F4A7C15)
    return state


# ---------------------------------------------------------------------------------------
# RNG


@njit(cache=True, inline="always")
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True)
def rng_next(rng, i):
    """Next 64-bit output of environment ``i``'s xoshiro256** stream."""
    s0 = rng[i, 0]
    s1 = rng[i, 1]
    s2 = rng[i, 2]
    s3 = rng[i, 3]
    result = _rotl(s1 * np.uint64(5), 7) * np.uint64(9)
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    rng[i, 0] = s0
    rng[i, 1] = s1
    rng[i, 2] = s2
    rng[i, 3] = s3
    return result


@njit(cache=True)
def rng_uniform(rng, i):
    """Uniform double in [0, 1)."""
    return float(rng_next(rng, i) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def rng_range(rng, i, lo, hi):
    """Uniform double in [lo, hi)."""
    return lo + (hi - lo) * rng_uniform(rng, i)


@njit(cache=True)
def rng_int(rng, i, lo, hi):
    """Uniform integer in [lo, hi) (hi > lo)."""
    return lo + int(rng_uniform(rng, i) * (hi - lo))


# ---------------------------------------------------------------------------------------
# Scenario generation


@njit(cache=True)
def _sample_attributes(p, rng, i, j, h_radius, h_vpref):
    if p[P_RANDOMIZE] > 0.5:
        h_vpref[i, j] = rng_range(rng, i, p[P_V_LO], p[P_V_HI])
        h_radius[i, j] = rng_range(rng, i, p[P_R_LO], p[P_R_HI])
    else:
        h_vpref[i, j] = p[P_H_VPREF]
        h_radius[i, j] = p[P_H_RADIUS]


@njit(cache=True)
def _clear_of_agents(p, i, j, px, py, r_pos, r_goal, h_pos, h_goal, h_radius, h_present):
    """True if (px, py) keeps the discomfort distance to the robot and humans 0..j-1 (positions and goals)."""
    disc = p[P_RW_DISC_DIST]
    if p[P_KINEMATICS] != KIN_HOLONOMIC:
        # The reference keeps humans farther from a unicycle robot, which cannot dodge quickly.
        min_robot = p[P_CIRCLE_R] / 2.0
    else:
        min_robot = h_radius[i, j] + p[P_ROBOT_R] + disc
    if math.hypot(px - r_pos[i, 0], py - r_pos[i, 1]) < min_robot:
        return False
    if math.hypot(px - r_goal[i, 0], py - r_goal[i, 1]) < min_robot:
        return False
    for k in range(j):
        if not h_present[i, k]:
            continue
        min_dist = h_radius[i, j] + h_radius[i, k] + disc
        if math.hypot(px - h_pos[i, k, 0], py - h_pos[i, k, 1]) < min_dist:
            return False
        if math.hypot(px - h_goal[i, k, 0], py - h_goal[i, k, 1]) < min_dist:
            return False
    return True


@njit(cache=True)
def _circle_point(p, rng, i, noise, scale):
    """A uniform point on the crossing circle plus U(-noise, noise) * scale per axis (the start
    noise times the human's v_pref, as the reference): its angle, then x, then y are drawn."""
    angle = rng_uniform(rng, i) * 2.0 * math.pi
    x = p[P_CIRCLE_R] * math.cos(angle) + rng_range(rng, i, -noise, noise) * scale
    y = p[P_CIRCLE_R] * math.sin(angle) + rng_range(rng, i, -noise, noise) * scale
    return x, y


@njit(cache=True)
def _start_crosser(i, j, px, py, h_pos, h_vel, h_goal, h_present, h_static):
    """Human slot j of env i: a moving circle crosser at rest at (px, py), its goal the opposite point."""
    h_pos[i, j, 0] = px
    h_pos[i, j, 1] = py
    h_goal[i, j, 0] = -px
    h_goal[i, j, 1] = -py
    h_vel[i, j, 0] = 0.0
    h_vel[i, j, 1] = 0.0
    h_present[i, j] = True
    h_static[i, j] = False


@njit(cache=True)
def _spawn_circle_crosser(p, rng, i, j, r_pos, r_goal, h_pos, h_vel, h_goal, h_radius, h_vpref,
                          h_present, h_static):
    """Human j starts on the circle (plus noise) and aims at the opposite point; the start (and,
    unless ``fidelity.first_goals``, the goal) keeps the discomfort distance to the robot and humans."""
    _sample_attributes(p, rng, i, j, h_radius, h_vpref)
    noise = p[P_START_NOISE]
    check_goal = p[P_FID_FIRST_GOALS] < 0.5
    px = 0.0
    py = 0.0
    for _ in range(_MAX_TRIES):
        px, py = _circle_point(p, rng, i, noise, h_vpref[i, j])
        if _clear_of_agents(p, i, j, px, py, r_pos, r_goal, h_pos, h_goal, h_radius, h_present) and \
                (not check_goal or _clear_of_agents(p, i, j, -px, -py, r_pos, r_goal, h_pos, h_goal, h_radius,
                                                    h_present)):
            break
    _start_crosser(i, j, px, py, h_pos, h_vel, h_goal, h_present, h_static)


@njit(cache=True)
def _spawn_overtaker(p, rng, i, j, r_pos, r_goal, h_pos, h_vel, h_goal, h_radius, h_vpref, h_present, h_static):
    """Human j (``humans.overtakers``) starts behind the robot's start, within 0.5 m of its line to
    the goal, and aims 0.5-2 m past the robot's goal at its own fast v_pref; the start keeps the
    discomfort distance to the robot and humans 0..j-1."""
    _sample_attributes(p, rng, i, j, h_radius, h_vpref)
    h_vpref[i, j] = rng_range(rng, i, p[P_OT_V_LO], p[P_OT_V_HI])
    dx = r_goal[i, 0] - r_pos[i, 0]
    dy = r_goal[i, 1] - r_pos[i, 1]
    norm = max(math.hypot(dx, dy), 1e-9)
    ux = dx / norm
    uy = dy / norm
    px = r_pos[i, 0]
    py = r_pos[i, 1]
    for _ in range(_MAX_TRIES):
        back = rng_range(rng, i, p[P_OT_GAP_LO], p[P_OT_GAP_HI])
        side = rng_range(rng, i, -0.5, 0.5)
        px = r_pos[i, 0] - ux * back - uy * side
        py = r_pos[i, 1] - uy * back + ux * side
        if _clear_of_agents(p, i, j, px, py, r_pos, r_goal, h_pos, h_goal, h_radius, h_present):
            break
    past = rng_range(rng, i, 0.5, 2.0)
    side = rng_range(rng, i, -0.5, 0.5)
    _start_crosser(i, j, px, py, h_pos, h_vel, h_goal, h_present, h_static)
    h_goal[i, j, 0] = r_goal[i, 0] + ux * past - uy * side
    h_goal[i, j, 1] = r_goal[i, 1] + uy * past + ux * side


@njit(cache=True)
def _largest_human_radius(p):
    """The largest radius a human can have: the reference's margins around rings are multiples of it."""
    return p[P_R_HI] if p[P_RANDOMIZE] > 0.5 else p[P_H_RADIUS]


@njit(cache=True)
def _off_rings(p, i, x, y, margin, group_center, group_radius, num_groups):
    """True if (x, y) lies farther than ring radius + ``margin`` from the centre of every ring of env i."""
    for g in range(num_groups[i]):
        if math.hypot(x - group_center[i, g, 0], y - group_center[i, g, 1]) <= group_radius[i, g] + margin:
            return False
    return True


@njit(cache=True)
def _off_movers(i, x, y, radius, skip, h_pos, h_radius, h_present, h_static):
    """True if a disc of ``radius`` at (x, y) overlaps no moving human of env i other than slot ``skip``."""
    for k in range(h_present.shape[1]):
        if k == skip or not h_present[i, k] or h_static[i, k]:
            continue
        if math.hypot(x - h_pos[i, k, 0], y - h_pos[i, k, 1]) <= h_radius[i, k] + radius:
            return False
    return True


@njit(cache=True)
def _goal_is_clear(p, i, j, gx, gy, r_pos, r_goal, h_pos, h_goal, h_radius, h_present, h_static, group_center,
                   group_radius, num_groups):
    """Whether (gx, gy) may be moving human j's new goal.

    Ours: it keeps the discomfort distance to the other humans' goals. ``fidelity.goal_redraws``
    (the reference's rule): in the FoV env it keeps the discomfort distance to the robot's position
    and goal and to the other humans' positions and goals; in the Group env it clears every ring by
    2 x the largest human radius and overlaps no moving human, j itself included.
    """
    disc = p[P_RW_DISC_DIST]
    if p[P_FID_REDRAWS] > 0.5 and p[P_SCENARIO] == SCENARIO_GROUP:
        return (_off_rings(p, i, gx, gy, h_radius[i, j] + 2.0 * _largest_human_radius(p), group_center,
                           group_radius, num_groups)
                and _off_movers(i, gx, gy, h_radius[i, j], -1, h_pos, h_radius, h_present, h_static))
    if p[P_FID_REDRAWS] > 0.5:
        near_robot = h_radius[i, j] + p[P_ROBOT_R] + disc
        if math.hypot(gx - r_pos[i, 0], gy - r_pos[i, 1]) < near_robot or \
                math.hypot(gx - r_goal[i, 0], gy - r_goal[i, 1]) < near_robot:
            return False
    for k in range(h_present.shape[1]):
        if k == j or not h_present[i, k]:
            continue
        min_dist = h_radius[i, j] + h_radius[i, k] + disc
        if math.hypot(gx - h_goal[i, k, 0], gy - h_goal[i, k, 1]) < min_dist:
            return False
        if p[P_FID_REDRAWS] > 0.5 and math.hypot(gx - h_pos[i, k, 0], gy - h_pos[i, k, 1]) < min_dist:
            return False
    return True


@njit(cache=True)
def _new_goal(p, rng, i, j, r_pos, r_goal, h_pos, h_goal, h_radius, h_vpref, h_present, h_static, group_center,
              group_radius, num_groups):
    """A new goal for moving human j on the circle (plus noise), drawn until :func:`_goal_is_clear`."""
    noise = p[P_START_NOISE]
    gx = 0.0
    gy = 0.0
    for _ in range(_MAX_TRIES):
        gx, gy = _circle_point(p, rng, i, noise, h_vpref[i, j])
        if _goal_is_clear(p, i, j, gx, gy, r_pos, r_goal, h_pos, h_goal, h_radius, h_present, h_static,
                          group_center, group_radius, num_groups):
            break
    h_goal[i, j, 0] = gx
    h_goal[i, j, 1] = gy


@njit(cache=True)
def _reset_fov(p, rng, i, n_h, r_pos, r_goal, h_pos, h_vel, h_goal, h_radius, h_vpref, h_present, h_static):
    w = p[P_ARENA_W]
    for _ in range(_MAX_TRIES):
        r_pos[i, 0] = rng_range(rng, i, -w, w)
        r_pos[i, 1] = rng_range(rng, i, -w, w)
        r_goal[i, 0] = rng_range(rng, i, -w, w)
        r_goal[i, 1] = rng_range(rng, i, -w, w)
        if math.hypot(r_goal[i, 0] - r_pos[i, 0], r_goal[i, 1] - r_pos[i, 1]) >= p[P_ROBOT_GOAL_MIN]:
            break
    for j in range(n_h):
        if j < p[P_OVERTAKERS]:
            _spawn_overtaker(p, rng, i, j, r_pos, r_goal, h_pos, h_vel, h_goal, h_radius, h_vpref, h_present,
                             h_static)
        else:
            _spawn_circle_crosser(p, rng, i, j, r_pos, r_goal, h_pos, h_vel, h_goal, h_radius, h_vpref,
                                  h_present, h_static)


@njit(cache=True)
def _reset_group(p, rng, i, n_h, r_pos, r_goal, h_pos, h_vel, h_goal, h_radius, h_vpref, h_present,
                 h_static, group_center, group_radius, num_groups):
    """Static circle groups while more than ``max_moving`` humans are unassigned, then crossers;
    the robot's start and goal as ours or, with ``fidelity.group_layout``, as the reference's
    (:func:`_place_group_robot_reference`)."""
    reference = p[P_FID_GROUP] > 0.5
    member_r = p[P_GROUP_MEMBER_R]
    rng_c = p[P_GROUP_CENTER_RANGE]
    assigned = 0
    remaining = n_h
    while remaining > p[P_MAX_MOVING_GROUP]:
        hi = min(int(p[P_GROUP_MAX]), remaining)
        lo = int(p[P_GROUP_MIN])
        size = lo if hi <= lo else rng_int(rng, i, lo, hi)
        radius = member_r * 2.0 * size / (2.0 * math.pi)
        cx = 0.0
        cy = 0.0
        for _ in range(_MAX_TRIES):
            cx = rng_range(rng, i, -rng_c, rng_c)
            cy = rng_range(rng, i, -rng_c, rng_c)
            ok = True
            for g in range(num_groups[i]):
                gap = radius + group_radius[i, g] + 2.0 * member_r
                if not reference:
                    # The reference keeps rings two member radii apart; we add the discomfort distance.
                    gap += p[P_RW_DISC_DIST]
                if math.hypot(cx - group_center[i, g, 0], cy - group_center[i, g, 1]) < gap:
                    ok = False
                    break
            if ok:
                break
        g = num_groups[i]
        group_center[i, g, 0] = cx
        group_center[i, g, 1] = cy
        group_radius[i, g] = radius
        num_groups[i] += 1
        for m in range(size):
            j = assigned + m
            a = 2.0 * math.pi * m / size
            h_pos[i, j, 0] = cx + radius * math.cos(a)
            h_pos[i, j, 1] = cy + radius * math.sin(a)
            h_goal[i, j, 0] = h_pos[i, j, 0]
            h_goal[i, j, 1] = h_pos[i, j, 1]
            h_vel[i, j, 0] = 0.0
            h_vel[i, j, 1] = 0.0
            h_radius[i, j] = member_r
            h_vpref[i, j] = 0.0
            h_present[i, j] = True
            h_static[i, j] = True
        assigned += size
        remaining -= size

    if reference:
        for j in range(assigned, n_h):
            _spawn_group_crosser_reference(p, rng, i, j, h_pos, h_vel, h_goal, h_radius, h_vpref, h_present,
                                           h_static, group_center, group_radius, num_groups)
        _place_group_robot_reference(p, rng, i, r_pos, r_goal, h_pos, h_radius, h_present, h_static, group_center,
                                     group_radius, num_groups)
        return

    # Robot start and goal: opposite points of a circle, rotated until clear of every group.
    rr = p[P_GROUP_ROBOT_R]
    angle0 = rng_uniform(rng, i) * 2.0 * math.pi
    angle = angle0
    clearance = p[P_ROBOT_R] + member_r + p[P_RW_DISC_DIST]
    # If no rotation is clear (never seen in thousands of seeds) the last one tried is kept.
    for k in range(int(2.0 * math.pi / p[P_GROUP_ROT_STEP]) + 1):
        angle = angle0 + k * p[P_GROUP_ROT_STEP]
        sx = rr * math.cos(angle)
        sy = rr * math.sin(angle)
        ok = True
        for g in range(num_groups[i]):
            limit = group_radius[i, g] + clearance
            if math.hypot(sx - group_center[i, g, 0], sy - group_center[i, g, 1]) < limit or \
                    math.hypot(-sx - group_center[i, g, 0], -sy - group_center[i, g, 1]) < limit:
                ok = False
                break
        if ok:
            break
    r_pos[i, 0] = rr * math.cos(angle)
    r_pos[i, 1] = rr * math.sin(angle)
    r_goal[i, 0] = -r_pos[i, 0]
    r_goal[i, 1] = -r_pos[i, 1]

    for j in range(assigned, n_h):
        _spawn_circle_crosser(p, rng, i, j, r_pos, r_goal, h_pos, h_vel, h_goal, h_radius, h_vpref,
                              h_present, h_static)


@njit(cache=True)
def _spawn_group_crosser_reference(p, rng, i, j, h_pos, h_vel, h_goal, h_radius, h_vpref, h_present, h_static,
                                   group_center, group_radius, num_groups):
    """``fidelity.group_layout``: moving human j of the Group env as the reference places it, before
    the robot exists: its start clears every ring by 2 x the largest human radius and overlaps no
    earlier moving human; neither the robot nor its own goal (the opposite point) is checked."""
    _sample_attributes(p, rng, i, j, h_radius, h_vpref)
    noise = p[P_START_NOISE]
    margin = h_radius[i, j] + 2.0 * _largest_human_radius(p)
    px = 0.0
    py = 0.0
    for _ in range(_MAX_TRIES):
        px, py = _circle_point(p, rng, i, noise, h_vpref[i, j])
        # Slot j is not present yet, so it does not count as its own neighbour.
        if _off_rings(p, i, px, py, margin, group_center, group_radius, num_groups) and \
                _off_movers(i, px, py, h_radius[i, j], j, h_pos, h_radius, h_present, h_static):
            break
    _start_crosser(i, j, px, py, h_pos, h_vel, h_goal, h_present, h_static)


@njit(cache=True)
def _place_group_robot_reference(p, rng, i, r_pos, r_goal, h_pos, h_radius, h_present, h_static, group_center,
                                 group_radius, num_groups):
    """``fidelity.group_layout``: the robot's start and goal of the Group env as the reference
    places them, on the ``group_robot_circle_radius`` circle after the humans.

    The start angle is rotated by ``group_rotation_step`` until the start clears every ring by
    2 x the largest human radius and overlaps no moving human; the goal starts at the opposite
    angle and is rotated on until it clears every ring by 4 x the largest human radius. The
    reference rotates forever; we stop after ``_MAX_TRIES`` rotations and keep the last one.
    """
    rr = p[P_GROUP_ROBOT_R]
    step = p[P_GROUP_ROT_STEP]
    robot_r = p[P_ROBOT_R]
    h_max = _largest_human_radius(p)
    angle = rng_uniform(rng, i) * 2.0 * math.pi
    for _ in range(_MAX_TRIES):
        sx = rr * math.cos(angle)
        sy = rr * math.sin(angle)
        if _off_rings(p, i, sx, sy, robot_r + 2.0 * h_max, group_center, group_radius, num_groups) and \
                _off_movers(i, sx, sy, robot_r, -1, h_pos, h_radius, h_present, h_static):
            break
        angle += step
    r_pos[i, 0] = rr * math.cos(angle)
    r_pos[i, 1] = rr * math.sin(angle)
    angle += math.pi
    for _ in range(_MAX_TRIES):
        if _off_rings(p, i, rr * math.cos(angle), rr * math.sin(angle), robot_r + 4.0 * h_max, group_center,
                      group_radius, num_groups):
            break
        angle += step
    r_goal[i, 0] = rr * math.cos(angle)
    r_goal[i, 1] = rr * math.sin(angle)


@njit(cache=True)
def reset_batch(p, mask, rng, r_pos, r_vel, r_theta, r_speed, r_omega, r_goal, h_pos, h_vel, h_goal, h_radius,
                h_vpref, h_present, h_static, n_humans, time, steps, prev_goal_dist, group_center, group_radius,
                num_groups):
    """Start a new episode in every environment with ``mask[i]``, drawing from its own RNG stream.

    The Group env's rings are written to ``group_center`` (B, G, 2), ``group_radius`` (B, G) and
    ``num_groups`` (B,) (0 rings in the other scenarios); the reference's goal re-draws check them.

    A replay scenario draws nothing here: the caller has written the robot's start and goal and the
    humans' first recorded frame (:mod:`crowdnav_dsrnn.sim.replay`); only the robot's motion state
    and the clock are reset.
    """
    num_envs, n_slots = h_present.shape
    for i in range(num_envs):
        if not mask[i]:
            continue
        num_groups[i] = 0
        if p[P_SCENARIO] == SCENARIO_REPLAY:
            n_humans[i] = 0
            for j in range(n_slots):
                n_humans[i] += h_present[i, j]
            _reset_robot_motion(p, i, r_pos, r_vel, r_theta, r_speed, r_omega, r_goal, time, steps, prev_goal_dist)
            continue
        lo = int(p[P_NH_LO])
        hi = int(p[P_NH_HI])
        n_h = lo if hi <= lo else rng_int(rng, i, lo, hi + 1)
        n_humans[i] = n_h
        for j in range(n_slots):
            h_present[i, j] = False
            h_static[i, j] = False
            h_pos[i, j, 0] = 0.0
            h_pos[i, j, 1] = 0.0
            h_vel[i, j, 0] = 0.0
            h_vel[i, j, 1] = 0.0
            h_goal[i, j, 0] = 0.0
            h_goal[i, j, 1] = 0.0
            h_radius[i, j] = p[P_H_RADIUS]
            h_vpref[i, j] = 0.0
        if p[P_SCENARIO] == SCENARIO_FOV:
            _reset_fov(p, rng, i, n_h, r_pos, r_goal, h_pos, h_vel, h_goal, h_radius, h_vpref,
                       h_present, h_static)
        else:
            _reset_group(p, rng, i, n_h, r_pos, r_goal, h_pos, h_vel, h_goal, h_radius, h_vpref,
                         h_present, h_static, group_center, group_radius, num_groups)
        _reset_robot_motion(p, i, r_pos, r_vel, r_theta, r_speed, r_omega, r_goal, time, steps, prev_goal_dist)


@njit(cache=True)
def _reset_robot_motion(p, i, r_pos, r_vel, r_theta, r_speed, r_omega, r_goal, time, steps, prev_goal_dist):
    """The robot of env i at rest with the initial heading, at time 0 (start and goal already set)."""
    r_vel[i, 0] = 0.0
    r_vel[i, 1] = 0.0
    r_theta[i] = p[P_INIT_HEADING]
    r_speed[i] = 0.0
    r_omega[i] = 0.0
    time[i] = 0.0
    steps[i] = 0
    prev_goal_dist[i] = math.hypot(r_goal[i, 0] - r_pos[i, 0], r_goal[i, 1] - r_pos[i, 1])


# ---------------------------------------------------------------------------------------
# Step


@njit(cache=True, inline="always")
def _segment_distance(ax, ay, bx, by):
    """Distance from the origin to the segment a-b."""
    dx = bx - ax
    dy = by - ay
    l2 = dx * dx + dy * dy
    if l2 < 1e-18:
        return math.hypot(ax, ay)
    t = -(ax * dx + ay * dy) / l2
    if t < 0.0:
        t = 0.0
    elif t > 1.0:
        t = 1.0
    return math.hypot(ax + t * dx, ay + t * dy)


@njit(cache=True)
def _clip(x, lo, hi):
    return min(max(x, lo), hi)


@njit(cache=True)
def diff_drive_command(action_v, action_omega, v_prev, omega_prev, min_speed, max_speed, max_omega,
                       max_accel, max_alpha, dt):
    """The (v, omega) a differential-drive base executes for a network action.

    The one mapping of the simulator and the policy node. The action is normalised: each
    component is clipped to [-1, 1], then -1..1 spans [min_speed, max_speed] for v and
    [-max_omega, max_omega] for omega (0 = half speed straight on); each component then moves
    from the previous command by at most max_accel * dt and max_alpha * dt (0 = no limit).
    """
    a_v = _clip(action_v, -1.0, 1.0)
    a_w = _clip(action_omega, -1.0, 1.0)
    v = min_speed + 0.5 * (a_v + 1.0) * (max_speed - min_speed)
    w = a_w * max_omega
    if max_accel > 0.0:
        v = _clip(v, v_prev - max_accel * dt, v_prev + max_accel * dt)
    if max_alpha > 0.0:
        w = _clip(w, omega_prev - max_alpha * dt, omega_prev + max_alpha * dt)
    return _clip(v, min_speed, max_speed), _clip(w, -max_omega, max_omega)


@njit(cache=True)
def diff_drive_action(v, omega, min_speed, max_speed, max_omega):
    """The normalised action whose target is (v, omega) (inverse of the first stage of
    :func:`diff_drive_command`; values outside the limits give actions outside [-1, 1])."""
    span = max_speed - min_speed
    a_v = 2.0 * (v - min_speed) / span - 1.0 if span > 0.0 else 0.0
    return a_v, omega / max_omega


@njit(cache=True)
def _arc(px, py, theta, v, omega, dt):
    """Pose after driving at (v, omega) for dt on the exact arc (heading wrapped to (-pi, pi])."""
    new_theta = theta + omega * dt
    if abs(omega) > 1e-9:
        nx = px + v / omega * (math.sin(new_theta) - math.sin(theta))
        ny = py - v / omega * (math.cos(new_theta) - math.cos(theta))
    else:
        nx = px + v * math.cos(theta) * dt
        ny = py + v * math.sin(theta) * dt
    return nx, ny, math.atan2(math.sin(new_theta), math.cos(new_theta))


@njit(cache=True)
def robot_motion(p, ax, ay, px, py, theta, speed, omega_prev):
    """Apply one action with the robot's kinematics.

    Returns (new_px, new_py, vx, vy, new_theta, new_speed, dtheta, omega) where (vx, vy) is the
    world velocity after the step. Holonomic: the action is the desired velocity, norm-clipped to
    v_pref, and the heading follows the velocity. Unicycle (the reference's): the action is
    (dv, dtheta), each clipped; the speed accumulates and is clipped to [-v_pref, v_pref].
    Diff-drive: the action is the target (v, omega), mapped by :func:`diff_drive_command`. Both
    non-holonomic robots move on the exact arc.
    """
    dt = p[P_DT]
    v_pref = p[P_ROBOT_VPREF]
    kin = p[P_KINEMATICS]
    if kin == KIN_HOLONOMIC:
        norm = math.hypot(ax, ay)
        if norm > v_pref:
            ax = ax / norm * v_pref
            ay = ay / norm * v_pref
            norm = v_pref
        new_theta = theta
        if norm > 1e-9:
            new_theta = math.atan2(ay, ax)
        return px + ax * dt, py + ay * dt, ax, ay, new_theta, norm, 0.0, 0.0
    if kin == KIN_UNICYCLE:
        dv = _clip(ax, -p[P_MAX_DV], p[P_MAX_DV])
        dth = _clip(ay, -p[P_MAX_DTH], p[P_MAX_DTH])
        v = _clip(speed + dv, -v_pref, v_pref)
        omega = dth / dt
    else:
        v, omega = diff_drive_command(ax, ay, speed, omega_prev, p[P_MIN_SPEED], v_pref, p[P_MAX_OMEGA],
                                      p[P_ACC_V], p[P_ACC_OMEGA], dt)
        dth = omega * dt
    nx, ny, new_theta = _arc(px, py, theta, v, omega, dt)
    return nx, ny, v * math.cos(new_theta), v * math.sin(new_theta), new_theta, v, dth, omega


@njit(cache=True)
def step_clearance(p, rx0, ry0, rx1, ry1, hx0, hy0, hx1, hy1, h_radius):
    """Smallest surface distance (m) between the robot and one human while both move in a straight
    line during a step, robot (rx0, ry0) -> (rx1, ry1) and human (hx0, hy0) -> (hx1, hy1)."""
    return _segment_distance(rx0 - hx0, ry0 - hy0, rx1 - hx1, ry1 - hy1) - h_radius - p[P_ROBOT_R]


@njit(cache=True)
def step_reward(p, d_min, goal_dist, prev_goal_dist, timed_out):
    """The reward of one step (paper eq. 1), the one definition of the simulator and the value planners.

    Parameters: d_min the step's smallest clearance to any human (m, :func:`step_clearance`),
    goal_dist and prev_goal_dist the robot's distance to its goal after and before the step,
    timed_out whether the step reaches the time limit. Returns (outcome code, reward term index,
    reward) in the order of precedence collision, success, timeout, discomfort, progress (with
    ``fidelity.timeout``, the reference's: timeout first); the non-holonomic spin and backward terms
    come on top (:func:`step_batch`).
    """
    if timed_out and p[P_FID_TIMEOUT] > 0.5:
        return TIMEOUT, T_TIMEOUT, p[P_RW_TIMEOUT]
    if d_min < 0.0:
        return COLLISION, T_COLLISION, p[P_RW_COLLISION]
    if goal_dist < p[P_GOAL_R]:
        return SUCCESS, T_SUCCESS, p[P_RW_SUCCESS]
    if timed_out:
        return TIMEOUT, T_TIMEOUT, p[P_RW_TIMEOUT]
    if d_min < p[P_RW_DISC_DIST]:
        return RUNNING, T_DISCOMFORT, (d_min - p[P_RW_DISC_DIST]) * p[P_RW_DISC_FACTOR] * p[P_DT]
    return RUNNING, T_PROGRESS, p[P_RW_POT] * (prev_goal_dist - goal_dist)


@njit(cache=True)
def lookahead_batch(p, robot_pos, robot_goal, actions, human_pos, human_vel, human_radius, human_known,
                    out_reward, out_outcome, out_pos, out_vel):
    """One-step lookahead of M robot states x A holonomic actions with the simulator's own motion,
    clearance and reward (:func:`robot_motion`, :func:`step_clearance`, :func:`step_reward`).

    The humans move in a straight line at ``human_vel`` during the step (what a planner assumes:
    it cannot know their ORCA velocities); only slots with ``human_known`` count. The time limit is
    not part of the lookahead (a planner does not see the clock).

    Parameters
    ----------
    robot_pos, robot_goal : (M, 2). actions : (A, 2) desired velocities (m/s).
    human_pos, human_vel : (M, N, 2); human_radius : (M, N); human_known : (M, N) bool.
    out_reward : (M, A) reward; out_outcome : (M, A) outcome code; out_pos, out_vel : (M, A, 2) the
        robot's position and velocity after the step.
    """
    num_states, n = human_known.shape
    num_actions = actions.shape[0]
    dt = p[P_DT]
    for m in range(num_states):
        px = robot_pos[m, 0]
        py = robot_pos[m, 1]
        prev_goal_dist = math.hypot(robot_goal[m, 0] - px, robot_goal[m, 1] - py)
        for a in range(num_actions):
            nx, ny, vx, vy, _, _, _, _ = robot_motion(p, actions[a, 0], actions[a, 1], px, py, 0.0, 0.0, 0.0)
            d_min = 1e9
            for j in range(n):
                if not human_known[m, j]:
                    continue
                hx = human_pos[m, j, 0]
                hy = human_pos[m, j, 1]
                d = step_clearance(p, px, py, nx, ny, hx, hy, hx + human_vel[m, j, 0] * dt,
                                   hy + human_vel[m, j, 1] * dt, human_radius[m, j])
                if d < d_min:
                    d_min = d
            goal_dist = math.hypot(robot_goal[m, 0] - nx, robot_goal[m, 1] - ny)
            outcome, _, value = step_reward(p, d_min, goal_dist, prev_goal_dist, False)
            out_reward[m, a] = value
            out_outcome[m, a] = outcome
            out_pos[m, a, 0] = nx
            out_pos[m, a, 1] = ny
            out_vel[m, a, 0] = vx
            out_vel[m, a, 1] = vy


@njit(cache=True)
def _preferred_velocity(p, i, j, h_pos, h_goal, h_vpref, pref):
    """Human j's preferred velocity (into ``pref`` (2,)): the reference's ORCA prefers a unit
    vector to the goal (the raw vector within 1 m), so v_pref only caps the speed ORCA may pick;
    preferred_speed "v_pref" scales it to v_pref."""
    gx = h_goal[i, j, 0] - h_pos[i, j, 0]
    gy = h_goal[i, j, 1] - h_pos[i, j, 1]
    dist = math.hypot(gx, gy)
    if dist > 1.0:
        gx /= dist
        gy /= dist
    if p[P_H_PREF_VPREF] > 0.5:
        gx *= h_vpref[i, j]
        gy *= h_vpref[i, j]
    pref[0] = gx
    pref[1] = gy


@njit(cache=True)
def human_velocities(p, i, h_pos, h_vel, h_goal, h_radius, h_vpref, h_present, h_static, out,
                     radius_buf, lines, proj_lines, order, dist_sq_buf, result):
    """ORCA velocities of env i's moving humans from one snapshot, ignoring the robot.

    Returns the number of humans for which linear_program3 was needed.
    """
    n = h_present.shape[1]
    inflate = p[P_ORCA_INFLATE]
    for j in range(n):
        radius_buf[j] = h_radius[i, j] + inflate
    pos = h_pos[i]
    vel = h_vel[i]
    active = h_present[i]
    pref = np.empty(2)
    n_lp3 = 0
    for j in range(n):
        out[j, 0] = 0.0
        out[j, 1] = 0.0
        if not h_present[i, j] or h_static[i, j]:
            continue
        _preferred_velocity(p, i, j, h_pos, h_goal, h_vpref, pref)
        n_lp3 += compute_new_velocity(j, pos, vel, radius_buf, pref, h_vpref[i, j], active,
                                      p[P_ORCA_NEIGHBOR_DIST], int(p[P_ORCA_MAX_NB]), p[P_ORCA_TH],
                                      p[P_DT], p[P_ORCA_RESP], lines, proj_lines, order, dist_sq_buf,
                                      result)
        out[j, 0] = result[0]
        out[j, 1] = result[1]
    return n_lp3


@njit(cache=True)
def aware_velocities(p, i, r_pos, r_vel, h_pos, h_vel, h_goal, h_radius, h_vpref, h_present, h_static, h_aware,
                     out, ext_pos, ext_vel, ext_radius, ext_active, lines, proj_lines, order, dist_sq_buf,
                     result):
    """Overwrite ``out[j]`` of every moving human j with ``h_aware[i, j]`` by its ORCA velocity
    with the robot as one more neighbour: the robot's position, its last velocity and its radius
    inflated as a human's (the reference's ``robot.visible``: the robot's observable state is
    appended to the human's ORCA observation). The ``ext_*`` buffers hold N + 1 agents."""
    n = h_present.shape[1]
    inflate = p[P_ORCA_INFLATE]
    for j in range(n):
        ext_pos[j, 0] = h_pos[i, j, 0]
        ext_pos[j, 1] = h_pos[i, j, 1]
        ext_vel[j, 0] = h_vel[i, j, 0]
        ext_vel[j, 1] = h_vel[i, j, 1]
        ext_radius[j] = h_radius[i, j] + inflate
        ext_active[j] = h_present[i, j]
    ext_pos[n, 0] = r_pos[i, 0]
    ext_pos[n, 1] = r_pos[i, 1]
    ext_vel[n, 0] = r_vel[i, 0]
    ext_vel[n, 1] = r_vel[i, 1]
    ext_radius[n] = p[P_ROBOT_R] + inflate
    ext_active[n] = True
    pref = np.empty(2)
    for j in range(n):
        if not h_present[i, j] or h_static[i, j] or not h_aware[i, j]:
            continue
        _preferred_velocity(p, i, j, h_pos, h_goal, h_vpref, pref)
        compute_new_velocity(j, ext_pos, ext_vel, ext_radius, pref, h_vpref[i, j], ext_active,
                             p[P_ORCA_NEIGHBOR_DIST], int(p[P_ORCA_MAX_NB]), p[P_ORCA_TH], p[P_DT],
                             p[P_ORCA_RESP], lines, proj_lines, order, dist_sq_buf, result)
        out[j, 0] = result[0]
        out[j, 1] = result[1]


@njit(cache=True)
def steer_replayed(p, active_env, r_pos, r_vel, h_pos, h_vel, h_radius, h_present, steer, with_robot, pref, vmax,
                   body, out_vel):
    """ORCA velocities of the recorded people who leave their recording (``steer`` (B, N)): each
    prefers ``pref`` (B, N, 2; its recorded velocity plus the way back to its recording) within
    ``vmax`` (B, N), with the other present people (at their positions and velocities) and, where
    ``with_robot`` (B, N) (it has noticed the robot), the robot as neighbours. The robot is kept
    at the distance :func:`aware_velocities` keeps (both radii and ORCA's margin); other people
    only at ``body`` radius each (recorded people walk closer together than ORCA's margins allow,
    and avoided each other in the recording already). Written to ``out_vel`` (B, N, 2); other
    slots untouched."""
    num_envs, n = h_present.shape
    inflate = p[P_ORCA_INFLATE]
    ext_pos = np.zeros((n + 1, 2))
    ext_vel = np.zeros((n + 1, 2))
    ext_radius = np.zeros(n + 1)
    ext_active = np.zeros(n + 1, np.bool_)
    lines = np.zeros((n + 1, 4))
    proj = np.zeros((n + 1, 4))
    order = np.zeros(n + 1, np.int64)
    dist = np.zeros(n + 1)
    result = np.zeros(2)
    pv = np.zeros(2)
    for i in range(num_envs):
        if not active_env[i]:
            continue
        for j in range(n):
            ext_pos[j, 0] = h_pos[i, j, 0]
            ext_pos[j, 1] = h_pos[i, j, 1]
            ext_vel[j, 0] = h_vel[i, j, 0]
            ext_vel[j, 1] = h_vel[i, j, 1]
            ext_radius[j] = body
            ext_active[j] = h_present[i, j]
        ext_pos[n, 0] = r_pos[i, 0]
        ext_pos[n, 1] = r_pos[i, 1]
        ext_vel[n, 0] = r_vel[i, 0]
        ext_vel[n, 1] = r_vel[i, 1]
        for j in range(n):
            if not (h_present[i, j] and steer[i, j]):
                continue
            ext_active[n] = with_robot[i, j]
            # The robot-person distance ORCA keeps is that of an aware simulated human.
            ext_radius[n] = p[P_ROBOT_R] + h_radius[i, j] + 2.0 * inflate - body
            pv[0] = pref[i, j, 0]
            pv[1] = pref[i, j, 1]
            speed = math.hypot(pv[0], pv[1])
            if speed > vmax[i, j]:
                pv[0] *= vmax[i, j] / speed
                pv[1] *= vmax[i, j] / speed
            compute_new_velocity(j, ext_pos, ext_vel, ext_radius, pv, vmax[i, j], ext_active,
                                 p[P_ORCA_NEIGHBOR_DIST], int(p[P_ORCA_MAX_NB]), p[P_ORCA_TH], p[P_DT],
                                 p[P_ORCA_RESP], lines, proj, order, dist, result)
            out_vel[i, j, 0] = result[0]
            out_vel[i, j, 1] = result[1]


@njit(cache=True)
def step_batch(p, active_env, actions, rng, r_pos, r_vel, r_theta, r_speed, r_omega, r_goal, h_pos, h_vel, h_goal,
               h_radius, h_vpref, h_present, h_static, time, steps, prev_goal_dist,
               out_reward, out_terms, out_outcome, out_dmin, scripted_vel, group_center, group_radius, num_groups,
               h_aware, out_free_vel):
    """Advance every environment with ``active_env[i]`` by one step of dt.

    Order within a step (as in CrowdNav): all human velocities from the same snapshot; the robot
    moves with its action; d_min is the smallest surface distance between the robot and any human
    along both agents' straight motion during the step (with ``fidelity.sampled_collisions``, the
    reference's: at the end of the step only); then all positions are integrated, the
    goal and time limit are checked, the reward is computed, and humans update their goals.

    In a replay scenario the humans' velocities of the step are ``scripted_vel`` (B, N, 2) (m/s,
    from the recording) instead of ORCA's, and they keep no goals; other scenarios ignore it.
    ``group_center``, ``group_radius`` and ``num_groups`` are the rings :func:`reset_batch` wrote.

    Humans who see the robot (``humans.awareness`` visible or attentive) avoid it where
    ``h_aware`` (B, N) is set (:func:`aware_velocities`); ``out_free_vel`` (B, N, 2) then gets
    every human's velocity of the step as it would have been without the robot (its ORCA
    velocity ignoring the robot; in replay the recording's), for the social cost
    (:class:`~crowdnav_dsrnn.sim.metrics.EpisodeMeter`). With ``invisible`` both are ignored.
    """
    num_envs, n = h_present.shape
    dt = p[P_DT]
    new_vel = np.zeros((n, 2))
    radius_buf = np.zeros(n)
    lines = np.zeros((n, 4))
    proj_lines = np.zeros((n, 4))
    order = np.zeros(n, np.int64)
    dist_sq_buf = np.zeros(n)
    result = np.zeros(2)
    seen = p[P_AWARENESS] != AWARE_INVISIBLE
    ext_pos = np.zeros((n + 1, 2))
    ext_vel = np.zeros((n + 1, 2))
    ext_radius = np.zeros(n + 1)
    ext_active = np.zeros(n + 1, np.bool_)
    ext_lines = np.zeros((n + 1, 4))
    ext_proj = np.zeros((n + 1, 4))
    ext_order = np.zeros(n + 1, np.int64)
    ext_dist = np.zeros(n + 1)
    n_terms = out_terms.shape[1]
    gc_interval = int(p[P_GC_INTERVAL_STEPS])
    replay = p[P_SCENARIO] == SCENARIO_REPLAY
    sampled = p[P_FID_SAMPLED] > 0.5
    for i in range(num_envs):
        for k in range(n_terms):
            out_terms[i, k] = 0.0
        out_reward[i] = 0.0
        out_outcome[i] = RUNNING
        if not active_env[i]:
            continue
        if replay:
            for j in range(n):
                new_vel[j, 0] = scripted_vel[i, j, 0]
                new_vel[j, 1] = scripted_vel[i, j, 1]
        else:
            human_velocities(p, i, h_pos, h_vel, h_goal, h_radius, h_vpref, h_present, h_static, new_vel,
                             radius_buf, lines, proj_lines, order, dist_sq_buf, result)
        if seen:
            for j in range(n):
                out_free_vel[i, j, 0] = new_vel[j, 0]
                out_free_vel[i, j, 1] = new_vel[j, 1]
            if not replay:
                aware_velocities(p, i, r_pos, r_vel, h_pos, h_vel, h_goal, h_radius, h_vpref, h_present, h_static,
                                 h_aware, new_vel, ext_pos, ext_vel, ext_radius, ext_active, ext_lines, ext_proj,
                                 ext_order, ext_dist, result)
        nx, ny, vx, vy, new_theta, new_speed, dth, new_omega = robot_motion(
            p, actions[i, 0], actions[i, 1], r_pos[i, 0], r_pos[i, 1], r_theta[i], r_speed[i], r_omega[i])

        d_min = 1e9
        for j in range(n):
            if not h_present[i, j]:
                continue
            hx1 = h_pos[i, j, 0] + new_vel[j, 0] * dt
            hy1 = h_pos[i, j, 1] + new_vel[j, 1] * dt
            if sampled:
                # The reference judges the states it samples, not the motion between them.
                d = math.hypot(nx - hx1, ny - hy1) - h_radius[i, j] - p[P_ROBOT_R]
            else:
                d = step_clearance(p, r_pos[i, 0], r_pos[i, 1], nx, ny, h_pos[i, j, 0], h_pos[i, j, 1], hx1, hy1,
                                   h_radius[i, j])
            if d < d_min:
                d_min = d
            h_pos[i, j, 0] = hx1
            h_pos[i, j, 1] = hy1
            h_vel[i, j, 0] = new_vel[j, 0]
            h_vel[i, j, 1] = new_vel[j, 1]
        r_pos[i, 0] = nx
        r_pos[i, 1] = ny
        r_vel[i, 0] = vx
        r_vel[i, 1] = vy
        r_theta[i] = new_theta
        r_speed[i] = new_speed
        r_omega[i] = new_omega
        steps[i] += 1
        time[i] = steps[i] * dt
        out_dmin[i] = d_min

        goal_dist = math.hypot(r_goal[i, 0] - nx, r_goal[i, 1] - ny)
        outcome, term, value = step_reward(p, d_min, goal_dist, prev_goal_dist[i], steps[i] >= p[P_MAX_STEPS])
        out_terms[i, term] = value
        out_outcome[i] = outcome
        prev_goal_dist[i] = goal_dist
        if p[P_KINEMATICS] != KIN_HOLONOMIC:
            out_terms[i, T_SPIN] = -p[P_RW_SPIN] * dth * dth
            if new_speed < 0.0:
                out_terms[i, T_BACK] = -p[P_RW_BACK] * abs(new_speed)
        out_terms[i, T_TIME] = -p[P_RW_TIME]
        total = 0.0
        for k in range(n_terms):
            total += out_terms[i, k]
        out_reward[i] = total

        if replay:
            continue
        # Goal updates of moving humans: a new goal on arrival, random changes every interval.
        periodic = steps[i] % gc_interval == 0
        for j in range(n):
            if not h_present[i, j] or h_static[i, j]:
                continue
            if math.hypot(h_goal[i, j, 0] - h_pos[i, j, 0], h_goal[i, j, 1] - h_pos[i, j, 1]) < h_radius[i, j]:
                if rng_uniform(rng, i) < p[P_END_GC_CHANCE]:
                    _new_goal(p, rng, i, j, r_pos, r_goal, h_pos, h_goal, h_radius, h_vpref, h_present, h_static,
                              group_center, group_radius, num_groups)
            elif periodic and rng_uniform(rng, i) < p[P_GC_CHANCE]:
                _new_goal(p, rng, i, j, r_pos, r_goal, h_pos, h_goal, h_radius, h_vpref, h_present, h_static,
                          group_center, group_radius, num_groups)
