"""Node health without ROS: input rates and ages, "no messages" warnings, and the statuses the
nodes publish on ``/diagnostics``.

Each node keeps an :class:`InputMonitor` per subscription, told of every arrival; once per
:data:`DIAGNOSTICS_PERIOD` it logs the monitors' :meth:`InputMonitor.silence_warning` and
publishes the :class:`Status` list that the functions below build (the node only translates it
into diagnostic_msgs/DiagnosticArray, :func:`crowdnav_dsrnn.ros_interface.statuses_to_diagnostics`).
Times are seconds of a monotonic wall clock, whatever clock the node runs on: a simulated clock
that does not run (no ``/clock`` publisher) is one of the silences to report.

Levels (those of diagnostic_msgs/DiagnosticStatus):

=========  ==============================================================================
``OK``     the expected inputs arrive and the node does its job (waiting for a goal included)
``WARN``   an expected input has not arrived yet; the last frame was skipped; the robot is
           stopped for a safety reason; the simulator stepped without an answer
``ERROR``  the node cannot do its job: no model loaded, a depth image without a valid pixel
``STALE``  an input that was arriving has been silent for ``silence_timeout``
=========  ==============================================================================
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

OK, WARN, ERROR, STALE = 0, 1, 2, 3
"""diagnostic_msgs/DiagnosticStatus levels."""
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
DIAGNOSTICS_PERIOD = 1.0
"""Wall seconds between two /diagnostics messages of a node (and two silence checks)."""
RATE_WINDOW = 5.0
"""Input rates are averaged over the last this many wall seconds."""
_MAX_SAMPLES = 4096
"""Arrival times kept per input (RATE_WINDOW at up to ~800 Hz)."""


@dataclass(frozen=True)
class NodeIOConfig:
    """Parameters that the driver-facing nodes (policy, localization, perception) share besides
    their own (one ROS parameter per field)."""

    reliable_inputs: bool = False
    """Subscribe RELIABLE: only reliable publishers match, and none of their messages is lost on the
    way (the simulated graph). False: BEST_EFFORT, which matches best-effort (sensor-data QoS) and
    reliable publishers alike, at the price of losing a message now and then (large images across
    processes)."""
    silence_timeout: float = 5.0
    """Warn "no messages on <topic> for N s" when an input has been silent this long (wall s), and
    again each time it has been silent as long again."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.silence_timeout) and self.silence_timeout > 0.0):
            raise ValueError(f"silence_timeout must be a positive number, got {self.silence_timeout}")


@dataclass
class Status:
    """One diagnostic_msgs/DiagnosticStatus: ``name`` is ``"<node>: <part>"`` as
    diagnostic_updater writes it; values are strings (diagnostic_msgs/KeyValue)."""

    name: str
    level: int
    message: str
    values: dict[str, str] = field(default_factory=dict)


class RateMeter:
    """Counts events (message arrivals, processed frames) and their recent rate.

    Parameters
    ----------
    start : wall time (s) from which a silence is counted before the first event.
    """

    def __init__(self, start: float):
        self.start = start
        self.count = 0
        self.last: float | None = None
        """Wall time of the newest event (None before the first)."""
        self._times: deque[float] = deque(maxlen=_MAX_SAMPLES)

    def received(self, now: float) -> None:
        self.count += 1
        self.last = now
        self._times.append(now)

    def age(self, now: float) -> float | None:
        """Seconds since the newest event (None before the first)."""
        return None if self.last is None else now - self.last

    def silence(self, now: float) -> float:
        """Seconds without an event: since the newest, or since ``start``."""
        return now - (self.start if self.last is None else self.last)

    def rate(self, now: float) -> float:
        """Events per second over the last :data:`RATE_WINDOW` (less just after ``start``)."""
        while self._times and self._times[0] <= now - RATE_WINDOW:
            self._times.popleft()
        span = min(RATE_WINDOW, now - self.start)
        return len(self._times) / span if span > 0.0 else 0.0


class InputMonitor(RateMeter):
    """The arrivals on one subscribed topic.

    Parameters
    ----------
    topic : the resolved topic name (what a user types into ``ros2 topic echo``).
    start : wall time (s) the subscription was made.
    expected : the node needs it to work (its silence is warned about and sets the level);
        False for inputs that come when they come (a goal).
    """

    def __init__(self, topic: str, start: float, expected: bool = True):
        super().__init__(start)
        self.topic = topic
        self.expected = expected
        self._warned = 0  # multiples of the timeout of the current silence already reported

    def received(self, now: float) -> None:
        super().received(now)
        self._warned = 0

    def silence_warning(self, now: float, timeout: float) -> str | None:
        """``"no messages on <topic> for N s"`` (N: the silence so far) the first time the silence
        reaches each multiple of ``timeout``, else None (an input that is not expected: always None)."""
        if not self.expected:
            return None
        silence = self.silence(now)
        multiple = int(silence // timeout)
        if multiple < 1 or multiple <= self._warned:
            return None
        self._warned = multiple
        return f"no messages on {self.topic} for {silence:.1f} s" + ("" if self.count else " (none since start-up)")


def _seconds(value: float | None) -> str:
    return "never" if value is None else f"{value:.2f}"


def input_status(node: str, monitors: list[InputMonitor], now: float, timeout: float | None) -> Status:
    """``"<node>: inputs"``: rate (Hz), age (s) and count of each input. Level: STALE when an
    expected input that was arriving has been silent for ``timeout``, WARN when one has never
    arrived, else OK; with ``timeout`` None (nothing is expected at any rate), OK."""
    values: dict[str, str] = {}
    level, problems = OK, []
    for monitor in monitors:
        values[f"{monitor.topic} rate (Hz)"] = f"{monitor.rate(now):.2f}"
        values[f"{monitor.topic} age (s)"] = _seconds(monitor.age(now))
        values[f"{monitor.topic} messages"] = str(monitor.count)
        if timeout is None or not monitor.expected:
            continue
        if monitor.last is None:
            level = max(level, WARN)
            problems.append(f"waiting for {monitor.topic}")
        elif monitor.silence(now) >= timeout:
            level = max(level, STALE)
            problems.append(f"no messages on {monitor.topic} for {monitor.silence(now):.1f} s")
    return Status(f"{node}: inputs", level, "; ".join(problems) or "receiving", values)


SAFE_STOPS = ("no goal", "goal reached")
"""Stop reasons of a policy that is doing its job (every other stop is a safety stop)."""


def policy_status(node: str, *, model: str, model_loaded: bool, goal_status: str, stop_reason: str | None,
                  commands: int, mode: str, lifecycle_state: str | None = None) -> Status:
    """``"<node>: control"``. Level: ERROR without a model (a managed node before configure), OK
    for a managed node that is inactive, WARN while stopped for a safety reason (stale or
    non-finite inputs), else OK (driving, waiting for a goal, at the goal).

    Parameters
    ----------
    model : what the node runs (its description; before the model is loaded, its parameter).
    goal_status : the goal status the node publishes (idle, active, reached).
    stop_reason : the reason of the last command if it was a stop, None if it drove.
    commands : commands published so far.
    mode : how commands are timed (lockstep, or the control period).
    lifecycle_state : a managed node's state label (unconfigured, inactive, active, ...); None
        for a plain node.
    """
    values = {"model": model, "model loaded": str(model_loaded).lower(), "goal status": goal_status,
              "last stop reason": stop_reason or "", "commands published": str(commands), "mode": mode}
    if lifecycle_state is not None:
        values["lifecycle state"] = lifecycle_state
    if not model_loaded:
        where = "" if lifecycle_state is None else f" (lifecycle state: {lifecycle_state})"
        return Status(f"{node}: control", ERROR, f"no model loaded{where}", values)
    if lifecycle_state not in (None, "active"):
        return Status(f"{node}: control", OK, f"{lifecycle_state}: model loaded, not commanding", values)
    if stop_reason is None:
        return Status(f"{node}: control", OK, "driving" if commands else "no command yet", values)
    if stop_reason in SAFE_STOPS:
        return Status(f"{node}: control", OK, "waiting for a goal" if stop_reason == "no goal" else stop_reason,
                      values)
    return Status(f"{node}: control", WARN, f"stopped: {stop_reason}", values)


def localization_status(node: str, *, published: int, warnings: dict[str, int], last_warning: str | None) -> Status:
    """``"<node>: odometry"``: robot states published and input warnings by kind. Level: WARN when
    the last odometry message gave a warning (dropped, a jump, low confidence), else OK."""
    values = {"robot states published": str(published)}
    values.update({f"warnings: {kind}": str(count) for kind, count in sorted(warnings.items())})
    if last_warning is not None:
        return Status(f"{node}: odometry", WARN, last_warning, values)
    return Status(f"{node}: odometry", OK, "publishing" if published else "no robot state yet", values)


def perception_status(node: str, *, fps: float, totals: dict[str, int], skipped: dict[str, int],
                      last_frame: str | None, unpaired_images: int) -> Status:
    """``"<node>: pipeline"``: frames processed per second and the pipeline's counts.

    Parameters
    ----------
    fps : frames processed per second (recently).
    totals : the pipeline's counts (frames, detections, published, without-depth frames, ...).
    skipped : frames skipped, by reason.
    last_frame : what became of the newest frame: "processed", "no depth", a skip reason, or
        None before the first. Level: ERROR for "no depth" (a dead depth stream: no humans are
        published), WARN for a skip, else OK.
    unpaired_images : colour or depth images that found no partner.
    """
    values = {"frames per second": f"{fps:.2f}"}
    values.update({key: str(value) for key, value in totals.items()})
    values["skipped"] = str(sum(skipped.values()))
    values.update({f"skipped: {reason}": str(count) for reason, count in sorted(skipped.items())})
    values["unpaired images"] = str(unpaired_images)
    name = f"{node}: pipeline"
    if last_frame is None:
        return Status(name, OK, "no frame yet", values)
    if last_frame == "processed":
        return Status(name, OK, f"{fps:.1f} frames/s", values)
    if last_frame == "no depth":
        return Status(name, ERROR, "the last depth image had no valid pixel: no humans published", values)
    return Status(name, WARN, f"last frame skipped: {last_frame}", values)


def lidar_status(node: str, *, scans_per_second: float, counts: dict[str, int], skipped: dict[str, int],
                 last_scan: str | None, camera: bool) -> Status:
    """``"<node>: lidar people"``: scans processed per second and the node's counts.

    ``last_scan``: what became of the newest scan ("processed", "no return", a skip reason, or None
    before the first). Level: ERROR for "no return" (a dead or blocked lidar: its humans are not
    published; with ``camera`` the camera's still are), WARN for a skip, else OK.
    """
    values = {"scans per second": f"{scans_per_second:.2f}", "camera fused": str(camera).lower()}
    values.update({key: str(value) for key, value in counts.items()})
    values["skipped"] = str(sum(skipped.values()))
    values.update({f"skipped: {reason}": str(count) for reason, count in sorted(skipped.items())})
    name = f"{node}: lidar people"
    if last_scan is None:
        return Status(name, OK, "no scan yet", values)
    if last_scan == "processed":
        return Status(name, OK, f"{scans_per_second:.1f} scans/s", values)
    if last_scan == "no return":
        rest = "the camera's people only" if camera else "no humans published"
        return Status(name, ERROR, f"the last scan had no return (dead or blocked lidar): {rest}", values)
    return Status(name, WARN, f"last scan skipped: {last_scan}", values)


def simulation_status(node: str, *, phase: str, episode: int, episodes: int, outcomes: dict[str, int],
                      answer_timeouts: int, ack_timeouts: int, peer_lost: str | None = None,
                      unscored: int = 0) -> Status:
    """``"<node>: simulation"``: the episode being played and the outcomes so far (of the scored
    episodes; ``unscored``: played but not scored, :mod:`sim_bridge.episodes`). Level: ERROR once
    the policy counts as dead (``peer_lost``: why; the run has stopped), WARN once the simulator
    stepped without the policy's answer or started without its acknowledgement (the run is then not
    step-for-step the simulator's), else OK."""
    values = {"phase": phase, "episode": str(episode), "episodes": str(episodes),
              "answer timeouts": str(answer_timeouts), "goal acknowledgement timeouts": str(ack_timeouts),
              "episodes not scored": str(unscored)}
    values.update({f"outcomes: {outcome}": str(count) for outcome, count in sorted(outcomes.items())})
    played = sum(outcomes.values()) + unscored
    message = f"{played} of {episodes} episodes played" + (f" ({unscored} not scored)" if unscored else "")
    if peer_lost is not None:
        return Status(f"{node}: simulation", ERROR, f"{message}; stopped: {peer_lost}", values)
    if answer_timeouts or ack_timeouts:
        return Status(f"{node}: simulation", WARN, f"{message}; {answer_timeouts} answer timeouts, "
                                                   f"{ack_timeouts} acknowledgement timeouts", values)
    return Status(f"{node}: simulation", OK, message, values)


def describe_interface(node: str, subscriptions: list[tuple[str, str, str]], publishers: list[tuple[str, str]]) -> str:
    """The start-up line of a node: what it subscribes to (resolved topic, type, reliability) and
    what it publishes (resolved topic, type)."""
    subscribed = ", ".join(f"{topic} ({kind}, {reliability})" for topic, kind, reliability in subscriptions)
    published = ", ".join(f"{topic} ({kind})" for topic, kind in publishers)
    return f"{node} subscribes to {subscribed or 'nothing'}; publishes {published or 'nothing'}"
