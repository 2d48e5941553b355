"""The sim bridge's logic without ROS: CrowdSim episodes one after another, and when to step.

:class:`EpisodeRunner` plays the test cases ``first_case .. first_case + num_episodes - 1``
(seeds :func:`crowdnav_dsrnn.seeds.case_seeds`) in a one-environment
:class:`~crowdnav_dsrnn.sim.batch.BatchCrowdSim` and measures each episode with the
:class:`~crowdnav_dsrnn.sim.metrics.EpisodeMeter` of :func:`crowdnav_dsrnn.rl.rollout.run_episodes`, so the ROS graph's results compare one to one with the pure-simulator evaluation.

:class:`Stepper` decides when to publish and step. Sim time advances by dt per step and per
episode start, from dt (never 0, which a ROS clock reads as "no time yet"); stamps are integer
nanoseconds. An episode goes

1. publish the goal (stamped with the episode's first state) and wait until the policy node
   acknowledges it on its goal status (re-published every second; ``goal_ack_timeout``), so the
   policy has reset before it sees the episode's first state;
2. publish a state (odometry, humans, scene markers, then the clock); then
   - lockstep: wait for the policy's one ``cmd_vel`` answer (``answer_timeout``: zero action and a
     warning), pace to ``real_time_factor`` (0 = no pacing), step, publish the next state;
   - real time: step every dt / real_time_factor with the latest ``cmd_vel`` (zero if none arrived
     within ``answer_timeout``). The clock also ticks at mid-step and states are stamped half a
     step off the dt grid, so a policy timer of period dt on sim time samples between two states,
     with both the odometry and the humans of the last one in, as on an unsynchronised robot
     (on the grid it would fire as the data goes out, and pair new humans with old odometry);
3. the step that ends the episode publishes its outcome instead of a state (the policy never
   answers a terminal state, so no command is in flight when the next episode starts).

**Scored episodes.** An outcome is the policy's only if the policy drove the whole episode. A step
whose action the simulator had to make up is a *missed command*: in lockstep a state not answered
within ``answer_timeout``; in real time a step at which the policy's last command of the episode
is older than ``answer_timeout`` and was not a stop (the policy node, stopped, sends one zero
command and then nothing: holding it is the policy's decision), or at which no command has come
for ``answer_timeout`` since the episode's first state (until then the robot waits for the first
command, as a robot does; the previous episode's command is not used). Each record carries
``answer_timeouts`` (the missed commands), ``goal_acknowledged`` (the policy acknowledged the goal
before the first state, so it knew where to go) and ``scored``: both held. An episode that is not
scored keeps its outcome and metrics in the record, is logged with the reason, is counted apart
in /diagnostics, and is left out of every rate and mean of
:func:`crowdnav_dsrnn.eval.evaluate.summarize`, which reports the number (``unscored``).

Before the first episode, lockstep also waits for the graph (the node reports when its
publishers and the cmd_vel subscription are matched). In lockstep without timeouts the
episode depends on nothing but the seed and the policy, whatever the machine's speed.

A policy that stopped answering (killed, hung, or ignoring the simulator's messages) is a dead
peer. The stepper waits on the policy for its goal acknowledgement, in lockstep for each answer,
and in real time for the whole episode: a policy that drives sends a command every control period,
and when nothing has come from it for :data:`PROBE_PERIOD` the stepper re-publishes the goal
(``probe_goal``, once per period), which a live policy node answers with its goal status (it
answers every goal message, repeats included, without resetting), so a stopped policy stays
heard. When, during a wait, nothing has come from the policy (no cmd_vel, no goal status) for
``peer_timeout`` wall seconds, counted from its last message or the wait's beginning if later,
the phase becomes ``peer_lost`` and the run stops there, mid-episode too: the episode in play gets
no outcome (a frozen robot's episode is no result), and the node exits with an error. Missed
commands before that step with a zero action, as above. Time the lockstep stepper spends on its
own (pacing after an answer) is not a wait, and a policy never heard from nor connected is
absent, not dead (real time has no graph wait: the policy may start later); its episodes are not
scored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_dsrnn.frames import base_to_world
from crowdnav_dsrnn.seeds import MAX_TEST_CASES
from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import SimConfig
from crowdnav_dsrnn.sim.metrics import EpisodeMeter
from perception.camera import CameraMount

GOAL_REPUBLISH_PERIOD = 1.0  # s (wall) between goal re-publications while waiting for the ack
PROBE_PERIOD = 1.0
"""Wall s of silence from the policy, in real time, after which the goal is re-published as a
liveness probe (and again each period): far below ``peer_timeout``, far above a control period."""
WATCHDOG_PERIOD = 0.05  # s (wall): timeouts and goal re-publication checks in lockstep


@dataclass(frozen=True)
class CrowdSimNodeConfig:
    """Parameters of the crowdsim node (one ROS parameter per field)."""

    experiment: str = "fov360"
    """Experiment name (fov90 ... group20) or YAML path."""
    first_case: int = 0
    """First test case k (seed ``TEST_SEED_OFFSET + k``, :mod:`crowdnav_dsrnn.seeds`)."""
    num_episodes: int = 10
    """Number of test cases to run, k .. k + num_episodes - 1."""
    real_time_factor: float = 1.0
    """Sim seconds per wall second; 0 = as fast as the policy answers (lockstep only)."""
    lockstep: bool = True
    """Step only when the policy has answered the last state (deterministic); False = step on a
    timer with the latest cmd_vel, like a real robot."""
    policy_phase: float = 0.5
    """Real time: the fraction of a step between publishing a state (with its camera frame) and the
    clock tick on the dt grid that fires the policy's timer, i.e. the time perception has for the
    frame before the policy reads its humans (a multiple of 1/8 in (0, 1); 0.5 = half a step). The
    synthetic camera renders one frame per step, so a frame not processed by then is a step old
    when the policy reads it."""
    answer_timeout: float = 5.0
    """Wall seconds to wait for a cmd_vel (lockstep), or the age after which the last cmd_vel is
    ignored (real time); the action is then zero."""
    goal_ack_timeout: float = 10.0
    """Wall seconds to wait for the policy's goal acknowledgement before starting anyway."""
    peer_timeout: float = 60.0
    """Wall seconds without a cmd_vel or goal status from the policy while waiting on it (its goal
    acknowledgement, its answer in lockstep, its commands or its answers to the goal re-published
    each second of silence in real time) after which it counts as dead: logged once, no outcome for
    the episode in play, and the node exits with code 1."""
    start_topic: str = ""
    """If set, wait for a message on this topic (std_msgs/String, latched) before the first
    episode: ``crowdnav graph --record`` sends it once its recorder is connected to every topic,
    so that no state is published before the recorder can take it ("" = start at once)."""
    apply_fov: bool = False
    """Publish only the humans inside the robot's FoV (as a camera would); False = all (the policy
    applies its FoV itself, exactly as the simulator does)."""
    nav_frame: str = "odom"
    """frame_id of the humans, the goal and the scene markers (the world frame)."""
    gif_path: str = ""
    """Write a GIF of one episode here ("" = none)."""
    gif_episode: int = 0
    """Which episode of the run (0-based) the GIF shows."""
    camera: bool = False
    """Publish a synthetic RGB-D camera on the robot with each state (realsense-ros topics: D435
    colour rgb8, aligned depth 16UC1 mm, camera_info) so a perception node can be in the loop."""
    camera_xyz: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Position (m) of the synthetic camera's camera_link (x forward, z up) in the robot base frame."""
    camera_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Orientation (roll, pitch, yaw; rad) of the synthetic camera's camera_link in the robot base frame."""
    lidar: str = ""
    """Publish a simulated 2D lidar's sensor_msgs/LaserScan on ``scan`` (frame ``laser``): a profile
    of :data:`perception.lidar.LIDAR_PROFILES` (rplidar_a1, rplidar_a2, rplidar_a3, lds_02), "" = none.
    Scans come at the lidar's own rate, rendered at the states interpolated to their times
    (:class:`sim_bridge.synthetic_lidar.ScanClock`), each published before the state that follows
    it; each episode plays in a room with clutter along its walls (``lidar_clutter``)."""
    lidar_xyz: tuple[float, float, float] = (0.0, 0.0, 0.25)
    """Position (m) of the laser frame in the robot base frame; z is the beam plane's height
    (below 0.8 m it cuts people's legs)."""
    lidar_yaw: float = 0.0
    """Yaw (rad) of the laser frame in the robot base frame."""
    lidar_clutter: float = 0.5
    """Clutter objects per metre of the room's walls (:meth:`sim_bridge.synthetic_lidar.Clutter.room`:
    table and chair legs, bins, pillars); 0 = bare walls."""

    def __post_init__(self) -> None:
        if not self.experiment or not self.nav_frame:
            raise ValueError("experiment and nav_frame must not be empty")
        if self.first_case < 0 or self.num_episodes < 1 or self.first_case + self.num_episodes > MAX_TEST_CASES:
            raise ValueError(f"test cases must lie in 0..{MAX_TEST_CASES - 1}, got first_case={self.first_case}, "
                             f"num_episodes={self.num_episodes}")
        if not (math.isfinite(self.real_time_factor) and self.real_time_factor >= 0.0):
            raise ValueError(f"real_time_factor must be >= 0, got {self.real_time_factor}")
        if self.real_time_factor == 0.0 and not self.lockstep:
            raise ValueError("real_time_factor 0 (as fast as possible) needs lockstep: true")
        if not (0.0 < self.policy_phase < 1.0 and float(self.policy_phase * PHASE_GRID).is_integer()):
            raise ValueError(f"policy_phase must be a multiple of 1/{PHASE_GRID} in (0, 1), got {self.policy_phase}")
        for name in ("answer_timeout", "goal_ack_timeout", "peer_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not 0 <= self.gif_episode < self.num_episodes:
            raise ValueError(f"gif_episode must be in 0..{self.num_episodes - 1}, got {self.gif_episode}")
        CameraMount(tuple(self.camera_xyz), tuple(self.camera_rpy))  # validates the mount
        if self.lidar:
            from perception.lidar import lidar_profile

            lidar_profile(self.lidar)  # an unknown name: a one-line error naming the known ones
            self.lidar_mount()
            if not (math.isfinite(self.lidar_clutter) and self.lidar_clutter >= 0.0):
                raise ValueError(f"lidar_clutter must be >= 0, got {self.lidar_clutter}")

    def lidar_mount(self):
        """The :class:`~perception.lidar.LidarMount` of ``lidar_xyz`` and ``lidar_yaw``."""
        from perception.lidar import LidarMount

        x, y, z = (float(v) for v in self.lidar_xyz)
        return LidarMount((x, y), float(self.lidar_yaw), z)


@dataclass
class SimFrame:
    """What the robot's drivers would report at one instant (world frame = navigation frame)."""

    stamp_ns: int
    robot_position: np.ndarray
    """(2,) m."""
    robot_velocity: np.ndarray
    """(2,) world frame, m/s."""
    robot_theta: float
    yaw_rate: float
    """rad/s over the last step."""
    robot_radius: float
    goal: np.ndarray
    """(2,)."""
    human_ids: np.ndarray
    """(K,) track ids = simulator slot indices."""
    human_positions: np.ndarray
    """(K, 2)."""
    human_velocities: np.ndarray
    """(K, 2) m/s, world frame."""
    human_radii: np.ndarray
    """(K,)."""
    human_visible: np.ndarray
    """(K,) bool, inside the robot's FoV."""
    fov: float
    """rad."""


class EpisodeRunner:
    """Test cases one after another in a one-environment simulator, with run_episodes' metrics.

    Parameters
    ----------
    sim_config : the experiment.
    seeds : one episode per seed, in order.
    cases : the test case number of each seed (for the records).
    gif_path, gif_index : write a GIF of episode ``gif_index`` (0-based) to ``gif_path``.
    title : GIF title prefix.
    gamma : as in :func:`~crowdnav_dsrnn.rl.rollout.run_episodes`.
    clock_offset_ns : added to every stamp (real time: (1 - policy_phase) of a step, so the policy's tick is on the dt grid).
    """

    def __init__(self, sim_config: SimConfig, seeds: list[int], cases: list[int] | None = None,
                 gif_path: str | Path | None = None, gif_index: int = 0, title: str = "",
                 gamma: float = 0.99, clock_offset_ns: int = 0):
        self.config = sim_config
        self.seeds = [int(s) for s in seeds]
        self.cases = list(cases) if cases is not None else list(range(len(self.seeds)))
        self.sim = BatchCrowdSim(sim_config, 1)
        self.dt = sim_config.time_step
        self.dt_ns = int(round(self.dt * 1e9))
        self.clock_offset_ns = int(clock_offset_ns)
        self.index = -1
        self.clock_steps = 0
        self.gif_path = Path(gif_path) if gif_path else None
        self.gif_index = gif_index
        self.title = title
        self.meter = EpisodeMeter(self.sim, gamma)
        self.frames: list[dict] = []
        self.yaw_rate = 0.0

    @property
    def stamp_ns(self) -> int:
        """Sim time of the current state (ns)."""
        return self.clock_steps * self.dt_ns + self.clock_offset_ns

    @property
    def finished(self) -> bool:
        return self.index >= len(self.seeds)

    def start_next(self) -> bool:
        """Reset to the next seed; False when every episode has been played."""
        self.index += 1
        if self.finished:
            return False
        self.sim.reset(seeds=[self.seeds[self.index]])
        self.clock_steps += 1
        self.meter.clear(0)
        self.yaw_rate = 0.0
        self.frames = [self.sim.snapshot(0)] if self._recording else []
        return True

    @property
    def _recording(self) -> bool:
        return self.gif_path is not None and self.index == self.gif_index

    def frame(self) -> SimFrame:
        s = self.sim.state
        present = np.flatnonzero(s.human_present[0])
        return SimFrame(
            stamp_ns=self.stamp_ns, robot_position=s.robot_pos[0].copy(), robot_velocity=s.robot_vel[0].copy(),
            robot_theta=float(s.robot_theta[0]), yaw_rate=self.yaw_rate, robot_radius=self.config.robot.radius,
            goal=s.robot_goal[0].copy(), human_ids=present.astype(np.int64),
            human_positions=s.human_pos[0, present].copy(), human_velocities=s.human_vel[0, present].copy(),
            human_radii=s.human_radius[0, present].copy(),
            human_visible=self.sim.observation["visible"][0, present] > 0.5, fov=self.sim.fov)

    def action_from_twist(self, linear_x: float, linear_y: float, angular_z: float) -> np.ndarray:
        """The simulator action of a base-frame Twist at the current state.

        Holonomic: the base-frame velocity in the world frame. Unicycle: [new speed - current
        speed, angular.z * dt], which the simulator clips as usual. Diff-drive: the normalised
        action of target [linear.x, angular.z] (the policy node already applied the same limits).
        """
        s = self.sim.state
        theta = float(s.robot_theta[0])
        if self.config.robot.kinematics == "holonomic":
            return base_to_world((linear_x, linear_y), theta)
        if self.config.robot.kinematics == "diff_drive":
            r = self.config.robot
            return np.array(K.diff_drive_action(linear_x, angular_z, r.min_speed, r.v_pref, r.max_angular_speed))
        return np.array([linear_x - float(s.robot_speed[0]), angular_z * self.dt])

    def step(self, action) -> dict[str, Any] | None:
        """Advance by dt with ``action`` (2,); the episode's record when it ends, else None."""
        self.meter.before_step()
        _, reward, terminated, truncated, outcome = self.sim.step(np.asarray(action, dtype=np.float64).reshape(1, 2))
        self.meter.after_step(reward)
        self.clock_steps += 1
        self.yaw_rate = float(self.meter.turn[0]) / self.dt
        if self._recording:
            self.frames.append(self.sim.snapshot(0))
        if not (terminated[0] or truncated[0]):
            return None
        return self._record(int(outcome[0]))

    def _record(self, code: int) -> dict[str, Any]:
        record = {"episode": self.index, "case": self.cases[self.index],
                  **self.meter.record(0, self.seeds[self.index], code)}
        if self._recording:
            from crowdnav_dsrnn.sim import render

            title = f"{self.title}case {record['case']}: {record['outcome']}"
            record["gif"] = str(render.save_gif(self.frames, self.gif_path, title, stride=2))
        return record


@dataclass
class Events:
    """What the node must do after a Stepper call, in this order."""

    outcomes: list[dict[str, Any]] = field(default_factory=list)
    """Finished episodes' records, to publish."""
    publish_goal: bool = False
    """Publish the current episode's goal (and the clock)."""
    publish_state: bool = False
    """Publish the current state: clock, odometry, humans, scene."""
    clock_ns: int | None = None
    """Publish only the clock, at this time (real time: the mid-step tick)."""
    probe_goal: bool = False
    """Re-publish the current episode's goal alone (real time: a liveness probe, not a new episode)."""
    warnings: list[tuple[str, str]] = field(default_factory=list)
    """(kind, message): kinds "ack timeout", "answer timeout"."""
    peer_lost: str | None = None
    """Why the policy counts as dead (the run stops here): the error to report, once."""
    done: bool = False
    """Every episode has been played."""


PHASE_GRID = 8
"""``policy_phase`` takes multiples of 1 / PHASE_GRID (the real-time timer then runs at that many
calls per step; 2 for the default half step)."""


def timer_calls_per_step(phase: float) -> int:
    """The fewest timer calls per step (2, 4 or 8) that put the policy's clock tick at ``phase``."""
    return next(m for m in (2, 4, PHASE_GRID) if float(phase * m).is_integer())


class Stepper:
    """When the sim bridge publishes and steps (see the module docstring). Times ``now`` are wall
    seconds of a monotonic clock."""

    WAIT_GRAPH, WAIT_ACK, WAIT_ANSWER, RUNNING, DONE = "wait_graph", "wait_ack", "wait_answer", "running", "done"
    PEER_LOST = "peer_lost"

    def __init__(self, config: CrowdSimNodeConfig, runner: EpisodeRunner):
        self.config = config
        self.runner = runner
        self.phase = self.WAIT_GRAPH
        self._cmd = np.zeros(3)
        self._cmd_time = -math.inf
        self._answered = False
        self._state_time = -math.inf
        self._ack_start = self._goal_time = -math.inf
        self._goal_stamp_ns = -1
        self._calls = 0  # real time: timer calls since the last state
        self._timeouts = 0  # the episode's missed commands
        self._acknowledged = False  # the episode's goal, before its first state
        self._episode_time = -math.inf  # wall time of the episode's first state
        self._heard = -math.inf  # wall time of the policy's last message (or of its connection)
        self._waiting = False  # the stepper waits on the policy
        self._wait_start = -math.inf
        self._probe_time = -math.inf

    @property
    def goal_stamp_ns(self) -> int:
        """Stamp of the current episode's goal (= its first state)."""
        return self._goal_stamp_ns

    @property
    def period(self) -> float:
        """Wall seconds per step when paced (inf when not)."""
        rtf = self.config.real_time_factor
        return self.runner.dt / rtf if rtf > 0.0 else math.inf

    @property
    def timer_period(self) -> float:
        """How often the node should call :meth:`on_timer` (wall s)."""
        if not self.config.lockstep:
            # step, the policy's clock tick at policy_phase, step, ...
            return self.period / timer_calls_per_step(self.config.policy_phase)
        return min(self.period, WATCHDOG_PERIOD)

    # -- events -------------------------------------------------------------------------
    def on_timer(self, now: float, graph_ready: bool = True) -> Events:
        events = Events()
        silence = now - max(self._heard, self._wait_start)
        if self._waiting and math.isfinite(self._heard) and silence > self.config.peer_timeout:
            self.phase = self.PEER_LOST
            self._waiting = False
            events.peer_lost = (f"no cmd_vel or goal status from the policy for {silence:.1f} s "
                                f"(peer_timeout {self.config.peer_timeout:g} s) while waiting on it: the policy "
                                "node died, hangs or ignores the simulator's messages; episode "
                                f"{self.runner.index} (case {self.runner.cases[self.runner.index]}) is not scored, "
                                "the run stops")
            return events
        if self.phase == self.WAIT_GRAPH:
            if graph_ready or not self.config.lockstep:
                if graph_ready:
                    self._heard = now  # the policy is connected: from now on its silence counts
                self._start_episode(now, events)
        elif self.phase == self.WAIT_ACK:
            if now - self._ack_start > self.config.goal_ack_timeout:
                events.warnings.append(("ack timeout", "no goal acknowledgement from the policy within "
                                        f"{self.config.goal_ack_timeout} s; starting the episode anyway "
                                        "(it will not be scored)"))
                self._first_state(now, events)
            elif now - self._goal_time >= GOAL_REPUBLISH_PERIOD:
                self._goal_time = now
                events.publish_goal = True
        elif self.phase == self.WAIT_ANSWER:
            if self._answered:
                if now >= self._state_time + self._pace():
                    self._advance(self._cmd, now, events)
            elif now - self._state_time > self.config.answer_timeout:
                events.warnings.append(("answer timeout", f"no cmd_vel within {self.config.answer_timeout} s; "
                                                          "stepping with a zero action (the episode will not be "
                                                          "scored)"))
                self._timeouts += 1
                self._advance(np.zeros(3), now, events)
        elif self.phase == self.RUNNING:
            calls = timer_calls_per_step(self.config.policy_phase)
            self._calls += 1
            if self._calls == round(self.config.policy_phase * calls):
                events.clock_ns = self.runner.stamp_ns + round(self.config.policy_phase * self.runner.dt_ns)
            elif self._calls >= calls:
                self._advance(self._real_time_action(now, events), now, events)
            if self.phase == self.RUNNING and now - max(self._heard, self._probe_time) >= PROBE_PERIOD:
                self._probe_time = now
                events.probe_goal = True
        return events

    def _real_time_action(self, now: float, events: Events) -> np.ndarray:
        """The latest command while it is fresh, else zero (a missed command unless the policy's
        last word was a stop, or the episode's first command is not due yet)."""
        timeout = self.config.answer_timeout
        if now - self._cmd_time <= timeout:
            return self._cmd
        silence = now - max(self._cmd_time, self._episode_time)
        if silence > timeout and (self._cmd_time < self._episode_time or np.any(self._cmd)):
            self._timeouts += 1
            events.warnings.append(("answer timeout", f"no cmd_vel for {silence:.1f} s (answer_timeout "
                                                      f"{timeout:g} s); stepping with a zero action"))
        return np.zeros(3)

    def on_goal_status(self, goal_stamp_ns: int | None, now: float) -> Events:
        """The policy reports the goal it is driving to (its stamp), or None."""
        events = Events()
        self._heard = now
        if self.phase == self.WAIT_ACK and goal_stamp_ns == self._goal_stamp_ns:
            self._waiting = False
            self._acknowledged = True
            self._first_state(now, events)
        return events

    def on_cmd(self, linear_x: float, linear_y: float, angular_z: float, now: float) -> Events:
        events = Events()
        self._heard = now
        self._cmd = np.array([linear_x, linear_y, angular_z], dtype=np.float64)
        self._cmd_time = now
        if self.phase == self.WAIT_ANSWER and not self._answered:
            self._answered = True
            self._waiting = False
            if now >= self._state_time + self._pace():
                self._advance(self._cmd, now, events)
        return events

    # -- transitions ----------------------------------------------------------------------
    def _wait_on_peer(self, now: float) -> None:
        """A wait on the policy begins (one already under way, after a timeout, goes on)."""
        if not self._waiting:
            self._waiting = True
            self._wait_start = now

    def _pace(self) -> float:
        return 0.0 if self.config.real_time_factor == 0.0 else self.period

    def _start_episode(self, now: float, events: Events) -> None:
        if not self.runner.start_next():
            self.phase = self.DONE
            self._waiting = False
            events.done = True
            return
        self._goal_stamp_ns = self.runner.stamp_ns
        self._timeouts = 0
        self._acknowledged = False
        self.phase = self.WAIT_ACK
        self._ack_start = self._goal_time = now
        self._wait_on_peer(now)
        events.publish_goal = True

    def _first_state(self, now: float, events: Events) -> None:
        """The episode's first state: from now on the policy commands this episode."""
        self._episode_time = now
        if not self.config.lockstep:
            self._cmd, self._cmd_time = np.zeros(3), -math.inf
        self._publish_state(now, events)

    def _publish_state(self, now: float, events: Events) -> None:
        events.publish_state = True
        self._state_time = now
        self._answered = False
        self._calls = 0
        self.phase = self.WAIT_ANSWER if self.config.lockstep else self.RUNNING
        self._wait_on_peer(now)

    def _advance(self, cmd: np.ndarray, now: float, events: Events) -> None:
        record = self.runner.step(self.runner.action_from_twist(*cmd))
        if record is None:
            self._publish_state(now, events)
            return
        record["answer_timeouts"] = self._timeouts
        record["goal_acknowledged"] = self._acknowledged
        record["scored"] = self._acknowledged and self._timeouts == 0
        events.outcomes.append(record)
        self._start_episode(now, events)
