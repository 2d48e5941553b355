"""Gymnasium registration of the six paper experiments and the TurtleBot experiment (cheap:
imports only gymnasium).

Ids: ``CrowdNav-FoV90-v0``, ``CrowdNav-FoV180-v0``, ``CrowdNav-FoV360-v0``,
``CrowdNav-Group10-v0``, ``CrowdNav-Group15-v0``, ``CrowdNav-Group20-v0``, ``CrowdNav-TurtleBot-v0``.
"""

from __future__ import annotations

import gymnasium as gym

from crowdnav_dsrnn.paths import EXPERIMENTS


DEPLOYMENT_EXPERIMENTS = ("turtlebot",)
"""Registered beside the paper's experiments: the robot the package is for."""


def env_id(experiment: str) -> str:
    """Gymnasium id of an experiment name (``fov360`` -> ``CrowdNav-FoV360-v0``)."""
    if experiment == "turtlebot":
        return "CrowdNav-TurtleBot-v0"
    return f"CrowdNav-{experiment.replace('fov', 'FoV').replace('group', 'Group')}-v0"


def register_envs() -> None:
    """Register every experiment once (idempotent)."""
    for name in EXPERIMENTS + DEPLOYMENT_EXPERIMENTS:
        if env_id(name) not in gym.registry:
            gym.register(id=env_id(name), entry_point="crowdnav_dsrnn.sim.env:make_env",
                         kwargs={"experiment": name})
