"""Helpers shared by the nodes: dataclass-backed parameters, throttled warnings, guarded callbacks,
and :class:`NodeHealth` (input monitors, "no messages" warnings, /diagnostics, the start-up line).

:class:`DataclassParameters` maps ROS parameters 1:1 onto the fields of a frozen library dataclass:
it declares one parameter per field, with the field's default and its docstring as the
description; builds the dataclass from the values the node started with, converted and
type-checked as a config file's are (:mod:`crowdnav_dsrnn.config`; then the dataclass's
``__post_init__`` validates them: an invalid params file fails at start-up, naming the field);
then validates every later change in a set-parameters callback by building the candidate
dataclass, and hands the accepted one to the node in a post-set callback.
"""

from __future__ import annotations

import dataclasses
import functools
import time
import traceback
from typing import Any, Callable, get_origin, get_type_hints

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy

from crowdnav_dsrnn import health
from crowdnav_dsrnn import ros_interface as ri
from crowdnav_dsrnn.config import convert_fields, field_docs, to_dict
from crowdnav_dsrnn.nodes import qos


class DataclassParameters:
    """The parameters of ``node`` for the fields of ``cls`` (see the module docstring).

    Parameters
    ----------
    node : the node that declares them.
    cls : a frozen dataclass whose fields all have defaults of type bool, int, float, str or
        tuple[float, ...].
    read_only : fields that cannot change after start-up (the node would have to be rebuilt).
    on_change : called with the new config after an accepted change.

    Attributes
    ----------
    config : the current config (an instance of ``cls``).
    """

    def __init__(self, node: Node, cls: type, read_only: tuple[str, ...] = (),
                 on_change: Callable[[Any], None] | None = None):
        self._node = node
        self._cls = cls
        self._hints = get_type_hints(cls)
        self._on_change = on_change
        docs = field_docs(cls)
        defaults = to_dict(cls())  # tuples as lists: ROS parameters are arrays
        self._names = [f.name for f in dataclasses.fields(cls)]
        for name in self._names:
            # A float field takes an integer too (`-p input_timeout:=1`): typed dynamically, its
            # value converted and checked by _convert.
            descriptor = ParameterDescriptor(description=docs.get(name, ""), read_only=name in read_only,
                                             dynamic_typing=self._hints[name] is float)
            node.declare_parameter(name, defaults[name], descriptor)
        try:
            self.config = cls(**self._convert({name: node.get_parameter(name).value for name in self._names}))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{node.get_name()}: invalid parameters: {exc}") from exc
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def _convert(self, values: dict[str, Any]) -> dict[str, Any]:
        """Parameter values as the dataclass's field types (the library's config conversion)."""
        # An array parameter can come as an array.array (one set through the parameter service),
        # which the conversion, made for YAML's lists, does not take for a tuple.
        plain = {name: list(value) if get_origin(self._hints[name]) is tuple and value is not None else value
                 for name, value in values.items()}
        return convert_fields(self._cls, plain)

    def _candidate(self, parameters: list[Parameter]):
        changes = self._convert({p.name: p.value for p in parameters if p.name in self._names})
        return dataclasses.replace(self.config, **changes) if changes else None

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        try:
            self._candidate(parameters)
        except (TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, parameters: list[Parameter]) -> None:
        if not any(p.name in self._names for p in parameters):
            return
        self.config = self._candidate(parameters)
        if self._on_change is not None:
            self._on_change(self.config)


class WarningThrottle:
    """Warnings at most once per ``period`` seconds (wall clock) per key, counting the repeats."""

    def __init__(self, logger, period: float = 2.0):
        self._logger = logger
        self._period = period
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warn(self, key: str, message: str) -> None:
        now = time.monotonic()
        if now - self._last.get(key, -float("inf")) < self._period:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        repeats = self._suppressed.pop(key, 0)
        self._last[key] = now
        self._logger.warning(message + (f" ({repeats} more since the last report)" if repeats else ""))


def guarded(throttle: WarningThrottle, callback: Callable) -> Callable:
    """``callback`` that logs (throttled) instead of raising, so a bad message never kills the node."""

    @functools.wraps(callback)
    def wrapper(*args, **kwargs):
        try:
            return callback(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - the node must survive anything a message can cause
            throttle.warn(f"exception in {callback.__name__}",
                          f"{callback.__name__} failed: {exc!r}\n{traceback.format_exc()}")
            return None

    return wrapper


def admit_sensor_stamp(verdict: str, stamp: float, what: str, skip: Callable[[str, str], None],
                       throttle: WarningThrottle) -> bool:
    """A sensor node's handling of :mod:`crowdnav_dsrnn.control.stamps`' verdict on the stamp (s)
    of its next ``what`` (a frame, a scan): False, after ``skip(reason, message)``, for one not
    newer than the last; a clock jump is warned about (the caller's pipeline restarted its tracks)
    and admitted."""
    from crowdnav_dsrnn.control import stamps

    if verdict in (stamps.STALE, stamps.REPEAT):
        skip("old stamp", f"stamp {stamp:.3f} s is not newer than the last {what}'s")
        return False
    if verdict == stamps.JUMP:
        throttle.warn("clock jump", f"clock jump: {what} stamp {stamp:.3f} s is more than {stamps.CLOCK_JUMP:g} s "
                                    f"behind the last {what}'s; tracks restarted")
    return True


def _type_name(msg_type: type) -> str:
    return f"{msg_type.__module__.split('.')[0]}/{msg_type.__name__}"


class NodeHealth:
    """A node's input monitors, its "no messages on <topic> for N s" warnings and its
    /diagnostics, on a timer of the steady clock (logic: :mod:`crowdnav_dsrnn.health`).

    Parameters
    ----------
    node : the node.
    throttle : the node's warning throttle (for exceptions in the status callback).
    statuses : called with the wall time (s, monotonic) at each report; returns the node's own
        statuses, published after the inputs' status.
    silence_timeout : returns the current silence timeout (s), or None for a node that expects
        nothing at any rate (no warnings, inputs always OK).
    """

    def __init__(self, node: Node, throttle: WarningThrottle, statuses: Callable[[float], list[health.Status]],
                 silence_timeout: Callable[[], float | None]):
        self._node = node
        self._statuses = statuses
        self._silence_timeout = silence_timeout
        self.inputs: list[health.InputMonitor] = []
        self._monitors: dict[Any, health.InputMonitor] = {}  # subscription -> its monitor
        self._pub = node.create_publisher(DiagnosticArray, ri.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        # Steady time: the reports and warnings go on when a simulated clock stands still.
        self._timer = node.create_timer(health.DIAGNOSTICS_PERIOD, guarded(throttle, self._report),
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def subscribe(self, msg_type, topic: str, callback: Callable, qos_profile: QoSProfile, expected: bool = True,
                  raw: bool = False):
        """``node.create_subscription`` whose arrivals ``inputs`` counts (every message, also one
        the callback then rejects). With ``raw`` the callback gets the serialized message (bytes)."""
        monitor = None

        def on_message(msg):
            monitor.received(time.monotonic())
            callback(msg)

        subscription = self._node.create_subscription(msg_type, topic, on_message, qos_profile, raw=raw)
        monitor = health.InputMonitor(subscription.topic_name, time.monotonic(), expected)
        self.inputs.append(monitor)
        self._monitors[subscription] = monitor
        return subscription

    def unsubscribe(self, subscription) -> None:
        """Destroy a subscription made by :meth:`subscribe`; its input is no longer reported."""
        self.inputs.remove(self._monitors.pop(subscription))
        self._node.destroy_subscription(subscription)

    def log_interface(self) -> None:
        """Log the start-up line: every subscription and publisher, by resolved name (/diagnostics last)."""
        node = self._node
        subscriptions = [(s.topic_name, _type_name(s.msg_type),
                          "reliable" if s.qos_profile.reliability == ReliabilityPolicy.RELIABLE else "best effort")
                         for s in node.subscriptions]
        publishers = [(p.topic_name, _type_name(p.msg_type)) for p in node.publishers
                      if p.topic_name != "/parameter_events" and p is not self._pub]
        publishers.append((self._pub.topic_name, _type_name(self._pub.msg_type)))
        node.get_logger().info(health.describe_interface(node.get_name(), subscriptions, publishers))

    def _report(self) -> None:
        now = time.monotonic()
        timeout = self._silence_timeout()
        if timeout is not None:
            for monitor in self.inputs:
                warning = monitor.silence_warning(now, timeout)
                if warning is not None:
                    self._node.get_logger().warning(warning)
        statuses = [health.input_status(self._node.get_name(), self.inputs, now, timeout)] + self._statuses(now)
        self._pub.publish(ri.statuses_to_diagnostics(statuses, self._node.get_clock().now().to_msg()))


def run_node(make_node: Callable[[], Any], name: str, startup_errors: tuple[type[BaseException], ...],
             args=None) -> int:
    """The Jazzy ``main()`` idiom shared by every node: init, build, spin, clean shutdown.

    A node that cannot start (``startup_errors``: invalid parameters, missing files) logs one
    fatal line and returns 1 instead of a traceback. A node with a ``finished`` future (an
    rclpy.task.Future) spins until it is done and returns its result, the exit code; every other
    node spins until shut down and returns 0.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:
        rclpy.init(args=args)
    except Exception as exc:  # noqa: BLE001 - rclpy reports a malformed --params-file so, as RCLError
        rclpy.logging.get_logger(name).fatal(" ".join(f"cannot start: {exc}".split()))
        return 1
    try:
        node = make_node()
    except startup_errors as exc:
        rclpy.logging.get_logger(name).fatal(str(exc))
        rclpy.try_shutdown()
        return 1
    finished = getattr(node, "finished", None)
    code = 0
    try:
        if finished is None:
            rclpy.spin(node)
        else:
            rclpy.spin_until_future_complete(node, finished)
            code = int(finished.result()) if finished.done() else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return code
