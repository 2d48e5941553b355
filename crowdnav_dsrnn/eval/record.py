"""Run single episodes with full snapshots, for figures, GIFs and the ``crowdnav sim`` command."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from crowdnav_dsrnn.sim.env import CrowdSimEnv


@dataclass
class RecordedEpisode:
    """One episode: its seed, outcome, and the snapshot of every step (see ``BatchCrowdSim.snapshot``)."""

    seed: int
    outcome: str
    time: float
    ret: float
    frames: list[dict] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)


def record_episode(env: CrowdSimEnv, policy, seed: int) -> RecordedEpisode:
    """Run ``policy`` (``reset(num_envs)`` / ``act(obs, done) -> action``) for one episode of ``seed``."""
    obs, info = env.reset(seed=seed)
    policy.reset(1)
    batched = {k: v[None] for k, v in obs.items()}
    done = np.ones(1, dtype=bool)
    ret = 0.0
    actions = []
    while True:
        action = np.asarray(policy.act(batched, done), dtype=np.float64).reshape(1, 2)[0]
        actions.append(action)
        obs, reward, terminated, truncated, info = env.step(action)
        ret += reward
        batched = {k: v[None] for k, v in obs.items()}
        done = np.zeros(1, dtype=bool)
        if terminated or truncated:
            break
    return RecordedEpisode(seed, info["outcome"], info["time"], ret, list(env.trajectory), actions)
