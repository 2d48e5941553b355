"""``ros2 run crowdnav_dsrnn localization_node``: T265 odometry -> the robot state the policy needs.

Subscribes ``camera/odom/sample`` (nav_msgs/Odometry of the T265 body), publishes
``crowdnav/odom`` (nav_msgs/Odometry of the robot base in the navigation frame, twist in the
navigation frame) with the input's stamp, and offers ``~/rezero`` (std_srvs/Trigger): the
robot's current pose becomes ``initial_pose``. NaN / inf, reordered stamps, jumps, low
confidence and stale input are reported as throttled warnings. The logic is
:class:`~crowdnav_dsrnn.control.localization.Localizer`.
"""

from __future__ import annotations

import sys

from nav_msgs.msg import Odometry
from rclpy.node import Node
from std_srvs.srv import Trigger

from crowdnav_dsrnn import ros_interface as ri
from crowdnav_dsrnn.control.localization import LocalizationConfig, Localizer
from crowdnav_dsrnn.nodes.common import DataclassParameters, WarningThrottle, guarded, run_node
from crowdnav_dsrnn.nodes import qos


class LocalizationNode(Node):
    """The localization node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("localization_node", **kwargs)
        self._throttle = WarningThrottle(self.get_logger())
        self._params = DataclassParameters(self, LocalizationConfig, on_change=self._on_parameters)
        config = self._params.config
        self._localizer = Localizer(config)
        self._pub = self.create_publisher(Odometry, ri.ROBOT_STATE, qos.SENSOR_QOS)
        self.create_subscription(Odometry, ri.CAMERA_ODOM, guarded(self._throttle, self._on_odometry), qos.SENSOR_QOS)
        self.create_service(Trigger, ri.REZERO_SERVICE, self._on_rezero)
        self._watchdog = self.create_timer(config.input_timeout, guarded(self._throttle, self._check_stale))

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds / 1e9

    def _on_parameters(self, config: LocalizationConfig) -> None:
        self._localizer.set_config(config)
        self._watchdog.timer_period_ns = int(config.input_timeout * 1e9)

    def _on_odometry(self, msg: Odometry) -> None:
        result = self._localizer.update(ri.odometry_to_camera(msg), self._now())
        for kind, warning in result.warnings:
            self._throttle.warn(kind, warning)
        if result.state is not None:
            config = self._params.config
            self._pub.publish(ri.planar_state_to_odometry(result.state, msg.header.stamp, config.nav_frame,
                                                          config.base_frame, msg.pose.covariance))

    def _on_rezero(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._localizer.request_rezero()
        x, y, yaw = self._params.config.initial_pose
        response.success = True
        response.message = f"the next odometry message re-zeroes the navigation frame to ({x}, {y}, {yaw})"
        self.get_logger().info(response.message)
        return response

    def _check_stale(self) -> None:
        warning = self._localizer.check_stale(self._now())
        if warning is not None:
            self._throttle.warn("stale", warning)


def main(args=None) -> int:
    return run_node(LocalizationNode, "localization_node", (ValueError,), args)


if __name__ == "__main__":
    sys.exit(main())
