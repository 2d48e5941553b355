"""The node graphs, described once: the launch files and ``crowdnav graph`` both read them.

``ros2 launch`` is not on PyPI, so ``crowdnav graph`` starts the nodes itself; the installed
launch files (``share/crowdnav_dsrnn/launch/*.launch.py``) build their ``launch_ros`` actions from
the same :class:`NodeSpec` lists and declare the :class:`LaunchArgument` lists here
(:data:`SIM_ARGUMENTS`, :data:`TURTLEBOT_ARGUMENTS`: ``turtlebot.launch.py lifecycle:=true`` starts
the managed :data:`POLICY_LIFECYCLE`), so node names, executables, parameter files, remaps and
arguments cannot drift apart. Each node also lists the topics it publishes (:class:`Topic`), which ``crowdnav graph
--record`` records and the RViz config (``config/crowdnav.rviz``) shows. This module is plain
Python (no ``launch`` import): tests check every name in it against a ``colcon build`` and the
topics against the running nodes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from crowdnav_dsrnn import ros_interface as ri


@dataclass(frozen=True)
class Topic:
    """A topic a node publishes."""

    name: str
    """Name as the node gives it (a relative name resolves in the node's namespace; remaps apply)."""
    type: str
    """Message type, ``pkg/msg/Type``."""
    qos: str
    """The publisher's profile: a name in :mod:`crowdnav_dsrnn.nodes.qos`."""
    on_demand: bool = False
    """Published only while someone subscribes (the work is done for subscribers only)."""


DIAGNOSTICS = Topic(ri.DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", "DIAGNOSTICS_QOS")
LOCALIZATION_TOPICS = (Topic(ri.ROBOT_STATE, "nav_msgs/msg/Odometry", "SENSOR_QOS"), DIAGNOSTICS)
POLICY_TOPICS = (Topic(ri.CMD_VEL, "geometry_msgs/msg/Twist", "COMMAND_QOS"),
                 Topic(ri.GOAL_STATUS, "std_msgs/msg/String", "LATCHED_QOS"), DIAGNOSTICS)
PERCEPTION_TOPICS = (Topic(ri.HUMANS, "visualization_msgs/msg/MarkerArray", "SENSOR_QOS"),
                     Topic(ri.PERCEPTION_ANNOTATED, "sensor_msgs/msg/Image", "IMAGE_QOS", on_demand=True),
                     Topic(ri.PERCEPTION_STATUS, "std_msgs/msg/String", "SENSOR_QOS"), DIAGNOSTICS)
LIDAR_PEOPLE_TOPICS = (Topic(ri.HUMANS, "visualization_msgs/msg/MarkerArray", "SENSOR_QOS"),
                       Topic(ri.LIDAR_STATUS, "std_msgs/msg/String", "SENSOR_QOS"), DIAGNOSTICS)
CROWDSIM_TOPICS = (Topic(ri.CLOCK, "rosgraph_msgs/msg/Clock", "SENSOR_QOS"),
                   Topic(ri.CAMERA_ODOM, "nav_msgs/msg/Odometry", "SENSOR_QOS"),
                   Topic(ri.GOAL, "geometry_msgs/msg/PoseStamped", "LATCHED_QOS"),
                   Topic(ri.SIM_HUMANS, "visualization_msgs/msg/MarkerArray", "SENSOR_QOS"),
                   Topic(ri.SIM_SCENE, "visualization_msgs/msg/MarkerArray", "SENSOR_QOS"),
                   Topic(ri.SIM_EPISODE, "std_msgs/msg/String", "EPISODE_QOS"), DIAGNOSTICS)
SIM_CAMERA_TOPICS = (Topic(ri.COLOUR_IMAGE, "sensor_msgs/msg/Image", "IMAGE_QOS"),
                     Topic(ri.DEPTH_IMAGE, "sensor_msgs/msg/Image", "IMAGE_QOS"),
                     Topic(ri.CAMERA_INFO, "sensor_msgs/msg/CameraInfo", "IMAGE_QOS"))
"""What crowdsim_node publishes in addition with its synthetic camera (``camera: true``)."""
SIM_LIDAR_TOPICS = (Topic(ri.SCAN, "sensor_msgs/msg/LaserScan", "SENSOR_QOS"),)
"""What crowdsim_node publishes in addition with its simulated lidar (``lidar: <profile>``)."""
SIM_LIDAR = "rplidar_a2"
"""The simulated graph's lidar: the profile lidar_people_node's shipped classifier is for."""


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
    publishes: tuple[Topic, ...] = ()
    """The topics the node publishes (before remaps)."""
    managed: bool = False
    """A managed (lifecycle) node: the launch files start it as ``launch_ros.actions.LifecycleNode``;
    it starts unconfigured, for a lifecycle manager or ``ros2 lifecycle set``."""


@dataclass(frozen=True)
class LaunchArgument:
    """A launch file's argument (``ros2 launch crowdnav_dsrnn <file> name:=value``)."""

    name: str
    default: str
    description: str


LOCALIZATION = NodeSpec("localization_node", "crowdnav_dsrnn", "localization_node",
                        "crowdnav_dsrnn.nodes.localization_node", "config/localization_node.yaml",
                        publishes=LOCALIZATION_TOPICS)
POLICY = NodeSpec("policy_node", "crowdnav_dsrnn", "policy_node", "crowdnav_dsrnn.nodes.policy_node",
                  "config/policy_node.yaml", publishes=POLICY_TOPICS)
PERCEPTION = NodeSpec("perception_node", "crowdnav_dsrnn", "perception_node", "perception.perception_node",
                      "config/perception_node.yaml", publishes=PERCEPTION_TOPICS)
LIDAR_PEOPLE = NodeSpec("lidar_people_node", "crowdnav_dsrnn", "lidar_people_node", "perception.lidar_people_node",
                        "config/lidar_people_node.yaml", publishes=LIDAR_PEOPLE_TOPICS)
CROWDSIM = NodeSpec("crowdsim_node", "sim_bridge", "crowdsim_node", "sim_bridge.crowdsim_node",
                    "config/crowdsim_node.yaml", publishes=CROWDSIM_TOPICS)
POLICY_LIFECYCLE = replace(POLICY, executable="policy_lifecycle_node",
                           module="crowdnav_dsrnn.nodes.policy_lifecycle_node", managed=True)
"""policy_node as a managed node (:mod:`crowdnav_dsrnn.nodes.policy_lifecycle_node`): the same node
name, parameters and topics; ``configure`` loads the model, ``activate`` starts commanding."""
ALL_NODES = (LOCALIZATION, POLICY, PERCEPTION, LIDAR_PEOPLE, CROWDSIM)

REALSENSE_4X = (
    (ri.COLOUR_IMAGE, "/camera/camera/color/image_raw"),
    (ri.DEPTH_IMAGE, "/camera/camera/aligned_depth_to_color/image_raw"),
    (ri.CAMERA_INFO, "/camera/camera/color/camera_info"),
)
"""perception_node's inputs onto realsense-ros 4.x's topics (``rs_launch.py align_depth.enable:=true``)."""
RELIABLE_INPUTS = (("reliable_inputs", True),)
"""The simulated graph's nodes subscribe RELIABLE: in lockstep a lost message is a step without an
answer, and images across processes are lost half the time best effort."""
SIM_TIME = (("use_sim_time", True),)
"""The simulated graph's nodes run on the simulator's /clock, which stamps everything in sim time
(on the wall clock every input would be stale)."""
SIM_ODOMETRY = (("zero_on_start", False),)
"""The simulator's odometry frame is its world frame, where the goals and humans are: keep it."""
KOBUKI_CMD_VEL = "/commands/velocity"
"""The Kobuki driver's velocity input."""
WHEEL_ODOMETRY = "/odom"
"""The Kobuki driver's wheel odometry."""
ROBOT_NAV_FRAME = (("nav_frame", "crowdnav_odom"),)
"""The robot graph's navigation frame. The Kobuki driver already owns ``odom`` (``odom ->
base_footprint``), and ours is another frame (re-zeroed where the graph starts, or the odometry
source's own): one name each, so that RViz and tf users never take one for the other."""


def sim_graph(perception: bool = False, lidar: bool = False) -> list[NodeSpec]:
    """The simulated robot: crowdsim_node, localization_node, policy_node, and the humans from
    perception_node on the synthetic camera (``perception``), from lidar_people_node on the
    simulated lidar (``lidar``), or from both fused in lidar_people_node (perception_node's humans
    remapped to :data:`~crowdnav_dsrnn.ros_interface.CAMERA_HUMANS`). Without either the policy
    reads the simulator's ground-truth humans. The nodes' inputs are RELIABLE
    (:data:`RELIABLE_INPUTS`), as the simulator publishes, and they run on its clock
    (:data:`SIM_TIME`, :data:`SIM_ODOMETRY`)."""
    localization = replace(LOCALIZATION, parameters=RELIABLE_INPUTS + SIM_TIME + SIM_ODOMETRY)
    policy = replace(POLICY, parameters=RELIABLE_INPUTS + SIM_TIME)
    if not (perception or lidar):
        return [CROWDSIM, localization, replace(policy, remaps=((ri.HUMANS, ri.SIM_HUMANS),))]
    crowdsim = replace(CROWDSIM, publishes=CROWDSIM.publishes + (SIM_CAMERA_TOPICS if perception else ())
                       + (SIM_LIDAR_TOPICS if lidar else ()))
    nodes = [crowdsim, localization]
    if perception:
        camera = replace(PERCEPTION, parameters=RELIABLE_INPUTS + SIM_TIME)
        nodes.append(replace(camera, remaps=((ri.HUMANS, ri.CAMERA_HUMANS),)) if lidar else camera)
    if lidar:
        fused = (("camera_humans_topic", ri.CAMERA_HUMANS),) if perception else ()
        nodes.append(replace(LIDAR_PEOPLE, parameters=RELIABLE_INPUTS + SIM_TIME + (("publish_on_pose", True),)
                             + fused))
    return nodes + [policy]


SIM_ARGUMENTS = (
    LaunchArgument("perception", "false", "true: humans from perception_node on the synthetic camera"),
    LaunchArgument("lidar", "false", "true: humans from lidar_people_node on the simulated RPLIDAR A2 "
                   "(with perception:=true, both fused in lidar_people_node)"),
)
"""sim.launch.py's arguments."""
TURTLEBOT_ARGUMENTS = (
    LaunchArgument("odometry", WHEEL_ODOMETRY, "nav_msgs/Odometry topic"),
    LaunchArgument("cmd_vel", KOBUKI_CMD_VEL, "the base's velocity input"),
    LaunchArgument("lifecycle", "false",
                   "true: the policy as a managed node (policy_lifecycle_node, same name, parameters and topics), "
                   "which starts unconfigured and commands once configured and activated (a lifecycle manager, or "
                   "ros2 lifecycle set /policy_node configure, then activate); false: policy_node, commanding at once"),
    LaunchArgument("lidar", "false",
                   "true: humans from lidar_people_node on a 2D lidar (rplidar_ros's scan; the static transform "
                   "base -> laser as lidar_people_node's mount_xyz / mount_yaw), all around the robot, and the "
                   "policy with the lidar model (models/dsrnn_turtlebot_lidar.pt, experiment turtlebot_lidar)"),
    LaunchArgument("scan", "/scan", "with lidar:=true: the sensor_msgs/LaserScan topic (rplidar_ros: /scan)"),
    LaunchArgument("camera", "true",
                   "with lidar:=true: also perception_node on the D435, its people fused into the lidar's tracks "
                   "(false: the lidar alone)"),
)
"""turtlebot.launch.py's arguments, in :func:`turtlebot_graph`'s order."""


def launch_flag(name: str, text: str) -> bool:
    """A launch argument's boolean value (true / false, as ``ros2 launch`` users write it; also 1 / 0)."""
    value = text.strip().lower()
    if value not in ("true", "false", "1", "0"):
        raise ValueError(f"launch argument {name}:={text!r}: must be true or false")
    return value in ("true", "1")


LIDAR_MODEL = (("model", "dsrnn_turtlebot_lidar.pt"), ("experiment", "turtlebot_lidar"))
"""The policy's model and experiment with the lidar (turtlebot.launch.py lidar:=true)."""


def turtlebot_graph(odometry: str = WHEEL_ODOMETRY, cmd_vel: str = KOBUKI_CMD_VEL,
                    lifecycle: bool = False, lidar: bool = False, scan: str = "/scan",
                    camera: bool = True) -> list[NodeSpec]:
    """The real TurtleBot: localization on the base's odometry, perception on realsense-ros 4.x,
    the policy with ``config/turtlebot.yaml`` into the Kobuki's velocity input (with ``lifecycle``
    the managed :data:`POLICY_LIFECYCLE`; arguments: :data:`TURTLEBOT_ARGUMENTS`), all in the
    navigation frame :data:`ROBOT_NAV_FRAME`. With ``lidar``, lidar_people_node on ``scan`` gives
    the policy its humans (fused with perception_node's, remapped to
    :data:`~crowdnav_dsrnn.ros_interface.CAMERA_HUMANS`, unless ``camera`` is off) and the policy
    runs the lidar model (:data:`LIDAR_MODEL`)."""
    policy = POLICY_LIFECYCLE if lifecycle else POLICY
    nodes = [replace(LOCALIZATION, remaps=((ri.CAMERA_ODOM, odometry),), parameters=ROBOT_NAV_FRAME)]
    if not lidar:
        nodes.append(replace(PERCEPTION, remaps=REALSENSE_4X, parameters=ROBOT_NAV_FRAME))
    else:
        if camera:
            nodes.append(replace(PERCEPTION, remaps=REALSENSE_4X + ((ri.HUMANS, ri.CAMERA_HUMANS),),
                                 parameters=ROBOT_NAV_FRAME))
        fused = (("camera_humans_topic", ri.CAMERA_HUMANS),) if camera else ()
        nodes.append(replace(LIDAR_PEOPLE, remaps=((ri.SCAN, scan),), parameters=ROBOT_NAV_FRAME + fused))
    nodes.append(replace(policy, params_file="config/turtlebot.yaml", remaps=((ri.CMD_VEL, cmd_vel),),
                         parameters=ROBOT_NAV_FRAME + (LIDAR_MODEL if lidar else ())))
    return nodes


def published_topics(specs: list[NodeSpec]) -> dict[str, Topic]:
    """Absolute name -> :class:`Topic` of everything the nodes of a graph publish (their remaps
    applied; the nodes run in the root namespace). Raises ValueError if two nodes publish one
    name with different types."""
    topics: dict[str, Topic] = {}
    for spec in specs:
        remaps = dict(spec.remaps)
        for topic in spec.publishes:
            name = remaps.get(topic.name, topic.name)
            name = name if name.startswith("/") else "/" + name
            if name in topics and topics[name].type != topic.type:
                raise ValueError(f"{name} is published as {topics[name].type} and {topic.type}")
            topics[name] = replace(topic, name=name)
    return topics
