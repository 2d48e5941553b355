"""The social force (SF) robot baseline (Helbing & Molnar 1995, reference-code constants).

dv = [KI (v_des - v) + sum_j A exp((r_i + r_j - d_ij) / B) n_ij] dt, then the speed is clipped
to v_pref; v_des points at the goal with speed v_pref and n_ij is the unit vector from human j
to the robot. The robot reacts to the humans it knows of (visible or extrapolated).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crowdnav_dsrnn.policies._common import as_batch, check_holonomic, unpack


@dataclass(frozen=True)
class SocialForceParams:
    """Social force constants (reference code)."""

    A: float = 2.0
    """Repulsion strength."""
    B: float = 1.0
    """Repulsion range (m)."""
    KI: float = 1.0
    """Gain of the goal attraction."""


class SocialForcePolicy:
    """Social force robot baseline (holonomic)."""

    def __init__(self, params: SocialForceParams = SocialForceParams(), time_step: float = 0.25):
        self.params = params
        self.time_step = float(time_step)

    @classmethod
    def from_sim_config(cls, sim_config) -> "SocialForcePolicy":
        check_holonomic(sim_config, "social force")
        return cls(SocialForceParams(), sim_config.time_step)

    def reset(self, num_envs: int | None = None) -> None:
        """Social force is memoryless; nothing to reset."""

    def act(self, obs: dict, done=None) -> np.ndarray:
        """Desired velocity [vx, vy] (m/s), shape (2,) or (B, 2)."""
        batch, single = as_batch(obs)
        robot_pos, robot_vel, goal, radius, v_pref, human_pos, _, human_radius, known = unpack(batch)
        p = self.params
        to_goal = goal - robot_pos
        dist_goal = np.linalg.norm(to_goal, axis=-1, keepdims=True)
        v_des = np.where(dist_goal > 1e-9, to_goal / np.maximum(dist_goal, 1e-9), 0.0) * v_pref[:, None]
        away = robot_pos[:, None, :] - human_pos
        d = np.linalg.norm(away, axis=-1)
        n_hat = away / np.maximum(d, 1e-9)[..., None]
        magnitude = p.A * np.exp((radius[:, None] + human_radius - d) / p.B) * known
        force = p.KI * (v_des - robot_vel) + (magnitude[..., None] * n_hat).sum(axis=1)
        vel = robot_vel + force * self.time_step
        speed = np.linalg.norm(vel, axis=-1, keepdims=True)
        vel = np.where(speed > v_pref[:, None], vel / np.maximum(speed, 1e-9) * v_pref[:, None], vel)
        return vel[0] if single else vel
