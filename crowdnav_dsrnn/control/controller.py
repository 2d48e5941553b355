"""The policy node's logic without ROS: :class:`PolicyController`.

One control step (:meth:`PolicyController.step`) turns the latest robot state, tracked humans and
goal into a velocity command:

1. safety checks: a goal exists, robot state and humans are at most ``input_timeout`` old
   (everything reaching the controller has already been checked for NaN / inf, also in float32,
   and so is the observation); otherwise a zero command with the reason;
2. goal reached (distance < ``goal_tolerance``): zero command, status "reached", goal cleared (the
   same goal message again is no new goal);
3. the observation, built by the simulator's own
   :func:`~crowdnav_dsrnn.sim.observation.build_observation` from the human slots of
   :class:`~crowdnav_dsrnn.control.tracks.TrackSlots` and the human memory (FoV, last-seen
   positions, extrapolation);
4. the policy's action (DS-RNN with hidden state kept per slot, or a baseline);
5. the action as a velocity: holonomic [vx, vy] (world) -> ``linear.x/y`` in the base frame;
   unicycle [dv, dtheta] clipped as in the simulator -> ``linear.x`` = new speed and
   ``angular.z`` = dtheta / dt; then the speed and acceleration limits.

A new goal starts a new episode for the policy, exactly like a simulator reset: hidden state,
human memory and slot assignment are cleared (tracks are re-acquired from the next humans
message). Time is in seconds of whatever clock stamps the inputs; "now" is never taken to be
earlier than the newest input stamp, so a clock that lags its inputs (sim time arriving on
/clock after the data) cannot make fresh data look stale. A reordered input (older than the newest
of its stream) is dropped; a clock jump (an input more than
:data:`~crowdnav_dsrnn.control.stamps.CLOCK_JUMP` older: a restarted bag, a reset clock, or the
valid stream after one message stamped in the future) restarts every input stream and the
policy's state from it (:mod:`crowdnav_dsrnn.control.stamps`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from crowdnav_dsrnn.control import stamps
from crowdnav_dsrnn.frames import world_to_base
from crowdnav_dsrnn.control.tracks import HumanDetections, TrackSlots, fits_float32, nearest
from crowdnav_dsrnn.paths import DEFAULT_MODEL
from crowdnav_dsrnn.sim.config import SimConfig
from crowdnav_dsrnn.sim.kernels import diff_drive_command
from crowdnav_dsrnn.sim.observation import DEFAULT_HUMAN_RADIUS, HumanMemory, build_observation

HUMANS_PER_SLOT = 4
"""A humans message is cut to the nearest ``HUMANS_PER_SLOT`` x (number of human slots) humans
before slot assignment: the slots keep the nearest anyway, and the cut bounds the work per message."""
MIN_HUMANS_BYTES = 1024
"""The smallest ``max_humans_bytes``: a humans message with its DELETEALL marker and a few humans."""
WATCHDOG_LEAD = 0.05
"""Seconds (at most a tenth of ``input_timeout``) before ``input_timeout`` at which inputs count as
stale, so that a watchdog callback running up to this late still stops within ``input_timeout``."""


@dataclass(frozen=True)
class PolicyNodeConfig:
    """Parameters of the policy node (one ROS parameter per field)."""

    model: str = DEFAULT_MODEL
    """Checkpoint to run (a relative path not found from the working directory is looked up in the
    package's models/ directory), or a baseline: 'orca' or 'sf'."""
    experiment: str = ""
    """Experiment (name or YAML path) the policy drives: its dt, robot and FoV. Empty: a
    checkpoint's own training experiment, fov360 for a baseline. A checkpoint must fit the
    experiment as in ``crowdnav evaluate`` (same kinematics and dt,
    :func:`~crowdnav_dsrnn.methods.check_model_fits`)."""
    lockstep: bool = False
    """Compute one command per (robot state, humans) pair with equal stamps instead of on a timer
    of period dt; for the simulator bridge's deterministic lockstep mode."""
    nav_frame: str = "odom"
    """Frame of the robot state, the humans and the goal; inputs in other frames are rejected."""
    input_timeout: float = 0.5
    """Robot state or humans older than this (s) stop the robot; cmd_vel is zero within this time
    of the older input's stamp (a watchdog, not the next control step)."""
    goal_tolerance: float = 0.3
    """The goal counts as reached within this distance (m); the simulator's success radius is the
    robot radius (0.3 m), the paper's robot used 0.6 m."""
    max_linear_speed: float = 1.0
    """Largest commanded linear speed (m/s); holonomic commands are norm-clipped. Below the speed the
    model was trained to drive (its robot's v_pref) the node warns at start; `crowdnav graph` raises
    it to the simulated robot's own limits."""
    max_angular_speed: float = 1.0
    """Largest commanded |angular.z| (rad/s)."""
    max_linear_accel: float = 0.0
    """Largest change of the commanded linear velocity (m/s^2); 0 = no limit. Safety stops are
    immediate."""
    max_angular_accel: float = 0.0
    """Largest change of the commanded angular velocity (rad/s^2); 0 = no limit."""
    track_timeout: float = 5.0
    """A track missing from the humans messages keeps its slot (extrapolated) for this long (s)."""
    stamped_cmd_vel: bool = False
    """Publish cmd_vel as geometry_msgs/TwistStamped (stamp: now, frame_id: base_frame), as
    ros2_control's diff_drive_controller takes it, instead of geometry_msgs/Twist."""
    base_frame: str = "base_link"
    """frame_id of the stamped commands (stamped_cmd_vel)."""
    max_humans_bytes: int = 524288
    """A humans message larger than this (serialized bytes) is dropped before it is deserialised,
    with a throttled warning, which bounds the work per message (the humans then go stale as if the
    message were lost). A tracked human's marker is about 230 bytes and takes about 0.14 ms to
    deserialise (bench/humans_message_cost.py): the default, 512 KiB, is about 2,200 humans, about
    0.3 s, twice a station crowd of 1,000 tracked people (232 kB); the policy keeps the nearest 4
    per human slot anyway."""

    def __post_init__(self) -> None:
        if not self.model:
            raise ValueError("model must name a checkpoint or a baseline ('orca', 'sf')")
        if not self.nav_frame or not self.base_frame:
            raise ValueError("nav_frame and base_frame must not be empty")
        positive = ("input_timeout", "max_linear_speed", "max_angular_speed", "track_timeout")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        for name in ("goal_tolerance", "max_linear_accel", "max_angular_accel"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {value}")
        if self.max_humans_bytes < MIN_HUMANS_BYTES:
            raise ValueError(f"max_humans_bytes must be at least {MIN_HUMANS_BYTES} (an empty humans message), "
                             f"got {self.max_humans_bytes}")


def _tighter(a: float, b: float) -> float:
    """The tighter of two acceleration limits where 0 means none."""
    if a <= 0.0:
        return b
    if b <= 0.0:
        return a
    return min(a, b)


def load_policy_for_node(config: PolicyNodeConfig) -> tuple[Any, SimConfig, str]:
    """The policy, the experiment it drives and a description, from ``config.model`` on
    ``config.experiment`` (empty: a checkpoint's training experiment, fov360 for a baseline).

    Raises
    ------
    ModelNotFoundError, crowdnav_dsrnn.rl.checkpoint.CheckpointError, ValueError
        Also a ValueError, one line, for a checkpoint that does not fit the experiment.
    """
    from crowdnav_dsrnn.methods import load_method

    try:
        method = load_method(config.model, config.experiment or None)
    except SystemExit as exc:  # check_model_fits speaks to a command line; a node reports a ValueError
        raise ValueError(str(exc).removeprefix("error: ")) from None
    return method.policy, method.sim_config, method.description


@dataclass
class RobotState:
    """The robot in the navigation frame, as the localization node publishes it."""

    stamp: float
    """Measurement time (s)."""
    position: np.ndarray
    """(2,) m."""
    velocity: np.ndarray
    """(2,) world-frame velocity (m/s)."""
    theta: float
    """Heading (rad)."""

    def __post_init__(self) -> None:
        self.position = np.asarray(self.position, dtype=np.float64).reshape(2)
        self.velocity = np.asarray(self.velocity, dtype=np.float64).reshape(2)
        self.theta = float(self.theta)
        values = np.concatenate([self.position, self.velocity, [self.theta, self.stamp]])
        if not np.all(np.isfinite(values)):
            raise ValueError("robot state contains NaN or inf")
        if not fits_float32(values[:5]):
            raise ValueError("robot state is beyond the float32 range of the policy")


@dataclass
class Goal:
    """A navigation goal."""

    stamp: float
    position: np.ndarray

    def __post_init__(self) -> None:
        self.position = np.asarray(self.position, dtype=np.float64).reshape(2)
        if not (np.all(np.isfinite(self.position)) and math.isfinite(self.stamp)):
            raise ValueError("goal contains NaN or inf")
        if not fits_float32(self.position):
            raise ValueError("goal is beyond the float32 range of the policy")

    def same_as(self, other: "Goal | None") -> bool:
        return other is not None and other.stamp == self.stamp and np.array_equal(other.position, self.position)


@dataclass
class Command:
    """One control step's output."""

    linear_x: float = 0.0
    """Base frame (m/s)."""
    linear_y: float = 0.0
    """Base frame (m/s); holonomic models only."""
    angular_z: float = 0.0
    """rad/s; unicycle models only."""
    stop_reason: str | None = None
    """Why the command is a stop (None for a policy command)."""
    action: np.ndarray | None = None
    """The policy's raw action (holonomic world [vx, vy] or unicycle [dv, dtheta]), if it ran."""


def slower_than_trained(robot, config: PolicyNodeConfig) -> list[str]:
    """What the node's limits (``config``) take away from the robot a policy was trained for
    (``robot``, a :class:`~crowdnav_dsrnn.sim.config.RobotConfig`): one line per limit below the
    robot's own, for the node to log as a warning (commands stay inside the node's limits)."""
    notes = []
    if config.max_linear_speed < robot.v_pref:
        notes.append(f"max_linear_speed {config.max_linear_speed:g} m/s is below the speed the policy was trained "
                     f"to drive (v_pref {robot.v_pref:g} m/s): its commands are capped there")
    if robot.kinematics == "diff_drive" and config.max_angular_speed < robot.max_angular_speed:
        notes.append(f"max_angular_speed {config.max_angular_speed:g} rad/s is below the turn rate the policy was "
                     f"trained with ({robot.max_angular_speed:g} rad/s): its commands are capped there")
    return notes


class PolicyController:
    """Policy + observation + safety + limits for one robot (see the module docstring).

    Parameters
    ----------
    policy : an :class:`~crowdnav_dsrnn.rl.rollout.EpisodePolicy` driving one environment: a
        baseline, or a network in a :class:`~crowdnav_dsrnn.rl.rollout.TorchPolicyAdapter` (whose
        ``forget_slots`` is called for the slots whose human changed).
    sim_config : the experiment the policy was trained for / configured with: dt, robot radius,
        v_pref, kinematics, FoV, number of human slots, dummy position.
    config : the node parameters.
    """

    def __init__(self, policy, sim_config: SimConfig, config: PolicyNodeConfig):
        self.policy = policy
        self.sim_config = sim_config
        self.config = config
        self.dt = sim_config.time_step
        self.fov = math.radians(sim_config.robot.fov_deg)
        self.holonomic = sim_config.robot.kinematics == "holonomic"
        self.slots = TrackSlots(sim_config.humans.max_humans, config.track_timeout)
        self.goal: Goal | None = None
        self._reached: Goal | None = None  # the goal last reached (cleared from self.goal)
        self.status = "idle"
        self.robot: RobotState | None = None
        self.humans_stamp: float | None = None
        self._newest_stamp = -math.inf
        self._consumed_stamp = -math.inf  # robot stamp of the last step (lockstep: one step per stamp)
        self._robot_order = stamps.StampOrder()
        self._humans_order = stamps.StampOrder()
        self.humans_dropped = 0
        """Humans of the latest humans message beyond the nearest (see HUMANS_PER_SLOT)."""
        self._memory_stamp: float | None = None  # robot stamp of the last observation
        self._last_velocity = np.zeros(2)  # last command: holonomic world [vx, vy], unicycle [v, omega]
        self._reset_episode()

    # -- inputs -------------------------------------------------------------------------
    def set_config(self, config: PolicyNodeConfig) -> None:
        """Apply changed parameters (limits, timeouts, tolerance)."""
        self.config = config
        self.slots.timeout = config.track_timeout

    def set_goal(self, goal: Goal) -> bool:
        """Take a goal; returns False for a repeat (same stamp and position) of the current goal or
        of the goal just reached (the same message again, as the sim bridge re-publishes it to
        probe that the policy is alive: it must not send a robot at its goal off once more).

        A new goal resets the hidden state, the human memory and the slots; the robot waits for
        the next humans message before it moves.
        """
        if goal.same_as(self.goal) or goal.same_as(self._reached):
            return False
        self.goal, self._reached = goal, None
        self.status = "active"
        self._reset_episode()
        return True

    def update_robot(self, state: RobotState) -> str:
        """Take a robot state. Returns the stamp verdict of :mod:`~crowdnav_dsrnn.control.stamps`:
        "stale" (a reordered message, dropped), "jump" (a clock jump: taken after
        :meth:`_clock_jump`), else "new" or "repeat"."""
        verdict = self._robot_order.check(state.stamp)
        if verdict == stamps.STALE:
            return verdict
        if verdict == stamps.JUMP:
            self._clock_jump(self._robot_order, state.stamp)
        self.robot = state
        self._newest_stamp = max(self._newest_stamp, state.stamp)
        return verdict

    def update_humans(self, detections: HumanDetections) -> str:
        """Take a humans message; returns the stamp verdict as :meth:`update_robot`."""
        verdict = self._humans_order.check(detections.stamp)
        if verdict == stamps.STALE:
            return verdict
        if verdict == stamps.JUMP:
            self._clock_jump(self._humans_order, detections.stamp)
        robot_position = None if self.robot is None else self.robot.position
        kept = nearest(detections, HUMANS_PER_SLOT * self.slots.num_slots, robot_position)
        self.humans_dropped = len(detections.ids) - len(kept.ids)
        self.slots.update(kept, robot_position)
        self.humans_stamp = detections.stamp
        self._newest_stamp = max(self._newest_stamp, detections.stamp)
        return verdict

    def _clock_jump(self, stream: stamps.StampOrder, stamp: float) -> None:
        """Restart every input stream on the timeline that ``stream`` jumped to at ``stamp``: what
        came before (robot state, tracks, memory, hidden state, the newest stamp) is forgotten,
        the goal is kept."""
        for order in (self._robot_order, self._humans_order):
            if order is not stream:
                order.reset()
        self.robot = None
        self._newest_stamp = stamp
        self._consumed_stamp = -math.inf
        self._reset_episode()

    def lockstep_ready(self) -> bool:
        """A robot state and humans with the same stamp, newer than the last step, are waiting."""
        return (self.robot is not None and self.humans_stamp is not None
                and self.robot.stamp == self.humans_stamp and self.robot.stamp > self._consumed_stamp)

    # -- the control step ------------------------------------------------------------------
    def step(self, now: float) -> Command:
        """One control step at time ``now`` (s); always returns a command (a stop when unsafe)."""
        cfg = self.config
        now = max(now, self._newest_stamp)
        if self.robot is not None:
            self._consumed_stamp = max(self._consumed_stamp, self.robot.stamp)
        if self.goal is None:
            return self._stop("no goal")
        # The same comparison as input_deadline's, so that the watchdog and the step agree.
        if self.robot is None or now >= self.robot.stamp + self._stale_age():
            return self._stop("robot state missing or older than input_timeout")
        if self.humans_stamp is None or now >= self.humans_stamp + self._stale_age():
            return self._stop("humans missing or older than input_timeout")
        robot = self.robot
        if float(np.hypot(*(self.goal.position - robot.position))) < cfg.goal_tolerance:
            self.goal, self._reached = None, self.goal
            self.status = "reached"
            return self._stop("goal reached")

        with np.errstate(over="ignore", invalid="ignore"):  # overflows are caught just below
            obs = self._observe(robot)
        if not all(np.all(np.isfinite(v)) for v in obs.values()):
            return self._stop("observation is not finite in float32 (inputs too far apart)")
        action = np.asarray(self.policy.act(obs, np.array([self._episode_start])), dtype=np.float64)
        self._episode_start = False
        action = action.reshape(2) if action.size == 2 else action
        if action.shape != (2,) or not np.all(np.isfinite(action)):
            # The recurrent state is as non-finite as the output by now: without a fresh start
            # the policy would never recover once the inputs are valid again.
            self._reset_policy()
            return self._stop("policy output is not a finite 2-vector (policy state reset)")
        command = self._command(action, robot)
        command.action = action
        return command

    def warm_up(self) -> None:
        """Run the observation builder and the policy once on a made-up state (the robot at the
        origin, its goal 5 m ahead, nobody around), then forget it all: the first real step does
        not pay for the compiled code's first call (numba's compile or cache load, torch's first
        forward), which on a loaded machine can take longer than a lockstep answer may."""
        goal, memory, memory_stamp = self.goal, self.memory, self._memory_stamp
        try:
            self.goal = Goal(0.0, (5.0, 0.0))
            with np.errstate(over="ignore", invalid="ignore"):
                obs = self._observe(RobotState(0.0, np.zeros(2), np.zeros(2), 0.0))
            self.policy.act(obs, np.array([True]))
        finally:
            self.goal, self.memory, self._memory_stamp = goal, memory, memory_stamp
            self._reset_policy()

    def _stale_age(self) -> float:
        timeout = self.config.input_timeout
        return timeout - min(WATCHDOG_LEAD, 0.1 * timeout)

    def input_deadline(self) -> float | None:
        """When (s, on the inputs' clock) the older of the robot state and the humans goes stale, so
        that the robot must be stopped; None while it is not driven (no goal, an input missing, or
        the last command a stop). The node's watchdog runs :meth:`watchdog` then: a stop never
        waits for the next control step, ``input_timeout`` is an upper bound."""
        if self.goal is None or self.robot is None or self.humans_stamp is None or not np.any(self._last_velocity):
            return None
        if self.robot.stamp < self.goal.stamp:
            # A robot state from before the goal (the new goal's is on its way): the robot is driven
            # on the old goal's last command, and the next command, not this state, decides. (In
            # the sim bridge's lockstep the old state is two steps old at a new episode's first
            # humans; a stop then would be taken for the first state's answer.)
            return None
        return min(self.robot.stamp, self.humans_stamp) + self._stale_age()

    def watchdog(self, now: float) -> Command | None:
        """A stop if the robot is driven on inputs that are stale at ``now`` (s), else None."""
        deadline = self.input_deadline()
        if deadline is None or max(now, self._newest_stamp) < deadline:
            return None
        return self._stop("robot state or humans older than input_timeout (watchdog)")

    def _observe(self, robot: RobotState) -> dict[str, np.ndarray]:
        """The batch-of-one observation of the current slots (updates the human memory)."""
        self.slots.expire(robot.stamp)
        freed = self.slots.pop_freed()
        if freed:
            self.memory.clear((0, freed))
            forget_slots = getattr(self.policy, "forget_slots", None)  # baselines keep nothing per slot
            if forget_slots is not None:
                forget_slots(freed)
        elapsed = 0.0 if self._memory_stamp is None else max(0.0, robot.stamp - self._memory_stamp)
        self._memory_stamp = robot.stamp

        s, mem = self.slots, self.memory
        detected = s.detected
        # A lost track the robot remembers goes in at exactly the position the builder would
        # extrapolate it to, so its memory evolves as for a human out of view; a lost track never
        # seen (it was only ever outside the FoV) has nothing to remember.
        lost = s.occupied & ~detected & mem.seen[0]
        extrapolated = mem.position[0] + mem.velocity[0] * elapsed
        lost2 = lost[:, None]
        human_pos = np.where(lost2, extrapolated, s.position)
        human_vel = np.where(lost2, mem.velocity[0], s.velocity)
        human_radius = np.where(lost, mem.radius[0], np.where(detected, s.radius, DEFAULT_HUMAN_RADIUS))
        present = detected | lost
        r = self.sim_config.robot
        obs, self.memory = build_observation(
            robot.position[None], robot.velocity[None], np.array([robot.theta]), r.radius, r.v_pref,
            self.goal.position[None], human_pos[None], human_vel[None], human_radius[None], present[None],
            self.fov, mem, np.array([elapsed]), self.sim_config.dummy_position, r.camera_yaw,
            frame=self.sim_config.observation_frame, fixed_heading=self.sim_config.fixed_heading)
        obs["visible"][0, lost] = 0.0
        return obs

    def _command(self, action: np.ndarray, robot: RobotState) -> Command:
        cfg, r = self.config, self.sim_config.robot
        if self.holonomic:
            velocity = action.copy()
            speed = float(np.hypot(*velocity))
            limit = min(cfg.max_linear_speed, r.v_pref)
            if speed > limit:
                velocity = velocity / speed * limit
            if cfg.max_linear_accel > 0.0:
                change = velocity - self._last_velocity
                max_change = cfg.max_linear_accel * self.dt
                norm = float(np.hypot(*change))
                if norm > max_change:
                    velocity = self._last_velocity + change / norm * max_change
            self._last_velocity = velocity
            linear = world_to_base(velocity, robot.theta)
            return Command(float(linear[0]), float(linear[1]), 0.0)
        if r.kinematics == "diff_drive":
            # The simulator's mapping itself, inside the tighter of the model's and the node's limits.
            v, omega = diff_drive_command(
                float(action[0]), float(action[1]), float(self._last_velocity[0]), float(self._last_velocity[1]),
                r.min_speed, min(r.v_pref, cfg.max_linear_speed), min(r.max_angular_speed, cfg.max_angular_speed),
                _tighter(r.max_linear_accel, cfg.max_linear_accel),
                _tighter(r.max_angular_accel, cfg.max_angular_accel), self.dt)
            self._last_velocity = np.array([v, omega])
            return Command(float(v), 0.0, float(omega))
        # Unicycle: the simulator's kinematics (crowdnav_dsrnn.sim.kernels.robot_motion).
        dv = min(max(action[0], -r.max_delta_v), r.max_delta_v)
        dtheta = min(max(action[1], -r.max_delta_theta), r.max_delta_theta)
        speed = robot.velocity[0] * math.cos(robot.theta) + robot.velocity[1] * math.sin(robot.theta)
        v = min(max(speed + dv, -r.v_pref), r.v_pref)
        omega = dtheta / self.dt
        v = min(max(v, -cfg.max_linear_speed), cfg.max_linear_speed)
        omega = min(max(omega, -cfg.max_angular_speed), cfg.max_angular_speed)
        last_v, last_omega = self._last_velocity
        if cfg.max_linear_accel > 0.0:
            step = cfg.max_linear_accel * self.dt
            v = min(max(v, last_v - step), last_v + step)
        if cfg.max_angular_accel > 0.0:
            step = cfg.max_angular_accel * self.dt
            omega = min(max(omega, last_omega - step), last_omega + step)
        self._last_velocity = np.array([v, omega])
        return Command(float(v), 0.0, float(omega))

    def _stop(self, reason: str) -> Command:
        self._last_velocity = np.zeros(2)
        return Command(stop_reason=reason)

    def _reset_policy(self) -> None:
        self.policy.reset(1)
        self._episode_start = True

    def _reset_episode(self) -> None:
        self._reset_policy()
        self.slots.reset()
        self.slots.pop_freed()
        self.memory = HumanMemory.empty((1, self.slots.num_slots))
        self._memory_stamp = None
        # The slots are empty until the next humans message: no step may take that for "nobody".
        self.humans_stamp = None
