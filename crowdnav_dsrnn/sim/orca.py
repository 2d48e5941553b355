"""ORCA (optimal reciprocal collision avoidance) with RVO2 semantics, compiled with numba.

Our own implementation of the algorithm of van den Berg et al. (2011) following the structure
of RVO2's ``Agent::computeNewVelocity``: one half-plane ("ORCA line") per neighbour, then
``linear_program2``; if it fails at line k, ``linear_program3`` from k. CrowdSim has no walls,
so there are no obstacle lines (``num_obst_lines`` is 0 throughout).

A line is stored as a row ``[point_x, point_y, direction_x, direction_y]``; the permitted
velocities lie to the left of ``direction`` (``det(direction, point - v) <= 0``).
Agents are rows of arrays, never objects.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

RVO_EPSILON = 1e-5


@njit(cache=True, inline="always")
def _det(ax: float, ay: float, bx: float, by: float) -> float:
    return ax * by - ay * bx


@njit(cache=True)
def linear_program1(lines, line_no, radius, opt_x, opt_y, direction_opt, result):
    """Optimise on line ``line_no`` subject to lines ``0..line_no-1`` and the speed circle.

    Writes the optimum into ``result`` (2,) and returns False if infeasible.
    """
    px = lines[line_no, 0]
    py = lines[line_no, 1]
    dx = lines[line_no, 2]
    dy = lines[line_no, 3]
    dot = px * dx + py * dy
    discriminant = dot * dot + radius * radius - (px * px + py * py)
    if discriminant < 0.0:
        # The speed circle fully invalidates this line.
        return False
    sqrt_disc = math.sqrt(discriminant)
    t_left = -dot - sqrt_disc
    t_right = -dot + sqrt_disc
    for i in range(line_no):
        denominator = _det(dx, dy, lines[i, 2], lines[i, 3])
        numerator = _det(lines[i, 2], lines[i, 3], px - lines[i, 0], py - lines[i, 1])
        if abs(denominator) <= RVO_EPSILON:
            # Lines are (almost) parallel.
            if numerator < 0.0:
                return False
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            # Line i bounds line line_no on the right.
            t_right = min(t_right, t)
        else:
            # Line i bounds line line_no on the left.
            t_left = max(t_left, t)
        if t_left > t_right:
            return False
    if direction_opt:
        # Optimise a direction: take the extreme end of the feasible interval.
        if opt_x * dx + opt_y * dy > 0.0:
            t = t_right
        else:
            t = t_left
    else:
        # Optimise the closest point to the preferred velocity.
        t = dx * (opt_x - px) + dy * (opt_y - py)
        if t < t_left:
            t = t_left
        elif t > t_right:
            t = t_right
    result[0] = px + t * dx
    result[1] = py + t * dy
    return True


@njit(cache=True)
def linear_program2(lines, num_lines, radius, opt_x, opt_y, direction_opt, result):
    """Closest velocity to ``opt`` (or extreme along a direction) satisfying all lines.

    Returns the number of lines on success, else the index of the line where it failed;
    ``result`` then holds the optimum of the lines before it.
    """
    if direction_opt:
        # opt is a unit direction here.
        result[0] = opt_x * radius
        result[1] = opt_y * radius
    elif opt_x * opt_x + opt_y * opt_y > radius * radius:
        norm = math.sqrt(opt_x * opt_x + opt_y * opt_y)
        result[0] = opt_x / norm * radius
        result[1] = opt_y / norm * radius
    else:
        result[0] = opt_x
        result[1] = opt_y
    temp = np.empty(2)
    for i in range(num_lines):
        if _det(lines[i, 2], lines[i, 3], lines[i, 0] - result[0], lines[i, 1] - result[1]) > 0.0:
            # result violates line i: the new optimum lies on line i.
            temp[0] = result[0]
            temp[1] = result[1]
            if not linear_program1(lines, i, radius, opt_x, opt_y, direction_opt, result):
                result[0] = temp[0]
                result[1] = temp[1]
                return i
    return num_lines


@njit(cache=True)
def linear_program3(lines, num_lines, num_obst_lines, begin_line, radius, result, proj_lines):
    """Infeasible case: minimise the maximum violation of the agent lines (3-D LP projected to 2-D).

    ``proj_lines`` is a scratch buffer with at least ``num_lines`` rows.
    """
    distance = 0.0
    temp = np.empty(2)
    for i in range(begin_line, num_lines):
        ix = lines[i, 0]
        iy = lines[i, 1]
        idx = lines[i, 2]
        idy = lines[i, 3]
        if _det(idx, idy, ix - result[0], iy - result[1]) > distance:
            # result violates line i by more than the current worst violation.
            n_proj = 0
            for j in range(num_obst_lines):
                proj_lines[n_proj, :] = lines[j, :]
                n_proj += 1
            for j in range(num_obst_lines, i):
                jx = lines[j, 0]
                jy = lines[j, 1]
                jdx = lines[j, 2]
                jdy = lines[j, 3]
                determinant = _det(idx, idy, jdx, jdy)
                if abs(determinant) <= RVO_EPSILON:
                    if idx * jdx + idy * jdy > 0.0:
                        # Same direction: line j adds nothing.
                        continue
                    # Opposite direction: the bisector.
                    point_x = 0.5 * (ix + jx)
                    point_y = 0.5 * (iy + jy)
                else:
                    s = _det(jdx, jdy, ix - jx, iy - jy) / determinant
                    point_x = ix + s * idx
                    point_y = iy + s * idy
                dir_x = jdx - idx
                dir_y = jdy - idy
                norm = math.sqrt(dir_x * dir_x + dir_y * dir_y)
                proj_lines[n_proj, 0] = point_x
                proj_lines[n_proj, 1] = point_y
                proj_lines[n_proj, 2] = dir_x / norm
                proj_lines[n_proj, 3] = dir_y / norm
                n_proj += 1
            temp[0] = result[0]
            temp[1] = result[1]
            if linear_program2(proj_lines, n_proj, radius, -idy, idx, True, result) < n_proj:
                # Should in principle not happen: keep the previous result (numerical error).
                result[0] = temp[0]
                result[1] = temp[1]
            distance = _det(idx, idy, ix - result[0], iy - result[1])


@njit(cache=True)
def build_orca_lines(i, pos, vel, radius, active, neighbor_dist, max_neighbors, time_horizon,
                     time_step, responsibility, lines, order, dist_sq_buf):
    """Fill ``lines`` with agent ``i``'s ORCA half-planes w.r.t. its nearest active neighbours.

    Parameters
    ----------
    pos, vel : (M, 2) arrays of all agents' positions (m) and velocities (m/s).
    radius : (M,) radii as used inside ORCA (already inflated).
    active : (M,) bool, agents that exist.
    lines : (>= M, 4) output buffer; ``order`` (M,) int and ``dist_sq_buf`` (M,) are scratch.

    Returns
    -------
    Number of lines written.
    """
    m = pos.shape[0]
    range_sq = neighbor_dist * neighbor_dist
    # Neighbours sorted by distance, as RVO2's kd-tree query inserts them.
    n_nb = 0
    for j in range(m):
        if j == i or not active[j]:
            continue
        dx = pos[j, 0] - pos[i, 0]
        dy = pos[j, 1] - pos[i, 1]
        d2 = dx * dx + dy * dy
        if d2 >= range_sq:
            continue
        k = n_nb
        while k > 0 and dist_sq_buf[k - 1] > d2:
            dist_sq_buf[k] = dist_sq_buf[k - 1]
            order[k] = order[k - 1]
            k -= 1
        dist_sq_buf[k] = d2
        order[k] = j
        n_nb += 1
    if n_nb > max_neighbors:
        n_nb = max_neighbors

    inv_time_horizon = 1.0 / time_horizon
    for k in range(n_nb):
        j = order[k]
        rel_px = pos[j, 0] - pos[i, 0]
        rel_py = pos[j, 1] - pos[i, 1]
        rel_vx = vel[i, 0] - vel[j, 0]
        rel_vy = vel[i, 1] - vel[j, 1]
        dist_sq = rel_px * rel_px + rel_py * rel_py
        combined_radius = radius[i] + radius[j]
        combined_radius_sq = combined_radius * combined_radius
        if dist_sq > combined_radius_sq:
            # No collision: vector from the cut-off centre to the relative velocity.
            wx = rel_vx - inv_time_horizon * rel_px
            wy = rel_vy - inv_time_horizon * rel_py
            w_length_sq = wx * wx + wy * wy
            dot1 = wx * rel_px + wy * rel_py
            if dot1 < 0.0 and dot1 * dot1 > combined_radius_sq * w_length_sq:
                # Project on the cut-off circle.
                w_length = math.sqrt(w_length_sq)
                ux_unit = wx / w_length
                uy_unit = wy / w_length
                dir_x = uy_unit
                dir_y = -ux_unit
                scale = combined_radius * inv_time_horizon - w_length
                ux = scale * ux_unit
                uy = scale * uy_unit
            else:
                # Project on the legs of the velocity obstacle.
                leg = math.sqrt(dist_sq - combined_radius_sq)
                if _det(rel_px, rel_py, wx, wy) > 0.0:
                    # Left leg.
                    dir_x = (rel_px * leg - rel_py * combined_radius) / dist_sq
                    dir_y = (rel_px * combined_radius + rel_py * leg) / dist_sq
                else:
                    # Right leg.
                    dir_x = -(rel_px * leg + rel_py * combined_radius) / dist_sq
                    dir_y = -(-rel_px * combined_radius + rel_py * leg) / dist_sq
                dot2 = rel_vx * dir_x + rel_vy * dir_y
                ux = dot2 * dir_x - rel_vx
                uy = dot2 * dir_y - rel_vy
        else:
            # Collision: project on the cut-off circle of time time_step.
            inv_time_step = 1.0 / time_step
            wx = rel_vx - inv_time_step * rel_px
            wy = rel_vy - inv_time_step * rel_py
            w_length = math.sqrt(wx * wx + wy * wy)
            if w_length < 1e-12:
                # Coincident agents with equal velocity: any direction separates them.
                wx = 1.0
                wy = 0.0
                w_length = 1.0
            ux_unit = wx / w_length
            uy_unit = wy / w_length
            dir_x = uy_unit
            dir_y = -ux_unit
            scale = combined_radius * inv_time_step - w_length
            ux = scale * ux_unit
            uy = scale * uy_unit
        lines[k, 0] = vel[i, 0] + responsibility * ux
        lines[k, 1] = vel[i, 1] + responsibility * uy
        lines[k, 2] = dir_x
        lines[k, 3] = dir_y
    return n_nb


@njit(cache=True)
def compute_new_velocity(i, pos, vel, radius, pref_vel, max_speed, active, neighbor_dist,
                         max_neighbors, time_horizon, time_step, responsibility, lines,
                         proj_lines, order, dist_sq_buf, result):
    """Agent ``i``'s ORCA velocity (written to ``result`` (2,)), from one snapshot of all agents.

    Returns 0 if linear_program2 succeeded, 1 if linear_program3 was needed.
    """
    n_lines = build_orca_lines(i, pos, vel, radius, active, neighbor_dist, max_neighbors,
                               time_horizon, time_step, responsibility, lines, order, dist_sq_buf)
    line_fail = linear_program2(lines, n_lines, max_speed, pref_vel[0], pref_vel[1], False, result)
    if line_fail < n_lines:
        linear_program3(lines, n_lines, 0, line_fail, max_speed, result, proj_lines)
        return 1
    return 0


def orca_lines(i: int, pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, *, active=None,
               neighbor_dist: float = 10.0, max_neighbors: int = 32, time_horizon: float = 5.0,
               time_step: float = 0.25, responsibility: float = 0.5) -> np.ndarray:
    """The ORCA lines of agent ``i`` as an (L, 4) array ``[point, direction]`` (for tests and plots)."""
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    vel = np.ascontiguousarray(vel, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    m = pos.shape[0]
    active = np.ones(m, dtype=np.bool_) if active is None else np.asarray(active, dtype=np.bool_)
    lines = np.zeros((m, 4))
    n = build_orca_lines(i, pos, vel, radius, active, neighbor_dist, max_neighbors, time_horizon,
                         time_step, responsibility, lines, np.zeros(m, np.int64), np.zeros(m))
    return lines[:n].copy()


def orca_velocity(i: int, pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, pref_vel: np.ndarray,
                  max_speed: float, *, active=None, neighbor_dist: float = 10.0, max_neighbors: int = 32,
                  time_horizon: float = 5.0, time_step: float = 0.25,
                  responsibility: float = 0.5) -> tuple[np.ndarray, bool]:
    """Convenience wrapper: agent ``i``'s new velocity and whether linear_program3 was used."""
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    vel = np.ascontiguousarray(vel, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    m = pos.shape[0]
    active = np.ones(m, dtype=np.bool_) if active is None else np.asarray(active, dtype=np.bool_)
    result = np.zeros(2)
    used_lp3 = compute_new_velocity(
        i, pos, vel, radius, np.asarray(pref_vel, dtype=np.float64), float(max_speed), active,
        float(neighbor_dist), int(max_neighbors), float(time_horizon), float(time_step),
        float(responsibility), np.zeros((m, 4)), np.zeros((m, 4)), np.zeros(m, np.int64),
        np.zeros(m), result)
    return result, bool(used_lp3)
