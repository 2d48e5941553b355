"""``ros2 run crowdnav_dsrnn policy_node``: robot state + tracked humans + goal -> /cmd_vel.

Subscribes ``crowdnav/odom`` (nav_msgs/Odometry from the localization node), ``crowdnav/humans``
(visualization_msgs/MarkerArray, id = track id) and ``goal_pose`` (geometry_msgs/PoseStamped, as
RViz sends it); publishes ``cmd_vel`` (geometry_msgs/Twist, base frame; with ``stamped_cmd_vel``
geometry_msgs/TwistStamped, stamped now in ``base_frame``, for ros2_control's diff_drive_controller) and
``crowdnav/goal_status`` (std_msgs/String, JSON ``{"status": "idle" | "active" | "reached",
"goal": [x, y] | null, "goal_stamp_ns": int | null, "frame_id": ...}``, latched; every goal
message, repeats included, is answered with the current status; a repeat, same stamp and position,
of the current goal or of the goal just reached changes nothing).

One command per control period dt of the model (a timer on the node's clock, sim time under
``use_sim_time``), or with ``lockstep`` one per (robot state, humans) pair with equal stamps. A
watchdog timer, armed after each command for the moment its inputs go stale, publishes the stop
then, so the robot stops within ``input_timeout`` of its inputs whatever the control period.
Stopped (no goal, goal reached, stale inputs), the node publishes one zero command and then
nothing until it drives again, so a teleop through a cmd_vel mux is not fought (in lockstep it
answers every simulator state); it logs "waiting for a goal" once at INFO.

The humans arrive serialized: a message larger than ``max_humans_bytes`` is dropped before rclpy
deserialises it (a throttled warning), which bounds the work per message (10,000 markers took
0.6-1 s to deserialise; ``bench/humans_message_cost.py``).

The inputs accept best-effort publishers unless ``reliable_inputs`` (:mod:`crowdnav_dsrnn.nodes.qos`);
the node logs its topics at start-up, warns "no messages on <topic> for N s" when the robot state
or the humans are silent for ``silence_timeout``, and publishes ``/diagnostics`` at 1 Hz: input
rates and ages, the model, the goal status and the last stop (:mod:`crowdnav_dsrnn.health`).
The logic is :class:`~crowdnav_dsrnn.control.controller.PolicyController`.

The same node as a managed (lifecycle) node is ``policy_lifecycle_node``
(:mod:`crowdnav_dsrnn.nodes.policy_lifecycle_node`); both are :class:`PolicyBehaviour`.
"""

from __future__ import annotations

import sys

from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from crowdnav_dsrnn import ros_interface as ri
from crowdnav_dsrnn.control import stamps
from crowdnav_dsrnn.control.controller import (Command, PolicyController, PolicyNodeConfig, load_policy_for_node,
                                              slower_than_trained)
from crowdnav_dsrnn.health import NodeIOConfig, Status, policy_status
from crowdnav_dsrnn.nodes.common import DataclassParameters, NodeHealth, WarningThrottle, guarded, run_node
from crowdnav_dsrnn.nodes import qos

READ_ONLY = ("model", "experiment", "lockstep", "stamped_cmd_vel")
"""Parameters fixed at start-up (the model, and what the publishers and timers are made of)."""
DEACTIVATED = "deactivated"
"""The stop reason of the zero command a managed node sends when it is deactivated."""
STOP_DELIVERY_TIMEOUT = 1.0
"""Wall seconds a managed node waits at most, before it destroys cmd_vel, for its last command (the
stop) to be acknowledged by the reliable subscribers."""


class PolicyBehaviour:
    """The policy node's behaviour, shared by :class:`PolicyNode` and the managed
    :class:`~crowdnav_dsrnn.nodes.policy_lifecycle_node.ManagedPolicyNode` (a mixin of an rclpy
    node class).

    :meth:`_declare` (parameters, /diagnostics) runs at construction; :meth:`_configure` loads the
    model and makes the topics and timers, :meth:`_release` destroys them and drops the model. The
    callbacks act only while ``_active``: commands go out while it is set, and :meth:`_halt` sends
    the one zero command that stops a driven robot.
    """

    # -- set-up and tear-down ------------------------------------------------------------------
    def _declare(self) -> None:
        self._throttle = WarningThrottle(self.get_logger())
        self._params = DataclassParameters(self, PolicyNodeConfig, read_only=READ_ONLY,
                                           on_change=self._on_parameters)
        self._io = DataclassParameters(self, NodeIOConfig, read_only=("reliable_inputs",))
        self._active = False
        self._controller: PolicyController | None = None
        self._description = self._params.config.model
        self._mode = "lockstep" if self._params.config.lockstep else "on the control period"
        self._commands = 0
        self._last_stop: str | None = None
        self._cmd_pub = self._status_pub = self._goal_sub = self._timer = self._watchdog = None
        self._inputs: list = []
        self._health = NodeHealth(self, self._throttle, self._diagnostics, lambda: self._io.config.silence_timeout)
        self._reset_outputs()

    def _reset_outputs(self) -> None:
        self._status = None
        self._goal_stamp_ns = None
        self._stop_sent = False  # the last command published was a stop
        self._waiting_logged = False

    def _configure(self) -> None:
        """Load the model; make the publishers, subscriptions and timers (the control timer
        running only while active). Raises as :func:`load_policy_for_node`."""
        config = self._params.config
        policy, sim_config, description = load_policy_for_node(config)
        self._controller = PolicyController(policy, sim_config, config)
        # Before the status says the node is up: its first real answer is then as fast as the rest.
        self._controller.warm_up()
        self._description = description
        self._mode = "lockstep" if config.lockstep else f"every {sim_config.time_step} s"
        self._cmd_pub = self._create_command_publisher(TwistStamped if config.stamped_cmd_vel else Twist)
        self._status_pub = self.create_publisher(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
        reliable = self._io.config.reliable_inputs
        self._inputs = [
            self._health.subscribe(Odometry, ri.ROBOT_STATE, self._input(self._on_robot_state),
                                   qos.input_qos(qos.SENSOR_QOS, reliable)),
            # Serialized, so that a message too large to deserialise is dropped unread.
            self._health.subscribe(MarkerArray, ri.HUMANS, self._input(self._on_humans_data),
                                   qos.input_qos(qos.SENSOR_QOS, reliable), raw=True),
            # A goal comes when it comes: not watched for silence ("waiting for a goal" says it once).
            self._health.subscribe(PoseStamped, ri.GOAL, self._input(self._on_goal, "goal"),
                                   qos.input_qos(qos.COMMAND_QOS, reliable), expected=False),
        ]
        self._goal_sub = self._inputs[-1]
        if not config.lockstep:
            self._timer = self.create_timer(sim_config.time_step, guarded(self._throttle, self._control))
            if not self._active:
                self._timer.cancel()
        # One-shot, armed after each command for the moment its inputs go stale.
        self._watchdog = self.create_timer(config.input_timeout, guarded(self._throttle, self._on_watchdog))
        self._watchdog.cancel()
        self._publish_status()
        self.get_logger().info(f"running the {description} ({sim_config.robot.kinematics}, "
                               f"FoV {sim_config.robot.fov_deg:g} deg, {sim_config.humans.max_humans} human "
                               f"slots), one command {self._mode}")
        for note in slower_than_trained(sim_config.robot, config):
            self.get_logger().warning(note)
        self._health.log_interface()

    def _create_command_publisher(self, msg_type):
        return self.create_publisher(msg_type, ri.CMD_VEL, qos.COMMAND_QOS)

    def _destroy_command_publisher(self, publisher) -> None:
        self.destroy_publisher(publisher)

    def _release(self) -> None:
        """Destroy what :meth:`_configure` made and drop the model (as far as it got)."""
        for timer in (self._timer, self._watchdog):
            if timer is not None:
                self.destroy_timer(timer)
        for subscription in self._inputs:
            self._health.unsubscribe(subscription)
        if self._cmd_pub is not None:
            # The last command, the stop of a shutdown while active, must reach the base first.
            self._cmd_pub.wait_for_all_acked(Duration(seconds=STOP_DELIVERY_TIMEOUT))
            self._destroy_command_publisher(self._cmd_pub)
        if self._status_pub is not None:
            self.destroy_publisher(self._status_pub)
        self._cmd_pub = self._status_pub = self._goal_sub = self._timer = self._watchdog = None
        self._inputs = []
        self._controller = None
        self._description = self._params.config.model
        self._reset_outputs()

    def _halt(self) -> None:
        """Stop commanding: timers off, one zero command if the last command drove the robot, and
        a fresh controller (no goal, policy state reset): activated again, it waits for a goal."""
        self._active = False
        for timer in (self._timer, self._watchdog):
            if timer is not None:
                timer.cancel()
        if self._commands and not self._stop_sent:
            self._send(Command(stop_reason=DEACTIVATED))
            self._last_stop = DEACTIVATED
            self._stop_sent = True
            self.get_logger().info("deactivated: robot stopped")
        controller = self._controller
        self._controller = PolicyController(controller.policy, controller.sim_config, self._params.config)
        self._goal_stamp_ns = None
        self._publish_status()

    def _activate(self) -> None:
        self._active = True
        self._waiting_logged = False
        if self._timer is not None:
            self._timer.reset()

    def _lifecycle_state(self) -> str | None:
        """The lifecycle state label of a managed node, None for the plain node."""
        return None

    # -- callbacks --------------------------------------------------------------------------------
    def _input(self, callback, name: str | None = None):
        """``callback`` guarded, and run only while active (a goal that comes while inactive is
        ignored with a warning; other inputs silently)."""
        def when_active(msg):
            if self._active:
                callback(msg)
            elif name is not None:
                self._throttle.warn(f"inactive {name}", f"{name} ignored: {self.get_name()} is not active")

        when_active.__name__ = callback.__name__
        return guarded(self._throttle, when_active)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds / 1e9

    def _on_parameters(self, config: PolicyNodeConfig) -> None:
        if self._controller is not None:
            before = slower_than_trained(self._controller.sim_config.robot, self._controller.config)
            self._controller.set_config(config)
            for note in slower_than_trained(self._controller.sim_config.robot, config):
                if note not in before:
                    self.get_logger().warning(note)

    def _on_robot_state(self, msg: Odometry) -> None:
        try:
            state = ri.odometry_to_robot_state(msg, self._params.config.nav_frame)
        except ValueError as exc:
            self._throttle.warn("robot state", f"robot state dropped: {exc}")
            return
        self._stamp_verdict("robot state", self._controller.update_robot(state), state.stamp)
        self._lockstep()

    def _on_humans_data(self, data: bytes) -> None:
        limit = self._params.config.max_humans_bytes
        if len(data) > limit:
            self._throttle.warn("humans too large", f"humans message dropped unread: {len(data)} bytes, more than "
                                                    f"max_humans_bytes ({limit})")
            return
        self._on_humans(deserialize_message(data, MarkerArray))

    def _on_humans(self, msg: MarkerArray) -> None:
        try:
            detections = ri.markers_to_detections(msg, self._params.config.nav_frame, self._now())
        except ValueError as exc:
            self._throttle.warn("humans", f"humans message dropped: {exc}")
            return
        self._stamp_verdict("humans", self._controller.update_humans(detections), detections.stamp)
        if self._controller.humans_dropped:
            self._throttle.warn("too many humans", f"humans message with {len(detections.ids)} humans: kept the "
                                                   f"nearest {len(detections.ids) - self._controller.humans_dropped}")
        self._lockstep()

    def _stamp_verdict(self, what: str, verdict: str, stamp: float) -> None:
        if verdict == stamps.STALE:
            self._throttle.warn(f"stale {what}", f"{what} dropped: stamp {stamp:.3f} s is older than the newest")
        elif verdict == stamps.JUMP:
            self._throttle.warn("clock jump", f"clock jump: {what} stamp {stamp:.3f} s is more than "
                                              f"{stamps.CLOCK_JUMP:g} s behind the newest input; inputs and "
                                              "policy state reset, goal kept")

    def _on_goal(self, msg: PoseStamped) -> None:
        try:
            goal = ri.pose_to_goal(msg, self._params.config.nav_frame)
        except ValueError as exc:
            self._throttle.warn("goal", f"goal ignored: {exc}")
            return
        if self._controller.set_goal(goal):
            self._goal_stamp_ns = ri.stamp_to_ns(msg.header.stamp)
            self._waiting_logged = False
            self.get_logger().info(f"new goal ({goal.position[0]:.2f}, {goal.position[1]:.2f}): state reset")
        self._publish_status(force=True)

    def _lockstep(self) -> None:
        if self._params.config.lockstep and self._controller.lockstep_ready():
            self._control()

    def _control(self) -> None:
        if self._active:
            self._publish_command(self._controller.step(self._now()))

    def _on_watchdog(self) -> None:
        self._watchdog.cancel()
        if not self._active:
            return
        command = self._controller.watchdog(self._now())
        if command is not None:
            self._publish_command(command)
        else:
            self._arm_watchdog()  # newer inputs arrived since the last command

    def _arm_watchdog(self) -> None:
        deadline = self._controller.input_deadline()
        if deadline is None:
            self._watchdog.cancel()
            return
        self._watchdog.timer_period_ns = max(1_000_000, int((deadline - self._now()) * 1e9))
        self._watchdog.reset()

    def _send(self, command: Command) -> None:
        config = self._params.config
        if config.stamped_cmd_vel:
            self._cmd_pub.publish(ri.command_to_twist_stamped(command, self.get_clock().now().to_msg(),
                                                              config.base_frame))
        else:
            self._cmd_pub.publish(ri.command_to_twist(command))
        self._commands += 1

    def _publish_command(self, command: Command) -> None:
        stopped = command.stop_reason is not None
        self._last_stop = command.stop_reason
        if stopped and self._stop_sent and not self._params.config.lockstep:
            # One zero command, then silence: a teleop or a cmd_vel mux can take over. (Lockstep
            # answers every simulator state, stop or not.)
            self._arm_watchdog()
            self._publish_status()
            return
        self._stop_sent = stopped
        self._send(command)
        if command.stop_reason == "goal reached":
            self.get_logger().info("goal reached: stopped")
        elif command.stop_reason == "no goal":
            if not self._waiting_logged:
                self._waiting_logged = True
                self.get_logger().info(f"waiting for a goal on {self._goal_sub.topic_name}")
        elif command.stop_reason is not None:
            self._throttle.warn(command.stop_reason, f"stopping: {command.stop_reason}")
        self._arm_watchdog()
        self._publish_status()

    def _diagnostics(self, now: float) -> list[Status]:
        controller = self._controller
        return [policy_status(self.get_name(), model=self._description, model_loaded=controller is not None,
                              goal_status="idle" if controller is None else controller.status,
                              stop_reason=self._last_stop, commands=self._commands, mode=self._mode,
                              lifecycle_state=self._lifecycle_state())]

    def _publish_status(self, force: bool = False) -> None:
        controller = self._controller
        goal = controller.goal
        status = {
            "status": controller.status,
            "goal": None if goal is None else [float(goal.position[0]), float(goal.position[1])],
            "goal_stamp_ns": None if goal is None else self._goal_stamp_ns,
            "frame_id": self._params.config.nav_frame,
        }
        if force or status != self._status:
            self._status = status
            self._status_pub.publish(ri.json_message(status))


class PolicyNode(PolicyBehaviour, Node):
    """The policy node (see the module docstring): configured and commanding from construction.
    Raises at construction when the model cannot be loaded or a parameter is invalid."""

    def __init__(self, **kwargs):
        Node.__init__(self, "policy_node", **kwargs)
        self._declare()
        self._active = True
        self._configure()


def main(args=None) -> int:
    return run_node(PolicyNode, "policy_node", (OSError, ValueError), args)


if __name__ == "__main__":
    sys.exit(main())
