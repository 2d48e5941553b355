"""The simulated graph: `ros2 launch crowdnav_dsrnn sim.launch.py [perception:=true] [lidar:=true]`.

crowdsim_node, localization_node and policy_node (and perception_node on the synthetic camera with
perception:=true, lidar_people_node on the simulated RPLIDAR A2 with lidar:=true, the two fused
with both), with the parameter files of share/crowdnav_dsrnn/config. The node list, the
arguments, the parameter files, the parameters set on top of them (reliable inputs) and the remaps
come from crowdnav_dsrnn.launch_spec, which `crowdnav graph` uses too.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from crowdnav_dsrnn.launch_spec import SIM_ARGUMENTS, SIM_LIDAR, launch_flag, sim_graph


def _nodes(context):
    share = get_package_share_directory("crowdnav_dsrnn")
    perception = launch_flag("perception", LaunchConfiguration("perception").perform(context))
    lidar = launch_flag("lidar", LaunchConfiguration("lidar").perform(context))
    overrides = {"crowdsim_node": {"camera": perception, **({"lidar": SIM_LIDAR} if lidar else {})}}
    return [Node(package=spec.package, executable=spec.executable, name=spec.name, output="screen",
                 parameters=[os.path.join(share, spec.params_file), dict(spec.parameters),
                             overrides.get(spec.name, {})],
                 remappings=list(spec.remaps))
            for spec in sim_graph(perception, lidar)]


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(argument.name, default_value=argument.default, description=argument.description)
          for argument in SIM_ARGUMENTS),
        OpaqueFunction(function=_nodes),
    ])
