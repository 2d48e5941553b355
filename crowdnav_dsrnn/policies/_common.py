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
