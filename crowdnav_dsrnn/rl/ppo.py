"""Recurrent PPO for DS-RNN and RNN+Attn crowd navigation (one file, cleanrl style).

Order: config dataclass -> env factory -> network -> rollout -> GAE -> update -> logging ->
checkpoint / resume -> ``train`` -> CLI (``main_train``).

Algorithm (cleanrl's ``ppo_atari_lstm.py`` with the reference code's settings, see
``TrainConfig``): ``num_envs`` envs x ``num_steps`` steps per rollout; the rollout's initial
hidden state is stored, and the update re-runs the network over the whole T-step sequence of
each minibatch of *whole envs* from that hidden state, so the recurrent state seen in the update
is the one seen in the rollout. Clipped surrogate, clipped value loss, advantages normalised
per minibatch, gradient norm clipping; approx KL ((ratio - 1) - log ratio), clip fraction and
explained variance are logged every update.

Time-limit bootstrap: a timeout is a truncation, not a terminal state. When an env is
truncated (and not terminated) its reward for that step gets ``gamma * V(final_obs)``, with the
value computed from the hidden state *before* the autoreset, then the step is treated as an
episode end as usual. Terminated episodes (success, collision) are not bootstrapped.

Seeds: training env i starts from seed 2000 + i and autoreset continues each env's own stream;
validation plays seeds 0..val_episodes-1; 1000..1999 (the test cases) are never used here.

Resume is exact: the checkpoint holds the whole env state (simulator arrays, human memory, the
current observation, running returns), the recurrent state and ``done`` flags at the update
boundary, the weights, the Adam state and every RNG state. A resumed run therefore produces the
same weights as an uninterrupted one. On resume, rows of ``progress.csv`` after the
checkpoint's update are dropped and TensorBoard events after it are purged, so the curve
continues without a gap or a repeated step. A run stopped with Ctrl-C (or SIGTERM) saves the
state of its last completed update first.
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import math
import os
import random
import signal
import sys
import threading
import time
import warnings
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from tqdm import tqdm

from crowdnav_dsrnn.argtypes import positive_int
from crowdnav_dsrnn.config import flatten, from_dict, load_config, replace_path, to_dict
from crowdnav_dsrnn.rl.checkpoint import (atomic_torch_save, check_resume_config, checkpoint_payload, load_checkpoint,
                                          save_update_checkpoints, trim_top)
from crowdnav_dsrnn.rl.networks import Hidden, NetworkConfig, Policy, build_network, with_velocity_columns
from crowdnav_dsrnn.rl.rollout import run_episodes, summarize_episodes
from crowdnav_dsrnn.seeds import TRAIN_SEED_BASE
from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.config import SimConfig, load_sim_config, with_fidelity, with_sensing
from crowdnav_dsrnn.sim.env import CrowdSimVectorEnv, MixedCrowdVectorEnv
from crowdnav_dsrnn.sim.replay import with_recorded_crowds


# ---------------------------------------------------------------------------------------------
# Config


@dataclass
class TrainConfig:
    """PPO training settings. Defaults are the paper's / reference code's (REFERENCE.md "PPO");
    ``config/train/*.yaml`` hold our tuned choices for a 2-core CPU."""

    experiment: str = "fov360"
    """Simulator config: an experiment name (``config/experiments/<name>.yaml``) or a YAML path."""
    sim: dict[str, Any] = field(default_factory=dict)
    """Overrides of the simulator config, nested (``{robot: {fov_deg: 90}}``) or dotted
    (``{"robot.fov_deg": 90}``)."""
    sensing: str | None = None
    """The sensing model trained with: ``perfect``, ``noisy`` (fitted to perception_node,
    ``config/sensing/d435_fitted.yaml``) or a YAML path; None keeps the experiment's. Applied
    before ``sim``; the resolved model is stored in the run's ``sim_config.yaml``."""
    fidelity: str | None = None
    """The reference code's behaviours trained with: ``reference`` (all), ``ours`` (none) or a
    comma-separated list of switches (:class:`~crowdnav_dsrnn.sim.config.FidelityConfig`); None
    keeps the experiment's. Applied after ``sensing``, before ``sim`` (so ``sim.fidelity.heading``
    still sets one switch); the resolved switches are stored with every checkpoint, and a model
    plays with the heading rule it was trained with."""
    network: NetworkConfig = field(default_factory=NetworkConfig)
    """The actor-critic network (kind "dsrnn" or "rnn_attn" and its sizes)."""
    replay_scenes: tuple[str, ...] = ()
    """Recorded crowds to train among as well (scene names or 4-column files,
    :mod:`crowdnav_dsrnn.sim.replay`), each with the experiment's robot, reward and sensing:
    ``replay_num_envs`` of the environments play them (split evenly, in this order), the others
    the experiment's own crowd (:class:`~crowdnav_dsrnn.sim.env.MixedCrowdVectorEnv`). Validation
    then plays ``val_episodes`` on the experiment and on every scene, pooled. Empty = the
    experiment only (every shipped model but the real-crowd one)."""
    replay_num_envs: int = 0
    """Environments among the recorded crowds of ``replay_scenes`` (a multiple of their number,
    below num_envs)."""
    total_steps: int = 10_000_000
    """Env steps to train for (rounded down to whole updates); may be raised on resume."""
    num_envs: int = 12
    """Parallel environments (the paper: 12)."""
    num_steps: int = 30
    """Steps per env per rollout (the paper: 30); also the BPTT length of the update."""
    num_minibatches: int = 2
    """Minibatches per epoch; each holds num_envs / num_minibatches whole envs."""
    update_epochs: int = 5
    """Passes over the rollout per update."""
    lr: float = 4e-5
    """Adam learning rate."""
    adam_eps: float = 1e-5
    """Adam epsilon."""
    anneal_lr: bool = False
    """Decay the learning rate linearly to 0 over total_steps (the reference keeps it constant)."""
    gamma: float = 0.99
    """Discount per step."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_coef: float = 0.2
    """PPO ratio clip (also the value clip range)."""
    clip_vloss: bool = True
    """Clip the value loss around the rollout's values (as the reference code)."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value loss coefficient."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""
    norm_adv: bool = True
    """Normalise advantages per minibatch (cleanrl; the reference normalises per update)."""
    seed: int = 1
    """Seeds torch (network init, action sampling), minibatch shuffling and python's random.
    The training envs always start from seeds 2000 + i."""
    torch_threads: int = 2
    """torch.set_num_threads for the run."""
    device: str = "cpu"
    """Torch device of the network ("cpu" or "cuda"); the simulator runs on the CPU."""
    checkpoint_every: int = 100
    """Write checkpoints/last.pt every this many updates (and after the last one)."""
    validate_every: int = 500
    """Validate every this many updates (0 = never); best.pt keeps the best validation success."""
    val_episodes: int = 100
    """Validation episodes, seeds 0..val_episodes-1, deterministic (mean) actions."""
    val_num_envs: int = 50
    """Environments stepped together during validation (speed only; results do not depend on it)."""
    keep_top_k: int = 5
    """Keep the weights of the ``keep_top_k`` best validated updates (by validation success, then
    collision) in ``checkpoints/top/``, so ``crowdnav export --revalidate N`` can pick among them
    on more episodes than one validation plays (0 = keep none; training is unaffected)."""
    log_every: int = 1
    """Write TensorBoard scalars and the progress-bar postfix every this many updates
    (progress.csv gets every update)."""
    run_dir: str | None = None
    """Output directory; default ``runs/<config-stem>-<YYYYmmdd-HHMMSS>``."""
    init_from: str | None = None
    """Warm start: initialise the network from this checkpoint or shipped model (same network
    config) before the first update; the optimizer starts fresh. Ignored on resume."""
    init_skip: tuple[str, ...] = ("actor_mean", "log_std")
    """Parameters whose names start with one of these keep their fresh initialisation in a warm
    start (default: the action head, whose meaning changes with the robot's kinematics)."""

    def __post_init__(self) -> None:
        if self.num_envs < 1 or self.num_steps < 1 or self.num_minibatches < 1 or self.update_epochs < 1:
            raise ValueError("num_envs, num_steps, num_minibatches and update_epochs must be >= 1")
        if self.num_envs % self.num_minibatches:
            raise ValueError(
                f"num_envs ({self.num_envs}) must be divisible by num_minibatches ({self.num_minibatches}): "
                "minibatches hold whole envs"
            )
        if self.checkpoint_every < 1 or self.log_every < 1 or self.validate_every < 0 or self.keep_top_k < 0:
            raise ValueError("checkpoint_every and log_every must be >= 1, validate_every and keep_top_k >= 0")
        if self.total_steps < self.num_envs * self.num_steps:
            raise ValueError(f"total_steps must be at least one update (num_envs x num_steps = "
                             f"{self.num_envs * self.num_steps}), got {self.total_steps}")
        if not (math.isfinite(self.lr) and self.lr > 0.0):
            raise ValueError(f"lr must be a positive number, got {self.lr}")
        self.replay_scenes = tuple(self.replay_scenes)
        if bool(self.replay_scenes) != (self.replay_num_envs > 0):
            raise ValueError("replay_scenes and replay_num_envs > 0 go together, got "
                             f"{list(self.replay_scenes)} and {self.replay_num_envs}")
        if self.replay_scenes and (self.replay_num_envs % len(self.replay_scenes)
                                   or self.replay_num_envs >= self.num_envs):
            raise ValueError(f"replay_num_envs ({self.replay_num_envs}) must be a multiple of the "
                             f"{len(self.replay_scenes)} replay scenes and below num_envs ({self.num_envs})")

    @property
    def batch_size(self) -> int:
        """Env steps per update."""
        return self.num_envs * self.num_steps

    @property
    def num_updates(self) -> int:
        """Updates of the whole run."""
        return self.total_steps // self.batch_size


RESUME_MUTABLE = ("total_steps", "checkpoint_every", "validate_every", "val_num_envs", "log_every",
                  "run_dir", "torch_threads", "device", "keep_top_k")
"""Fields that may differ between a run and its resume; all others must match the checkpoint."""


def load_train_config(path: str | os.PathLike | None = None, overrides: Sequence[str] = ()) -> TrainConfig:
    """Read a training YAML (or the defaults if ``path`` is None) and apply ``key.sub=value``
    overrides (values parsed with ``yaml.safe_load``; ``sim.*`` reaches the simulator config).

    Raises ValueError naming the file / override for unknown keys or ill-typed values, and for a
    simulator config (experiment, sensing, ``sim.*``) that does not load.
    """
    return load_config(TrainConfig, path, overrides, what="training config", check=sim_config_of)


def sim_config_of(cfg: TrainConfig) -> SimConfig:
    """The simulator config of a training config: the experiment with ``cfg.sensing``,
    ``cfg.fidelity`` and then ``cfg.sim`` applied."""
    sim_config = with_fidelity(with_sensing(load_sim_config(cfg.experiment), cfg.sensing), cfg.fidelity)
    for dotted, value in flatten(cfg.sim).items():
        sim_config = replace_path(sim_config, dotted, value)
    return sim_config


def default_run_dir(stem: str) -> Path:
    """``runs/<stem>-<YYYYmmdd-HHMMSS>`` (relative to the working directory)."""
    return Path("runs") / f"{Path(stem).stem}-{time.strftime('%Y%m%d-%H%M%S')}"


def run_training(train_fn, cfg, args, default_stem: str, command: str) -> int:
    """The command line's end of a training run (``crowdnav train`` and ``train-dvl``): the run
    directory from ``--run-dir`` / ``--resume`` / :func:`default_run_dir` of ``default_stem``, then
    ``train_fn(cfg, resume=, progress=)``; Ctrl-C or SIGTERM (the last completed update is saved by
    ``train_fn``) ends with how to go on, exit status 130."""
    if args.run_dir:
        cfg = dataclasses.replace(cfg, run_dir=args.run_dir)
    elif not args.resume and cfg.run_dir is None:
        cfg = dataclasses.replace(cfg, run_dir=str(default_run_dir(default_stem)))
    try:
        run_dir = train_fn(cfg, resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt as exc:
        target = args.resume or cfg.run_dir
        print(f"\ninterrupted ({exc or 'Ctrl-C'}): the last completed update is saved in {target}/checkpoints/"
              f"last.pt; continue with: {command} --resume {target}", file=sys.stderr)
        return 130
    print(f"run directory: {run_dir}")
    return 0


# ---------------------------------------------------------------------------------------------
# Env factory


def crowd_parts(cfg: TrainConfig, sim_config: SimConfig) -> list[SimConfig]:
    """The crowds a run trains and validates among: the experiment's, then each of
    ``cfg.replay_scenes`` with its robot (:func:`~crowdnav_dsrnn.sim.replay.with_recorded_crowds`)."""
    return with_recorded_crowds(sim_config, cfg.replay_scenes)


def make_env(cfg: TrainConfig, sim_config: SimConfig) -> CrowdSimVectorEnv | MixedCrowdVectorEnv:
    """The training vector env (same-step autoreset), reset with seeds 2000 + i: the
    experiment's, or with ``cfg.replay_scenes`` a mixed batch (the experiment's crowd in the
    first num_envs - replay_num_envs environments, then each scene's)."""
    if cfg.replay_scenes:
        parts = crowd_parts(cfg, sim_config)
        per_scene = cfg.replay_num_envs // len(cfg.replay_scenes)
        vec = MixedCrowdVectorEnv([(parts[0], cfg.num_envs - cfg.replay_num_envs)]
                                  + [(config, per_scene) for config in parts[1:]])
    else:
        vec = CrowdSimVectorEnv(sim_config, cfg.num_envs)
    vec.reset(seed=TRAIN_SEED_BASE)
    return vec


def env_state(vec: CrowdSimVectorEnv) -> dict[str, Any]:
    """The env's :meth:`~crowdnav_dsrnn.sim.env.CrowdSimVectorEnv.state_dict` as tensors, the
    checkpoint's format."""
    def to_torch(tree):
        return {k: to_torch(v) for k, v in tree.items()} if isinstance(tree, dict) else torch.from_numpy(tree)

    return to_torch(vec.state_dict())


def restore_env_state(vec: CrowdSimVectorEnv, saved: dict[str, Any]) -> None:
    """Inverse of :func:`env_state`."""
    def to_numpy(tree):
        return {k: to_numpy(v) for k, v in tree.items()} if isinstance(tree, dict) else tree.cpu().numpy()

    vec.load_state_dict(to_numpy(saved))


# ---------------------------------------------------------------------------------------------
# Network: build_network(cfg.network) from crowdnav_dsrnn.rl.networks; helpers for its inputs.


def obs_to_torch(obs: dict[str, np.ndarray], keys: Sequence[str], device: torch.device) -> dict[str, torch.Tensor]:
    """The network's keys of a numpy observation batch as float32 tensors."""
    return {k: torch.as_tensor(obs[k], dtype=torch.float32, device=device) for k in keys}


def clone_hidden(hidden: Hidden) -> Hidden:
    """A copy of a recurrent state (the rollout's initial hidden must not alias the running one)."""
    return {k: v.clone() for k, v in hidden.items()}


# ---------------------------------------------------------------------------------------------
# Rollout


@dataclass
class RolloutBuffer:
    """Preallocated (num_steps, num_envs, ...) storage of one rollout.

    ``dones[t] = 1`` means ``obs[t]`` starts a new episode; ``hidden0`` is the recurrent state
    before ``obs[0]``; ``rewards`` include the time-limit bootstrap.
    """

    obs: dict[str, torch.Tensor]
    actions: torch.Tensor
    logprobs: torch.Tensor
    rewards: torch.Tensor
    dones: torch.Tensor
    values: torch.Tensor
    hidden0: Hidden

    @classmethod
    def allocate(cls, policy: Policy, sample_obs: dict[str, np.ndarray], num_steps: int,
                 device: torch.device) -> "RolloutBuffer":
        num_envs, num_humans = sample_obs["spatial_edges"].shape[:2]
        ts = (num_steps, num_envs)
        obs = {k: torch.zeros(ts + sample_obs[k].shape[1:], device=device) for k in policy.obs_keys}
        return cls(obs, torch.zeros(ts + (policy.cfg.action_dim,), device=device), torch.zeros(ts, device=device),
                   torch.zeros(ts, device=device), torch.zeros(ts, device=device), torch.zeros(ts, device=device),
                   policy.initial_hidden(num_envs, num_humans, device))


@dataclass
class Timer:
    """Seconds spent per phase of one update (perf_counter sums)."""

    inference: float = 0.0
    env: float = 0.0
    update: float = 0.0


@torch.no_grad()
def collect_rollout(
    policy: Policy,
    vec: CrowdSimVectorEnv,
    buf: RolloutBuffer,
    next_obs: dict[str, np.ndarray],
    next_done: torch.Tensor,
    hidden: Hidden,
    gamma: float,
    timer: Timer,
) -> tuple[dict[str, np.ndarray], torch.Tensor, Hidden, list[tuple[int, float, float]]]:
    """Fill ``buf`` with one rollout; the recurrent state goes in and comes out as data.

    Returns the next observation, next done flags, hidden state and the finished episodes as
    (outcome code, return, duration s).
    """
    device = buf.rewards.device
    keys = policy.obs_keys
    finished: list[tuple[int, float, float]] = []
    buf.hidden0 = clone_hidden(hidden)
    for step in range(buf.rewards.shape[0]):
        t0 = time.perf_counter()
        obs_t = obs_to_torch(next_obs, keys, device)
        for k in keys:
            buf.obs[k][step] = obs_t[k]
        buf.dones[step] = next_done
        action, logprob, value, hidden = policy.act(obs_t, hidden, next_done)
        buf.actions[step], buf.logprobs[step], buf.values[step] = action, logprob, value
        actions_np = action.cpu().numpy()
        t1 = time.perf_counter()
        next_obs, reward, terminated, truncated, info = vec.step(actions_np)
        t2 = time.perf_counter()
        bootstrap = truncated & ~terminated
        if bootstrap.any():
            # The finished episode's value with its own hidden state (before the reset zeroes it).
            idx = np.flatnonzero(bootstrap)
            final_obs = obs_to_torch({k: info["final_obs"][k][idx] for k in keys}, keys, device)
            idx_t = torch.as_tensor(idx, device=device)
            final_hidden = {k: v[idx_t] for k, v in hidden.items()}
            final_value = policy(final_obs, final_hidden, torch.zeros(len(idx), device=device))[0]
            reward[idx] += gamma * final_value.cpu().numpy()
        done = terminated | truncated
        buf.rewards[step] = torch.as_tensor(reward, dtype=torch.float32, device=device)
        next_done = torch.as_tensor(done, dtype=torch.float32, device=device)
        for i in np.flatnonzero(done):
            finished.append((int(info["outcome"][i]), float(info["episode_return"][i]), float(info["episode_time"][i])))
        timer.inference += t1 - t0 + time.perf_counter() - t2
        timer.env += t2 - t1
    return next_obs, next_done, hidden, finished


# ---------------------------------------------------------------------------------------------
# GAE


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    next_value: torch.Tensor,
    next_done: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a (T, B) rollout.

    ``dones[t] = 1``: obs[t] starts a new episode, so step t-1 was the last of its episode;
    ``next_value`` / ``next_done`` (B,) belong to the observation after the rollout.
    Returns advantages (T, B) and returns = advantages + values.
    """
    num_steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    lastgaelam = torch.zeros_like(next_value)
    for t in reversed(range(num_steps)):
        if t == num_steps - 1:
            nextnonterminal, nextvalues = 1.0 - next_done, next_value
        else:
            nextnonterminal, nextvalues = 1.0 - dones[t + 1], values[t + 1]
        delta = rewards[t] + gamma * nextvalues * nextnonterminal - values[t]
        advantages[t] = lastgaelam = delta + gamma * gae_lambda * nextnonterminal * lastgaelam
    return advantages, advantages + values


# ---------------------------------------------------------------------------------------------
# Update


def ppo_update(
    policy: Policy,
    optimizer: torch.optim.Optimizer,
    buf: RolloutBuffer,
    advantages: torch.Tensor,
    returns: torch.Tensor,
    cfg: TrainConfig,
    rng: np.random.Generator,
) -> dict[str, float]:
    """``update_epochs`` passes of clipped PPO over minibatches of whole envs.

    Each minibatch re-runs the network over its envs' full T-step sequences from the stored
    initial hidden state. Returns losses, entropy, approx KL and clip fraction averaged over all
    minibatches, and the explained variance of the rollout's values.
    """
    num_envs = buf.rewards.shape[1]
    envs_per_mb = num_envs // cfg.num_minibatches
    env_inds = np.arange(num_envs)
    sums = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "approx_kl": 0.0, "clip_frac": 0.0}
    count = 0
    for _ in range(cfg.update_epochs):
        rng.shuffle(env_inds)
        for start in range(0, num_envs, envs_per_mb):
            mb = torch.as_tensor(env_inds[start:start + envs_per_mb], device=buf.rewards.device)
            newlogprob, entropy, newvalue = policy.evaluate_actions(
                {k: v[:, mb] for k, v in buf.obs.items()},
                {k: v[mb] for k, v in buf.hidden0.items()},
                buf.dones[:, mb],
                buf.actions[:, mb],
            )
            logratio = newlogprob - buf.logprobs[:, mb]
            ratio = logratio.exp()
            with torch.no_grad():
                approx_kl = ((ratio - 1) - logratio).mean()
                clip_frac = ((ratio - 1.0).abs() > cfg.clip_coef).float().mean()

            mb_adv = advantages[:, mb]
            if cfg.norm_adv:
                mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
            pg_loss = torch.max(
                -mb_adv * ratio, -mb_adv * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)
            ).mean()

            mb_ret = returns[:, mb]
            if cfg.clip_vloss:
                old_values = buf.values[:, mb]
                v_clipped = old_values + (newvalue - old_values).clamp(-cfg.clip_coef, cfg.clip_coef)
                v_loss = 0.5 * torch.max((newvalue - mb_ret) ** 2, (v_clipped - mb_ret) ** 2).mean()
            else:
                v_loss = 0.5 * ((newvalue - mb_ret) ** 2).mean()
            entropy_loss = entropy.mean()
            loss = pg_loss - cfg.ent_coef * entropy_loss + cfg.vf_coef * v_loss

            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.max_grad_norm)
            optimizer.step()

            for key, value in (("policy_loss", pg_loss), ("value_loss", v_loss), ("entropy", entropy_loss),
                               ("approx_kl", approx_kl), ("clip_frac", clip_frac)):
                sums[key] += float(value.detach())
            count += 1
    stats = {k: v / count for k, v in sums.items()}
    y_pred, y_true = buf.values.flatten(), returns.flatten()
    var_y = float(y_true.var())
    stats["explained_variance"] = math.nan if var_y == 0 else 1.0 - float((y_true - y_pred).var()) / var_y
    return stats


# ---------------------------------------------------------------------------------------------
# Logging


CSV_COLUMNS = (
    "global_step", "update", "episodes", "success_rate", "collision_rate", "timeout_rate", "mean_return",
    "mean_episode_time", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac",
    "explained_variance", "lr", "env_steps_per_s", "wall_time_s", "time_inference_s", "time_env_s",
    "time_update_s", "val_success_rate", "val_collision_rate", "val_timeout_rate", "val_nav_time",
)
"""progress.csv columns; rates and means over the last 100 finished training episodes; time_*
are the seconds of the update spent in network inference (rollout), env steps and the PPO
update (GAE + optimisation); val_* only on validation rows (empty otherwise)."""


def episode_stats(recent: deque) -> dict[str, float]:
    """Rates and means of the recent (outcome, return, time) episodes; NaN when there are none."""
    if not recent:
        return {k: math.nan for k in ("success_rate", "collision_rate", "timeout_rate", "mean_return",
                                      "mean_episode_time")}
    outcomes = np.array([e[0] for e in recent])
    return {
        "success_rate": float(np.mean(outcomes == K.SUCCESS)),
        "collision_rate": float(np.mean(outcomes == K.COLLISION)),
        "timeout_rate": float(np.mean(outcomes == K.TIMEOUT)),
        "mean_return": float(np.mean([e[1] for e in recent])),
        "mean_episode_time": float(np.mean([e[2] for e in recent])),
    }


def validate(policy: Policy, sim_config: SimConfig, cfg: TrainConfig) -> dict[str, float]:
    """Deterministic episodes on seeds 0..val_episodes-1: success / collision / timeout rates and
    the mean navigation time of the successes; with ``cfg.replay_scenes``, those seeds in the
    experiment and in every scene, pooled (a scene's cases of seeds 0..99 are other windows than
    its test cases, seeds 1000..)."""
    episodes = []
    for config in crowd_parts(cfg, sim_config):
        episodes += run_episodes(policy, config, range(cfg.val_episodes), num_envs=cfg.val_num_envs,
                                 deterministic=True)
    return summarize_episodes(episodes)


def _csv_value(value: Any) -> Any:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return value


def _truncate_csv(path: Path, last_update: int) -> None:
    """Keep the header and the complete rows up to ``last_update`` (atomically)."""
    if not path.is_file():
        return
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return
    col = rows[0].index("update")
    # A run killed mid-write can leave a short last row: drop it with the rows after the checkpoint.
    kept = [rows[0]] + [r for r in rows[1:] if len(r) == len(rows[0]) and int(r[col]) <= last_update]
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh).writerows(kept)
    os.replace(tmp, path)


def _summary_writer(run_dir: Path, purge_step: int | None):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as exc:  # tensorboard is optional for training
        warnings.warn(f"TensorBoard logging disabled ({exc})", stacklevel=2)
        return None
    return SummaryWriter(str(run_dir / "tb"), purge_step=purge_step)


def open_run_files(run_dir: Path, cfg: dict[str, Any], sim_config: SimConfig, command: str, last_update: int,
                   columns: Sequence[str]):
    """Write the run's resolved ``config.yaml`` and ``sim_config.yaml`` and open its
    ``progress.csv`` for appending, cut after ``last_update`` (``crowdnav train`` and
    ``crowdnav train-dvl``); returns (file, csv.DictWriter)."""
    _write_yaml(run_dir / "config.yaml", cfg,
                f"# Resolved training config of this run ({command} --config / --resume read it).\n")
    _write_yaml(run_dir / "sim_config.yaml", to_dict(sim_config), "# Simulator config this run trains on.\n")
    csv_path = run_dir / "progress.csv"
    # On resume, the rows after the checkpoint go; on a fresh start (a run killed before its first
    # checkpoint and started again in the same directory) every row goes.
    _truncate_csv(csv_path, last_update)
    new_csv = not csv_path.is_file() or csv_path.stat().st_size == 0
    csv_file = open(csv_path, "a", newline="", encoding="utf-8")
    writer = csv.DictWriter(csv_file, fieldnames=list(columns))
    if new_csv:
        writer.writeheader()
        csv_file.flush()
    return csv_file, writer


def _write_yaml(path: Path, data: dict[str, Any], header: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(header)
        yaml.safe_dump(data, fh, sort_keys=False)
    os.replace(tmp, path)


@dataclass
class Counters:
    """How far a run has got: logged every update and saved in every checkpoint."""

    global_step: int = 0
    """Env steps trained."""
    update: int = 0
    """Updates done."""
    episodes: int = 0
    """Training episodes finished."""
    best_val: float = -math.inf
    """Best validation success rate so far (``best.pt`` holds its weights)."""
    wall_time: float = 0.0
    """Seconds trained, over every session of the run."""
    recent: deque = field(default_factory=lambda: deque(maxlen=100))
    """(outcome code, return, duration s) of the last 100 finished training episodes."""


def progress_row(counters: Counters, stats: dict[str, float], val: dict[str, float] | None) -> dict[str, Any]:
    """One update's progress.csv row and TensorBoard scalars: the counters, the recent episodes'
    rates (:func:`episode_stats`), the update's ``stats`` and, on validation updates, ``val_*``."""
    row = {"global_step": counters.global_step, "update": counters.update, "episodes": counters.episodes,
           **episode_stats(counters.recent), **stats}
    if val is not None:
        row.update({f"val_{k}": v for k, v in val.items()})
    row["wall_time_s"] = counters.wall_time
    return row


class RunLog:
    """A run's record besides its checkpoints.

    ``config.yaml`` and ``sim_config.yaml`` are written on opening; then :meth:`write` adds a
    row per update to ``progress.csv``, TensorBoard scalars every ``log_every`` updates and on
    validation updates, and advances the progress bar. Opened at ``counters``, it drops the csv
    rows after ``counters.update`` and, when ``resumed``, purges the TensorBoard events after
    ``counters.global_step``, so a resumed curve has no gap and no repeated step.
    """

    def __init__(self, run_dir: Path, cfg: TrainConfig, sim_config: SimConfig, counters: Counters, *,
                 resumed: bool, progress: bool):
        self._csv_file, self._csv = open_run_files(run_dir, to_dict(cfg), sim_config, "crowdnav train",
                                                   counters.update, CSV_COLUMNS)
        self._tb = _summary_writer(run_dir, purge_step=counters.global_step + cfg.batch_size if resumed else None)
        total = cfg.num_updates * cfg.batch_size
        self._bar = tqdm(total=total, initial=min(counters.global_step, total), disable=not progress, unit="step",
                         dynamic_ncols=True, desc=run_dir.name)
        self._log_every, self._batch_size = cfg.log_every, cfg.batch_size

    def write(self, row: dict[str, Any]) -> None:
        """Record one update's :func:`progress_row`."""
        update, step = row["update"], row["global_step"]
        self._csv.writerow({k: _csv_value(row.get(k)) for k in CSV_COLUMNS})
        self._csv_file.flush()
        if self._tb is not None and (update % self._log_every == 0 or "val_success_rate" in row):
            for key, value in row.items():
                if key not in ("global_step", "update") and not (isinstance(value, float) and math.isnan(value)):
                    self._tb.add_scalar(f"{'val' if key.startswith('val_') else 'train'}/{key}", value, step)
        if update % self._log_every == 0 and not math.isnan(row["success_rate"]):
            self._bar.set_postfix(success=f"{row['success_rate']:.2f}", ret=f"{row['mean_return']:.1f}",
                                  refresh=False)
        self._bar.update(self._batch_size)

    def close(self) -> None:
        """Close the bar, progress.csv and the TensorBoard writer."""
        self._bar.close()
        self._csv_file.close()
        if self._tb is not None:
            self._tb.close()


# ---------------------------------------------------------------------------------------------
# Checkpoint and resume


def open_run(cfg: TrainConfig, resume: str | os.PathLike | None, device: torch.device | str,
             mutable: Sequence[str] = RESUME_MUTABLE) -> tuple[TrainConfig, Path, SimConfig, dict[str, Any] | None]:
    """The run directory (its ``checkpoints/`` made), the simulator config and, on resume, the
    checkpoint to continue from. ``cfg`` is a training config of ``crowdnav train`` or
    ``train-dvl`` (its ``experiment``, ``run_dir`` and simulator fields); ``mutable``: the fields a
    resume may change (the Deep V-Learning trainer passes its own).

    Returns
    -------
    cfg : ``cfg`` with ``run_dir`` set.
    run_dir : ``resume``, else ``cfg.run_dir`` or :func:`default_run_dir`.
    sim_config : on resume the checkpoint's (as trained, even if the YAML changed since), else
        :func:`sim_config_of` ``cfg``.
    saved : the loaded ``checkpoints/last.pt`` on resume, else None.

    Raises
    ------
    ValueError
        On resume: the checkpoint holds no training state, or ``cfg`` differs from its config in
        a field outside ``mutable``.
    FileExistsError
        Without resume: ``run_dir`` already holds a run.
    """
    saved = None
    if resume is not None:
        run_dir = Path(resume)
        last = run_dir / "checkpoints" / "last.pt"
        saved = load_checkpoint(last, device)
        if saved.get("kind") != "training" or "state" not in saved:
            raise ValueError(f"{last} holds no training state (an exported model cannot be resumed)")
        # Fields added since the run was saved take their defaults, which keep its behaviour.
        check_resume_config(to_dict(cfg), to_dict(from_dict(type(cfg), saved["config"])), tuple(mutable), last)
        sim_config = from_dict(SimConfig, saved["sim_config"])
    else:
        run_dir = Path(cfg.run_dir) if cfg.run_dir else default_run_dir(cfg.experiment)
        if (run_dir / "checkpoints" / "last.pt").exists():
            raise FileExistsError(f"{run_dir} already holds a run; resume it or choose another run_dir")
        sim_config = sim_config_of(cfg)
    (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    return dataclasses.replace(cfg, run_dir=str(run_dir)), run_dir, sim_config, saved


def warm_start(policy: Policy, source: str | os.PathLike, skip: Sequence[str], device: torch.device) -> list[str]:
    """Copy the weights of checkpoint or model ``source`` into ``policy``, except names starting
    with a prefix in ``skip``; returns the names copied. Shapes must match (same network config),
    except that a ``human_velocity`` network starts from one without it with zero weight on the
    velocity (:func:`~crowdnav_dsrnn.rl.networks.with_velocity_columns`)."""
    from crowdnav_dsrnn.paths import ModelNotFoundError, resolve_model

    try:
        path = resolve_model(str(source))
    except ModelNotFoundError as exc:
        raise ModelNotFoundError(f"init_from {source}: no such checkpoint ({' or '.join(map(str, exc.tried))}); give "
                                 "a checkpoint path or a file under models/ (`crowdnav export` writes one)",
                                 exc.tried) from None
    weights = dict(load_checkpoint(path, device)["model"])
    own = policy.state_dict()
    for k in own:
        if k in weights and own[k].shape != weights[k].shape:
            widened = with_velocity_columns(k, weights[k], policy.cfg)
            if widened is not None and widened.shape == own[k].shape:
                weights[k] = widened
    missing = sorted(set(own) - set(weights))
    mismatched = sorted(k for k in own if k in weights and own[k].shape != weights[k].shape)
    if missing or mismatched:
        raise ValueError(f"init_from {path}: not the same network (missing {missing[:3]}, "
                         f"different shapes {mismatched[:3]})")
    copied = [k for k in own if not any(k.startswith(prefix) for prefix in skip)]
    own.update({k: weights[k] for k in copied})
    policy.load_state_dict(own)
    return copied


def training_state(optimizer: torch.optim.Optimizer, vec: CrowdSimVectorEnv, rng: np.random.Generator,
                   device: torch.device, hidden: Hidden, next_done: torch.Tensor, counters: Counters) -> dict[str, Any]:
    """The checkpoint's ``state`` at an update boundary: optimizer, every RNG, the env, the
    rollout's carried hidden state and done flags, the counters (tensors copied, so it stays
    valid while training goes on). ``global_step`` and ``update`` go in the payload itself."""
    rng_state = {"torch": torch.get_rng_state(), "numpy": rng.bit_generator.state, "python": random.getstate(),
                 "cuda": torch.cuda.get_rng_state(device) if device.type == "cuda" else None}
    return {
        "optimizer": copy.deepcopy(optimizer.state_dict()), "rng": rng_state, "episodes": counters.episodes,
        "recent": [list(e) for e in counters.recent], "best_val_success": counters.best_val,
        "wall_time_s": counters.wall_time, "env": env_state(vec),
        "hidden": {k: v.detach().cpu().clone() for k, v in hidden.items()}, "next_done": next_done.cpu().clone(),
    }


def restore_training_state(saved: dict[str, Any], policy: Policy, optimizer: torch.optim.Optimizer,
                           vec: CrowdSimVectorEnv, rng: np.random.Generator,
                           device: torch.device) -> tuple[Hidden, torch.Tensor, Counters]:
    """Inverse of :func:`training_state` (and the weights) for a checkpoint ``saved``; returns
    the carried hidden state and done flags, and the counters."""
    st = saved["state"]
    policy.load_state_dict(saved["model"])
    optimizer.load_state_dict(st["optimizer"])
    torch.set_rng_state(st["rng"]["torch"].cpu())
    if device.type == "cuda" and st["rng"].get("cuda") is not None:
        torch.cuda.set_rng_state(st["rng"]["cuda"].cpu(), device)
    rng.bit_generator.state = st["rng"]["numpy"]
    random.setstate(st["rng"]["python"])
    restore_env_state(vec, st["env"])
    counters = Counters(global_step=int(saved["global_step"]), update=int(saved["update"]),
                        episodes=int(st["episodes"]), best_val=float(st["best_val_success"]),
                        wall_time=float(st["wall_time_s"]))
    counters.recent.extend(tuple(e) for e in st["recent"])
    return {k: v.to(device) for k, v in st["hidden"].items()}, st["next_done"].to(device), counters


# ---------------------------------------------------------------------------------------------
# Training loop


def train_iteration(policy: Policy, optimizer: torch.optim.Optimizer, vec: CrowdSimVectorEnv, buf: RolloutBuffer,
                    next_obs: dict[str, np.ndarray], next_done: torch.Tensor, hidden: Hidden, cfg: TrainConfig,
                    rng: np.random.Generator, update: int) -> tuple[dict[str, np.ndarray], torch.Tensor, Hidden,
                                                                    list[tuple[int, float, float]], dict[str, float]]:
    """Update number ``update`` (from 1): anneal the learning rate, roll out, GAE, PPO update.

    Returns
    -------
    next_obs, next_done, hidden : what the next rollout starts from.
    finished : the rollout's finished episodes as (outcome code, return, duration s).
    stats : :func:`ppo_update`'s statistics, the learning rate, env steps per second and the
        seconds spent in network inference, env steps and the update (``CSV_COLUMNS``).
    """
    t_start = time.perf_counter()
    timer = Timer()
    if cfg.anneal_lr:
        optimizer.param_groups[0]["lr"] = cfg.lr * (1.0 - (update - 1.0) / cfg.num_updates)
    next_obs, next_done, hidden, finished = collect_rollout(
        policy, vec, buf, next_obs, next_done, hidden, cfg.gamma, timer)

    t_update = time.perf_counter()
    with torch.no_grad():
        next_value = policy(obs_to_torch(next_obs, policy.obs_keys, buf.rewards.device), hidden, next_done)[0]
    advantages, returns = compute_gae(buf.rewards, buf.values, buf.dones, next_value, next_done,
                                      cfg.gamma, cfg.gae_lambda)
    stats = ppo_update(policy, optimizer, buf, advantages, returns, cfg, rng)
    t_end = time.perf_counter()
    timer.update = t_end - t_update
    stats.update({"lr": optimizer.param_groups[0]["lr"], "env_steps_per_s": cfg.batch_size / (t_end - t_start),
                  "time_inference_s": timer.inference, "time_env_s": timer.env, "time_update_s": timer.update})
    return next_obs, next_done, hidden, finished, stats


def train(cfg: TrainConfig, resume: str | os.PathLike | None = None, progress: bool = True) -> Path:
    """Train with PPO; returns the run directory.

    The run directory holds ``config.yaml`` (this config, resolved), ``sim_config.yaml`` (the
    simulator config trained on), ``progress.csv`` (one row per update, ``CSV_COLUMNS``),
    ``tb/`` (TensorBoard) and ``checkpoints/last.pt`` (+ ``best.pt``, best validation success,
    and ``top/``, the weights of the ``keep_top_k`` best validated updates with ``index.json``).

    Parameters
    ----------
    cfg : the training config. With ``resume``, every field but ``RESUME_MUTABLE`` must equal
        the checkpoint's (raise ``total_steps`` to train longer).
    resume : a run directory; training continues exactly from its ``checkpoints/last.pt``.
    progress : show a tqdm bar over env steps.

    Raises
    ------
    KeyboardInterrupt
        After saving the last completed update, when Ctrl-C or SIGTERM stopped the run.
    """
    device = torch.device(cfg.device)
    cfg, run_dir, sim_config, saved = open_run(cfg, resume, device)
    torch.set_num_threads(cfg.torch_threads)
    random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)

    vec = make_env(cfg, sim_config)
    policy = build_network(cfg.network).to(device)
    optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.lr, eps=cfg.adam_eps)
    hidden = policy.initial_hidden(cfg.num_envs, vec.observation["spatial_edges"].shape[1], device)
    next_done = torch.ones(cfg.num_envs, device=device)
    counters = Counters()
    if saved is not None:
        hidden, next_done, counters = restore_training_state(saved, policy, optimizer, vec, rng, device)
        trim_top(run_dir / "checkpoints" / "top", counters.global_step)
    elif cfg.init_from:
        warm_start(policy, cfg.init_from, cfg.init_skip, device)
    next_obs = vec.observation

    buf = RolloutBuffer.allocate(policy, next_obs, cfg.num_steps, device)
    config_dict = to_dict(cfg)
    log = RunLog(run_dir, cfg, sim_config, counters, resumed=saved is not None, progress=progress)
    session_start, wall_before = time.perf_counter(), counters.wall_time
    boundary, saved_update = None, counters.update
    restore_sigterm = _sigterm_as_keyboard_interrupt()
    try:
        for update in range(counters.update + 1, cfg.num_updates + 1):
            next_obs, next_done, hidden, finished, stats = train_iteration(
                policy, optimizer, vec, buf, next_obs, next_done, hidden, cfg, rng, update)
            counters.update, counters.global_step = update, counters.global_step + cfg.batch_size
            counters.episodes += len(finished)
            counters.recent.extend(finished)

            val = None
            if cfg.validate_every and update % cfg.validate_every == 0:
                val = validate(policy, sim_config, cfg)
            improved = val is not None and val["success_rate"] > counters.best_val
            if improved:
                counters.best_val = val["success_rate"]
            counters.wall_time = wall_before + time.perf_counter() - session_start
            log.write(progress_row(counters, stats, val))

            boundary = checkpoint_payload(
                policy, sim_config, config=config_dict, global_step=counters.global_step, update=update,
                state=training_state(optimizer, vec, rng, device, hidden, next_done, counters))
            due = update % cfg.checkpoint_every == 0 or update == cfg.num_updates
            save_update_checkpoints(run_dir / "checkpoints", boundary, last=due, best=improved, val=val,
                                    keep_top_k=cfg.keep_top_k)
            if due:
                saved_update = update
    except KeyboardInterrupt:
        # The last completed update is a consistent state: keep it so no work is lost.
        if boundary is not None and boundary["update"] > saved_update:
            atomic_torch_save(boundary, run_dir / "checkpoints" / "last.pt")
        raise
    finally:
        restore_sigterm()
        log.close()
    return run_dir


def _sigterm_as_keyboard_interrupt():
    """Treat SIGTERM like Ctrl-C during training (so the state is saved); returns the undo."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


# ---------------------------------------------------------------------------------------------
# Command line


def main_train(argv: Sequence[str] | None = None) -> int:
    """``crowdnav train --config config/train/fov360.yaml [--total-steps N] [--resume RUN_DIR]
    [--run-dir DIR] [--set key=value ...]``."""
    parser = argparse.ArgumentParser(prog="crowdnav train", description="Train DS-RNN / RNN+Attn with PPO.")
    parser.add_argument("--config", help="training YAML (config/train/*.yaml); default: the paper's "
                        "settings, or RUN_DIR/config.yaml with --resume")
    parser.add_argument("--total-steps", type=positive_int, help="env steps to train for (may be raised on resume)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its last checkpoint")
    parser.add_argument("--run-dir", help="output directory (default runs/<config-stem>-<YYYYmmdd-HHMMSS>)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config field, e.g. --set lr=1e-4 --set network.kind=rnn_attn "
                        "--set sim.robot.fov_deg=90 (repeatable)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.resume and args.run_dir:
        parser.error("--resume RUN_DIR already names the run directory; drop --run-dir")

    overrides = list(args.overrides)
    if args.total_steps is not None:
        overrides.append(f"total_steps={args.total_steps}")
    config_path = args.config
    if config_path is None and args.resume:
        config_path = str(Path(args.resume) / "config.yaml")
    cfg = load_train_config(config_path, overrides)
    return run_training(train, cfg, args, args.config or cfg.experiment, "crowdnav train")


__all__ = [
    "TrainConfig", "load_train_config", "sim_config_of", "make_env", "RolloutBuffer", "collect_rollout",
    "compute_gae", "ppo_update", "validate", "Counters", "progress_row", "RunLog", "open_run", "training_state",
    "restore_training_state", "train_iteration", "train", "main_train", "run_training", "CSV_COLUMNS",
]
