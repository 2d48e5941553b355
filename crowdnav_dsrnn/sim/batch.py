"""A batch of CrowdSim environments stepped together (the engine behind the Gymnasium APIs).

:class:`BatchCrowdSim` owns the state arrays of ``num_envs`` environments and steps them in one
compiled call (:mod:`crowdnav_dsrnn.sim.kernels`), then builds every observation with the shared
:func:`~crowdnav_dsrnn.sim.observation.build_observation`. It never resets on its own:
:class:`~crowdnav_dsrnn.sim.env.CrowdSimVectorEnv` adds autoreset, evaluation resets finished
environments with the next test case's seed.

In the replay scenario (:mod:`crowdnav_dsrnn.sim.replay`) each reset draws the environment's
test case, whose every frame is kept in :class:`ReplayFrames`; a step moves the humans along it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.attention import (REJOIN_DISTANCE, REJOIN_TIME, REPLAY_BODY_RADIUS, REPLAY_MAX_SPEED, AttentionState,
                                          attention_seed_state, pack_attention, update_attention)
from crowdnav_dsrnn.sim.config import SimConfig
from crowdnav_dsrnn.sim.observation import HumanMemory, build_observation, view_heading
from crowdnav_dsrnn.sim.replay import ReplayCrowd
from crowdnav_dsrnn.sim.sensing import SensingState, pack_sensing, sense_batch, sensing_seed_state


@dataclass
class SimState:
    """State of B environments with N human slots (world frame, SI units)."""

    rng: np.ndarray            #: (B, 4) uint64 xoshiro256** state per environment
    robot_pos: np.ndarray      #: (B, 2)
    robot_vel: np.ndarray      #: (B, 2) world velocity of the last step
    robot_theta: np.ndarray    #: (B,) heading (rad)
    robot_speed: np.ndarray    #: (B,) signed speed (unicycle, diff-drive) or |v| (holonomic)
    robot_omega: np.ndarray    #: (B,) angular velocity of the last step (diff-drive; else 0)
    robot_goal: np.ndarray     #: (B, 2)
    human_pos: np.ndarray      #: (B, N, 2)
    human_vel: np.ndarray      #: (B, N, 2)
    human_goal: np.ndarray     #: (B, N, 2)
    human_radius: np.ndarray   #: (B, N)
    human_v_pref: np.ndarray   #: (B, N)
    human_present: np.ndarray  #: (B, N) bool, slot holds a human this episode
    human_static: np.ndarray   #: (B, N) bool, member of a static group
    num_humans: np.ndarray     #: (B,) int
    time: np.ndarray           #: (B,) s since the episode started
    steps: np.ndarray          #: (B,) int
    prev_goal_dist: np.ndarray  #: (B,) distance to goal after the last step
    group_center: np.ndarray   #: (B, G, 2) centres of the Group env's rings (G = N + 1 slots)
    group_radius: np.ndarray   #: (B, G) their radii
    num_groups: np.ndarray     #: (B,) int, rings in use (0 outside the Group env)

    @classmethod
    def zeros(cls, num_envs: int, num_slots: int) -> "SimState":
        b, n = num_envs, num_slots
        # A ring has at least one member, so N + 1 ring slots always suffice.
        g = n + 1
        return cls(np.zeros((b, 4), np.uint64), np.zeros((b, 2)), np.zeros((b, 2)), np.zeros(b), np.zeros(b),
                   np.zeros(b), np.zeros((b, 2)), np.zeros((b, n, 2)), np.zeros((b, n, 2)), np.zeros((b, n, 2)),
                   np.full((b, n), 0.3), np.zeros((b, n)), np.zeros((b, n), bool), np.zeros((b, n), bool),
                   np.zeros(b, np.int64), np.zeros(b), np.zeros(b, np.int64), np.zeros(b), np.zeros((b, g, 2)),
                   np.zeros((b, g)), np.zeros(b, np.int64))

    def rings(self):
        """The ring arrays in the order the kernels take them (after the step outputs)."""
        return self.group_center, self.group_radius, self.num_groups

    def arrays(self):
        """The arrays in the order the kernels take them (after ``rng``)."""
        return (self.robot_pos, self.robot_vel, self.robot_theta, self.robot_speed, self.robot_omega,
                self.robot_goal,
                self.human_pos, self.human_vel, self.human_goal, self.human_radius, self.human_v_pref,
                self.human_present, self.human_static)


@dataclass
class ReplayFrames:
    """The recorded humans of B replay environments at every step of their episodes."""

    position: np.ndarray  #: (B, T + 1, N, 2) m, arena frame (0 in empty slots)
    present: np.ndarray   #: (B, T + 1, N) bool
    velocity: np.ndarray  #: (B, T + 1, N, 2) m/s, as observed at each step
    window_start: np.ndarray  #: (B,) s, where each episode's window starts in the recording
    case_seed: np.ndarray  #: (B,) int64, the seed of each environment's case (which fixes the rest)

    @classmethod
    def zeros(cls, num_envs: int, num_frames: int, num_slots: int) -> "ReplayFrames":
        b, t, n = num_envs, num_frames, num_slots
        return cls(np.zeros((b, t, n, 2)), np.zeros((b, t, n), bool), np.zeros((b, t, n, 2)), np.zeros(b),
                   np.zeros(b, np.int64))


class BatchCrowdSim:
    """``num_envs`` independent CrowdSim environments with the same :class:`SimConfig`.

    Parameters
    ----------
    config : the experiment.
    num_envs : batch size B.
    """

    def __init__(self, config: SimConfig, num_envs: int):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.config = config
        self.num_envs = num_envs
        self.num_slots = config.humans.max_humans
        self.params = K.pack_params(config)
        self.fov = math.radians(config.robot.fov_deg)
        self.camera_yaw = config.robot.camera_yaw
        self.fixed_heading = config.fixed_heading
        """The robot node's constant theta under the reference's heading rule, else None."""
        self.state = SimState.zeros(num_envs, self.num_slots)
        # The sensing model (perfect sensing skips it: the observation builder's FoV test is the same).
        self.noisy_sensing = not config.sensing.is_identity
        self.sensing_params = pack_sensing(config.sensing, self.fov, self.camera_yaw, config.time_step)
        self.sensing = SensingState.zeros(num_envs, self.num_slots)
        b, n = num_envs, self.num_slots
        self._sensed = (np.zeros((b, n, 2)), np.zeros((b, n, 2)), np.zeros((b, n), bool), np.zeros((b, n), bool),
                        np.zeros((b, n), bool))
        self.memory = HumanMemory.empty((num_envs, self.num_slots))
        self.outcome = np.zeros(num_envs, np.int64)
        self.min_dist = np.full(num_envs, np.inf)
        self.reward_terms = np.zeros((num_envs, len(K.REWARD_TERMS)))
        self._all = np.ones(num_envs, bool)
        self._reward = np.zeros(num_envs)
        self._obs: dict[str, np.ndarray] | None = None
        self._scripted_vel = np.zeros((num_envs, self.num_slots, 2))
        self.replay = ReplayCrowd.from_sim_config(config) if config.scenario == "replay" else None
        """The recorded crowd (replay scenario), else None."""
        self.frames = (ReplayFrames.zeros(num_envs, config.max_steps + 1, self.num_slots)
                       if self.replay is not None else None)
        """Every step of each replay environment's episode (replay scenario), else None."""
        self.humans_see_robot = config.humans.awareness != "invisible"
        """Humans avoid the robot (``humans.awareness`` visible or attentive)."""
        self.attention_params = pack_attention(config)
        self.attention = AttentionState.zeros(num_envs, self.num_slots)
        self.free_velocity = np.zeros((num_envs, self.num_slots, 2))
        """(B, N, 2) each human's velocity of the last step as it would have been without the robot
        (humans who see the robot only; :func:`~crowdnav_dsrnn.sim.kernels.step_batch`)."""

    # -- state ----------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything that determines the simulator's future, as copies of its numpy arrays:
        ``state``, ``memory`` and ``sensing`` (a dict per dataclass field), ``outcome``,
        ``min_dist``, ``reward_terms``, ``reward`` and the last observation ``obs``; in the replay
        scenario ``frames`` holds each environment's case seed only (its frames are drawn again on
        load), which keeps a training checkpoint small."""
        def fields(obj) -> dict[str, np.ndarray]:
            return {f.name: np.array(getattr(obj, f.name), copy=True) for f in dataclasses.fields(obj)}

        return {
            "state": fields(self.state), "memory": fields(self.memory), "sensing": fields(self.sensing),
            **({"attention": fields(self.attention)} if self.humans_see_robot else {}),
            "outcome": self.outcome.copy(), "min_dist": self.min_dist.copy(),
            "reward_terms": self.reward_terms.copy(), "reward": self._reward.copy(),
            "obs": {k: np.array(v, copy=True) for k, v in self.observation.items()},
            **({"frames": {"case_seed": self.frames.case_seed.copy()}} if self.frames is not None else {}),
        }

    def load_state_dict(self, saved: dict[str, Any]) -> None:
        """Inverse of :meth:`state_dict` (arrays, or anything ``np.array`` copies, e.g. CPU
        tensors). A state without ``sensing`` (saved before the sensing model existed) keeps the
        current sensing state; one with fewer reward terms gets the new ones at 0."""
        for name, value in saved["state"].items():
            setattr(self.state, name, np.array(value, copy=True))
        for name, value in saved["memory"].items():
            setattr(self.memory, name, np.array(value, copy=True))
        for name, value in saved.get("sensing", {}).items():
            setattr(self.sensing, name, np.array(value, copy=True))
        for name, value in saved.get("attention", {}).items():
            setattr(self.attention, name, np.array(value, copy=True))
        self.outcome = np.array(saved["outcome"], copy=True)
        self.min_dist = np.array(saved["min_dist"], copy=True)
        terms = np.array(saved["reward_terms"], copy=True)
        # A state saved before a reward term existed holds fewer columns; the new ones were 0.
        self.reward_terms = np.zeros((terms.shape[0], len(K.REWARD_TERMS)))
        self.reward_terms[:, :terms.shape[1]] = terms
        self._reward = np.array(saved["reward"], copy=True)
        self._obs = {k: np.array(v, copy=True) for k, v in saved["obs"].items()}
        frames = saved.get("frames", {})
        if "position" in frames:  # saved with every frame (before case seeds were kept)
            for name, value in frames.items():
                setattr(self.frames, name, np.array(value, copy=True))
        elif "case_seed" in frames:
            for i, seed in enumerate(np.array(frames["case_seed"], dtype=np.int64)):
                self._draw_case(i, int(seed))

    # -- resets -------------------------------------------------------------------------
    def seed_envs(self, indices: Sequence[int], seeds: Sequence[int]) -> None:
        """Set the RNG stream of environments ``indices`` from episode ``seeds``."""
        for i, s in zip(indices, seeds):
            self.state.rng[i] = K.seed_state(s)
            self.sensing.rng[i] = sensing_seed_state(s)
            self.attention.rng[i] = attention_seed_state(s)

    def reset(self, mask: np.ndarray | None = None, seeds: Sequence[int] | None = None) -> dict[str, np.ndarray]:
        """Start new episodes where ``mask`` (all envs by default); returns the observation of all envs.

        With ``seeds`` (one per selected env), each selected env's episode is the one of that seed;
        without, each env continues its own RNG stream.
        """
        mask = self._all.copy() if mask is None else np.asarray(mask, dtype=bool)
        idx = slice(None) if mask.all() else np.flatnonzero(mask)
        if seeds is not None:
            seeds = list(seeds)
            if len(seeds) != int(mask.sum()):
                raise ValueError(f"got {len(seeds)} seeds for {int(mask.sum())} environments")
            self.seed_envs(np.flatnonzero(mask), seeds)
        s = self.state
        if self.replay is not None:
            # Without seeds a case seed comes from the env's own stream, so autoreset stays reproducible.
            case_seeds = seeds if seeds is not None else [int(K.rng_next(s.rng, i)) >> 1 for i in np.flatnonzero(mask)]
            self._start_replay(np.flatnonzero(mask), case_seeds)
        K.reset_batch(self.params, mask, s.rng, *s.arrays(), s.num_humans, s.time, s.steps, s.prev_goal_dist,
                      *s.rings())
        self.outcome[idx] = K.RUNNING
        self.min_dist[idx] = np.inf
        self.reward_terms[idx] = 0.0
        self.memory.clear(idx)
        self.sensing.clear(idx)
        self.attention.clear(idx)
        obs_sub, mem_sub = self._observe(idx, elapsed=0.0, mask=mask)
        self._store(idx, obs_sub, mem_sub)
        return self._obs

    # -- stepping -----------------------------------------------------------------------
    def step(self, actions: np.ndarray, active: np.ndarray | None = None):
        """One step of every (active) environment, without autoreset.

        Parameters
        ----------
        actions : (B, 2) holonomic [vx, vy] (m/s) or unicycle [dv, dtheta].
        active : (B,) bool, environments to advance (default all); others keep their state.

        Returns
        -------
        obs, reward (B,), terminated (B,), truncated (B,) and the outcome codes (B,)
        (:data:`~crowdnav_dsrnn.sim.kernels.OUTCOME_NAMES`).
        """
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {actions.shape}")
        if not np.all(np.isfinite(actions)):
            raise ValueError("actions contain NaN or inf")
        active = self._all if active is None else np.asarray(active, dtype=bool)
        s = self.state
        if self.frames is not None:
            self._scripted_vel[:] = self._replay_frame(s.steps + 1)[2]
        recorded = None
        if self.humans_see_robot:
            update_attention(self.attention_params, active, s.steps, s.robot_pos, s.human_pos, s.human_vel,
                             s.human_goal, s.human_present, s.human_static, *self.attention.arrays())
            if self.frames is not None:
                recorded = self._scripted_vel.copy()
                self._steer_off_recording(active)
        K.step_batch(self.params, active, actions, s.rng, *s.arrays(), s.time, s.steps, s.prev_goal_dist,
                     self._reward, self.reward_terms, self.outcome, self.min_dist, self._scripted_vel, *s.rings(),
                     self.attention.aware, self.free_velocity)
        idx = slice(None) if active is self._all else np.flatnonzero(active)
        if self.frames is not None:
            moved = (s.human_pos.copy(), s.human_vel.copy()) if recorded is not None else None
            self._set_replay_humans(np.flatnonzero(active), s.steps)
            if recorded is not None:
                self._rejoin(active, *moved)
                # The counterfactual of a recorded person is their recording.
                self.free_velocity[active] = recorded[active]
        obs_sub, mem_sub = self._observe(idx, elapsed=self.config.time_step, mask=active)
        self._store(idx, obs_sub, mem_sub)
        outcome = self.outcome.copy()
        terminated = (outcome == K.SUCCESS) | (outcome == K.COLLISION)
        truncated = outcome == K.TIMEOUT
        return self._obs, self._reward.copy(), terminated, truncated, outcome

    # -- replay ---------------------------------------------------------------------------
    def _start_replay(self, envs: np.ndarray, seeds: Sequence[int]) -> None:
        """Draw the test case of each seed into environments ``envs``: robot start, goal, humans."""
        s = self.state
        for i, seed in zip(envs, seeds):
            case = self._draw_case(i, int(seed))
            s.robot_pos[i], s.robot_goal[i] = case.robot_start, case.robot_goal
            s.human_radius[i] = self.config.humans.radius
            s.human_v_pref[i] = self.config.humans.v_pref
            s.human_static[i] = False
        self._set_replay_humans(envs, np.zeros(self.num_envs, np.int64))

    def _steer_off_recording(self, active: np.ndarray) -> None:
        """The velocities of the step (into ``_scripted_vel``) of the recorded people who avoid the
        robot or are away from their recording (:mod:`crowdnav_dsrnn.sim.attention`)."""
        s, a = self.state, self.attention
        steer = active[:, None] & s.human_present & (a.aware | a.off_path)
        if not steer.any():
            return
        recorded_now = self._replay_frame(s.steps)[0]
        pref = self._scripted_vel + (recorded_now - s.human_pos) / REJOIN_TIME
        vmax = np.maximum(REPLAY_MAX_SPEED, 1.2 * np.linalg.norm(self._scripted_vel, axis=-1))
        K.steer_replayed(self.params, active, s.robot_pos, s.robot_vel, s.human_pos, s.human_vel, s.human_radius,
                         s.human_present, steer, a.aware, pref, vmax, REPLAY_BODY_RADIUS, self._scripted_vel)

    def _rejoin(self, active: np.ndarray, moved_pos: np.ndarray, moved_vel: np.ndarray) -> None:
        """After the recorded frame was written: people who were steered and are still recorded keep
        where they walked unless that is within REJOIN_DISTANCE of their recording (then they are back
        on it, exactly)."""
        s, a = self.state, self.attention
        steered = active[:, None] & (a.aware | a.off_path) & s.human_present
        off = steered & (np.linalg.norm(moved_pos - s.human_pos, axis=-1) > REJOIN_DISTANCE)
        s.human_pos[off] = moved_pos[off]
        s.human_goal[off] = moved_pos[off]
        s.human_vel[off] = moved_vel[off]
        a.off_path[active] = off[active]

    def _draw_case(self, i: int, seed: int):
        """The case of ``seed`` into environment ``i``'s frames; returns it."""
        f = self.frames
        case = self.replay.case(seed)
        f.position[i], f.present[i], f.velocity[i] = case.position, case.present, case.velocity
        f.window_start[i], f.case_seed[i] = case.window_start, seed
        return case

    def _replay_frame(self, k: np.ndarray):
        """Frame ``k[i]`` of each environment i (``k`` (B,) int; frames past the window are empty).

        Returns
        -------
        position (B, N, 2) m, present (B, N) bool, the velocity (B, N, 2) m/s of the move from
        frame k - 1 to k (0 unless present in both), and the observed velocity (B, N, 2) m/s.
        """
        f = self.frames
        rows = np.arange(self.num_envs)
        last = f.present.shape[1] - 1
        kk = np.clip(k, 0, last)
        inside = (k <= last)[:, None]
        present = f.present[rows, kk] & inside
        prev = f.present[rows, np.clip(k - 1, 0, last)]
        moving = (present & prev & (k >= 1)[:, None])[..., None]
        return f.position[rows, kk], present, np.where(moving, f.velocity[rows, kk], 0.0), f.velocity[rows, kk]

    def _set_replay_humans(self, envs: np.ndarray, k: np.ndarray) -> None:
        """The humans of environments ``envs`` as recorded at frame ``k[i]`` (``k`` (B,) int)."""
        s = self.state
        pos, present, _, vel = self._replay_frame(k)
        s.human_pos[envs] = pos[envs]
        s.human_goal[envs] = pos[envs]
        s.human_present[envs] = present[envs]
        s.human_vel[envs] = np.where(present[envs][..., None], vel[envs], 0.0)

    # -- observation ----------------------------------------------------------------------
    def _observe(self, idx, elapsed: float, mask: np.ndarray):
        s = self.state
        mem = HumanMemory(self.memory.position[idx], self.memory.velocity[idx], self.memory.radius[idx],
                          self.memory.seen[idx])
        human_pos, human_vel, present, detected, reset = s.human_pos, s.human_vel, s.human_present, None, None
        if self.noisy_sensing:
            human_pos, human_vel, present, detected, switched = self._sensed
            t = self.sensing
            view = s.robot_theta if self.fixed_heading is None else view_heading(s.robot_vel)
            sense_batch(*self.sensing_params, mask, t.rng, s.robot_pos, view, s.human_pos, s.human_vel,
                        s.human_radius, s.human_present, t.hits, t.misses, t.confirmed, t.fp_left, t.fp_pos,
                        human_pos, human_vel, present, detected, switched)
            # An identity switch (or a new phantom) is a new track: its slot's memory starts over.
            mem.clear(switched[idx])
            detected, reset = detected[idx], switched[idx]
        return build_observation(
            s.robot_pos[idx], s.robot_vel[idx], s.robot_theta[idx], self.config.robot.radius,
            self.config.robot.v_pref, s.robot_goal[idx], human_pos[idx], human_vel[idx],
            s.human_radius[idx], present[idx], self.fov, mem,
            np.full(s.time[idx].shape, elapsed), self.config.dummy_position, self.camera_yaw, detected,
            self.config.observation_frame, self.fixed_heading, reset)

    def _store(self, idx, obs_sub, mem_sub) -> None:
        """Write the observation and memory of environments ``idx`` (a slice means all)."""
        if isinstance(idx, slice):
            self._obs, self.memory = obs_sub, mem_sub
            return
        if self._obs is None:
            self._obs = {k: np.zeros((self.num_envs,) + v.shape[1:], v.dtype) for k, v in obs_sub.items()}
        else:
            # Returned observations are never mutated later: copy before writing.
            self._obs = {k: v.copy() for k, v in self._obs.items()}
        for k, v in obs_sub.items():
            self._obs[k][idx] = v
        self.memory.position[idx] = mem_sub.position
        self.memory.velocity[idx] = mem_sub.velocity
        self.memory.radius[idx] = mem_sub.radius
        self.memory.seen[idx] = mem_sub.seen

    def published_humans(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """World positions (N, 2) of env ``i``'s human slots as the robot last sensed them, and
        which of them it sees now (N,) bool (phantoms included)."""
        visible = self.observation["visible"][i] > 0.5
        positions = self._sensed[0][i] if self.noisy_sensing else self.state.human_pos[i]
        return positions.copy(), visible

    def sensing_switched(self) -> np.ndarray:
        """(B, N) bool: slots whose track changed identity (or became a phantom) in the last
        observation; all False with perfect sensing."""
        return self._sensed[4].copy()

    @property
    def observation(self) -> dict[str, np.ndarray]:
        """The latest observation of all environments."""
        if self._obs is None:
            raise RuntimeError("call reset() first")
        return self._obs

    def outcome_names(self, outcome: np.ndarray) -> list[str]:
        """Names of outcome codes."""
        return [K.OUTCOME_NAMES[int(o)] for o in outcome]

    def snapshot(self, i: int) -> dict:
        """Plain copy of environment ``i``'s state for rendering and logging."""
        s = self.state
        present = s.human_present[i].copy()
        return {
            "time": float(s.time[i]),
            "robot_pos": s.robot_pos[i].copy(),
            "robot_vel": s.robot_vel[i].copy(),
            "robot_theta": float(s.robot_theta[i]),
            # Where the FoV points: the heading, or the velocity under the reference's heading rule.
            "view_theta": float(s.robot_theta[i] if self.fixed_heading is None else view_heading(s.robot_vel[i])),
            "robot_radius": self.config.robot.radius,
            "goal": s.robot_goal[i].copy(),
            "human_pos": s.human_pos[i][present].copy(),
            "human_goal": s.human_goal[i][present].copy(),
            "human_radius": s.human_radius[i][present].copy(),
            "human_static": s.human_static[i][present].copy(),
            "human_visible": self.observation["visible"][i][present] > 0.5,
            **({"human_aware": self.attention.aware[i][present].copy()} if self.humans_see_robot else {}),
            # The slot of each listed human: the lists shrink and grow as recorded people come and go.
            "human_slots": np.flatnonzero(present),
            "fov": self.fov,
        }
