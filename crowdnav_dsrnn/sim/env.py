"""Gymnasium APIs of CrowdSim: one environment, and a batched vector environment for training."""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import SimConfig, load_sim_config


def observation_space(config: SimConfig) -> spaces.Dict:
    """The observation space of one environment (keys of :mod:`crowdnav_dsrnn.sim.observation`)."""
    n = config.humans.max_humans
    f32 = np.float32
    inf = np.inf
    return spaces.Dict({
        "robot_node": spaces.Box(-inf, inf, (7,), f32),
        "temporal_edges": spaces.Box(-inf, inf, (2,), f32),
        "spatial_edges": spaces.Box(-inf, inf, (n, 2), f32),
        "spatial_mask": spaces.Box(0.0, 1.0, (n,), f32),
        "visible": spaces.Box(0.0, 1.0, (n,), f32),
        "num_humans": spaces.Box(0, n, (1,), np.int64),
        "human_velocities": spaces.Box(-inf, inf, (n, 2), f32),
        "human_radii": spaces.Box(0.0, inf, (n,), f32),
        "slot_reset": spaces.Box(0.0, 1.0, (n,), f32),
    })


def action_space(config: SimConfig) -> spaces.Box:
    """Holonomic: desired [vx, vy] (norm clipped to v_pref by the env). Unicycle: [dv, dtheta].
    Diff-drive: normalised [v, omega] in [-1, 1] (mapped into the limits, then acceleration-limited
    by the env: :func:`~crowdnav_dsrnn.sim.kernels.diff_drive_command`)."""
    r = config.robot
    if r.kinematics == "holonomic":
        return spaces.Box(-r.v_pref, r.v_pref, (2,), np.float32)
    if r.kinematics == "diff_drive":
        return spaces.Box(-1.0, 1.0, (2,), np.float32)
    return spaces.Box(np.array([-r.max_delta_v, -r.max_delta_theta], np.float32),
                      np.array([r.max_delta_v, r.max_delta_theta], np.float32), dtype=np.float32)


def _resolve_config(config: SimConfig | str | None, experiment: str | None) -> SimConfig:
    if isinstance(config, SimConfig):
        return config
    return load_sim_config(config or experiment or "fov360")


class CrowdSimEnv(gym.Env):
    """CrowdSim (Liu et al., ICRA 2021, Sec. IV-A): a robot crosses a crowd of ORCA humans.

    **Observation** (dict, world frame): ``robot_node`` (7) = [px, py, radius, gx, gy, v_pref,
    theta]; ``temporal_edges`` (2) = robot [vx, vy]; ``spatial_edges`` (N, 2) = human - robot
    position; ``spatial_mask`` (N) = slot holds a known human; ``visible`` (N) = in the FoV now;
    ``num_humans`` (1); ``human_velocities`` (N, 2) and ``human_radii`` (N) as last observed
    (for the reactive baselines; not a DS-RNN input). Never-seen humans sit at the dummy position
    (15, 15); humans out of view are extrapolated at their last observed velocity.

    **Action**: holonomic [vx, vy] in m/s, norm clipped to v_pref (1 m/s); unicycle [dv, dtheta],
    each clipped to +-0.1 per step.

    **Reward** (eq. 1): -20 on collision (d_min < 0); 2.5 (d_min - 0.25) when 0 < d_min < 0.25;
    +10 when the goal is within the robot radius; otherwise 2 (d_goal[t-1] - d_goal[t]).
    Unicycle adds -2 dtheta^2 and -2 |v| when v < 0; ``reward.time_penalty`` (our option, default 0)
    subtracts a constant every step. ``info["reward_terms"]`` holds each term.

    **Start**: FoV env, robot start and goal uniform in [-6, 6]^2 at least 6 m apart, humans on
    the radius-6 circle (with noise) aiming at the opposite point; Group env, static circle
    groups, the robot on opposite points of a radius-5.5 circle clear of groups; replay env, a
    window of a recorded crowd re-centred on the arena, the robot's straight path across its main
    flow (:mod:`crowdnav_dsrnn.sim.replay`; the number of people then varies over time).

    **Episode end**: terminated on success or collision; truncated at the time limit (50 s).
    ``info["outcome"]`` is one of 'running', 'success', 'collision', 'timeout'.

    **Fidelity**: ``config.fidelity`` reproduces, one switch each, the reference code's holonomic
    heading (theta fixed at pi/2, FoV along the velocity), Group env layout, unchecked first human
    goals, goal re-draws and timeout (49 s, before collision and success);
    see :class:`~crowdnav_dsrnn.sim.config.FidelityConfig`. All off by default.

    Parameters
    ----------
    config : a :class:`SimConfig`, an experiment name (``"fov90"``...) or a YAML path.
    experiment : alternative way to name the experiment.
    render_mode : None, "rgb_array" or "human" (a matplotlib window).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    def __init__(self, config: SimConfig | str | None = None, *, experiment: str | None = None,
                 render_mode: str | None = None):
        self.config = _resolve_config(config, experiment)
        self.sim = BatchCrowdSim(self.config, 1)
        self.observation_space = observation_space(self.config)
        self.action_space = action_space(self.config)
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.config.time_step)))
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self._trajectory: list[dict] = []
        self._fig = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            # The episode of a seed is the same here, in the batch and in evaluation.
            episode_seed = int(seed)
        else:
            episode_seed = int(self.np_random.integers(0, 2**63 - 1))
        obs = self.sim.reset(seeds=[episode_seed])
        self._trajectory = [self.sim.snapshot(0)]
        return self._single(obs), self._info(K.RUNNING)

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(1, 2)
        obs, reward, terminated, truncated, outcome = self.sim.step(action)
        self._trajectory.append(self.sim.snapshot(0))
        if self.render_mode == "human":
            self.render()
        return self._single(obs), float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._info(outcome[0])

    def _single(self, obs):
        return {k: v[0] for k, v in obs.items()}

    def _info(self, outcome: int) -> dict[str, Any]:
        s = self.sim.state
        return {
            "outcome": K.OUTCOME_NAMES[int(outcome)],
            "is_success": int(outcome) == K.SUCCESS,
            "time": float(s.time[0]),
            "min_dist": float(self.sim.min_dist[0]),
            "reward_terms": dict(zip(K.REWARD_TERMS, self.sim.reward_terms[0].tolist())),
        }

    @property
    def trajectory(self) -> list[dict]:
        """Snapshots of the current episode (for rendering)."""
        return self._trajectory

    def render(self):
        from crowdnav_dsrnn.sim import render as R

        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'.")
            return None
        if self.render_mode == "rgb_array":
            return R.frame_to_array(self.config, self._trajectory)
        self._fig = R.show_frame(self.config, self._trajectory, self._fig, 1.0 / self.metadata["render_fps"])
        return None

    def close(self):
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None


class CrowdSimVectorEnv(VectorEnv):
    """``num_envs`` CrowdSim environments stepped in one compiled call, with same-step autoreset.

    When an episode ends, the returned observation is already the first of the next episode; the
    last observation of the finished one is in ``info["final_obs"]`` and its info in
    ``info["final_info"]`` (Gymnasium's SAME_STEP autoreset), masked by ``info["_final_obs"]``.
    ``info["outcome"]`` (int codes, :data:`~crowdnav_dsrnn.sim.kernels.OUTCOME_NAMES`),
    ``info["episode_time"]`` and ``info["episode_return"]`` describe the step's finished episodes.

    ``reset(seed=s)`` seeds environment i with ``s + i``; later episodes continue each env's stream.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, config: SimConfig | str | None = None, num_envs: int = 16, *, experiment: str | None = None):
        self.config = _resolve_config(config, experiment)
        self.num_envs = int(num_envs)
        self.sim = BatchCrowdSim(self.config, self.num_envs)
        self.single_observation_space = observation_space(self.config)
        self.single_action_space = action_space(self.config)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._returns = np.zeros(self.num_envs)

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed if isinstance(seed, int) or seed is None else None)
        if seed is None:
            seeds = [int(x) for x in self.np_random.integers(0, 2**63 - 1, size=self.num_envs)]
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = [int(s) for s in seed]
        obs = self.sim.reset(seeds=seeds)
        self._returns[:] = 0.0
        return {k: v.copy() for k, v in obs.items()}, {}

    def state_dict(self) -> dict[str, Any]:
        """The simulator's :meth:`~BatchCrowdSim.state_dict` and the running episode returns
        (``returns``): what a resumed training run needs to continue exactly."""
        return {**self.sim.state_dict(), "returns": self._returns.copy()}

    def load_state_dict(self, saved: dict[str, Any]) -> None:
        """Inverse of :meth:`state_dict`."""
        self.sim.load_state_dict(saved)
        self._returns = np.array(saved["returns"], copy=True)

    @property
    def observation(self) -> dict[str, np.ndarray]:
        """The latest observation of all environments (the first of the next episode where one
        just ended)."""
        return self.sim.observation

    def step(self, actions):
        obs, reward, terminated, truncated, outcome = self.sim.step(np.asarray(actions, dtype=np.float64))
        self._returns += reward
        done = terminated | truncated
        info: dict[str, Any] = {"outcome": outcome, "min_dist": self.sim.min_dist.copy()}
        if done.any():
            final_obs = {k: v.copy() for k, v in obs.items()}
            info["final_obs"] = final_obs
            info["_final_obs"] = done.copy()
            info["final_info"] = {
                "outcome": outcome.copy(), "episode_return": self._returns.copy(),
                "episode_time": self.sim.state.time.copy(), "_outcome": done.copy(),
                "_episode_return": done.copy(), "_episode_time": done.copy(),
            }
            info["_final_info"] = done.copy()
            info["episode_return"] = np.where(done, self._returns, 0.0)
            info["episode_time"] = np.where(done, self.sim.state.time, 0.0)
            self._returns[done] = 0.0
            obs = self.sim.reset(mask=done)
        return {k: v.copy() for k, v in obs.items()}, reward, terminated, truncated, info


def padded(config: SimConfig, num_slots: int) -> SimConfig:
    """``config`` with at least ``num_slots`` human slots (the extra ones stay empty)."""
    if config.humans.max_humans >= num_slots:
        return config
    return dataclasses.replace(config, humans=dataclasses.replace(config.humans, slots=int(num_slots)))


class MixedCrowdVectorEnv(VectorEnv):
    """Several crowds in one training batch: parts of :class:`CrowdSimVectorEnv` side by side
    (e.g. the FoV 360 ORCA crowd and recorded crowds, :mod:`crowdnav_dsrnn.sim.replay`), each with
    its own config and number of environments, their human slots padded to the largest part's
    (empty slots look as in any env: dummy position, mask 0). Environments are numbered part
    after part; ``reset(seed=s)`` seeds environment i with ``s + i`` in every part, so a mixed
    batch of one part is that part's :class:`CrowdSimVectorEnv`. Steps, autoreset and infos are
    the parts' own, concatenated.

    Parameters
    ----------
    parts : (config, num_envs) per crowd; the robot (kinematics, FoV, time step) must be the same
        in all, as the policy is one.

    Raises
    ------
    ValueError
        No part, a part without environments, or parts whose robots or time steps differ.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, parts: list[tuple[SimConfig, int]]):
        if not parts or any(n < 1 for _, n in parts):
            raise ValueError("a mixed batch needs at least one part, each with >= 1 environment")
        first = parts[0][0]
        for config, _ in parts[1:]:
            if config.robot != first.robot or config.time_step != first.time_step:
                raise ValueError("the parts of a mixed batch must share the robot and the time step "
                                 f"(got {first.robot} at {first.time_step} s and {config.robot} at "
                                 f"{config.time_step} s)")
        num_slots = max(config.humans.max_humans for config, _ in parts)
        self.parts = [CrowdSimVectorEnv(padded(config, num_slots), n) for config, n in parts]
        """The crowds, in environment order."""
        self.config = self.parts[0].config
        self.num_envs = sum(p.num_envs for p in self.parts)
        self._bounds = np.cumsum([0] + [p.num_envs for p in self.parts])
        self.single_observation_space = self.parts[0].single_observation_space
        self.single_action_space = self.parts[0].single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def _slices(self):
        return [slice(a, b) for a, b in zip(self._bounds[:-1], self._bounds[1:])]

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed if isinstance(seed, int) or seed is None else None)
        if isinstance(seed, int):
            seed = [seed + i for i in range(self.num_envs)]
        for part, sl in zip(self.parts, self._slices()):
            part.reset(seed=None if seed is None else [int(s) for s in seed[sl]])
        return {k: v.copy() for k, v in self.observation.items()}, {}

    @property
    def observation(self) -> dict[str, np.ndarray]:
        """The latest observation of all environments, part after part."""
        return _concat([p.observation for p in self.parts])

    def state_dict(self) -> dict[str, Any]:
        """Each part's :meth:`CrowdSimVectorEnv.state_dict` under ``part<k>``."""
        return {f"part{k}": p.state_dict() for k, p in enumerate(self.parts)}

    def load_state_dict(self, saved: dict[str, Any]) -> None:
        """Inverse of :meth:`state_dict`."""
        if set(saved) != {f"part{k}" for k in range(len(self.parts))}:
            raise ValueError(f"saved state of parts {sorted(saved)} does not fit a batch of {len(self.parts)} parts")
        for k, p in enumerate(self.parts):
            p.load_state_dict(saved[f"part{k}"])

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.float64)
        results = [p.step(actions[sl]) for p, sl in zip(self.parts, self._slices())]
        obs = _concat([r[0] for r in results])
        reward, terminated, truncated = (np.concatenate([r[k] for r in results]) for k in (1, 2, 3))
        info: dict[str, Any] = {
            "outcome": np.concatenate([r[4]["outcome"] for r in results]),
            "min_dist": np.concatenate([r[4]["min_dist"] for r in results]),
        }
        done = terminated | truncated
        if done.any():
            # Parts without a finished episode contribute their current observation, masked out.
            final = [r[4]["final_obs"] if "final_obs" in r[4] else r[0] for r in results]
            info["final_obs"] = _concat(final)
            info["_final_obs"] = done.copy()
            info["final_info"] = {
                "outcome": info["outcome"].copy(),
                "episode_return": np.concatenate([r[4].get("episode_return", np.zeros(len(r[1]))) for r in results]),
                "episode_time": np.concatenate([r[4].get("episode_time", np.zeros(len(r[1]))) for r in results]),
                "_outcome": done.copy(), "_episode_return": done.copy(), "_episode_time": done.copy(),
            }
            info["_final_info"] = done.copy()
            info["episode_return"] = info["final_info"]["episode_return"].copy()
            info["episode_time"] = info["final_info"]["episode_time"].copy()
        return obs, reward, terminated, truncated, info


def _concat(observations: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    if len(observations) == 1:
        return {k: v.copy() for k, v in observations[0].items()}
    return {k: np.concatenate([o[k] for o in observations]) for k in observations[0]}


def make_env(experiment: str = "fov360", humans: str | None = None, **kwargs) -> CrowdSimEnv:
    """Factory used by the Gymnasium registry; ``humans`` (invisible, visible, attentive) replaces
    the experiment's ``humans.awareness`` (``gym.make("CrowdNav-FoV360-v0", humans="attentive")``)."""
    from crowdnav_dsrnn.sim.config import with_humans

    return CrowdSimEnv(with_humans(load_sim_config(experiment), humans), **kwargs)


def make_replay_env(scene: str, experiment: str = "fov360", data_dir: str = "", extend_tracks: float = 0.0,
                    **kwargs) -> CrowdSimEnv:
    """Factory of the replay ids (``CrowdNav-ETH-v0``...): ``experiment``'s robot among the
    recorded crowd ``scene`` (a scene name or a 4-column file, :mod:`crowdnav_dsrnn.sim.replay`);
    ``extend_tracks`` as :class:`~crowdnav_dsrnn.sim.recordings.ReplayConfig`'s (e.g.
    ``gym.make("CrowdNav-Hotel-v0", extend_tracks=2.0)``)."""
    from crowdnav_dsrnn.sim.recordings import ReplayConfig
    from crowdnav_dsrnn.sim.replay import replay_sim_config

    config = replay_sim_config(load_sim_config(experiment),
                               ReplayConfig(source=scene, data_dir=data_dir, extend_tracks=extend_tracks))
    return CrowdSimEnv(config, **kwargs)


__all__ = ["CrowdSimEnv", "CrowdSimVectorEnv", "MixedCrowdVectorEnv", "padded", "observation_space", "action_space", "make_env", "make_replay_env"]
