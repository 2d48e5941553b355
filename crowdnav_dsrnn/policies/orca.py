"""The ORCA robot baseline: the robot runs ORCA (RVO2 semantics) against the humans it knows of.

The robot is an ORCA agent among the humans in its memory (visible, or extrapolated after
leaving the FoV). With the default ``responsibility`` 0.5 it assumes, as ORCA does, that the
humans take half of the avoidance, which they never do here (they ignore the robot): this is
the paper's baseline and the reason it collides in dense crowds.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numba import njit

from crowdnav_dsrnn.policies._common import as_batch, check_holonomic, unpack
from crowdnav_dsrnn.sim.config import OrcaParams
from crowdnav_dsrnn.sim.orca import compute_new_velocity


@njit(cache=True)
def _orca_batch(robot_pos, robot_vel, goal, robot_radius, v_pref, human_pos, human_vel, human_radius,
                known, inflate, neighbor_dist, max_neighbors, time_horizon, time_step, responsibility, out):
    b, n = known.shape
    pos = np.zeros((n + 1, 2))
    vel = np.zeros((n + 1, 2))
    radius = np.zeros(n + 1)
    active = np.zeros(n + 1, np.bool_)
    lines = np.zeros((n + 1, 4))
    proj = np.zeros((n + 1, 4))
    order = np.zeros(n + 1, np.int64)
    dist = np.zeros(n + 1)
    pref = np.zeros(2)
    result = np.zeros(2)
    for i in range(b):
        pos[0, :] = robot_pos[i]
        vel[0, :] = robot_vel[i]
        radius[0] = robot_radius[i] + inflate
        active[0] = True
        for j in range(n):
            pos[j + 1, :] = human_pos[i, j]
            vel[j + 1, :] = human_vel[i, j]
            radius[j + 1] = human_radius[i, j] + inflate
            active[j + 1] = known[i, j]
        gx = goal[i, 0] - robot_pos[i, 0]
        gy = goal[i, 1] - robot_pos[i, 1]
        d = np.hypot(gx, gy)
        if d > 1.0:
            gx /= d
            gy /= d
        pref[0] = gx
        pref[1] = gy
        compute_new_velocity(0, pos, vel, radius, pref, v_pref[i], active, neighbor_dist, max_neighbors,
                             time_horizon, time_step, responsibility, lines, proj, order, dist, result)
        out[i, 0] = result[0]
        out[i, 1] = result[1]


class OrcaPolicy:
    """ORCA robot baseline (holonomic).

    Parameters
    ----------
    params : ORCA parameters (REFERENCE.md: neighbour distance 10 m, horizon 5 s, safety space).
    time_step : the control period dt (s), used by ORCA's collision case.
    """

    def __init__(self, params: OrcaParams = OrcaParams(), time_step: float = 0.25):
        self.params = params
        self.time_step = float(time_step)

    @classmethod
    def from_sim_config(cls, sim_config) -> "OrcaPolicy":
        check_holonomic(sim_config, "ORCA")
        return cls(replace(sim_config.humans.orca), sim_config.time_step)

    def reset(self, num_envs: int | None = None) -> None:
        """ORCA is memoryless; nothing to reset."""

    def act(self, obs: dict, done=None) -> np.ndarray:
        """Desired velocity [vx, vy] (m/s), shape (2,) or (B, 2)."""
        batch, single = as_batch(obs)
        robot_pos, robot_vel, goal, radius, v_pref, human_pos, human_vel, human_radius, known = unpack(batch)
        out = np.zeros((robot_pos.shape[0], 2))
        p = self.params
        _orca_batch(robot_pos, robot_vel, goal, radius, v_pref, human_pos, human_vel, human_radius, known,
                    p.radius_margin + p.safety_space, p.neighbor_dist, p.max_neighbors, p.time_horizon,
                    self.time_step, p.responsibility, out)
        return out[0] if single else out
