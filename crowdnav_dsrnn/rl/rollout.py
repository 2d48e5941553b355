"""Run whole episodes on fixed seeds: validation during training, and the evaluation protocol.

:func:`run_episodes` steps a :class:`~crowdnav_dsrnn.sim.batch.BatchCrowdSim` (no autoreset) with
any policy object that has

- ``reset(num_envs)``: forget everything (called once, before the first step);
- ``act(obs, done_mask) -> actions``: ``obs`` the simulator's observation dict of (B, ...)
  arrays, ``done_mask`` (B,) bool = "obs[b] starts a new episode", actions a (B, 2) numpy array.

Each environment slot plays one seed after the other; a finished slot takes the next unplayed
seed, or stops when none is left. Episode k of the protocol is fully defined by its seed, so the
results do not depend on ``num_envs`` (up to floating point in batched network inference).
Seeds: validation 0..999, test 1000..1999, training >= 2000.

:class:`TorchPolicyAdapter` gives a recurrent :class:`~crowdnav_dsrnn.rl.networks.Policy` that
interface, owning its hidden state.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Iterable, Protocol

import numpy as np
import torch

from crowdnav_dsrnn.rl.networks import Policy
from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import SimConfig
from crowdnav_dsrnn.sim.metrics import EpisodeMeter


class EpisodePolicy(Protocol):
    """What :func:`run_episodes` needs from a policy (baselines, wrapped networks)."""

    def reset(self, num_envs: int) -> None: ...

    def act(self, obs: dict[str, np.ndarray], done_mask: np.ndarray) -> np.ndarray: ...


class TorchPolicyAdapter:
    """A recurrent :class:`Policy` network as an :class:`EpisodePolicy`: the one stateful wrapper
    of a network, for the evaluation (B environments) and the policy node (one robot).

    Holds the hidden state of ``num_envs`` environments; ``act`` zeroes the rows whose
    ``done_mask`` is set (the network does it from its ``done`` input) and keeps the rest. The
    deterministic action is ``Policy.act_mean``: ``Policy.act(deterministic=True)``'s action
    without the critic and the distribution. The hidden state of human slot i is
    ``hidden["spatial"][:, i]``; :meth:`forget_slots` zeroes the rows of slots whose human changed.

    Parameters
    ----------
    policy : the network (put in eval mode by the caller if it matters; ours has no dropout).
    device : where inference runs; default the network's.
    deterministic : take the mean action (the paper's test-time behaviour) instead of sampling.
    """

    def __init__(self, policy: Policy, device: torch.device | str | None = None, deterministic: bool = True):
        self.policy = policy
        self.device = next(policy.parameters()).device if device is None else torch.device(device)
        self.deterministic = deterministic
        self.hidden: dict[str, torch.Tensor] | None = None
        self.num_envs = 0

    def reset(self, num_envs: int) -> None:
        """Start over with ``num_envs`` environments (the hidden state is built on the first act)."""
        self.num_envs = int(num_envs)
        self.hidden = None

    def forget_slots(self, slots: list[int]) -> None:
        """Zero the hidden state of human slots ``slots`` (in every environment)."""
        if slots and self.hidden is not None and "spatial" in self.hidden:
            self.hidden["spatial"][:, slots] = 0.0

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], done_mask: np.ndarray) -> np.ndarray:
        """(B, 2) actions for the observation batch ``obs``; float64 numpy."""
        # slot_reset is optional: observations without it (older bags, hand-built ones) forget nothing.
        obs_t = {k: torch.as_tensor(np.asarray(obs[k]), dtype=torch.float32, device=self.device)
                 for k in self.policy.obs_keys if k != "slot_reset" or k in obs}
        batch, num_humans = obs_t["spatial_edges"].shape[:2]
        if self.hidden is None:
            self.hidden = self.policy.initial_hidden(batch, num_humans, self.device)
        done = torch.as_tensor(np.asarray(done_mask, dtype=np.float32), device=self.device)
        if self.deterministic:
            action, self.hidden = self.policy.act_mean(obs_t, self.hidden, done)
        else:
            action, _, _, self.hidden = self.policy.act(obs_t, self.hidden, done)
        return action.cpu().numpy().astype(np.float64)


def _as_episode_policy(policy: Any, deterministic: bool) -> EpisodePolicy:
    if isinstance(policy, Policy):
        return TorchPolicyAdapter(policy, deterministic=deterministic)
    if hasattr(policy, "act") and hasattr(policy, "reset") and not isinstance(policy, type):
        return policy
    if callable(policy):  # a factory (a class counts)
        return _as_episode_policy(policy(), deterministic)
    raise TypeError("expected a Policy network, an object with reset()/act(), or a factory; "
                    f"got {type(policy).__name__}")


def run_episodes(
    policy: EpisodePolicy | Policy | Callable[[], EpisodePolicy],
    sim_config: SimConfig,
    seeds: Iterable[int],
    num_envs: int = 32,
    deterministic: bool = True,
    progress: bool = False,
    gamma: float = 0.99,
) -> list[dict[str, Any]]:
    """Play one episode per seed and measure it.

    Parameters
    ----------
    policy : an :class:`EpisodePolicy`, a :class:`Policy` network (wrapped in a
        :class:`TorchPolicyAdapter`), or a zero-argument factory of either.
    sim_config : the experiment.
    seeds : one episode per seed, e.g. ``range(100)`` (validation) or ``range(1000, 1500)`` (test).
    num_envs : environments stepped together (capped at the number of seeds).
    deterministic : for a network: the mean action. Ignored for other policy objects.
    progress : show a tqdm bar over finished episodes.
    gamma : discount of ``discounted_return``, applied per second of travel at v_pref
        (CrowdNav's ``gamma ** (t * dt * v_pref)``), so it does not depend on dt.

    Returns
    -------
    One record per seed, in the order of ``seeds``, with the keys of
    :class:`~crowdnav_dsrnn.sim.metrics.EpisodeMeter`.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        return []
    agent = _as_episode_policy(policy, deterministic)
    b = max(1, min(int(num_envs), len(seeds)))
    sim = BatchCrowdSim(sim_config, b)
    meter = EpisodeMeter(sim, gamma)

    slot_seed_idx = np.arange(b)  # index into seeds of the episode each slot plays
    next_idx = b
    obs = sim.reset(seeds=seeds[:b])
    agent.reset(b)
    done_mask = np.ones(b, bool)
    active = np.ones(b, bool)
    results: list[dict[str, Any] | None] = [None] * len(seeds)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(seeds), desc="episodes", unit="ep")
    while active.any():
        actions = agent.act(obs, done_mask)
        meter.before_step()
        obs, reward, terminated, truncated, outcome = sim.step(actions, active)
        meter.after_step(reward, active)

        finished = (terminated | truncated) & active
        reset_mask = np.zeros(b, bool)
        new_seeds = []
        for i in np.flatnonzero(finished):
            results[slot_seed_idx[i]] = meter.record(i, seeds[slot_seed_idx[i]], int(outcome[i]))
            if next_idx < len(seeds):
                slot_seed_idx[i] = next_idx
                new_seeds.append(seeds[next_idx])
                next_idx += 1
                reset_mask[i] = True
            else:
                active[i] = False
        if bar is not None and finished.any():
            bar.update(int(finished.sum()))
        if reset_mask.any():
            obs = sim.reset(mask=reset_mask, seeds=new_seeds)
        done_mask = reset_mask
    if bar is not None:
        bar.close()
    return results  # type: ignore[return-value]


def summarize_episodes(episodes: list[dict[str, Any]]) -> dict[str, float]:
    """Success / collision / timeout rates and the mean navigation time over successes (NaN if
    there is none) of :func:`run_episodes` results."""
    n = len(episodes)
    if n == 0:
        return {"success_rate": math.nan, "collision_rate": math.nan, "timeout_rate": math.nan, "nav_time": math.nan}
    outcomes = [e["outcome"] for e in episodes]
    nav = [e["nav_time"] for e in episodes if e["outcome"] == "success"]
    return {
        "success_rate": outcomes.count("success") / n,
        "collision_rate": outcomes.count("collision") / n,
        "timeout_rate": outcomes.count("timeout") / n,
        "nav_time": float(np.mean(nav)) if nav else math.nan,
    }


__all__ = ["EpisodePolicy", "TorchPolicyAdapter", "run_episodes", "summarize_episodes"]
