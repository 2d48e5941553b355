"""Correctness of the ORCA solver (``crowdnav_dsrnn.sim.orca``) against independent solvers.

A line is ``[point, direction]``; velocity ``v`` satisfies it when
``det(direction, point - v) <= 0`` (``v`` left of the line). The checks:

- the ORCA half-planes have the geometry of the paper (hand cases, and the reciprocal
  guarantee: velocities inside both agents' half-planes never collide within the horizon);
- when the half-planes are feasible, ``orca_velocity`` is the closest feasible velocity to the
  preferred one (compared with scipy's SLSQP on the same QP);
- when they are not (linear_program3), the result minimises the largest violation (compared
  with an SLSQP min-max solve).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from crowdnav_dsrnn.sim.orca import orca_lines, orca_velocity

INFLATED = 0.16  # radius_margin + safety_space of the humans' OrcaParams
TIME_HORIZON = 5.0
TIME_STEP = 0.25


def violations(lines: np.ndarray, v: np.ndarray) -> np.ndarray:
    """det(direction, point - v) per line: <= 0 where v satisfies the line."""
    return lines[:, 2] * (lines[:, 1] - v[1]) - lines[:, 3] * (lines[:, 0] - v[0])


def random_scene(rng: np.random.Generator, dense: bool):
    """Agents 2..8 with inflated radii; dense scenes overlap and rush at each other (LP3)."""
    m = int(rng.integers(2, 9))
    spread = 1.0 if dense else 4.0
    pos = rng.uniform(-spread, spread, (m, 2))
    vel = rng.uniform(-1.5, 1.5, (m, 2)) * (2.0 if dense else 1.0)
    radius = rng.uniform(0.3, 0.5, m) + INFLATED
    pref = rng.uniform(-1.5, 1.5, 2)
    max_speed = float(rng.uniform(0.5, 1.5))
    return pos, vel, radius, pref, max_speed


def closest_feasible_slsqp(lines, pref, max_speed):
    """argmin |v - pref|^2 s.t. all lines and |v| <= max_speed (best of a few starts)."""
    constraints = [
        {"type": "ineq", "fun": lambda v: -violations(lines, v),
         "jac": lambda v: np.stack([-lines[:, 3], lines[:, 2]], axis=1)},
        {"type": "ineq", "fun": lambda v: max_speed**2 - v @ v, "jac": lambda v: -2.0 * v},
    ]
    best = None
    for x0 in (np.zeros(2), 0.5 * pref, np.array([0.1, -0.1])):
        res = minimize(lambda v: np.sum((v - pref) ** 2), x0, jac=lambda v: 2.0 * (v - pref),
                       constraints=constraints, method="SLSQP", options={"ftol": 1e-12, "maxiter": 300})
        feasible = violations(lines, res.x).max() <= 1e-7 and res.x @ res.x <= max_speed**2 + 1e-7
        if feasible and (best is None or res.fun < best.fun):
            best = res
    return best


def min_max_violation_slsqp(lines, max_speed, starts):
    """min over |v| <= max_speed of max_k violation_k(v), as min t s.t. violation_k(v) <= t."""
    constraints = [
        {"type": "ineq", "fun": lambda x: x[2] - violations(lines, x[:2])},
        {"type": "ineq", "fun": lambda x: max_speed**2 - x[:2] @ x[:2]},
    ]
    best = np.inf
    for s in starts:
        x0 = np.r_[s, violations(lines, s).max()]
        res = minimize(lambda x: x[2], x0, jac=lambda x: np.array([0.0, 0.0, 1.0]), constraints=constraints,
                       method="SLSQP", options={"ftol": 1e-12, "maxiter": 300})
        if res.x[:2] @ res.x[:2] <= max_speed**2 + 1e-7:
            best = min(best, violations(lines, res.x[:2]).max())
    return best


# ---------------------------------------------------------------------------------------
# Half-plane geometry


def test_head_on_line_by_hand():
    # A at the origin, B 8 m ahead, both still; combined radius 0.92, horizon 5 s: the closing
    # speed may be at most (8 - 0.92) / 5 = 1.416 m/s, half of it (0.708) is A's share.
    pos = np.array([[0.0, 0.0], [8.0, 0.0]])
    vel = np.zeros((2, 2))
    radius = np.array([0.46, 0.46])
    lines = orca_lines(0, pos, vel, radius, time_horizon=TIME_HORIZON, time_step=TIME_STEP)
    np.testing.assert_allclose(lines, [[0.708, 0.0, 0.0, 1.0]], atol=1e-12)
    v, used_lp3 = orca_velocity(0, pos, vel, radius, np.array([1.0, 0.0]), 1.0)
    assert not used_lp3
    np.testing.assert_allclose(v, [0.708, 0.0], atol=1e-12)
    # Sideways motion is not restricted by a head-on neighbour this far away.
    v, _ = orca_velocity(0, pos, vel, radius, np.array([0.0, 1.0]), 1.0)
    np.testing.assert_allclose(v, [0.0, 1.0], atol=1e-12)


def test_overlapping_agents_separate_within_one_time_step():
    # Collision case: the cut-off circle of time dt. Centres 0.5 m apart, combined radius 0.92:
    # each must move away at (0.92 - 0.5) / 2 / dt = 0.84 m/s to be apart after one step.
    pos = np.array([[0.0, 0.0], [0.5, 0.0]])
    vel = np.zeros((2, 2))
    radius = np.array([0.46, 0.46])
    lines = orca_lines(0, pos, vel, radius, time_step=TIME_STEP)
    np.testing.assert_allclose(lines, [[-0.84, 0.0, 0.0, 1.0]], atol=1e-12)
    v0, lp3_0 = orca_velocity(0, pos, vel, radius, np.zeros(2), 1.0, time_step=TIME_STEP)
    v1, lp3_1 = orca_velocity(1, pos, vel, radius, np.zeros(2), 1.0, time_step=TIME_STEP)
    assert not lp3_0 and not lp3_1
    np.testing.assert_allclose(v0, [-0.84, 0.0], atol=1e-12)
    np.testing.assert_allclose(v1, [0.84, 0.0], atol=1e-12)
    new_dist = np.linalg.norm((pos[1] + v1 * TIME_STEP) - (pos[0] + v0 * TIME_STEP))
    assert new_dist == pytest.approx(0.92, abs=1e-12)


def test_reciprocal_guarantee_no_collision_within_horizon():
    """ORCA theorem: if A and B both pick velocities in their half-planes, they do not collide
    within the time horizon (the lines are built from one snapshot, responsibility 0.5)."""
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(300):
        pos = rng.uniform(-3.0, 3.0, (2, 2))
        vel = rng.uniform(-1.5, 1.5, (2, 2))
        radius = rng.uniform(0.3, 0.5, 2) + INFLATED
        combined = radius.sum()
        if np.linalg.norm(pos[1] - pos[0]) <= combined + 1e-3:
            continue
        line_a = orca_lines(0, pos, vel, radius)[0]
        line_b = orca_lines(1, pos, vel, radius)[0]
        # Symmetry of the construction: B's line is A's mirrored (u -> -u, direction -> -direction).
        np.testing.assert_allclose(line_b[2:], -line_a[2:], atol=1e-9)
        for _ in range(20):
            picks = []
            for line, v_own in ((line_a, vel[0]), (line_b, vel[1])):
                left = np.array([-line[3], line[2]])
                picks.append(line[:2] + rng.uniform(-3, 3) * line[2:] + rng.uniform(0.0, 2.0) * left)
            va, vb = picks
            assert violations(line_a[None], va)[0] <= 1e-12 and violations(line_b[None], vb)[0] <= 1e-12
            # Closest approach of B relative to A over t in [0, horizon].
            rel_p = pos[1] - pos[0]
            rel_v = vb - va
            t = np.clip(-(rel_p @ rel_v) / max(rel_v @ rel_v, 1e-18), 0.0, TIME_HORIZON)
            closest = np.linalg.norm(rel_p + rel_v * t)
            assert closest >= combined - 1e-9, (pos, vel, radius, va, vb)
            checked += 1
    assert checked > 3000


def test_neighbourhood_selection():
    pos = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 1.5], [-2.0, -2.0], [11.0, 0.0]])
    vel = np.zeros((5, 2))
    radius = np.full(5, 0.46)
    # The agent 11 m away is beyond neighbor_dist (10 m).
    assert len(orca_lines(0, pos, vel, radius)) == 3
    # max_neighbors keeps the nearest ones: (0, 1.5) then (-2, -2).
    two = orca_lines(0, pos, vel, radius, max_neighbors=2)
    np.testing.assert_allclose(two, orca_lines(0, pos[[0, 2, 3]], vel[:3], radius[:3]))
    # Inactive agents do not exist.
    active = np.array([True, False, True, True, True])
    np.testing.assert_allclose(orca_lines(0, pos, vel, radius, active=active),
                               orca_lines(0, pos[[0, 2, 3]], vel[:3], radius[:3]))
    # Alone: the preferred velocity, clipped to the speed circle.
    v, used_lp3 = orca_velocity(0, pos[:1], vel[:1], radius[:1], np.array([3.0, 4.0]), 1.5)
    assert not used_lp3
    np.testing.assert_allclose(v, [0.9, 1.2], atol=1e-12)


# ---------------------------------------------------------------------------------------
# Linear programs against SLSQP


def test_linear_program2_is_the_closest_feasible_velocity():
    rng = np.random.default_rng(2024)
    compared = constrained = 0
    for _ in range(200):
        pos, vel, radius, pref, max_speed = random_scene(rng, dense=False)
        lines = orca_lines(0, pos, vel, radius)
        v, used_lp3 = orca_velocity(0, pos, vel, radius, pref, max_speed)
        if used_lp3:
            continue
        assert violations(lines, v).max() <= 1e-9
        assert np.linalg.norm(v) <= max_speed + 1e-9
        ref = closest_feasible_slsqp(lines, pref, max_speed)
        assert ref is not None, "SLSQP found no feasible point although linear_program2 did"
        # The QP is strictly convex: optimum unique, same point and value.
        assert np.sum((v - pref) ** 2) <= ref.fun + 1e-7
        np.testing.assert_allclose(v, ref.x, atol=1e-4)
        compared += 1
        constrained += bool(np.linalg.norm(v - pref) > 1e-6)
    assert compared >= 120
    # Most scenes must really constrain the velocity (pref outside the feasible set).
    assert constrained >= 80, constrained


def test_linear_program3_minimises_the_largest_violation():
    rng = np.random.default_rng(99)
    n_lp3 = 0
    for _ in range(200):
        pos, vel, radius, pref, max_speed = random_scene(rng, dense=True)
        lines = orca_lines(0, pos, vel, radius)
        v, used_lp3 = orca_velocity(0, pos, vel, radius, pref, max_speed)
        assert np.linalg.norm(v) <= max_speed + 1e-9
        if not used_lp3:
            assert violations(lines, v).max() <= 1e-9
            continue
        n_lp3 += 1
        worst = violations(lines, v).max()
        best = min_max_violation_slsqp(lines, max_speed, [np.zeros(2), 0.5 * pref, v])
        # linear_program3 is used only when the half-planes really have no common point ...
        assert best > 1e-6, f"feasible (min-max violation {best}) but linear_program3 was used"
        # ... and then it is as good as the independent min-max optimum.
        assert worst == pytest.approx(best, abs=1e-5)
    assert n_lp3 > 50, f"linear_program3 exercised in only {n_lp3} scenes"
