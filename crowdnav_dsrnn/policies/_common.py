"""Helpers shared by the reactive baselines: unpacking observations into world-frame arrays."""

from __future__ import annotations

import numpy as np


def as_batch(obs: dict) -> tuple[dict, bool]:
    """Return a batched view of ``obs`` and whether the input was a single observation."""
    single = np.asarray(obs["robot_node"]).ndim == 1
    if single:
        return {k: np.asarray(v)[None] for k, v in obs.items()}, True
    return {k: np.asarray(v) for k, v in obs.items()}, False


def unpack(obs: dict):
    """World-frame arrays of a batched observation.

    Returns robot_pos (B, 2), robot_vel (B, 2), goal (B, 2), robot_radius (B,), v_pref (B,),
    human_pos (B, N, 2), human_vel (B, N, 2), human_radius (B, N), known (B, N) bool.
    """
    node = obs["robot_node"].astype(np.float64)
    robot_pos = node[:, 0:2]
    human_pos = robot_pos[:, None, :] + obs["spatial_edges"].astype(np.float64)
    return (robot_pos, obs["temporal_edges"].astype(np.float64), node[:, 3:5], node[:, 2], node[:, 5],
            human_pos, obs["human_velocities"].astype(np.float64), obs["human_radii"].astype(np.float64),
            obs["spatial_mask"] > 0.5)


def check_holonomic(sim_config, name: str) -> None:
    if sim_config.robot.kinematics != "holonomic":
        raise ValueError(f"the {name} baseline drives a holonomic robot (the paper's setting); "
                         f"this experiment uses {sim_config.robot.kinematics!r} kinematics")


class DiffDriveAdapter:
    """A holonomic policy on a differential-drive robot: its desired world velocity u becomes the
    target [v, omega] = [|u| max(cos e, 0), e / dt], e the heading error to u, given as the
    normalised action of :func:`~crowdnav_dsrnn.sim.kernels.diff_drive_command` (which then
    applies the robot's speed and acceleration limits)."""

    def __init__(self, policy, sim_config):
        self.policy = policy
        self.time_step = float(sim_config.time_step)
        r = sim_config.robot
        self.min_speed, self.max_speed, self.max_omega = r.min_speed, r.v_pref, r.max_angular_speed

    def reset(self, num_envs: int | None = None) -> None:
        self.policy.reset(num_envs)

    def act(self, obs: dict, done=None) -> np.ndarray:
        batch, single = as_batch(obs)
        u = np.atleast_2d(np.asarray(self.policy.act(batch, done), dtype=np.float64))
        theta = batch["robot_node"][:, 6].astype(np.float64)
        speed = np.hypot(u[:, 0], u[:, 1])
        err = np.where(speed > 1e-9, np.arctan2(u[:, 1], u[:, 0]) - theta, 0.0)
        err = np.arctan2(np.sin(err), np.cos(err))
        v = speed * np.maximum(np.cos(err), 0.0)
        span = self.max_speed - self.min_speed
        out = np.stack([2.0 * (v - self.min_speed) / span - 1.0, err / self.time_step / self.max_omega], axis=-1)
        return out[0] if single else out
