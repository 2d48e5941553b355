"""Robot crowd navigation with the Decentralized Structural-RNN (DS-RNN, Liu et al., ICRA 2021)."""

__version__ = "0.1.0"

from crowdnav_dsrnn.envs import register_envs as _register_envs

_register_envs()
