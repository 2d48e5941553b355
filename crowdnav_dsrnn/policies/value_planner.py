"""The planner core shared by the Deep V-Learning baselines CADRL, OM-SARL and RGL.

A value network V(s) scores joint states of the robot and the crowd; the planner picks the
action a of a fixed holonomic set that maximises

    Q(s, a) = r(s, a) + gamma_bar * (1 - terminal(s, a)) * V(s'_a),   gamma_bar = gamma ** (dt * v_pref)

(CrowdNav's normalised discount, ``crowd_nav/policy/multi_human_rl.py`` of vita-epfl/CrowdNav).
``r`` and ``terminal`` come from the simulator's own reward, :func:`~crowdnav_dsrnn.sim.kernels.step_reward`
via :func:`~crowdnav_dsrnn.sim.kernels.lookahead_batch`; the humans move in a straight line at
their estimated velocities during the step, the robot by the simulator's holonomic motion. The
next crowd of s'_a comes from the value model (:meth:`ValueModel.next_humans`): constant
velocity for CADRL and OM-SARL, RGL's learned state predictor.

Lookahead is batched: every action of every episode goes through one network call
(the candidates of B episodes are a (B, A) batch of joint states against a (B, 1) crowd).
With ``depth`` > 1 the planner searches a tree as RGL does (``model_predictive_rl.py`` of
ChanganVR/RelationalGraphLearning): the ``width`` best actions by one-step Q are expanded, and

    V_d(s) = V(s) / d + (d - 1) / d * max_a [r(s, a) + gamma_bar * V_{d-1}(s'_a)],   V_1 = V.

Joint states (:class:`JointState`) are world-frame tensors; each network turns them into its own
input (:mod:`crowdnav_dsrnn.rl.value_networks`).

Human velocities. These planners need the humans' velocities to propagate them. The robot does
not measure velocities: :class:`VelocityEstimator` takes them from consecutive observations,
(p_t - p_{t-1}) / dt per human slot, 0 for a slot seen for the first time. Out-of-view humans are
the observation builder's (:func:`~crowdnav_dsrnn.sim.observation.build_observation`): seen
before, they are extrapolated at their last observed velocity, which the estimator then returns;
never seen, they are absent. With perfect sensing the estimate equals the simulator's velocity of
the last step.

The reference implementation's planners "query the environment" for the humans' next states
(``query_env = true`` in CrowdNav's policy.config), i.e. they see ORCA's true next step; ours do
not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from crowdnav_dsrnn.policies._common import as_batch, check_holonomic
from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.config import SimConfig

ROBOT_FIELDS = ("px", "py", "vx", "vy", "radius", "gx", "gy", "v_pref")
"""Columns of :attr:`JointState.robot` (world frame, m, m/s)."""
HUMAN_FIELDS = ("px", "py", "vx", "vy", "radius")
"""Columns of :attr:`JointState.humans` (world frame, m, m/s)."""


def holonomic_actions(v_pref: float, speed_samples: int = 5, rotation_samples: int = 16) -> np.ndarray:
    """The discrete action set: stop, then ``speed_samples`` speeds x ``rotation_samples`` headings.

    Speeds are exponentially spaced up to v_pref, (e^((i + 1) / S) - 1) / (e - 1) * v_pref, headings
    uniform in [0, 2 pi) (CrowdNav's ``build_action_space``: 5 x 16 + 1 = 81 actions).

    Returns
    -------
    (1 + S * R, 2) desired velocities [vx, vy] (m/s), ordered heading-major.
    """
    speeds = (np.exp((np.arange(speed_samples) + 1.0) / speed_samples) - 1.0) / (math.e - 1.0) * v_pref
    headings = np.arange(rotation_samples) * (2.0 * math.pi / rotation_samples)
    vx = np.cos(headings)[:, None] * speeds[None, :]
    vy = np.sin(headings)[:, None] * speeds[None, :]
    return np.concatenate([np.zeros((1, 2)), np.stack([vx.ravel(), vy.ravel()], axis=-1)])


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of the planner (defaults: CrowdNav's, see REFERENCE.md "Baselines from CrowdNav")."""

    gamma: float = 0.9
    """Discount per second of travel at v_pref: gamma_bar = gamma ** (dt * v_pref) per step (0.974 at
    dt = 0.25 s). DS-RNN's PPO uses 0.99 per step; the value planners keep their papers' 0.9."""
    speed_samples: int = 5
    """Speeds of the action set."""
    rotation_samples: int = 16
    """Headings of the action set."""
    depth: int = 1
    """Lookahead depth: 1 = one-step lookahead (CADRL, OM-SARL); d > 1 = RGL's d-step tree search."""
    width: int = 2
    """Actions expanded per node below the root when depth > 1 (RGL's planning width)."""
    chunk_rows: int = 0
    """Speed only: plan the states of one call in chunks of at most this many candidate x human
    rows (at least one state per chunk); 0 = all at once. Past ~8k rows a network call gets slower
    per row on this CPU: OM-SARL at 20 humans plans ~1.2x faster in chunks of 5 episodes than all
    32 at once (``bench/planner_throughput.py --chunk-rows 8192``). Q values then differ from
    unchunked ones in the last float bits (matrix products of other shapes), so the default keeps
    every committed evaluation reproducible; the Group training runs set 8192."""

    def __post_init__(self) -> None:
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"planner.gamma must be in (0, 1], got {self.gamma}")
        if self.speed_samples < 1 or self.rotation_samples < 1 or self.depth < 1 or self.width < 1:
            raise ValueError("planner.speed_samples, rotation_samples, depth and width must be >= 1")
        if self.chunk_rows < 0:
            raise ValueError(f"planner.chunk_rows must be >= 0, got {self.chunk_rows}")


@dataclass
class JointState:
    """Robot and crowd, world frame, float32 tensors.

    ``robot`` (*L, 8) holds :data:`ROBOT_FIELDS`, ``humans`` (*H, N, 5) :data:`HUMAN_FIELDS` and
    ``mask`` (*H, N) which slots hold a known human. The leading shapes L and H broadcast: the
    planner scores (B, A) candidate robot states against a (B, 1) crowd.
    """

    robot: torch.Tensor
    humans: torch.Tensor
    mask: torch.Tensor

    @property
    def lead(self) -> torch.Size:
        """The broadcast leading shape."""
        return torch.broadcast_shapes(self.robot.shape[:-1], self.humans.shape[:-2])

    def numpy(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(robot, humans, mask) as numpy arrays (for storage)."""
        return self.robot.numpy(), self.humans.numpy(), self.mask.numpy()

    @classmethod
    def from_numpy(cls, robot, humans, mask) -> "JointState":
        return cls(torch.as_tensor(np.asarray(robot), dtype=torch.float32),
                   torch.as_tensor(np.asarray(humans), dtype=torch.float32),
                   torch.as_tensor(np.asarray(mask), dtype=torch.bool))


def observation_arrays(obs: dict, human_vel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(robot (B, 8), humans (B, N, 5), mask (B, N)) of a batched world-frame observation, with the
    humans' velocities ``human_vel`` (B, N, 2) (from :class:`VelocityEstimator`)."""
    node = np.asarray(obs["robot_node"], dtype=np.float64)
    robot = np.concatenate([node[:, 0:2], np.asarray(obs["temporal_edges"], dtype=np.float64), node[:, 2:3],
                            node[:, 3:5], node[:, 5:6]], axis=-1)
    human_pos = node[:, None, 0:2] + np.asarray(obs["spatial_edges"], dtype=np.float64)
    mask = np.asarray(obs["spatial_mask"]) > 0.5
    humans = np.concatenate([human_pos, human_vel, np.asarray(obs["human_radii"], dtype=np.float64)[..., None]],
                            axis=-1)
    humans[~mask] = 0.0  # absent slots carry no information (the dummy position is not a place)
    return robot, humans, mask


class VelocityEstimator:
    """Human velocities from consecutive observations: (p_t - p_{t-1}) / dt per slot.

    A slot known now and at the previous step of the same episode gets the finite difference,
    any other (first sighting, new episode, forgotten slot) 0.

    Parameters
    ----------
    time_step : dt between consecutive observations (s), the control period.
    """

    def __init__(self, time_step: float):
        self.time_step = float(time_step)
        self.prev_pos: np.ndarray | None = None
        self.prev_known: np.ndarray | None = None

    def reset(self, num_envs: int | None = None) -> None:
        self.prev_pos = self.prev_known = None

    def estimate(self, human_pos: np.ndarray, known: np.ndarray, done: np.ndarray | None) -> np.ndarray:
        """(B, N, 2) velocities for positions (B, N, 2) and known (B, N) without updating the memory;
        ``done`` (B,) marks observations that start an episode."""
        if self.prev_pos is None or self.prev_pos.shape != human_pos.shape:
            return np.zeros_like(human_pos)
        valid = known & self.prev_known
        if done is not None:
            valid &= ~np.asarray(done, dtype=bool)[:, None]
        return np.where(valid[..., None], (human_pos - self.prev_pos) / self.time_step, 0.0)

    def update(self, human_pos: np.ndarray, known: np.ndarray, done: np.ndarray | None) -> np.ndarray:
        """:meth:`estimate`, then remember these positions for the next step."""
        vel = self.estimate(human_pos, known, done)
        self.prev_pos, self.prev_known = human_pos.copy(), known.copy()
        return vel

    def forget_slots(self, slots) -> None:
        """The humans of ``slots`` changed: their next velocity starts from 0 again."""
        if self.prev_known is not None and len(slots):
            self.prev_known[:, list(slots)] = False

    def forget(self, mask: np.ndarray) -> None:
        """The humans of the (B, N) ``mask`` changed (an observation's ``slot_reset``): as
        :meth:`forget_slots`, per environment."""
        mask = np.asarray(mask) > 0.5
        if self.prev_known is not None and mask.shape == self.prev_known.shape:
            self.prev_known &= ~mask

    def state_dict(self) -> dict[str, np.ndarray]:
        if self.prev_pos is None:
            return {}
        return {"prev_pos": self.prev_pos.copy(), "prev_known": self.prev_known.copy()}

    def load_state_dict(self, saved: dict) -> None:
        if not saved:
            self.reset()
            return
        self.prev_pos = np.array(saved["prev_pos"], dtype=np.float64)
        self.prev_known = np.array(saved["prev_known"], dtype=bool)


class ValueModel(Protocol):
    """What the planner needs from a value network (:mod:`crowdnav_dsrnn.rl.value_networks`)."""

    def value(self, state: JointState) -> torch.Tensor:
        """V(s), shape ``state.lead``."""

    def next_humans(self, state: JointState, time_step: float) -> torch.Tensor:
        """The crowd one step later, (*H, N, 5) :data:`HUMAN_FIELDS`."""


def constant_velocity(humans: torch.Tensor, time_step: float) -> torch.Tensor:
    """Humans (..., N, 5) one step later at constant velocity (CADRL's and SARL's propagation)."""
    out = humans.clone()
    out[..., 0:2] += humans[..., 2:4] * time_step
    return out


def step_discount(config: PlannerConfig, sim_config: SimConfig) -> float:
    """gamma_bar, the discount of one step: gamma ** (dt * v_pref)."""
    return config.gamma ** (sim_config.time_step * sim_config.robot.v_pref)


def monte_carlo_values(rewards: np.ndarray, discount: float) -> np.ndarray:
    """Imitation-learning targets: the discounted return from each step of one episode,
    V_t = sum_{k >= t} discount^(k - t) r_k (CrowdNav's ``update_memory``)."""
    values = np.zeros(len(rewards))
    acc = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + discount * acc
        values[t] = acc
    return values


def td_targets(reward: torch.Tensor, terminal: torch.Tensor, next_value: torch.Tensor,
               discount: float) -> torch.Tensor:
    """Reinforcement-learning targets r + gamma_bar (1 - terminal) V_target(s') (a time-limit
    truncation is not terminal: it bootstraps)."""
    return reward + discount * (1.0 - terminal.float()) * next_value


class ValuePlanner:
    """Batched lookahead over the discrete action set with a :class:`ValueModel`.

    Parameters
    ----------
    model : the value network.
    sim_config : the experiment (its reward, dt, robot radius and v_pref; holonomic only).
    config : planner settings.
    """

    def __init__(self, model: ValueModel, sim_config: SimConfig, config: PlannerConfig = PlannerConfig()):
        check_holonomic(sim_config, "value planner")
        self.model = model
        self.sim_config = sim_config
        self.config = config
        self.params = K.pack_params(sim_config)
        self.time_step = float(sim_config.time_step)
        self.actions = holonomic_actions(sim_config.robot.v_pref, config.speed_samples, config.rotation_samples)
        self.discount = step_discount(config, sim_config)

    @property
    def num_actions(self) -> int:
        return len(self.actions)

    def one_step(self, state: JointState) -> tuple[torch.Tensor, torch.Tensor, JointState]:
        """Reward (M, A), terminal (M, A) bool and the next states (robot (M, A), crowd (M, 1)) of
        every action from states with leading shape (M,)."""
        robot = state.robot.double().numpy()
        humans = state.humans.double().numpy()
        m, a = robot.shape[0], self.num_actions
        reward, outcome = np.zeros((m, a)), np.zeros((m, a), np.int64)
        pos, vel = np.zeros((m, a, 2)), np.zeros((m, a, 2))
        K.lookahead_batch(self.params, robot[:, 0:2], robot[:, 5:7], self.actions, humans[..., 0:2], humans[..., 2:4],
                          humans[..., 4], state.mask.numpy(), reward, outcome, pos, vel)
        next_robot = state.robot[:, None, :].expand(m, a, len(ROBOT_FIELDS)).clone()
        next_robot[..., 0:2] = torch.from_numpy(pos).float()
        next_robot[..., 2:4] = torch.from_numpy(vel).float()
        next_humans = self.model.next_humans(state, self.time_step)
        terminal = torch.from_numpy((outcome == K.SUCCESS) | (outcome == K.COLLISION))
        return (torch.from_numpy(reward).float(), terminal,
                JointState(next_robot, next_humans[:, None], state.mask[:, None]))

    @torch.no_grad()
    def q_values(self, state: JointState, depth: int | None = None) -> torch.Tensor:
        """Q (M, A) of states with leading shape (M,); with depth > 1 only the ``width`` actions
        kept by the search have a value, the others -inf."""
        return self._q(state, self.config.depth if depth is None else depth)

    def _q(self, state: JointState, depth: int) -> torch.Tensor:
        reward, terminal, nxt = self.one_step(state)
        live = self.discount * (~terminal).float()
        q = reward + live * self.model.value(nxt)
        if depth == 1:
            return q
        m, width = q.shape[0], min(self.config.width, self.num_actions)
        keep = q.topk(width, dim=-1).indices                                      # (M, w)
        rows = torch.arange(m)[:, None].expand(m, width)
        crowd = nxt.humans.shape[2:]
        child = JointState(nxt.robot[rows, keep].reshape(m * width, -1),
                           nxt.humans.expand(m, width, *crowd).reshape(m * width, *crowd),
                           nxt.mask.expand(m, width, crowd[0]).reshape(m * width, -1))
        # RGL's V_d(s') = V(s') / d + (d - 1) / d * max_a Q_{d-1}(s', a) for the kept children.
        planned = (self.model.value(child) / depth
                   + (depth - 1) / depth * self._q(child, depth - 1).max(dim=-1).values).reshape(m, width)
        out = torch.full_like(q, -math.inf)
        out[rows, keep] = reward[rows, keep] + live[rows, keep] * planned
        return out

    @torch.no_grad()
    def plan(self, state: JointState) -> tuple[np.ndarray, torch.Tensor]:
        """The best action index (M,) and Q (M, A) of states with leading shape (M,), planned in
        chunks of states (``config.chunk_rows``)."""
        m, rows = state.robot.shape[0], self.num_actions * max(1, state.humans.shape[-2])
        per = max(1, self.config.chunk_rows // rows) if self.config.chunk_rows else m
        if m <= per:
            q = self.q_values(state)
        else:
            q = torch.cat([self.q_values(JointState(state.robot[i:i + per], state.humans[i:i + per],
                                                    state.mask[i:i + per])) for i in range(0, m, per)])
        return q.argmax(dim=-1).numpy(), q


class ValuePlannerPolicy:
    """A value network with its planner as an episode policy (``reset``, ``act``): what the
    evaluation, the policy node and ``crowdnav graph`` run for CADRL, OM-SARL and RGL.

    Parameters
    ----------
    model : the value network.
    sim_config : the experiment it plays (holonomic, world-frame observations).
    config : planner settings.
    epsilon : probability of a uniformly random action (exploration while training; 0 to evaluate).
    rng : the generator of exploration (a fresh default one if None).
    """

    def __init__(self, model: ValueModel, sim_config: SimConfig, config: PlannerConfig = PlannerConfig(),
                 epsilon: float = 0.0, rng: np.random.Generator | None = None):
        if sim_config.observation_frame != "world":
            raise ValueError("the value planners read world-frame observations (observation_frame 'world')")
        self.planner = ValuePlanner(model, sim_config, config)
        self.estimator = VelocityEstimator(sim_config.time_step)
        self.epsilon = float(epsilon)
        self.rng = rng if rng is not None else np.random.default_rng()

    def reset(self, num_envs: int | None = None) -> None:
        self.estimator.reset(num_envs)

    def forget_slots(self, slots) -> None:
        self.estimator.forget_slots(slots)

    def observe(self, obs: dict, done=None) -> JointState:
        """The joint state (leading shape (B,)) of a batched observation; updates the velocity memory."""
        node = np.asarray(obs["robot_node"], dtype=np.float64)
        human_pos = node[:, None, 0:2] + np.asarray(obs["spatial_edges"], dtype=np.float64)
        known = np.asarray(obs["spatial_mask"]) > 0.5
        if "slot_reset" in obs:  # a new track in a slot: its velocity starts from 0 again
            self.estimator.forget(np.asarray(obs["slot_reset"]).reshape(known.shape))
        vel = self.estimator.update(human_pos, known, done)
        return JointState.from_numpy(*observation_arrays(obs, vel))

    def choose(self, state: JointState) -> np.ndarray:
        """Action indices (B,): the planner's best, or with probability epsilon a random one."""
        if self.epsilon >= 1.0:
            return self.rng.integers(0, self.planner.num_actions, size=state.robot.shape[0])
        best, _ = self.planner.plan(state)
        if self.epsilon > 0.0:
            explore = self.rng.random(len(best)) < self.epsilon
            best = np.where(explore, self.rng.integers(0, self.planner.num_actions, size=len(best)), best)
        return best

    def act(self, obs: dict, done=None) -> np.ndarray:
        """Desired velocity [vx, vy] (m/s), shape (2,) or (B, 2)."""
        batch, single = as_batch(obs)
        action = self.planner.actions[self.choose(self.observe(batch, done))]
        return action[0] if single else action


__all__ = ["ROBOT_FIELDS", "HUMAN_FIELDS", "holonomic_actions", "PlannerConfig", "JointState", "observation_arrays",
           "VelocityEstimator", "ValueModel", "constant_velocity", "step_discount", "monte_carlo_values",
           "td_targets", "ValuePlanner", "ValuePlannerPolicy"]
