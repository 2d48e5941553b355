"""Gymnasium registration of the six paper experiments, the TurtleBot experiment and the
recorded crowds (cheap: imports only gymnasium; a replay env reads its data when made).

Ids: ``CrowdNav-FoV90-v0``, ``CrowdNav-FoV180-v0``, ``CrowdNav-FoV360-v0``,
``CrowdNav-Group10-v0``, ``CrowdNav-Group15-v0``, ``CrowdNav-Group20-v0``, ``CrowdNav-TurtleBot-v0``;
the fov360 robot among the ETH/UCY pedestrians (:mod:`crowdnav_dsrnn.sim.replay`):
``CrowdNav-ETH-v0``, ``CrowdNav-Hotel-v0``, ``CrowdNav-Univ-v0``, ``CrowdNav-Zara1-v0``,
``CrowdNav-Zara2-v0`` (keyword ``data_dir`` for data outside data/ethucy).

The simulated-crowd ids take ``humans="invisible" | "visible" | "attentive"`` (what the humans
know of the robot, :data:`crowdnav_dsrnn.sim.config.HUMAN_AWARENESS`; default the experiment's,
invisible, the paper's protocol).
"""

from __future__ import annotations

import gymnasium as gym

from crowdnav_dsrnn.paths import EXPERIMENTS


DEPLOYMENT_EXPERIMENTS = ("turtlebot",)
"""Registered beside the paper's experiments: the robot the package is for."""


REPLAY_ENV_IDS = {"eth": "CrowdNav-ETH-v0", "hotel": "CrowdNav-Hotel-v0", "univ": "CrowdNav-Univ-v0",
                  "zara1": "CrowdNav-Zara1-v0", "zara2": "CrowdNav-Zara2-v0"}
"""Recorded scene -> its Gymnasium id (the scenes of :data:`crowdnav_dsrnn.sim.recordings.SCENES`)."""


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
    for scene, replay_id in REPLAY_ENV_IDS.items():
        if replay_id not in gym.registry:
            gym.register(id=replay_id, entry_point="crowdnav_dsrnn.sim.env:make_replay_env", kwargs={"scene": scene})
