"""CrowdSim: the paper's 2D crowd simulator (FoV and Group environments), batched and compiled.

- :mod:`~crowdnav_dsrnn.sim.config`: typed experiment configuration.
- :mod:`~crowdnav_dsrnn.sim.orca`: ORCA with RVO2 semantics (numba).
- :mod:`~crowdnav_dsrnn.sim.kernels`: scenario generation and the step, per-env RNG (numba).
- :mod:`~crowdnav_dsrnn.sim.observation`: the one observation builder (also used on the robot).
- :mod:`~crowdnav_dsrnn.sim.recordings`: recorded pedestrians (ETH/UCY 4-column files) as tracks.
- :mod:`~crowdnav_dsrnn.sim.replay`: the replay scenario's humans and test cases among them.
- :mod:`~crowdnav_dsrnn.sim.batch`: B environments as arrays.
- :mod:`~crowdnav_dsrnn.sim.env`: Gymnasium ``Env`` and ``VectorEnv``.
- :mod:`~crowdnav_dsrnn.sim.render`: figures and GIFs (matplotlib, imported lazily).
"""
