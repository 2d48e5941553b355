"""The node graphs, described once: the launch files and ``crowdnav graph`` both read them.

``ros2 launch`` is not on PyPI, so ``crowdnav graph`` starts the nodes itself; the installed
launch files (``share/crowdnav_dsrnn/launch/*.launch.py``) build their ``launch_ros`` actions from
the same :class:`NodeSpec` lists, so node names, executables, parameter files and remaps cannot
drift apart. This module is plain Python (no ``launch`` import): tests check every name in it
against a ``colcon build``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from crowdnav_dsrnn import ros_interface as ri


@dataclass(frozen=True)
class NodeSpec:
    """One node of a graph."""

    name: str
    """Node name (also the top key of its parameter file)."""
    package: str
    """ROS package of the executable (``ros2 run <package> <executable>``)."""
    executable: str
    """Executable in ``lib/<package>/``."""
    module: str
    """The Python module the executable runs (``python -m <module>``, how ``crowdnav graph`` starts it)."""
    params_file: str
    """Parameter file, relative to ``share/crowdnav_dsrnn/``."""
    remaps: tuple[tuple[str, str], ...] = ()
    """(from, to) topic remaps."""
    parameters: tuple[tuple[str, Any], ...] = ()
    """(name, value) parameters set on top of ``params_file``: what this graph needs of the node."""


LOCALIZATION = NodeSpec("localization_node", "crowdnav_dsrnn", "localization_node",
                        "crowdnav_dsrnn.nodes.localization_node", "config/localization_node.yaml")
POLICY = NodeSpec("policy_node", "crowdnav_dsrnn", "policy_node", "crowdnav_dsrnn.nodes.policy_node",
                  "config/policy_node.yaml")
PERCEPTION = NodeSpec("perception_node", "crowdnav_dsrnn", "perception_node", "perception.perception_node",
                      "config/perception_node.yaml")
CROWDSIM = NodeSpec("crowdsim_node", "sim_bridge", "crowdsim_node", "sim_bridge.crowdsim_node",
                    "config/crowdsim_node.yaml")
ALL_NODES = (LOCALIZATION, POLICY, PERCEPTION, CROWDSIM)

REALSENSE_4X = (
    (ri.COLOUR_IMAGE, "/camera/camera/color/image_raw"),
    (ri.DEPTH_IMAGE, "/camera/camera/aligned_depth_to_color/image_raw"),
    (ri.CAMERA_INFO, "/camera/camera/color/camera_info"),
)
"""perception_node's inputs onto realsense-ros 4.x's topics (``rs_launch.py align_depth.enable:=true``)."""
RELIABLE_INPUTS = (("reliable_inputs", True),)
"""The simulated graph's nodes subscribe RELIABLE: in lockstep a lost message is a step without an
answer, and images across processes are lost half the time best effort."""
KOBUKI_CMD_VEL = "/commands/velocity"
"""The Kobuki driver's velocity input."""
WHEEL_ODOMETRY = "/odom"
"""The Kobuki driver's wheel odometry."""


def sim_graph(perception: bool = False) -> list[NodeSpec]:
    """The simulated robot: crowdsim_node, localization_node, policy_node (and perception_node on the
    synthetic camera). Without perception the policy reads the simulator's ground-truth humans. The
    nodes' inputs are RELIABLE (:data:`RELIABLE_INPUTS`), as the simulator publishes."""
    localization = replace(LOCALIZATION, parameters=RELIABLE_INPUTS)
    policy = replace(POLICY, parameters=RELIABLE_INPUTS)
    if perception:
        return [CROWDSIM, localization, replace(PERCEPTION, parameters=RELIABLE_INPUTS), policy]
    return [CROWDSIM, localization, replace(policy, remaps=((ri.HUMANS, ri.SIM_HUMANS),))]


def turtlebot_graph(odometry: str = WHEEL_ODOMETRY, cmd_vel: str = KOBUKI_CMD_VEL) -> list[NodeSpec]:
    """The real TurtleBot: localization on the base's odometry, perception on realsense-ros 4.x,
    the policy with ``config/turtlebot.yaml`` into the Kobuki's velocity input."""
    return [
        replace(LOCALIZATION, remaps=((ri.CAMERA_ODOM, odometry),)),
        replace(PERCEPTION, remaps=REALSENSE_4X),
        replace(POLICY, params_file="config/turtlebot.yaml", remaps=((ri.CMD_VEL, cmd_vel),)),
    ]
