"""Robot policies that need no training: the paper's reactive baselines ORCA and social force.

Every policy is a plain object with ``reset(num_envs=None)`` and ``act(obs, done=None) -> action``;
``obs`` is the simulator's observation dict, single (``robot_node`` (7,)) or batched ((B, 7)).
The simulator never imports this package.
"""

import dataclasses

from crowdnav_dsrnn.policies._common import DiffDriveAdapter
from crowdnav_dsrnn.policies.orca import OrcaPolicy
from crowdnav_dsrnn.policies.social_force import SocialForceParams, SocialForcePolicy

BASELINES = {"orca": OrcaPolicy, "sf": SocialForcePolicy}


def make_baseline(name: str, sim_config):
    """A baseline policy by name (``orca`` or ``sf``) for an experiment's :class:`SimConfig`.

    On a differential-drive robot the holonomic baseline's velocity is tracked by
    :class:`DiffDriveAdapter` (turn toward it, drive at its forward component).
    """
    try:
        cls = BASELINES[name]
    except KeyError:
        raise ValueError(f"unknown baseline {name!r}; choose from {sorted(BASELINES)}") from None
    if sim_config.robot.kinematics == "diff_drive":
        holonomic = dataclasses.replace(sim_config, robot=dataclasses.replace(sim_config.robot, kinematics="holonomic"))
        return DiffDriveAdapter(cls.from_sim_config(holonomic), sim_config)
    return cls.from_sim_config(sim_config)


__all__ = ["DiffDriveAdapter", "OrcaPolicy", "SocialForcePolicy", "SocialForceParams", "BASELINES", "make_baseline"]
