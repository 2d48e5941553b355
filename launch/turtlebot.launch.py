"""The real TurtleBot 2i: `ros2 launch crowdnav_dsrnn turtlebot.launch.py [odometry:=/odom] [cmd_vel:=/commands/velocity]`.

Starts localization_node on the base's odometry, perception_node on realsense-ros 4.x's D435 topics
(start the camera with `ros2 launch realsense2_camera rs_launch.py align_depth.enable:=true`) and
policy_node with config/turtlebot.yaml (models/dsrnn_turtlebot.pt, the Kobuki's limits) into the
Kobuki driver's velocity input. Node list, parameter files and remaps: crowdnav_dsrnn.launch_spec.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from crowdnav_dsrnn.launch_spec import KOBUKI_CMD_VEL, WHEEL_ODOMETRY, turtlebot_graph


def _nodes(context):
    share = get_package_share_directory("crowdnav_dsrnn")
    specs = turtlebot_graph(LaunchConfiguration("odometry").perform(context),
                            LaunchConfiguration("cmd_vel").perform(context))
    return [Node(package=spec.package, executable=spec.executable, name=spec.name, output="screen",
                 parameters=[os.path.join(share, spec.params_file), dict(spec.parameters)],
                 remappings=list(spec.remaps))
            for spec in specs]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("odometry", default_value=WHEEL_ODOMETRY, description="nav_msgs/Odometry topic"),
        DeclareLaunchArgument("cmd_vel", default_value=KOBUKI_CMD_VEL, description="the base's velocity input"),
        OpaqueFunction(function=_nodes),
    ])
