"""The real TurtleBot 2i: `ros2 launch crowdnav_dsrnn turtlebot.launch.py [odometry:=/odom] [cmd_vel:=/commands/velocity] [lifecycle:=true] [lidar:=true [scan:=/scan] [camera:=false]]`.

Starts localization_node on the base's odometry, perception_node on realsense-ros 4.x's D435 topics
(start the camera with `ros2 launch realsense2_camera rs_launch.py align_depth.enable:=true`) and
policy_node with config/turtlebot.yaml (models/dsrnn_turtlebot.pt, the Kobuki's limits) into the
Kobuki driver's velocity input; with lifecycle:=true the policy is the managed
policy_lifecycle_node, which waits unconfigured for a lifecycle manager. With lidar:=true,
lidar_people_node finds the people in the 2D lidar's scans (start it with `ros2 launch
rplidar_ros rplidar_a2m8_launch.py`; the static transform base -> laser goes in
config/lidar_people_node.yaml, mount_xyz and mount_yaw), fused with perception_node's camera
people unless camera:=false, and the policy drives the lidar model. Node list, arguments,
parameter files and remaps: crowdnav_dsrnn.launch_spec.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node

from crowdnav_dsrnn.launch_spec import TURTLEBOT_ARGUMENTS, launch_flag, turtlebot_graph


def _nodes(context):
    share = get_package_share_directory("crowdnav_dsrnn")
    values = {argument.name: LaunchConfiguration(argument.name).perform(context) for argument in TURTLEBOT_ARGUMENTS}
    specs = turtlebot_graph(values["odometry"], values["cmd_vel"],
                            lifecycle=launch_flag("lifecycle", values["lifecycle"]),
                            lidar=launch_flag("lidar", values["lidar"]), scan=values["scan"],
                            camera=launch_flag("camera", values["camera"]))
    actions = []
    for spec in specs:
        common = dict(package=spec.package, executable=spec.executable, name=spec.name, output="screen",
                      parameters=[os.path.join(share, spec.params_file), dict(spec.parameters)],
                      remappings=list(spec.remaps))
        actions.append(LifecycleNode(namespace="", **common) if spec.managed else Node(**common))
    return actions


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(argument.name, default_value=argument.default, description=argument.description)
          for argument in TURTLEBOT_ARGUMENTS),
        OpaqueFunction(function=_nodes),
    ])
