"""Deep V-Learning for the value-network baselines CADRL, OM-SARL and RGL (one file, cleanrl style).

Order: config dataclass -> env factory -> replay buffer -> demonstrations (imitation learning)
-> value update -> RL rollout -> validation -> checkpoint / resume -> ``train`` -> CLI.

The algorithm of their papers (vita-epfl/CrowdNav ``train.py``, ``explorer.py``, ``trainer.py``):

1. Imitation learning. ORCA drives ``il_episodes`` episodes; the states of the episodes that end
   in success or collision are stored with their discounted returns (Monte-Carlo values,
   :func:`~crowdnav_dsrnn.policies.value_planner.monte_carlo_values`), and the value network is
   fitted to them for ``il_epochs`` epochs (MSE).
2. Reinforcement learning. The planner (:class:`~crowdnav_dsrnn.policies.value_planner.ValuePlannerPolicy`)
   drives with epsilon-greedy exploration (epsilon linear from ``epsilon_start`` to ``epsilon_end``
   over ``epsilon_decay`` episodes); transitions go to a FIFO replay memory (which starts with the
   demonstrations); after each episode ``train_batches`` minibatches fit V(s) to the TD targets
   r + gamma_bar (1 - terminal) V_target(s') of a target network copied every
   ``target_update_interval`` episodes (targets computed at update time, as RGL's trainer does).
   RGL's state predictor is fitted on the same minibatches to the humans' next velocities.

The reward is the simulator's (the paper: the same reward as DS-RNN), the states are what the
robot observes, with human velocities estimated from consecutive observations
(:class:`~crowdnav_dsrnn.policies.value_planner.VelocityEstimator`).

Differences from the reference, for this 2-core CPU and our batched simulator:

- ``num_envs`` episodes are played together (CrowdNav plays one at a time); ``steps_per_iteration``
  steps of all of them make an iteration, after which ``train_batches`` x (episodes finished)
  minibatches are fitted, CrowdNav's ratio of updates to episodes.
- Every RL transition is stored, timeouts included (a truncation bootstraps with V_target(s'));
  CrowdNav stores only the episodes that end in success or collision.
- Seeds: training env i starts from seed 2000 + i (demonstrations, then RL, one stream per env);
  validation plays seeds 0..val_episodes-1.

Resume is exact at a phase boundary (after the demonstrations, after each IL epoch) and at an
RL iteration: the checkpoint holds the weights, the target network, the optimizer, the replay
memory, the environments, the velocity memory, every RNG and the counters. Ctrl-C or SIGTERM
stops at the next boundary and saves it (demonstrations are collected again from the start).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import lzma
import math
import os
import random
import signal
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import yaml
from tqdm import tqdm

from crowdnav_dsrnn.argtypes import positive_int
from crowdnav_dsrnn.config import load_config, to_dict
from crowdnav_dsrnn.policies import OrcaPolicy
from crowdnav_dsrnn.policies.value_planner import (HUMAN_FIELDS, ROBOT_FIELDS, JointState, PlannerConfig,
                                                   ValuePlannerPolicy, monte_carlo_values, observation_arrays,
                                                   step_discount, td_targets)
from crowdnav_dsrnn.rl.checkpoint import checkpoint_payload, save_update_checkpoints, trim_top
from crowdnav_dsrnn.rl.ppo import (_csv_value, env_state, episode_stats, open_run, open_run_files, restore_env_state,
                                   run_training, sim_config_of, warm_start)
from crowdnav_dsrnn.rl.rollout import run_episodes, summarize_episodes
from crowdnav_dsrnn.rl.value_networks import ValueNetwork, ValueNetworkConfig, build_value_network
from crowdnav_dsrnn.seeds import TRAIN_SEED_BASE
from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.config import SimConfig
from crowdnav_dsrnn.sim.env import CrowdSimVectorEnv


# ---------------------------------------------------------------------------------------------
# Config


@dataclass
class DVLConfig:
    """Deep V-Learning settings. Defaults are CrowdNav's ``train.config`` (CADRL, SARL); RGL's
    (``configs/icra_benchmark/config.py``) differ in the optimizer and a few counts, see
    ``config/train/rgl_*.yaml``."""

    experiment: str = "fov360"
    """Simulator config: an experiment name or a YAML path."""
    sim: dict[str, Any] = field(default_factory=dict)
    """Overrides of the simulator config, nested or dotted (as in ``crowdnav train``)."""
    sensing: str | None = None
    """The sensing model trained with (perfect, noisy or a YAML path); None keeps the experiment's."""
    fidelity: str | None = None
    """The reference code's behaviours trained with (``reference``, ``ours`` or a list of switches,
    as :class:`~crowdnav_dsrnn.rl.ppo.TrainConfig`'s); None keeps the experiment's."""
    network: ValueNetworkConfig = field(default_factory=ValueNetworkConfig)
    """The value network (kind cadrl, sarl, om_sarl or rgl, and its sizes)."""
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    """The planner of validation and of the shipped policy (gamma, action set, lookahead depth)."""
    rollout_depth: int = 1
    """Lookahead depth while collecting RL episodes (RGL trains with depth 1 and plans deeper at test)."""
    num_envs: int = 32
    """Episodes played together (ours; CrowdNav plays one)."""
    optimizer: Literal["sgd", "adam"] = "sgd"
    """CrowdNav: SGD with momentum 0.9; RGL: Adam."""
    batch_size: int = 100
    """Minibatch size (states)."""
    il_episodes: int = 3000
    """ORCA demonstration episodes (only those ending in success or collision are kept)."""
    il_epochs: int = 50
    """Epochs of value regression on the demonstrations."""
    il_lr: float = 0.001
    """Learning rate of imitation learning. CrowdNav: 0.01 with its rewards of +1 / -0.25; ours are
    +10 / -20 (the paper's eq. 1), so the MSE gradients are about ten times larger, and 0.01 diverged
    here (measured, SGD with momentum, CADRL and OM-SARL); 0.001 converges."""
    rl_episodes: int = 10000
    """Training episodes of the RL phase; may be raised on resume."""
    rl_lr: float = 0.0001
    """Learning rate of the RL phase (a fresh optimizer, as CrowdNav's ``set_learning_rate``).
    CrowdNav: 0.001; divided by ten for our reward scale, as ``il_lr``."""
    train_batches: int = 100
    """Minibatches fitted per finished training episode."""
    steps_per_iteration: int = 10
    """Env steps of every environment between two rounds of updates."""
    target_update_interval: int = 50
    """Copy the network to the target network every this many RL episodes."""
    capacity: int = 100_000
    """Replay memory size (transitions)."""
    epsilon_start: float = 0.5
    """Exploration at the first RL episode."""
    epsilon_end: float = 0.1
    """Exploration after ``epsilon_decay`` episodes."""
    epsilon_decay: int = 4000
    """RL episodes of the linear decay."""
    motion_coef: float = 1.0
    """RGL: weight of the state predictor's loss (a separate graph, so only its scale matters)."""
    validate_every: int = 1000
    """Validate every this many RL episodes (0 = never; also after IL and at the end)."""
    val_episodes: int = 100
    """Validation episodes, seeds 0..val_episodes-1, greedy actions."""
    val_num_envs: int = 50
    """Environments stepped together during validation (speed only)."""
    keep_top_k: int = 5
    """Keep the weights of the ``keep_top_k`` best validations in ``checkpoints/top/``."""
    checkpoint_every: int = 200
    """Write checkpoints/last.pt every this many RL episodes (and at every phase boundary)."""
    seed: int = 1
    """Seeds torch (initialisation), exploration, minibatches and python's random."""
    torch_threads: int = 1
    """torch.set_num_threads for the run."""
    run_dir: str | None = None
    """Output directory; default ``runs/<config-stem>-<YYYYmmdd-HHMMSS>``."""
    init_from: str | None = None
    """Warm start: the weights of this checkpoint or shipped model (same network config) instead of
    a fresh initialisation, before the demonstrations (il_episodes 0: straight to RL). Ignored on
    resume."""

    def __post_init__(self) -> None:
        counts = ("num_envs", "batch_size", "steps_per_iteration", "target_update_interval", "capacity",
                  "checkpoint_every", "val_episodes", "val_num_envs", "rollout_depth")
        bad = [name for name in counts if getattr(self, name) < 1]
        bad += [name for name in ("il_episodes", "il_epochs", "rl_episodes", "train_batches", "epsilon_decay",
                                  "validate_every", "keep_top_k") if getattr(self, name) < 0]
        if bad:
            raise ValueError(f"{', '.join(bad)} must be >= 1 (counts) or >= 0 (may be zero)")
        for name in ("il_lr", "rl_lr"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0.0):
                raise ValueError(f"{name} must be a positive number, got {getattr(self, name)}")
        if not 0.0 <= self.epsilon_end <= 1.0 or not 0.0 <= self.epsilon_start <= 1.0:
            raise ValueError("epsilon_start and epsilon_end must lie in [0, 1]")
        if self.optimizer not in ("sgd", "adam"):
            raise ValueError(f"optimizer must be 'sgd' or 'adam', got {self.optimizer!r}")

    def epsilon(self, episode: int) -> float:
        """Exploration rate at RL episode ``episode``."""
        if episode >= self.epsilon_decay:
            return self.epsilon_end
        return self.epsilon_start + (self.epsilon_end - self.epsilon_start) * episode / self.epsilon_decay


RESUME_MUTABLE = ("rl_episodes", "validate_every", "val_num_envs", "checkpoint_every", "keep_top_k", "run_dir",
                  "torch_threads")
"""Fields that may differ between a run and its resume."""


def load_dvl_config(path: str | os.PathLike | None = None, overrides: Sequence[str] = ()) -> DVLConfig:
    """A training YAML (or the defaults) with ``key.sub=value`` overrides, as ``crowdnav train``'s.

    Raises ValueError naming the file or override for unknown keys and ill-typed values, and for
    a simulator config that does not load.
    """
    return load_config(DVLConfig, path, overrides, what="training config", check=sim_config_of)


# ---------------------------------------------------------------------------------------------
# Env factory


def make_env(cfg: DVLConfig, sim_config: SimConfig) -> CrowdSimVectorEnv:
    """The training vector env (same-step autoreset), reset with seeds 2000 + i."""
    vec = CrowdSimVectorEnv(sim_config, cfg.num_envs)
    vec.reset(seed=TRAIN_SEED_BASE)
    return vec


def next_states(learner: ValuePlannerPolicy, obs: dict, done: np.ndarray, info: dict) -> tuple[np.ndarray, ...]:
    """The states s' after a step (robot, humans, mask arrays): the finished episodes' last
    observations where ``done``, the next observation elsewhere; velocities from the learner's
    estimator without updating it."""
    src = obs
    if done.any():
        src = {k: np.where(done.reshape((-1,) + (1,) * (v.ndim - 1)), info["final_obs"][k], v) for k, v in obs.items()}
    node = np.asarray(src["robot_node"], dtype=np.float64)
    pos = node[:, None, 0:2] + np.asarray(src["spatial_edges"], dtype=np.float64)
    vel = learner.estimator.estimate(pos, np.asarray(src["spatial_mask"]) > 0.5, None)
    return observation_arrays(src, vel)


# ---------------------------------------------------------------------------------------------
# Replay memory


class ReplayBuffer:
    """FIFO memory of transitions (s, r, terminal, s') and, for demonstrations, the Monte-Carlo
    value of s (NaN for RL transitions). Preallocated numpy arrays of ``capacity`` rows."""

    KEYS = ("robot", "humans", "mask", "reward", "terminal", "next_robot", "next_humans", "next_mask", "mc_value")

    def __init__(self, capacity: int, num_humans: int):
        c, n = capacity, num_humans
        self.capacity = capacity
        self.data = {
            "robot": np.zeros((c, len(ROBOT_FIELDS)), np.float32), "humans": np.zeros((c, n, len(HUMAN_FIELDS)), np.float32),
            "mask": np.zeros((c, n), bool), "reward": np.zeros(c, np.float32), "terminal": np.zeros(c, bool),
            "next_robot": np.zeros((c, len(ROBOT_FIELDS)), np.float32),
            "next_humans": np.zeros((c, n, len(HUMAN_FIELDS)), np.float32), "next_mask": np.zeros((c, n), bool),
            "mc_value": np.full(c, np.nan, np.float32),
        }
        self.pos = 0
        self.size = 0

    def push(self, **rows: np.ndarray) -> None:
        """Append rows (every key of :data:`KEYS` but ``mc_value`` required, same length)."""
        count = len(rows["reward"])
        rows.setdefault("mc_value", np.full(count, np.nan))
        idx = (self.pos + np.arange(count)) % self.capacity
        for key in self.KEYS:
            self.data[key][idx] = rows[key]
        self.pos = int((self.pos + count) % self.capacity)
        self.size = int(min(self.size + count, self.capacity))

    def batch(self, idx: np.ndarray) -> dict[str, Any]:
        """Rows ``idx`` as tensors: ``state`` and ``next_state`` (:class:`JointState`), ``reward``,
        ``terminal``, ``mc_value``."""
        d = {k: v[idx] for k, v in self.data.items()}
        return {"state": JointState.from_numpy(d["robot"], d["humans"], d["mask"]),
                "next_state": JointState.from_numpy(d["next_robot"], d["next_humans"], d["next_mask"]),
                "reward": torch.from_numpy(d["reward"]), "terminal": torch.from_numpy(d["terminal"]),
                "mc_value": torch.from_numpy(d["mc_value"])}

    STATE_KEYS = (("robot", "humans", "mask"), ("next_robot", "next_humans", "next_mask"))

    def state_dict(self) -> dict[str, Any]:
        """The filled rows, lossless and compact enough to commit a run's resume state: a state
        and the next state of the transition before it are the same row, so the joint states (s and
        s') are stored once each, with an index per transition, and every array is lzma-compressed
        (preset 1). About 30 % of the raw arrays' size: 6.5 MB instead of 22.3 MB for the 79k rows of
        the RGL FoV 180 deg demonstrations, ~1 s to write."""
        n = self.size
        parts = [np.concatenate([self.data[k][:n].reshape(n, self.data[k][0].size).view(np.uint8) for k in keys],
                                axis=1) for keys in self.STATE_KEYS]
        rows = np.ascontiguousarray(np.concatenate(parts))
        unique, index = np.unique(rows.view(np.dtype((np.void, rows.shape[1]))).ravel(), return_inverse=True)
        unique = unique.view(np.uint8).reshape(len(unique), rows.shape[1])
        arrays: dict[str, np.ndarray] = {"index": index.astype(np.int32)}
        offset = 0
        for key in self.STATE_KEYS[0]:  # split back into fields: they compress better one by one
            width = self.data[key][0].nbytes
            arrays[key] = np.ascontiguousarray(unique[:, offset:offset + width]).view(self.data[key].dtype)
            offset += width
        for key in ("reward", "terminal", "mc_value"):
            arrays[key] = self.data[key][:n]
        return {"pos": self.pos, "size": n, "format": "unique-lzma",
                "arrays": {k: (lzma.compress(np.ascontiguousarray(a).tobytes(), preset=1), str(a.dtype), a.shape)
                           for k, a in arrays.items()}}

    def load_state_dict(self, saved: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` (or the plain per-key tensors of checkpoints written before it)."""
        self.pos, n = int(saved["pos"]), int(saved["size"])
        self.size = n
        if "data" in saved:
            for k, v in saved["data"].items():
                self.data[k][:n] = v.numpy()
            return
        arrays = {k: np.frombuffer(lzma.decompress(raw), dtype=dtype).reshape(shape)
                  for k, (raw, dtype, shape) in saved["arrays"].items()}
        index = arrays.pop("index")
        for half, keys in enumerate(self.STATE_KEYS):
            rows = index[half * n:(half + 1) * n]
            for key, field_name in zip(keys, self.STATE_KEYS[0]):
                self.data[key][:n] = arrays[field_name][rows].reshape(self.data[key][:n].shape)
        for key in ("reward", "terminal", "mc_value"):
            self.data[key][:n] = arrays[key]


# ---------------------------------------------------------------------------------------------
# Demonstrations


def collect_demonstrations(cfg: DVLConfig, vec: CrowdSimVectorEnv, learner: ValuePlannerPolicy,
                           buffer: ReplayBuffer, discount: float, progress: bool) -> dict[str, float]:
    """ORCA drives ``cfg.il_episodes`` episodes in ``vec``; successes and collisions go to ``buffer``
    with their Monte-Carlo values. Returns the demonstrations' outcome rates and transition count."""
    orca = OrcaPolicy.from_sim_config(vec.config)
    obs = vec.sim.observation
    done = np.ones(vec.num_envs, bool)
    learner.reset(vec.num_envs)
    episodes: list[list[tuple]] = [[] for _ in range(vec.num_envs)]
    outcomes: list[int] = []
    bar = tqdm(total=cfg.il_episodes, disable=not progress, unit="ep", desc="ORCA demonstrations", dynamic_ncols=True)
    while len(outcomes) < cfg.il_episodes:
        state = learner.observe(obs, done)
        actions = orca.act(obs)
        obs, reward, terminated, truncated, info = vec.step(actions)
        done = terminated | truncated
        nxt = next_states(learner, obs, done, info)
        robot, humans, mask = state.numpy()
        for i in range(vec.num_envs):
            episodes[i].append((robot[i], humans[i], mask[i], reward[i], terminated[i], nxt[0][i], nxt[1][i], nxt[2][i]))
        for i in np.flatnonzero(done):
            outcome = int(info["outcome"][i])
            if len(outcomes) < cfg.il_episodes:
                outcomes.append(outcome)
                bar.update(1)
                if outcome in (K.SUCCESS, K.COLLISION):
                    cols = list(zip(*episodes[i]))
                    rewards = np.array(cols[3])
                    buffer.push(robot=np.stack(cols[0]), humans=np.stack(cols[1]), mask=np.stack(cols[2]),
                                reward=rewards, terminal=np.array(cols[4]), next_robot=np.stack(cols[5]),
                                next_humans=np.stack(cols[6]), next_mask=np.stack(cols[7]),
                                mc_value=monte_carlo_values(rewards, discount))
            episodes[i] = []
    bar.close()
    codes = np.array(outcomes)
    return {"success_rate": float(np.mean(codes == K.SUCCESS)), "collision_rate": float(np.mean(codes == K.COLLISION)),
            "timeout_rate": float(np.mean(codes == K.TIMEOUT)), "transitions": buffer.size}


# ---------------------------------------------------------------------------------------------
# Value update


def make_optimizer(cfg: DVLConfig, net: ValueNetwork, lr: float) -> torch.optim.Optimizer:
    if cfg.optimizer == "adam":
        return torch.optim.Adam(net.parameters(), lr=lr)
    return torch.optim.SGD(net.parameters(), lr=lr, momentum=0.9)


def value_step(net: ValueNetwork, optimizer: torch.optim.Optimizer, batch: dict[str, Any], target: torch.Tensor,
               motion_coef: float) -> tuple[float, float]:
    """One gradient step of MSE(V(s), target) (+ RGL's state-predictor loss); returns both losses."""
    value_loss = torch.nn.functional.mse_loss(net(batch["state"]), target)
    loss, motion = value_loss, math.nan
    if net.predicts_motion:
        nxt = batch["next_state"]
        motion_loss = net.motion_loss(batch["state"], nxt.humans[..., 2:4], batch["state"].mask & nxt.mask)
        loss = loss + motion_coef * motion_loss
        motion = float(motion_loss.detach())
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return float(value_loss.detach()), motion


def imitation_epoch(net: ValueNetwork, optimizer: torch.optim.Optimizer, buffer: ReplayBuffer, cfg: DVLConfig,
                    rng: np.random.Generator) -> tuple[float, float]:
    """One epoch of value regression on the buffer's demonstrations; mean losses."""
    idx = np.flatnonzero(~np.isnan(buffer.data["mc_value"][:buffer.size]))
    rng.shuffle(idx)
    losses = []
    for start in range(0, len(idx), cfg.batch_size):
        batch = buffer.batch(idx[start:start + cfg.batch_size])
        losses.append(value_step(net, optimizer, batch, batch["mc_value"], cfg.motion_coef))
    return _mean_losses(losses)


def _mean_losses(losses: list[tuple[float, float]]) -> tuple[float, float]:
    """Mean value loss and mean motion loss (NaN where there is none) of (value, motion) pairs."""
    if not losses:
        return math.nan, math.nan
    arr = np.array(losses)
    motion = arr[:, 1][~np.isnan(arr[:, 1])]
    return float(arr[:, 0].mean()), float(motion.mean()) if len(motion) else math.nan


def rl_updates(net: ValueNetwork, target_net: ValueNetwork, optimizer: torch.optim.Optimizer, buffer: ReplayBuffer,
               cfg: DVLConfig, count: int, discount: float, rng: np.random.Generator) -> tuple[float, float]:
    """``count`` minibatches of TD regression against the target network; mean losses."""
    losses = []
    for _ in range(count):
        batch = buffer.batch(rng.integers(0, buffer.size, size=min(cfg.batch_size, buffer.size)))
        with torch.no_grad():
            target = td_targets(batch["reward"], batch["terminal"], target_net(batch["next_state"]), discount)
        losses.append(value_step(net, optimizer, batch, target, cfg.motion_coef))
    return _mean_losses(losses)


# ---------------------------------------------------------------------------------------------
# RL rollout


def rl_iteration(cfg: DVLConfig, vec: CrowdSimVectorEnv, learner: ValuePlannerPolicy, buffer: ReplayBuffer,
                 obs: dict, done: np.ndarray, episode: int) -> tuple[dict, np.ndarray, list[tuple[int, float, float]]]:
    """``cfg.steps_per_iteration`` epsilon-greedy steps of every env; transitions go to ``buffer``.
    Returns the next observation and done flags and the finished episodes (outcome, return, time)."""
    finished: list[tuple[int, float, float]] = []
    for _ in range(cfg.steps_per_iteration):
        learner.epsilon = cfg.epsilon(episode + len(finished))
        state = learner.observe(obs, done)
        index = learner.choose(state)
        obs, reward, terminated, truncated, info = vec.step(learner.planner.actions[index])
        done = terminated | truncated
        nxt = next_states(learner, obs, done, info)
        robot, humans, mask = state.numpy()
        buffer.push(robot=robot, humans=humans, mask=mask, reward=reward, terminal=terminated, next_robot=nxt[0],
                    next_humans=nxt[1], next_mask=nxt[2])
        for i in np.flatnonzero(done):
            finished.append((int(info["outcome"][i]), float(info["episode_return"][i]), float(info["episode_time"][i])))
    return obs, done, finished


# ---------------------------------------------------------------------------------------------
# Validation


def validate(net: ValueNetwork, sim_config: SimConfig, cfg: DVLConfig) -> dict[str, float]:
    """Greedy planner episodes on seeds 0..val_episodes-1: rates, navigation time and mean return."""
    net.eval()
    episodes = run_episodes(ValuePlannerPolicy(net, sim_config, cfg.planner), sim_config, range(cfg.val_episodes),
                            num_envs=cfg.val_num_envs)
    net.train()
    return {**summarize_episodes(episodes), "mean_return": float(np.mean([e["return"] for e in episodes]))}


# ---------------------------------------------------------------------------------------------
# Logging, checkpoint and resume


CSV_COLUMNS = (
    "global_step", "update", "phase", "episodes", "epsilon", "grad_steps", "value_loss", "motion_loss",
    "success_rate", "collision_rate", "timeout_rate", "mean_return", "mean_episode_time", "env_steps_per_s", "wall_time_s",
    "val_success_rate", "val_collision_rate", "val_timeout_rate", "val_nav_time", "val_mean_return",
)
"""progress.csv columns: one row per IL epoch (phase "il") and per RL iteration (phase "rl");
``update`` numbers the rows; rates over the last 100 finished training episodes; val_* on
validation rows."""


@dataclass
class Progress:
    """The counters of a run (all in the checkpoint)."""

    phase: str = "demos"
    """"demos" (collecting), "il" (fitting the demonstrations), "rl" or "done"."""
    il_epoch: int = 0
    episodes: int = 0
    """Finished RL episodes."""
    env_steps: int = 0
    grad_steps: int = 0
    update: int = 0
    """Rows of progress.csv written."""
    update_credit: float = 0.0
    """Minibatches owed to finished episodes and not fitted yet."""
    best_val: float = -math.inf
    wall_time: float = 0.0


def _payload(net, target_net, optimizer, sim_config, cfg, prog: Progress, buffer, vec, learner, rng, recent, done):
    state = {
        "done": torch.from_numpy(done.copy()),
        "progress": dataclasses.asdict(prog), "optimizer": copy.deepcopy(optimizer.state_dict()),
        "target": {k: v.detach().clone() for k, v in target_net.state_dict().items()} if target_net else None,
        "buffer": buffer.state_dict(), "env": env_state(vec),
        "estimator": {k: torch.from_numpy(v) for k, v in learner.estimator.state_dict().items()},
        "rng": {"torch": torch.get_rng_state(), "numpy": rng.bit_generator.state, "python": random.getstate(),
                "explore": learner.rng.bit_generator.state},
        "recent": [list(e) for e in recent],
    }
    return checkpoint_payload(net, sim_config, config=to_dict(cfg), global_step=prog.env_steps, update=prog.update,
                              state=state)


class _StopFlag:
    """Ctrl-C / SIGTERM ask the loop to stop at its next boundary (where the state is consistent)."""

    def __init__(self):
        self.requested = False
        self._previous: dict[int, Any] = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.requested:  # a second Ctrl-C stops at once
            raise KeyboardInterrupt(f"signal {signum}")
        self.requested = True

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        return False


# ---------------------------------------------------------------------------------------------
# Training loop


def train(cfg: DVLConfig, resume: str | os.PathLike | None = None, progress: bool = True) -> Path:
    """Imitation learning then RL; returns the run directory.

    The run directory holds ``config.yaml``, ``sim_config.yaml``, ``progress.csv``
    (:data:`CSV_COLUMNS`), ``demonstrations.yaml`` (ORCA's outcome rates) and
    ``checkpoints/last.pt`` (+ ``best.pt``, best validation success, and ``top/``).

    Raises
    ------
    KeyboardInterrupt
        After saving the state, when Ctrl-C or SIGTERM stopped the run (resume continues it).
    """
    cfg, run_dir, sim_config, saved = open_run(cfg, resume, "cpu", RESUME_MUTABLE)

    torch.set_num_threads(cfg.torch_threads)
    random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    vec = make_env(cfg, sim_config)
    net = build_value_network(cfg.network)
    learner = ValuePlannerPolicy(net, sim_config, dataclasses.replace(cfg.planner, depth=cfg.rollout_depth),
                                 rng=np.random.default_rng(cfg.seed + 1))
    discount = step_discount(cfg.planner, sim_config)
    buffer = ReplayBuffer(cfg.capacity, sim_config.humans.max_humans)
    prog = Progress()
    recent: deque = deque(maxlen=100)
    target_net = None
    optimizer = make_optimizer(cfg, net, cfg.il_lr)
    obs, done = vec.sim.observation, np.ones(cfg.num_envs, bool)

    if saved is None and cfg.init_from:
        warm_start(net, cfg.init_from, (), torch.device("cpu"))
    if saved is not None:
        st = saved["state"]
        prog = Progress(**st["progress"])
        net.load_state_dict(saved["model"])
        if st["target"] is not None:  # the RL phase has begun: its optimizer and target network
            optimizer = make_optimizer(cfg, net, cfg.rl_lr)
            target_net = copy.deepcopy(net)
            target_net.load_state_dict(st["target"])
        optimizer.load_state_dict(st["optimizer"])
        buffer.load_state_dict(st["buffer"])
        restore_env_state(vec, st["env"])
        learner.estimator.load_state_dict({k: v.numpy() for k, v in st["estimator"].items()})
        torch.set_rng_state(st["rng"]["torch"])
        rng.bit_generator.state = st["rng"]["numpy"]
        learner.rng.bit_generator.state = st["rng"]["explore"]
        random.setstate(st["rng"]["python"])
        recent.extend(tuple(e) for e in st["recent"])
        obs, done = vec.sim.observation, st["done"].numpy().copy()
        trim_top(run_dir / "checkpoints" / "top", prog.env_steps)

    csv_file, writer = open_run_files(run_dir, to_dict(cfg), sim_config, "crowdnav train-dvl", prog.update,
                                      CSV_COLUMNS)
    session_start, wall_before = time.perf_counter(), prog.wall_time

    def save(kind_best: bool = False, val: dict | None = None) -> None:
        prog.wall_time = wall_before + time.perf_counter() - session_start
        payload = _payload(net, target_net, optimizer, sim_config, cfg, prog, buffer, vec, learner, rng, recent, done)
        save_update_checkpoints(run_dir / "checkpoints", payload, last=True, best=kind_best, val=val,
                                keep_top_k=cfg.keep_top_k)

    def log(row: dict[str, Any], val: dict | None = None) -> bool:
        prog.update += 1
        improved = False
        if val is not None:
            row.update({f"val_{k}": v for k, v in val.items()})
            if val["success_rate"] > prog.best_val:
                prog.best_val, improved = val["success_rate"], True
        row.update({"global_step": prog.env_steps, "update": prog.update, "episodes": prog.episodes,
                    "grad_steps": prog.grad_steps,
                    "wall_time_s": wall_before + time.perf_counter() - session_start})
        writer.writerow({k: _csv_value(row.get(k)) for k in CSV_COLUMNS})
        csv_file.flush()
        return improved

    try:
        with _StopFlag() as stop:
            if prog.phase == "demos" and cfg.il_episodes:
                demo = collect_demonstrations(cfg, vec, learner, buffer, discount, progress)
                (run_dir / "demonstrations.yaml").write_text(yaml.safe_dump(demo), encoding="utf-8")
                obs, done = vec.sim.observation, np.ones(cfg.num_envs, bool)
            if prog.phase == "demos":
                prog.phase = "il" if cfg.il_epochs > 0 and buffer.size else "rl"
                save()
            if prog.phase == "il":
                for epoch in tqdm(range(prog.il_epoch, cfg.il_epochs), initial=prog.il_epoch, total=cfg.il_epochs,
                                  disable=not progress, unit="epoch", desc="imitation learning", dynamic_ncols=True):
                    v_loss, m_loss = imitation_epoch(net, optimizer, buffer, cfg, rng)
                    prog.il_epoch = epoch + 1
                    last = prog.il_epoch == cfg.il_epochs
                    val = validate(net, sim_config, cfg) if last else None
                    improved = log({"phase": "il", "value_loss": v_loss, "motion_loss": m_loss}, val)
                    save(improved, val)
                    if stop.requested and not last:
                        raise KeyboardInterrupt("stop requested")
            if target_net is None:
                prog.phase = "rl"
                optimizer = make_optimizer(cfg, net, cfg.rl_lr)
                target_net = copy.deepcopy(net)
                save()
            bar = tqdm(total=cfg.rl_episodes, initial=min(prog.episodes, cfg.rl_episodes), disable=not progress,
                       unit="ep", desc=run_dir.name, dynamic_ncols=True)
            while prog.episodes < cfg.rl_episodes and not stop.requested:
                t0 = time.perf_counter()
                net.eval()
                obs, done, finished = rl_iteration(cfg, vec, learner, buffer, obs, done, prog.episodes)
                net.train()
                before = prog.episodes
                prog.episodes += len(finished)
                prog.env_steps += cfg.steps_per_iteration * cfg.num_envs
                recent.extend(finished)
                prog.update_credit += cfg.train_batches * len(finished)
                count = int(prog.update_credit)
                prog.update_credit -= count
                v_loss, m_loss = rl_updates(net, target_net, optimizer, buffer, cfg, count, discount, rng)
                prog.grad_steps += count
                if prog.episodes // cfg.target_update_interval > before // cfg.target_update_interval:
                    target_net.load_state_dict(net.state_dict())
                end = prog.episodes >= cfg.rl_episodes
                val = None
                if end or (cfg.validate_every and prog.episodes // cfg.validate_every > before // cfg.validate_every):
                    val = validate(net, sim_config, cfg)
                row = {"phase": "rl", "epsilon": learner.epsilon, "value_loss": v_loss, "motion_loss": m_loss,
                       **episode_stats(recent),
                       "env_steps_per_s": cfg.steps_per_iteration * cfg.num_envs / (time.perf_counter() - t0)}
                improved = log(row, val)
                bar.update(prog.episodes - before)
                if recent:
                    bar.set_postfix(success=f"{row['success_rate']:.2f}", eps=f"{learner.epsilon:.2f}", refresh=False)
                if end:
                    prog.phase = "done"
                if (end or val is not None or stop.requested
                        or prog.episodes // cfg.checkpoint_every > before // cfg.checkpoint_every):
                    save(improved, val)
            bar.close()
            if stop.requested and prog.phase != "done":
                raise KeyboardInterrupt("stop requested")
    finally:
        csv_file.close()
    return run_dir


# ---------------------------------------------------------------------------------------------
# Command line


def main_train_dvl(argv: Sequence[str] | None = None) -> int:
    """``crowdnav train-dvl --config config/train/cadrl_fov360.yaml [--rl-episodes N]
    [--resume RUN_DIR] [--run-dir DIR] [--set key=value ...]``."""
    parser = argparse.ArgumentParser(prog="crowdnav train-dvl",
                                     description="Train CADRL / OM-SARL / RGL value networks (Deep V-Learning: "
                                     "imitation learning from ORCA, then RL).")
    parser.add_argument("--config", help="training YAML (config/train/{cadrl,om_sarl,rgl}_*.yaml); default: "
                        "CrowdNav's settings, or RUN_DIR/config.yaml with --resume")
    parser.add_argument("--rl-episodes", type=positive_int, help="RL episodes to train for (may be raised on resume)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its last checkpoint")
    parser.add_argument("--run-dir", help="output directory (default runs/<config-stem>-<YYYYmmdd-HHMMSS>)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config field, e.g. --set network.kind=rgl --set experiment=fov90 (repeatable)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    if args.resume and args.run_dir:
        parser.error("--resume RUN_DIR already names the run directory; drop --run-dir")
    overrides = list(args.overrides)
    if args.rl_episodes is not None:
        overrides.append(f"rl_episodes={args.rl_episodes}")
    config_path = args.config or (str(Path(args.resume) / "config.yaml") if args.resume else None)
    cfg = load_dvl_config(config_path, overrides)
    return run_training(train, cfg, args, args.config or cfg.network.kind, "crowdnav train-dvl")


__all__ = ["DVLConfig", "load_dvl_config", "make_env", "ReplayBuffer", "collect_demonstrations", "imitation_epoch",
           "rl_updates", "rl_iteration", "validate", "train", "main_train_dvl", "CSV_COLUMNS"]
