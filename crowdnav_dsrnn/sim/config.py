"""Typed configuration of CrowdSim.

Defaults are the reference implementation's values (CrowdNav_DSRNN, see
``shared/REFERENCE.md``); where we deliberately differ the field docstring says so.
Configs are frozen dataclasses loaded from YAML with :func:`load_sim_config`; the generic
dict / YAML / dotted-path plumbing is :mod:`crowdnav_dsrnn.config`'s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

# from_dict, to_dict and replace_path stay importable from here too: most callers want them
# beside SimConfig.
from crowdnav_dsrnn.config import from_dict, load_config, replace_path, to_dict  # noqa: F401
from crowdnav_dsrnn.sim.recordings import ReplayConfig


def _require(where: str, value: float, low: float = 0.0, high: float = math.inf, *, open_low: bool = True) -> None:
    """Raise a ValueError naming ``where`` and the valid range unless ``value`` lies in it (NaN never does)."""
    inside = (value > low if open_low else value >= low) and value <= high
    if not inside:
        interval = f"{'(' if open_low else '['}{low:g}, {high:g}{')' if math.isinf(high) else ']'}"
        raise ValueError(f"{where} must be in {interval}, got {value}")


@dataclass(frozen=True)
class OrcaParams:
    """ORCA parameters with RVO2 semantics (used by the humans and the ORCA robot baseline)."""

    neighbor_dist: float = 10.0
    """Agents farther than this (m) are ignored."""
    max_neighbors: int = 32
    """At most this many nearest neighbours are considered (the reference uses all agents)."""
    time_horizon: float = 5.0
    """Horizon (s) of the velocity obstacles between agents."""
    time_horizon_obst: float = 5.0
    """Horizon (s) for static obstacles; kept for RVO2 parity (CrowdSim has no walls)."""
    safety_space: float = 0.15
    """Extra radius (m) added to each agent inside ORCA (reference: 0.15 for humans)."""
    radius_margin: float = 0.01
    """Constant radius margin (m) the reference adds inside ORCA, on top of ``safety_space``."""
    responsibility: float = 0.5
    """Share of the avoidance each agent takes (RVO2: 0.5, reciprocal)."""

    def __post_init__(self) -> None:
        for name in ("neighbor_dist", "time_horizon", "time_horizon_obst"):
            _require(f"orca.{name}", getattr(self, name))
        _require("orca.max_neighbors", self.max_neighbors, 1, open_low=False)
        for name in ("safety_space", "radius_margin"):
            _require(f"orca.{name}", getattr(self, name), open_low=False)
        _require("orca.responsibility", self.responsibility, 0.0, 1.0)


@dataclass(frozen=True)
class RobotConfig:
    """The robot: body, kinematics and sensor."""

    kinematics: str = "holonomic"
    """'holonomic' (action = desired [vx, vy]), 'unicycle' (the reference's: action = [dv, dtheta])
    or 'diff_drive' (a differential-drive base such as the Kobuki: action = target [v, omega],
    mapped into the speed and acceleration limits below by
    :func:`crowdnav_dsrnn.sim.kernels.diff_drive_command`, the one function the policy node uses too)."""
    radius: float = 0.3
    """Body radius (m)."""
    v_pref: float = 1.0
    """Maximum speed (m/s); holonomic actions are norm-clipped to it."""
    fov_deg: float = 360.0
    """Field of view (degrees), centred on the heading; no range limit."""
    initial_heading: float = math.pi / 2
    """Heading (rad) at the start of an episode (reference: pi/2)."""
    max_delta_v: float = 0.1
    """Unicycle: |dv| per step is clipped to this (m/s)."""
    max_delta_theta: float = 0.1
    """Unicycle: |dtheta| per step is clipped to this (rad)."""
    min_speed: float = 0.0
    """Diff-drive: lowest linear speed (m/s); 0 = never drive backwards (the camera looks forward)."""
    max_angular_speed: float = 1.0
    """Diff-drive: |omega| limit (rad/s)."""
    max_linear_accel: float = 0.0
    """Diff-drive: |dv/dt| limit (m/s^2); 0 = none."""
    max_angular_accel: float = 0.0
    """Diff-drive: |domega/dt| limit (rad/s^2); 0 = none."""
    camera_yaw: float = 0.0
    """Yaw (rad) of the camera mount relative to the heading; the FoV is centred on heading + this."""
    goal_radius: float = 0.0
    """Success when the robot centre is within this (m) of the goal; 0 = the robot's radius (the
    reference's rule)."""

    def __post_init__(self) -> None:
        if self.kinematics not in ("holonomic", "unicycle", "diff_drive"):
            raise ValueError("robot.kinematics must be 'holonomic', 'unicycle' or 'diff_drive', "
                             f"got {self.kinematics!r}")
        if self.min_speed > 0 or self.min_speed < -self.v_pref:
            raise ValueError(f"robot.min_speed must be in [-v_pref, 0], got {self.min_speed}")
        if self.max_angular_speed <= 0 or self.max_linear_accel < 0 or self.max_angular_accel < 0:
            raise ValueError("robot.max_angular_speed must be positive and the acceleration limits >= 0")
        if not 0.0 < self.fov_deg <= 360.0:
            raise ValueError(f"robot.fov_deg must be in (0, 360], got {self.fov_deg}")
        for name in ("radius", "v_pref"):
            _require(f"robot.{name}", getattr(self, name))
        for name in ("max_delta_v", "max_delta_theta"):
            _require(f"robot.{name}", getattr(self, name), open_low=False)


HUMAN_AWARENESS = ("invisible", "visible", "attentive")
"""What the humans know of the robot (``humans.awareness``, ``--humans``): ``invisible`` (the
paper's protocol: they never react to it), ``visible`` (the reference code's ``robot.visible``:
every moving human counts the robot among its ORCA neighbours, always) or ``attentive`` (our
option: only a human who has noticed the robot, :class:`AttentionConfig`)."""


@dataclass(frozen=True)
class AttentionConfig:
    """When a human notices the robot (``humans.awareness: attentive``; our option, beyond the
    reference codes: CrowdNav++ has a human view cone and one human that may be blind, nothing more).

    A human notices the robot once the robot has been inside the human's view cone (centred on
    the direction it walks, or faces when standing) and within ``range`` for ``reaction_time``
    seconds; from then on it counts the robot among its ORCA neighbours, as a ``visible`` human
    does. It forgets the robot once the robot has been out of its view for ``forget_time``. A
    fraction ``inattentive_fraction`` of the humans (drawn per human, from the test case's seed)
    never notices it. Static group members never move, in every mode, as in the reference.
    """

    fov_deg: float = 180.0
    """Horizontal view (degrees) in which a human notices the robot. The human visual field spans
    about 200-220 degrees horizontally (Strasburger, Rentschler and Juttner, J. Vision 2011); its
    far periphery detects motion poorly, so we take the frontal 180 degrees."""
    range: float = 5.0
    """Noticing range (m, centre to centre). Pedestrians start adapting their path to another
    walker some 4-5 m ahead (Moussaid, Helbing and Theraulaz, PNAS 2011, use a 4-5 m interaction
    horizon); 5 m is also the range of the issue's first measurement."""
    reaction_time: float = 0.5
    """Seconds the robot must be in view before the human reacts: a choice reaction time is about
    0.4-0.6 s (simple visual reaction about 0.2-0.3 s); rounded up to whole steps of dt."""
    forget_time: float = 2.0
    """Seconds out of view after which the human stops avoiding the robot (people do not track
    what is behind them); our choice, a few steps of memory."""
    inattentive_fraction: float = 0.1
    """Share of humans who never notice the robot (on their phones). Thompson et al. (Injury
    Prevention 2013) saw 29.8 % of pedestrians at crossings doing something distracting, 7.3 %
    texting; we take 10 %: texting and phone calls, not music (listeners still see)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fov_deg) and 0.0 < self.fov_deg <= 360.0):
            raise ValueError(f"humans.attention.fov_deg must be in (0, 360], got {self.fov_deg}")
        for name in ("range", "reaction_time", "forget_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"humans.attention.{name} must be a finite number >= 0, got {value}")
        if self.range <= 0.0:
            raise ValueError(f"humans.attention.range must be > 0, got {self.range}")
        if not (math.isfinite(self.inattentive_fraction) and 0.0 <= self.inattentive_fraction <= 1.0):
            raise ValueError(f"humans.attention.inattentive_fraction must be in [0, 1], got {self.inattentive_fraction}")


@dataclass(frozen=True)
class HumanConfig:
    """The humans: how many, their bodies, and how they choose goals."""

    num_humans: int = 5
    """Humans per episode (the upper end when ``num_humans_range`` is set)."""
    num_humans_range: tuple[int, int] | None = None
    """If set, [lo, hi]: each episode draws its number of humans uniformly from lo..hi
    (our generalisation; the paper uses a fixed number). Slots are padded to ``hi``."""
    radius: float = 0.3
    """Radius (m) when attributes are not randomised."""
    v_pref: float = 1.0
    """Maximum speed (m/s) when attributes are not randomised."""
    randomize_attributes: bool = True
    """Draw radius and v_pref per human per episode from the ranges below."""
    radius_range: tuple[float, float] = (0.3, 0.5)
    """Uniform range of the radius (m)."""
    v_pref_range: tuple[float, float] = (0.5, 1.5)
    """Uniform range of the maximum speed (m/s)."""
    preferred_speed: str = "unit"
    """What a human's ORCA prefers: "unit" (the reference, CrowdNav's ORCA policy) a unit vector
    toward its goal (the raw vector within 1 m), so humans walk at about 1 m/s and ``v_pref`` only
    caps the speed ORCA may pick to avoid others; "v_pref" (our option) that vector times
    ``v_pref``, so each human walks at its own speed (recorded pedestrians: median 1.16-1.50 m/s
    in four of the five ETH/UCY scenes, results/real/walking_speeds.json)."""
    start_noise: float = 0.5
    """Start (and goal) noise: U(-start_noise, start_noise) * v_pref per axis (m)."""
    overtakers: int = 0
    """Our option (FoV env; the others ignore it): the first ``overtakers`` humans of an episode
    start ``overtaker_gap_range`` behind the robot's start, within 0.5 m of its line to the goal,
    and walk to 0.5-2 m past its goal at a speed drawn from ``overtaker_speed_range``; after that
    they choose goals as every human. They ignore the robot as every human does: the recorded
    walkers who catch the robot from behind (results/NOTES.md, issue 17). Needs
    ``preferred_speed: v_pref``. 0 (the default) is the paper's crowd."""
    overtaker_speed_range: tuple[float, float] = (1.3, 2.0)
    """Uniform range of an overtaker's v_pref (m/s)."""
    overtaker_gap_range: tuple[float, float] = (2.0, 5.0)
    """Uniform range of how far behind the robot's start an overtaker starts (m)."""
    goal_change_interval: float = 5.0
    """Every this many seconds each moving human may change goal."""
    goal_change_chance: float = 0.25
    """Probability of a goal change at each interval."""
    end_goal_change_chance: float = 1.0
    """Probability of a new goal when a human reaches its goal (continuous flow)."""
    orca: OrcaParams = field(default_factory=OrcaParams)
    """ORCA parameters of the humans."""
    awareness: str = "invisible"
    """What the humans know of the robot (:data:`HUMAN_AWARENESS`): ``invisible`` (the default, the
    paper's protocol), ``visible`` (the reference's ``robot.visible``: the robot, its position,
    last velocity and radius inflated as a human's, is one more ORCA neighbour of every moving
    human) or ``attentive`` (only the humans who noticed it, ``attention``)."""
    attention: AttentionConfig = field(default_factory=AttentionConfig)
    """When a human notices the robot (``awareness: attentive`` only)."""
    slots: int = 0
    """Human slots in arrays and observations when more than the humans need (0 = as many as the
    most humans of an episode): a training batch that mixes crowds pads every part to its
    largest (:class:`~crowdnav_dsrnn.sim.env.MixedCrowdVectorEnv`). Extra slots stay empty."""

    @property
    def max_humans(self) -> int:
        """Number of human slots in arrays and observations."""
        most = int(self.num_humans_range[1]) if self.num_humans_range is not None else int(self.num_humans)
        return max(most, int(self.slots))

    def __post_init__(self) -> None:
        if self.num_humans_range is not None:
            lo, hi = self.num_humans_range
            if not 0 <= lo <= hi:
                raise ValueError(f"humans.num_humans_range must satisfy 0 <= lo <= hi, got {self.num_humans_range}")
        if self.num_humans < 0 or self.slots < 0:
            raise ValueError("humans.num_humans and humans.slots must be >= 0")
        for name in ("radius", "v_pref", "goal_change_interval"):
            _require(f"humans.{name}", getattr(self, name))
        for name in ("radius_range", "v_pref_range", "overtaker_speed_range", "overtaker_gap_range"):
            lo, hi = getattr(self, name)
            _require(f"humans.{name}[0]", lo)
            _require(f"humans.{name}[1]", hi, lo, open_low=False)
        _require("humans.start_noise", self.start_noise, open_low=False)
        if self.awareness not in HUMAN_AWARENESS:
            raise ValueError(f"humans.awareness must be one of {', '.join(HUMAN_AWARENESS)}, got {self.awareness!r}")
        if self.preferred_speed not in ("unit", "v_pref"):
            raise ValueError(f"humans.preferred_speed must be 'unit' or 'v_pref', got {self.preferred_speed!r}")
        for name in ("goal_change_chance", "end_goal_change_chance"):
            _require(f"humans.{name}", getattr(self, name), 0.0, 1.0, open_low=False)
        fewest = self.num_humans_range[0] if self.num_humans_range is not None else self.num_humans
        _require("humans.overtakers", self.overtakers, 0, fewest, open_low=False)
        if self.overtakers and self.preferred_speed != "v_pref":
            raise ValueError("humans.overtakers needs humans.preferred_speed 'v_pref' (with 'unit' every human "
                             "walks at about 1 m/s, the robot's speed, and none overtakes)")


@dataclass(frozen=True)
class RewardConfig:
    """The paper's reward (eq. 1) with the reference code's constants."""

    success: float = 10.0
    """Reward for reaching the goal (episode terminates)."""
    collision: float = -20.0
    """Reward for a collision, d_min < 0 (episode terminates)."""
    timeout: float = 0.0
    """Reward at the time limit (episode is truncated)."""
    discomfort_dist: float = 0.25
    """Discomfort zone (m) around humans."""
    discomfort_penalty_factor: float = 10.0
    """Discomfort reward = (d_min - discomfort_dist) * factor * dt (= 2.5 (d_min - 0.25) at dt = 0.25)."""
    potential_factor: float = 2.0
    """Potential shaping 2 (d_goal[t-1] - d_goal[t]) otherwise."""
    spin_penalty_factor: float = 2.0
    """Unicycle and diff-drive: -factor * dtheta^2 every step (dtheta = rotation of the step)."""
    back_penalty_factor: float = 2.0
    """Unicycle and diff-drive: -factor * |v| when the speed is negative."""
    time_penalty: float = 0.0
    """Our option, not the paper's: -time_penalty on every step, on top of the terms above. 0 (the
    default) is the paper's reward, which pays for time only through the discount."""

    def __post_init__(self) -> None:
        _require("reward.time_penalty", self.time_penalty, open_low=False)


@dataclass(frozen=True)
class SensingConfig:
    """Parameters of the sensing model, :mod:`crowdnav_dsrnn.sim.sensing` (defaults: perfect sensing
    inside the FoV)."""

    max_range: float = 0.0
    """Largest detection range (m) from the camera; 0 = unlimited."""
    min_range: float = 0.0
    """Smallest detection range (m); nearer people are not detected (too close for the image)."""
    occlusion: bool = False
    """People hidden behind nearer people, seen from the camera, are not detected."""
    occlusion_threshold: float = 0.5
    """A person is hidden when more than this fraction of its angular width is covered."""
    occlusion_rays: int = 9
    """Rays across a person's angular width used to measure the covered fraction."""
    range_bins: tuple[float, ...] = ()
    """Upper edges (m) of the range bins of ``detection_prob`` and ``position_noise``; the last
    bin extends to infinity. Empty: one bin."""
    detection_prob: tuple[float, ...] = ()
    """Per range bin (len(range_bins) + 1 values), probability that a visible, unoccluded person
    is detected in a step; empty = 1."""
    start_prob: tuple[float, ...] = ()
    """Per range bin, probability of a detection in a step that follows a step without one
    (detections come in runs: a person the detector misses tends to stay missed); empty = the
    bin's ``detection_prob``, i.e. independent steps."""
    position_noise: tuple[float, ...] = ()
    """Per range bin, standard deviation (m) of the position error per axis; empty = 0."""
    confirm_delay: float = 0.0
    """Seconds of detections in a row before a new track is published."""
    max_age: float = 0.0
    """Seconds a confirmed track survives without a detection."""
    id_switch_rate: float = 0.0
    """Identity switches per second of a published track."""
    false_positive_rate: float = 0.0
    """Phantom people per second (into free human slots only)."""
    false_positive_duration: float = 0.0
    """Seconds a phantom person stays published."""
    latency: float = 0.0
    """Seconds between the moment an image is taken and its humans reach the policy."""
    forget_lost: bool = False
    """A confirmed track missed for more than ``max_age`` is forgotten: its slot's memory is
    cleared (the person is unknown until tracked again), as perception_node ends the track and
    the policy node frees its slot. False (the paper's simulator): a person once seen stays in
    memory, extrapolated at its last velocity."""
    source: str = ""
    """Where the parameters come from (for example the fit that produced them); informational."""

    def __post_init__(self) -> None:
        nb = len(self.range_bins) + 1
        bins = list(self.range_bins)
        if any(not (math.isfinite(b) and b > 0) for b in bins) or any(b >= c for b, c in zip(bins, bins[1:])):
            raise ValueError(f"sensing.range_bins must be positive, finite and strictly increasing, got {self.range_bins}")
        for name in ("detection_prob", "start_prob", "position_noise"):
            values = getattr(self, name)
            if values and len(values) != nb:
                raise ValueError(f"sensing.{name} needs {nb} values (one per range bin), got {len(values)}")
        if any(not 0.0 <= p <= 1.0 for p in self.detection_prob + self.start_prob):
            raise ValueError(f"sensing.detection_prob and start_prob must lie in [0, 1], got "
                             f"{self.detection_prob}, {self.start_prob}")
        if any(s < 0 for s in self.position_noise):
            raise ValueError("sensing.position_noise must be >= 0")
        for name in ("max_range", "min_range", "confirm_delay", "max_age", "id_switch_rate",
                     "false_positive_rate", "false_positive_duration", "latency"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"sensing.{name} must be a finite number >= 0, got {value}")
        if self.max_range and self.min_range >= self.max_range:
            raise ValueError("sensing.min_range must be below max_range")
        if not 0.0 <= self.occlusion_threshold <= 1.0 or self.occlusion_rays < 1:
            raise ValueError("sensing.occlusion_threshold must lie in [0, 1] and occlusion_rays be >= 1")

    @property
    def is_identity(self) -> bool:
        """Perfect sensing: the ground truth inside the FoV."""
        return (self.max_range == 0.0 and self.min_range == 0.0 and not self.occlusion
                and all(p == 1.0 for p in self.detection_prob + self.start_prob)
                and all(s == 0.0 for s in self.position_noise)
                and self.confirm_delay == 0.0 and self.id_switch_rate == 0.0
                and self.false_positive_rate == 0.0 and self.latency == 0.0 and not self.forget_lost)

    def bin_index(self, distance: np.ndarray) -> np.ndarray:
        """Range bin of each distance."""
        return np.searchsorted(np.asarray(self.range_bins, dtype=np.float64), distance, side="right")


REFERENCE_TIMEOUT_LEAD = 1.0
"""Seconds before ``time_limit`` at which the reference code times out (its ``time_limit - 1``)."""


@dataclass(frozen=True)
class FidelityConfig:
    """Switches that reproduce, one each, behaviours of the reference code (CrowdNav_DSRNN) that
    ours deliberately do differently. All False (the default) is our simulator, with which every
    committed result was made; :data:`FIDELITY_PRESETS` ``reference`` sets them all.

    ``heading`` is part of a model's observation convention: a checkpoint keeps the value it was
    trained with and plays with it whatever the experiment says
    (:func:`crowdnav_dsrnn.methods.load_method`). The others only change the test cases and the
    episode's end.
    """

    heading: bool = False
    """Holonomic robot only. True (reference): the robot node's theta stays at
    ``robot.initial_heading`` for the whole episode, and the FoV is centred on atan2(vy, vx) of the
    last velocity, which is 0 (facing +x) whenever the robot is at rest. False (ours): theta is the
    direction of the last non-zero velocity (kept at rest), the same for the node and the FoV."""
    group_layout: bool = False
    """Group env. True (reference): rings only keep 2 member radii apart; the moving humans are
    placed before the robot, clear of the rings by 2 x the largest human radius and not
    overlapping each other, but never checked against the robot, and their goals not at all; the
    robot start is rotated (``group_rotation_step``) until it clears every ring by 2 x the largest
    human radius and overlaps no moving human; the goal starts opposite and is rotated on until it
    clears every ring by 4 x the largest human radius, so start and goal are not always antipodal.
    False (ours): rings keep the discomfort distance too, start and goal are antipodal and rotated
    together until both clear every ring by the discomfort distance, and the moving humans keep the
    discomfort distance to the robot, its goal and each other, goals included."""
    first_goals: bool = False
    """True (reference): a new circle crosser's first goal (the point opposite its start) is not
    checked, so it may lie on the robot's start or goal or on another human. False (ours): it is
    checked like the start."""
    goal_redraws: bool = False
    """True (reference): a moving human's new goal (every ``goal_change_interval`` with
    ``goal_change_chance``, and on arrival) keeps the discomfort distance to the robot's current
    position and goal and to the other humans' positions and goals (FoV env), or clears the rings
    by 2 x the largest human radius and overlaps no moving human's position, its own included
    (Group env). False (ours): it keeps the discomfort distance to the other humans' goals only."""
    timeout: bool = False
    """True (reference): the episode times out once time >= ``time_limit`` - 1 s (49 s), and the
    timeout wins over a collision or success on the same step. False (ours): time >=
    ``time_limit``, after collision and success."""
    sampled_collisions: bool = False
    """True (reference, its ``calc_reward``): collision and discomfort are judged on the distance
    between robot and humans in the state at the end of each step only, so a robot and a human
    that pass through each other within a step do not collide. False (ours, as the original
    CrowdNav): the smallest distance along both agents' straight motion during the step."""


FIDELITY_FLAGS = tuple(f.name for f in dataclasses.fields(FidelityConfig))
"""The switches of :class:`FidelityConfig`, in declaration order."""
FIDELITY_PRESETS = {"ours": FidelityConfig(), "reference": FidelityConfig(**{name: True for name in FIDELITY_FLAGS})}
"""``--fidelity`` presets: ``ours`` (every switch off, the default) and ``reference`` (all on)."""


def fidelity_config(spec: str) -> FidelityConfig:
    """A :class:`FidelityConfig` from a preset name (``ours``, ``reference``) or a comma-separated
    list of the switches to turn on (``heading,timeout``), as ``--fidelity`` takes it.

    Raises
    ------
    ValueError
        Naming the presets and switches when ``spec`` is neither.
    """
    spec = str(spec).strip()
    if spec in FIDELITY_PRESETS:
        return FIDELITY_PRESETS[spec]
    names = [name.strip() for name in spec.split(",") if name.strip()]
    unknown = [name for name in names if name not in FIDELITY_FLAGS]
    if unknown or not names:
        raise ValueError(f"fidelity {spec!r}: give a preset ({', '.join(FIDELITY_PRESETS)}) or a comma-separated "
                         f"list of switches ({', '.join(FIDELITY_FLAGS)})")
    return FidelityConfig(**{name: True for name in names})


def with_fidelity(config: "SimConfig", spec: "str | FidelityConfig | None") -> "SimConfig":
    """``config`` with the fidelity switches ``spec`` (a preset, a list as :func:`fidelity_config`
    reads it, or a :class:`FidelityConfig`); None: unchanged."""
    if spec is None:
        return config
    fidelity = spec if isinstance(spec, FidelityConfig) else fidelity_config(spec)
    return dataclasses.replace(config, fidelity=fidelity)


@dataclass(frozen=True)
class SimConfig:
    """One CrowdSim experiment (FoV or Group environment)."""

    scenario: str = "fov"
    """'fov' (circle crossers, robot start/goal uniform in the square), 'group' (static circle groups)
    or 'replay' (recorded pedestrians, ``replay``; :mod:`crowdnav_dsrnn.sim.replay`)."""
    time_step: float = 0.25
    """Simulation and control period dt (s)."""
    time_limit: float = 50.0
    """Episode is truncated when time >= time_limit (the reference stops at 49 s: ``fidelity.timeout``)."""
    circle_radius: float = 6.0
    """Radius (m) of the circle humans start and aim on."""
    arena_half_width: float = 6.0
    """FoV env: robot start and goal are uniform in [-w, w]^2."""
    robot_goal_min_dist: float = 6.0
    """FoV env: start and goal are resampled until at least this far apart (m)."""
    group_robot_circle_radius: float = 5.5
    """Group env: robot start and goal lie on this circle, on opposite sides (not always opposite
    with ``fidelity.group_layout``)."""
    group_rotation_step: float = 0.2
    """Group env: the robot start angle is rotated by this (rad) until clear of the groups (and the
    goal's too with ``fidelity.group_layout``)."""
    group_center_range: float = 3.0
    """Group env: group centres are uniform in [-r, r]^2."""
    group_min_size: int = 4
    """Group env: smallest static group."""
    group_max_size: int = 10
    """Group env: group sizes are randint(min, min(max, remaining)) (upper bound exclusive)."""
    group_member_radius: float = 0.3
    """Group env: radius of static group members (m)."""
    max_moving_in_group_env: int = 4
    """Group env: groups are formed while more than this many humans are unassigned."""
    observation_frame: str = "world"
    """'world' (the paper's observation: world-frame positions, heading as an input) or 'robot'
    (our option for non-holonomic robots: everything in the robot's frame, so a policy needs no
    rotation by its heading and no global position; see
    :func:`crowdnav_dsrnn.sim.observation.build_observation`)."""
    dummy_position: tuple[float, float] = (15.0, 15.0)
    """Where never-seen (and padded) humans appear in the observation (world frame, m)."""
    robot: RobotConfig = field(default_factory=RobotConfig)
    """The robot."""
    humans: HumanConfig = field(default_factory=HumanConfig)
    """The humans."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """The reward."""
    sensing: SensingConfig = field(default_factory=SensingConfig)
    """What the robot's people tracker reports (:mod:`crowdnav_dsrnn.sim.sensing`); the default
    is the paper's perfect sensing inside the FoV."""
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    """The recorded crowd of the 'replay' scenario (ignored by the others)."""
    fidelity: FidelityConfig = field(default_factory=FidelityConfig)
    """Switches to the reference code's behaviours where ours differ (default: all ours)."""

    def __post_init__(self) -> None:
        if self.scenario not in ("fov", "group", "replay"):
            raise ValueError(f"scenario must be 'fov', 'group' or 'replay', got {self.scenario!r}")
        if self.scenario == "replay" and not self.replay.source:
            raise ValueError("the replay scenario needs replay.source (a scene name or a 4-column file)")
        if self.observation_frame not in ("world", "robot"):
            raise ValueError(f"observation_frame must be 'world' or 'robot', got {self.observation_frame!r}")
        for name in ("time_step", "time_limit", "circle_radius", "arena_half_width", "group_robot_circle_radius",
                     "group_member_radius"):
            _require(name, getattr(self, name))
        _require("time_step", self.time_step, high=self.time_limit)
        # Start and goal are resampled until this far apart: it must be below the square's diagonal.
        _require("robot_goal_min_dist", self.robot_goal_min_dist, 0.0, 2.0 * math.sqrt(2.0) * self.arena_half_width
                 * (1.0 - 1e-6), open_low=False)
        _require("group_min_size", self.group_min_size, 1, open_low=False)
        _require("group_max_size", self.group_max_size, self.group_min_size, open_low=False)
        if self.fidelity.timeout:
            _require("time_limit", self.time_limit, REFERENCE_TIMEOUT_LEAD + self.time_step, open_low=False)

    @property
    def max_steps(self) -> int:
        """Number of steps after which an episode is truncated (``time_limit``, or 1 s earlier with
        ``fidelity.timeout``)."""
        limit = self.time_limit - (REFERENCE_TIMEOUT_LEAD if self.fidelity.timeout else 0.0)
        return int(math.ceil(limit / self.time_step - 1e-9))

    @property
    def fixed_heading(self) -> float | None:
        """The robot node's constant theta under the reference's holonomic heading rule
        (``fidelity.heading`` on a holonomic robot), else None: the heading is the robot's own.
        See :func:`crowdnav_dsrnn.sim.observation.build_observation`."""
        if self.fidelity.heading and self.robot.kinematics == "holonomic":
            return self.robot.initial_heading
        return None


def load_sim_config(source: str | Path | Mapping[str, Any]) -> SimConfig:
    """Load a :class:`SimConfig` from an experiment name (``fov360``), a YAML path or a mapping."""
    if isinstance(source, Mapping):
        return from_dict(SimConfig, source)
    from crowdnav_dsrnn.paths import experiment_config_path

    return load_config(SimConfig, experiment_config_path(source), what="experiment config")


SENSING_PRESETS = {"perfect": None, "noisy": "d435_fitted", "lidar": "rplidar_a2_fitted"}
"""``--sensing`` names: perfect sensing (the identity), the parameters fitted to perception_node
(``noisy``: ``config/sensing/d435_fitted.yaml``), or to the lidar people pipeline on the RPLIDAR
A2 (``lidar``: ``config/sensing/rplidar_a2_fitted.yaml``); both written by ``crowdnav perception-fit``."""


def load_sensing_config(spec: str | Path) -> SensingConfig:
    """A :class:`SensingConfig` from a preset name (``perfect``, ``noisy``) or a YAML path."""
    spec = str(spec)
    if spec in SENSING_PRESETS and SENSING_PRESETS[spec] is None:
        return SensingConfig()
    if spec in SENSING_PRESETS:
        from crowdnav_dsrnn.paths import config_dir

        path = config_dir() / "sensing" / f"{SENSING_PRESETS[spec]}.yaml"
        if not path.is_file():
            raise FileNotFoundError(f"no fitted sensing model at {path}; run `crowdnav perception-fit` first")
    else:
        path = Path(spec)
        if not path.is_file():
            raise FileNotFoundError(f"sensing model not found: {path} (give perfect, noisy or a YAML path)")
    import yaml

    try:
        content = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: not a sensing model ({exc})") from None
    if not content or (isinstance(content, dict) and "sensing" in content and not content["sensing"]):
        raise ValueError(f"{path}: an empty sensing model; give its fields (an empty file is not perfect sensing: "
                         "say --sensing perfect)")
    # `crowdnav perception-fit` writes the fields under "sensing:"; a bare mapping of them is read too.
    return load_config(SensingConfig, path, what="sensing model", section="sensing")


def with_sensing(config: SimConfig, spec: str | Path | None) -> SimConfig:
    """``config`` with the sensing model ``spec`` (None: unchanged)."""
    if spec is None:
        return config
    return dataclasses.replace(config, sensing=load_sensing_config(spec))


def with_humans(config: SimConfig, awareness: str | None) -> SimConfig:
    """``config`` with the humans' ``awareness`` of the robot (``--humans``: invisible, visible,
    attentive); None: unchanged.

    Raises
    ------
    ValueError
        An unknown mode, naming the three.
    """
    if awareness is None:
        return config
    if awareness not in HUMAN_AWARENESS:
        raise ValueError(f"--humans must be one of {', '.join(HUMAN_AWARENESS)}, got {awareness!r}")
    return dataclasses.replace(config, humans=dataclasses.replace(config.humans, awareness=awareness))
