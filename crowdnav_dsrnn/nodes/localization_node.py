"""``ros2 run crowdnav_dsrnn localization_node``: T265 odometry -> the robot state the policy needs.

Subscribes ``camera/odom/sample`` (nav_msgs/Odometry of the T265 body), publishes
``crowdnav/odom`` (nav_msgs/Odometry of the robot base in the navigation frame, twist in the
navigation frame) with the input's stamp, and offers ``~/rezero`` (std_srvs/Trigger): the
robot's current pose becomes ``initial_pose``. Messages with NaN / inf, reordered stamps or a
position standard deviation above ``max_position_std`` (low tracking confidence) are dropped, pose
jumps handled; each is counted by kind in /diagnostics and reported as a throttled warning. The
logic is :class:`~crowdnav_dsrnn.control.localization.Localizer`.

The input accepts best-effort publishers unless ``reliable_inputs`` (:mod:`crowdnav_dsrnn.nodes.qos`);
the node logs its topics at start-up, warns "no messages on <topic> for N s" when the odometry
is silent for ``silence_timeout``, and publishes ``/diagnostics`` at 1 Hz: the input's rate and
age, robot states published, warnings by kind (:mod:`crowdnav_dsrnn.health`).
"""

from __future__ import annotations

import sys

from nav_msgs.msg import Odometry
from rclpy.node import Node
from std_srvs.srv import Trigger

from crowdnav_dsrnn import ros_interface as ri
from crowdnav_dsrnn.control.localization import LocalizationConfig, Localizer
from crowdnav_dsrnn.health import NodeIOConfig, Status, localization_status
from crowdnav_dsrnn.nodes.common import DataclassParameters, NodeHealth, WarningThrottle, guarded, run_node
from crowdnav_dsrnn.nodes import qos


class LocalizationNode(Node):
    """The localization node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("localization_node", **kwargs)
        self._throttle = WarningThrottle(self.get_logger())
        self._params = DataclassParameters(self, LocalizationConfig, on_change=self._on_parameters)
        self._io = DataclassParameters(self, NodeIOConfig, read_only=("reliable_inputs",))
        self._localizer = Localizer(self._params.config)
        self._published = 0
        self._warnings: dict[str, int] = {}
        self._last_warning: str | None = None
        self._pub = self.create_publisher(Odometry, ri.ROBOT_STATE, qos.SENSOR_QOS)
        self._health = NodeHealth(self, self._throttle, self._diagnostics, lambda: self._io.config.silence_timeout)
        self._health.subscribe(Odometry, ri.CAMERA_ODOM, guarded(self._throttle, self._on_odometry),
                               qos.input_qos(qos.SENSOR_QOS, self._io.config.reliable_inputs))
        self.create_service(Trigger, ri.REZERO_SERVICE, self._on_rezero)
        self._health.log_interface()

    def _on_parameters(self, config: LocalizationConfig) -> None:
        self._localizer.set_config(config)

    def _on_odometry(self, msg: Odometry) -> None:
        result = self._localizer.update(ri.odometry_to_camera(msg))
        self._last_warning = result.warnings[-1][1] if result.warnings else None
        for kind, warning in result.warnings:
            self._warnings[kind] = self._warnings.get(kind, 0) + 1
            self._throttle.warn(kind, warning)
        if result.state is not None:
            config = self._params.config
            self._pub.publish(ri.planar_state_to_odometry(result.state, msg.header.stamp, config.nav_frame,
                                                          config.base_frame, msg.pose.covariance))
            self._published += 1

    def _on_rezero(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._localizer.request_rezero()
        x, y, yaw = self._params.config.initial_pose
        response.success = True
        response.message = f"the next odometry message re-zeroes the navigation frame to ({x}, {y}, {yaw})"
        self.get_logger().info(response.message)
        return response

    def _diagnostics(self, now: float) -> list[Status]:
        return [localization_status(self.get_name(), published=self._published, warnings=self._warnings,
                                    last_warning=self._last_warning)]


def main(args=None) -> int:
    return run_node(LocalizationNode, "localization_node", (ValueError,), args)


if __name__ == "__main__":
    sys.exit(main())
