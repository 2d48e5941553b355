"""Replayed crowds: recorded pedestrians as CrowdSim's humans, and the test cases among them.

The humans of a ``scenario: replay`` experiment follow recorded trajectories
(:mod:`crowdnav_dsrnn.sim.recordings`: the 4-column format, the frame step, where the data is),
linearly interpolated to the simulator's dt; they ignore the robot (the paper's invisible
setting). The number of people varies over time: a slot is empty (``human_present`` False, so
the observation shows the dummy position with mask 0) before its person enters and after they
leave. :class:`~crowdnav_dsrnn.sim.batch.BatchCrowdSim` keeps every frame of each episode and
moves the humans along it; collisions are checked along their straight motion of each step, as
for ORCA humans.

**Scenes** (ids of :mod:`crowdnav_dsrnn.envs`, the fov360 robot): ``CrowdNav-ETH-v0`` (from
``eth_original.txt``), ``CrowdNav-Hotel-v0``, ``CrowdNav-Univ-v0``, ``CrowdNav-Zara1-v0``,
``CrowdNav-Zara2-v0``; ``crowdnav evaluate --real-crowd FILE`` takes any 4-column file.

**Test cases.** Case k of a scene is the episode of seed ``1000 + k`` (:mod:`crowdnav_dsrnn.seeds`);
the test set of every scene is cases 0..499 (seeds 1000..1499), as for the simulated
experiments. A case draws, from ``numpy.random.default_rng(seed)``, up to ``max_tries`` times:

1. the window start t0, uniform among the recording's annotation times at which at least one
   person is present and from which a whole episode (``time_limit``) fits into the recording
   (if none fits, among all such times); the window holds the sim times t0 + k dt,
   k = 0..max_steps;
2. re-centring: the arena origin is the mean of every position in the window (scenes have no
   common frame, and their origins sit at image corners);
3. the main flow: the axis u of the principal eigenvector of sum(v v^T) over the window's
   velocities faster than 0.1 m/s (people walking both ways along a street are one flow);
   x if nobody walks;
4. the robot's path: direction d = u turned by +90 or -90 degrees (even odds) plus a uniform
   angle in +-``crossing_jitter_deg``; its midpoint is shifted along u by a uniform amount in
   +-``crossing_offset``; start = midpoint - ``crossing_length``/2 d, goal = midpoint +
   ``crossing_length``/2 d. The straight path thus crosses the flow at 90 +- jitter degrees;
5. acceptance: nobody comes within ``clearance`` (robot radius + human radius + discomfort
   distance) of the start during the first ``start_clear_time`` seconds, and no human slot is
   within it of the goal for more than ``goal_linger_time`` seconds of the window in all (so
   nobody stands on the goal); otherwise draw again (after ``max_tries`` draws the last one is
   kept).

Every draw goes through that one Generator, so a case depends on its seed and the recording only,
never on the batch it runs in. With the defaults (fov360's robot, dt = 0.25 s, 50 s episodes)
case 0 starts its window at 147.2 s (eth), 113.2 s (hotel), 33.6 s (univ), 62.0 s (zara1) and
75.2 s (zara2) of the recording.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from crowdnav_dsrnn.sim.config import SimConfig
from crowdnav_dsrnn.sim.recordings import Recording, ReplayConfig, load_recording

TEST_CASES_PER_SCENE = 500
"""The test set of a scene: cases 0..499 (seeds 1000..1499)."""
SLOW_SPEED = 0.1
"""m/s; slower samples are standing people, left out of the flow direction."""
_EPS = 1e-6


def interpolate_track(sample_time: np.ndarray, sample_pos: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One track at times ``t``: linear between its samples, absent outside them.

    Parameters
    ----------
    sample_time : (S,) s, increasing. sample_pos : (S, 2) m. t : (T,) s.

    Returns
    -------
    position (T, 2) m (0 where absent) and present (T,) bool.
    """
    present = (t >= sample_time[0] - _EPS) & (t <= sample_time[-1] + _EPS)
    pos = np.zeros((len(t), 2))
    pos[present, 0] = np.interp(t[present], sample_time, sample_pos[:, 0])
    pos[present, 1] = np.interp(t[present], sample_time, sample_pos[:, 1])
    return pos, present


def sample_window(recording: Recording, times: np.ndarray, num_slots: int) -> tuple[np.ndarray, np.ndarray]:
    """Every slot of the recording at ``times``.

    Parameters
    ----------
    times : (T,) s, increasing. num_slots : N >= ``recording.num_slots``.

    Returns
    -------
    position (T, N, 2) m in the recording's frame (0 in empty slots) and present (T, N) bool.
    """
    pos = np.zeros((len(times), num_slots, 2))
    present = np.zeros((len(times), num_slots), bool)
    overlapping = np.flatnonzero((recording.start <= times[-1] + _EPS) & (recording.end >= times[0] - _EPS))
    for p in overlapping:
        rows = slice(recording.offsets[p], recording.offsets[p + 1])
        track_pos, inside = interpolate_track(recording.time[rows], recording.position[rows], times)
        k = recording.slot[p]
        pos[inside, k] = track_pos[inside]
        present[inside, k] = True
    return pos, present


def observed_velocity(position: np.ndarray, present: np.ndarray, dt: float) -> np.ndarray:
    """Each slot's velocity at each step: over the step just taken, or over the next one at a
    person's first step (0 for a person seen at one step only).

    Parameters
    ----------
    position : (T, N, 2) m. present : (T, N) bool. dt : s.

    Returns
    -------
    (T, N, 2) m/s.
    """
    vel = np.zeros_like(position)
    step = (position[1:] - position[:-1]) / dt
    both = (present[1:] & present[:-1])[..., None]
    vel[1:] = np.where(both, step, 0.0)
    first = present[:-1] & ~np.concatenate([np.zeros((1,) + present.shape[1:], bool), present[:-2]])
    vel[:-1] = np.where((first & present[1:])[..., None], step, vel[:-1])
    return vel


def flow_axis(velocity: np.ndarray, present: np.ndarray) -> np.ndarray:
    """The main flow's axis: principal eigenvector of sum(v v^T) over present samples faster
    than :data:`SLOW_SPEED` (a sign-free direction; x if nobody walks).

    Parameters
    ----------
    velocity : (..., 2) m/s. present : (...) bool.

    Returns
    -------
    (2,) unit vector.
    """
    v = velocity[present]
    v = v[np.linalg.norm(v, axis=1) > SLOW_SPEED]
    if len(v) == 0:
        return np.array([1.0, 0.0])
    _, vectors = np.linalg.eigh(v.T @ v)
    axis = vectors[:, -1]
    return axis if axis[0] > 0 or (axis[0] == 0 and axis[1] > 0) else -axis


@dataclass
class ReplayCase:
    """One test case: a window of the recording, re-centred, and the robot's start and goal."""

    seed: int
    """The case's seed."""
    window_start: float
    """t0 (s since the recording's first frame) of the window's first step."""
    centre: np.ndarray
    """(2,) m, the recording's point at the arena origin."""
    flow_axis: np.ndarray
    """(2,) unit vector of the main flow."""
    robot_start: np.ndarray
    """(2,) m, arena frame."""
    robot_goal: np.ndarray
    """(2,) m, arena frame."""
    position: np.ndarray
    """(T + 1, N, 2) m, arena frame, every slot at steps 0..max_steps (0 where empty)."""
    present: np.ndarray
    """(T + 1, N) bool."""
    velocity: np.ndarray
    """(T + 1, N, 2) m/s (:func:`observed_velocity`)."""


class ReplayCrowd:
    """The test cases of one recording for one simulator configuration.

    Parameters
    ----------
    recording : the tracks. config : how cases are drawn. dt : simulator step (s).
    max_steps : steps per episode (the window holds max_steps + 1 frames).
    clearance : m, distance from the robot's start and goal that people must keep (step 5).
    num_slots : N, human slots of the simulator (>= ``recording.num_slots``).
    """

    def __init__(self, recording: Recording, config: ReplayConfig, dt: float, max_steps: int, clearance: float,
                 num_slots: int):
        if num_slots < recording.num_slots:
            raise ValueError(f"replay {recording.name!r} needs {recording.num_slots} human slots, the config has "
                             f"{num_slots} (build it with crowdnav_dsrnn.sim.replay.replay_sim_config)")
        self.recording = recording
        self.config = config
        self.dt = dt
        self.max_steps = max_steps
        self.clearance = clearance
        self.num_slots = num_slots
        occupied = np.unique(np.round(recording.time, 6))  # annotation times with somebody present
        fits = occupied[occupied + max_steps * dt <= recording.time.max() + _EPS]
        self.window_starts = fits if len(fits) else occupied
        """Candidate window starts t0 (s): annotation times with somebody present."""

    @classmethod
    def from_sim_config(cls, config: SimConfig) -> "ReplayCrowd":
        """The crowd of ``config.replay`` with that config's dt, episode length, slots and clearance."""
        recording = load_recording(config.replay, config.time_step)
        clearance = config.robot.radius + config.humans.radius + config.reward.discomfort_dist
        return cls(recording, config.replay, config.time_step, config.max_steps, clearance,
                   config.humans.max_humans)

    def case(self, seed: int) -> ReplayCase:
        """The test case of ``seed`` (the rule of the module docstring)."""
        cfg = self.config
        rng = np.random.default_rng(int(seed))
        steps = np.arange(self.max_steps + 1)
        start_steps = int(math.ceil(cfg.start_clear_time / self.dt - 1e-9)) + 1
        linger_steps = int(math.floor(cfg.goal_linger_time / self.dt + 1e-9))
        case = None
        for _ in range(cfg.max_tries):
            t0 = float(self.window_starts[rng.integers(len(self.window_starts))])
            pos, present = sample_window(self.recording, t0 + steps * self.dt, self.num_slots)
            centre = pos[present].mean(axis=0) if present.any() else np.zeros(2)
            pos = np.where(present[..., None], pos - centre, 0.0)
            vel = observed_velocity(pos, present, self.dt)
            axis = flow_axis(vel, present)
            turn = math.copysign(math.pi / 2, rng.uniform(-1.0, 1.0)) + math.radians(
                rng.uniform(-cfg.crossing_jitter_deg, cfg.crossing_jitter_deg))
            c, s = math.cos(turn), math.sin(turn)
            direction = np.array([c * axis[0] - s * axis[1], s * axis[0] + c * axis[1]])
            middle = axis * rng.uniform(-cfg.crossing_offset, cfg.crossing_offset)
            robot_start = middle - 0.5 * cfg.crossing_length * direction
            robot_goal = middle + 0.5 * cfg.crossing_length * direction
            case = ReplayCase(int(seed), t0, centre, axis, robot_start, robot_goal, pos, present, vel)
            near_start = present[:start_steps] & (np.linalg.norm(pos[:start_steps] - robot_start, axis=-1)
                                                   < self.clearance)
            near_goal = present & (np.linalg.norm(pos - robot_goal, axis=-1) < self.clearance)
            if not near_start.any() and near_goal.sum(axis=0).max(initial=0) <= linger_steps:
                break
        return case


def replay_sim_config(base: SimConfig, replay: ReplayConfig) -> SimConfig:
    """``base`` (its robot, reward, dt, time limit, sensing) among the recorded crowd ``replay``:
    the replay scenario with as many human slots as the recording needs, each human of radius
    ``base.humans.radius``.

    Raises
    ------
    FileNotFoundError
        The recording is missing (:func:`~crowdnav_dsrnn.sim.recordings.resolve_source`).
    """
    recording = load_recording(replay, base.time_step)
    humans = dataclasses.replace(base.humans, num_humans=recording.num_slots, num_humans_range=None,
                                 randomize_attributes=False)
    return dataclasses.replace(base, scenario="replay", replay=replay, humans=humans)


def with_recorded_crowds(base: SimConfig, scenes: Sequence[str]) -> list[SimConfig]:
    """``base`` and, for each of ``scenes`` (scene names or 4-column files), its robot among that
    recorded crowd (:func:`replay_sim_config`): the crowds a run trains, validates and is
    re-validated among (``TrainConfig.replay_scenes``).

    Raises
    ------
    FileNotFoundError
        A recording is missing.
    """
    return [base] + [replay_sim_config(base, ReplayConfig(source=scene)) for scene in scenes]


__all__ = ["ReplayCase", "with_recorded_crowds", "ReplayCrowd", "TEST_CASES_PER_SCENE", "interpolate_track", "sample_window",
           "observed_velocity", "flow_axis", "replay_sim_config"]
