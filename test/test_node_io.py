"""What the nodes offer a robot's drivers, in-process: best-effort inputs, stamped commands, the
start-up line, "no messages" warnings and /diagnostics.

Drivers with sensor-data QoS publish BEST_EFFORT; each node must match them and act on what they
send. Best effort may drop a message, so the tests send until the outcome is there
(:func:`deliver`); every wait is for an outcome (``ros_helpers.spin_until``), never for a time.
Log lines are read from /rosout, where every node publishes them.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rcl_interfaces.msg import Log  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from crowdnav_dsrnn import ros_interface as ri  # noqa: E402
from crowdnav_dsrnn.health import OK, STALE, WARN  # noqa: E402
from crowdnav_dsrnn.nodes import qos  # noqa: E402
from crowdnav_dsrnn.nodes.localization_node import LocalizationNode  # noqa: E402
from crowdnav_dsrnn.nodes.policy_node import PolicyNode  # noqa: E402
from crowdnav_dsrnn.rl.checkpoint import save_checkpoint  # noqa: E402
from sim_bridge.crowdsim_node import CrowdSimNode  # noqa: E402
from ros_helpers import HANG_BOUND_S, Probe, spin_until  # noqa: E402
from test_nodes import SHORT_FOV360, goal, humans, robot_state  # noqa: E402

pytestmark = pytest.mark.ros

BEST_EFFORT = qos_profile_sensor_data
"""What drivers publish with (rmw_qos_profile_sensor_data: BEST_EFFORT, VOLATILE, depth 5)."""
ROSOUT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""/rosout as rcl publishes it: a late subscriber still gets the start-up lines."""


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread(one_torch_thread):
    """Every test here runs with one torch thread (see conftest.one_torch_thread)."""


@pytest.fixture(scope="module")
def model_path(tmp_path_factory, tiny_network):
    return save_checkpoint(tmp_path_factory.mktemp("model") / "tiny.pt", tiny_network(), SHORT_FOV360, kind="model")


def deliver(executor, send, arrived, what: str = "a best-effort message") -> None:
    """``send()`` until ``arrived()``: best effort may drop a message (spins between sends, so
    the number of sends depends on the machine's speed, the outcome does not)."""
    start = time.monotonic()
    while not arrived():
        assert time.monotonic() - start < HANG_BOUND_S, f"{what}: never arrived"
        send()
        for _ in range(20):
            executor.spin_once(timeout_sec=0.05)
            if arrived():
                return


class Watcher(Probe):
    """Records /rosout (log lines by node name) and /diagnostics (the latest status by name)."""

    def __init__(self, make):
        super().__init__(make, "watcher")
        self.logs: list[Log] = []
        self.statuses: dict[str, object] = {}
        self.record(Log, "/rosout", ROSOUT_QOS, callback=self.logs.append)
        self.record(DiagnosticArray, ri.DIAGNOSTICS, qos.DIAGNOSTICS_QOS,
                    callback=lambda m: self.statuses.update({s.name: s for s in m.status}))

    def logged(self, node: str, *texts: str) -> bool:
        """Whether ``node`` logged a line holding every one of ``texts``."""
        return any(log.name == node and all(text in log.msg for text in texts) for log in self.logs)

    def values(self, name: str) -> dict[str, str]:
        return {kv.key: kv.value for kv in self.statuses[name].values}


def assert_best_effort(node) -> None:
    """Every input of ``node`` is BEST_EFFORT (else a best-effort publisher would never match)."""
    assert {s.topic_name: s.qos_profile.reliability for s in node.subscriptions} == \
        {s.topic_name: ReliabilityPolicy.BEST_EFFORT for s in node.subscriptions}


def level(status) -> int:
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


# -- policy node -------------------------------------------------------------------------------------
def test_policy_node_acts_on_best_effort_inputs_and_publishes_stamped_commands(ros, model_path):
    """A best-effort robot state, humans and goal drive the robot; with stamped_cmd_vel the command
    is a TwistStamped stamped now in base_frame."""
    make, executor = ros
    node = make(PolicyNode, parameter_overrides=[Parameter("model", value=str(model_path)),
                                                 Parameter("lockstep", value=True),
                                                 Parameter("stamped_cmd_vel", value=True),
                                                 Parameter("base_frame", value="base_footprint")])
    assert_best_effort(node)
    probe = Probe(make)
    state_pub = probe.publisher(Odometry, ri.ROBOT_STATE, BEST_EFFORT)
    humans_pub = probe.publisher(MarkerArray, ri.HUMANS, BEST_EFFORT)
    goal_pub = probe.publisher(PoseStamped, ri.GOAL, BEST_EFFORT)
    probe.record(TwistStamped, ri.CMD_VEL, qos.COMMAND_QOS)
    probe.record(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
    cmds, statuses = probe.received[ri.CMD_VEL], probe.received[ri.GOAL_STATUS]
    spin_until(executor, lambda: all(p.get_subscription_count() for p in (state_pub, humans_pub, goal_pub)))

    def now_ns() -> int:
        return node.get_clock().now().nanoseconds

    goal_ns = now_ns()
    deliver(executor, lambda: goal_pub.publish(goal(goal_ns, 4.0, 0.0)),
            lambda: statuses and json.loads(statuses[-1].data)["status"] == "active", "the goal")

    def pair():
        stamp = now_ns()
        state_pub.publish(robot_state(stamp))
        humans_pub.publish(humans(stamp, [(3.0, 1.0)]))

    before = now_ns()
    deliver(executor, pair, lambda: cmds, "robot state and humans")
    command = cmds[-1]
    assert command.header.frame_id == "base_footprint"
    assert before <= ri.stamp_to_ns(command.header.stamp) <= now_ns()
    assert math.hypot(command.twist.linear.x, command.twist.linear.y) > 0.05  # it drives


# -- localization node --------------------------------------------------------------------------------
def test_localization_node_acts_on_best_effort_odometry_and_warns_when_it_stops(ros):
    """Best-effort odometry gives robot states; silence gives the "no messages" warning, with the
    resolved topic name, once per silence_timeout; the start-up line names the topics."""
    make, executor = ros
    node = make(LocalizationNode, parameter_overrides=[Parameter("zero_on_start", value=False),
                                                       Parameter("silence_timeout", value=0.3)])
    assert_best_effort(node)
    watcher = Watcher(make)
    odom_pub = watcher.publisher(Odometry, ri.CAMERA_ODOM, BEST_EFFORT)
    watcher.record(Odometry, ri.ROBOT_STATE)
    states = watcher.received[ri.ROBOT_STATE]
    spin_until(executor, lambda: watcher.logged("localization_node", "no messages on /camera/odom/sample for ",
                                                "s (none since start-up)"))
    assert watcher.logged("localization_node", "localization_node subscribes to /camera/odom/sample "
                                               "(nav_msgs/Odometry, best effort); publishes /crowdnav/odom "
                                               "(nav_msgs/Odometry)")
    spin_until(executor, lambda: odom_pub.get_subscription_count())
    stamp = [1_000_000_000]

    def odometry():
        stamp[0] += 10_000_000
        msg = Odometry()
        msg.header.stamp = ri.ns_to_stamp(stamp[0])
        msg.pose.pose.orientation.w = 1.0
        odom_pub.publish(msg)

    deliver(executor, odometry, lambda: states, "odometry")
    count = len(watcher.logs)
    spin_until(executor, lambda: any(log.msg.startswith("no messages on /camera/odom/sample for ")
                                     and log.msg.endswith(" s") for log in watcher.logs[count:]))
    name = "localization_node: inputs"
    spin_until(executor, lambda: name in watcher.statuses and level(watcher.statuses[name]) == STALE)
    assert int(watcher.values(name)["/camera/odom/sample messages"]) >= 1
    spin_until(executor, lambda: "localization_node: odometry" in watcher.statuses)
    assert int(watcher.values("localization_node: odometry")["robot states published"]) == len(states)


# -- diagnostics of the policy and the simulator ---------------------------------------------------------------
def test_policy_and_crowdsim_nodes_publish_diagnostics_and_start_up_lines(ros, model_path):
    make, executor = ros
    policy = make(PolicyNode, parameter_overrides=[Parameter("model", value=str(model_path)),
                                                   Parameter("silence_timeout", value=0.3)])
    make(CrowdSimNode, parameter_overrides=[Parameter("num_episodes", value=1)])
    watcher = Watcher(make)
    wanted = ("policy_node: inputs", "policy_node: control", "crowdsim_node: inputs", "crowdsim_node: simulation")
    spin_until(executor, lambda: all(name in watcher.statuses for name in wanted))

    inputs = watcher.statuses["policy_node: inputs"]
    assert level(inputs) == WARN and "waiting for /crowdnav/odom" in inputs.message
    assert {"/crowdnav/odom rate (Hz)", "/crowdnav/humans age (s)", "/goal_pose messages"} <= \
        set(watcher.values("policy_node: inputs"))
    control = watcher.values("policy_node: control")
    assert control["model loaded"] == "true" and control["goal status"] == "idle"
    assert level(watcher.statuses["crowdsim_node: inputs"]) == OK  # the simulator expects nothing at a rate
    assert watcher.values("crowdsim_node: simulation")["episodes"] == "1"

    # Silence is reported for the robot state and the humans, not for the goal (it comes when it comes).
    spin_until(executor, lambda: watcher.logged("policy_node", "no messages on /crowdnav/humans for "))
    assert watcher.logged("policy_node", "no messages on /crowdnav/odom for ")
    assert [m.topic for m in policy._health.inputs if m.expected] == ["/crowdnav/odom", "/crowdnav/humans"]
    assert watcher.logged("policy_node", "policy_node subscribes to /crowdnav/odom (nav_msgs/Odometry, best effort), "
                                         "/crowdnav/humans (visualization_msgs/MarkerArray, best effort), "
                                         "/goal_pose (geometry_msgs/PoseStamped, best effort); publishes /cmd_vel "
                                         "(geometry_msgs/Twist)")
    assert watcher.logged("crowdsim_node", "crowdsim_node subscribes to /cmd_vel (geometry_msgs/Twist, reliable)")
    assert watcher.logged("crowdsim_node", "/camera/odom/sample (nav_msgs/Odometry)")


def test_reliable_inputs_subscribe_reliable(ros, model_path):
    make, executor = ros
    node = make(PolicyNode, parameter_overrides=[Parameter("model", value=str(model_path)),
                                                 Parameter("reliable_inputs", value=True)])
    assert {s.topic_name: s.qos_profile.reliability for s in node.subscriptions} == {
        "/crowdnav/odom": ReliabilityPolicy.RELIABLE, "/crowdnav/humans": ReliabilityPolicy.RELIABLE,
        "/goal_pose": ReliabilityPolicy.RELIABLE}
    assert not node.set_parameters([Parameter("reliable_inputs", value=False)])[0].successful  # read-only
    assert node.set_parameters([Parameter("silence_timeout", value=2.0)])[0].successful
    assert not node.set_parameters([Parameter("silence_timeout", value=-1.0)])[0].successful


# -- perception node ------------------------------------------------------------------------------------------
@pytest.mark.usefixtures("yolo_files")
def test_perception_node_acts_on_best_effort_camera_and_reports_its_pipeline(ros):
    """Best-effort colour, depth and camera_info (as realsense-ros with sensor-data QoS) give
    frames processed, humans published and the pipeline's diagnostics."""
    from sensor_msgs.msg import CameraInfo, Image

    from perception import messages
    from perception.camera import PlanarPose
    from perception.perception_node import PerceptionNode
    from sim_bridge.synthetic_camera import SyntheticCamera

    make, executor = ros
    node = make(PerceptionNode, parameter_overrides=[Parameter("depth_offset", value=0.3),
                                                     Parameter("silence_timeout", value=0.3)])
    assert_best_effort(node)
    watcher = Watcher(make)
    colour_pub = watcher.publisher(Image, ri.COLOUR_IMAGE, BEST_EFFORT)
    depth_pub = watcher.publisher(Image, ri.DEPTH_IMAGE, BEST_EFFORT)
    info_pub = watcher.publisher(CameraInfo, ri.CAMERA_INFO, BEST_EFFORT)
    odom_pub = watcher.publisher(Odometry, "/" + ri.ROBOT_STATE, BEST_EFFORT)
    watcher.record(MarkerArray, ri.HUMANS)
    spin_until(executor, lambda: all(p.get_subscription_count() for p in (colour_pub, depth_pub, info_pub, odom_pub)))
    spin_until(executor, lambda: watcher.logged("perception_node", "no messages on /camera/color/image_raw for "))
    assert watcher.logged("perception_node", "perception_node subscribes to /camera/color/image_raw "
                                             "(sensor_msgs/Image, best effort), /camera/aligned_depth_to_color/image_raw "
                                             "(sensor_msgs/Image, best effort), /camera/color/camera_info "
                                             "(sensor_msgs/CameraInfo, best effort), /crowdnav/odom "
                                             "(nav_msgs/Odometry, best effort); publishes /crowdnav/humans")

    camera = SyntheticCamera()
    robot = PlanarPose(1.0, 0.5, 0.3)
    deliver(executor, lambda: info_pub.publish(messages.intrinsics_to_camera_info(camera.intrinsics)),
            lambda: node.camera_info is not None, "camera_info")
    rgb, depth_mm = camera.render(robot, robot.base_to_world(np.array([[3.0, 0.5]])), 0.3)
    t = [100.0]

    def frame():
        t[0] += 0.1
        stamp = ri.seconds_to_stamp(t[0])
        odom = Odometry()
        odom.header.stamp, odom.header.frame_id = stamp, "odom"
        odom.pose.pose.position.x, odom.pose.pose.position.y = robot.x, robot.y
        odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(robot.yaw / 2), math.cos(robot.yaw / 2)
        odom_pub.publish(odom)
        colour_pub.publish(messages.numpy_to_image(rgb, "rgb8", stamp, ri.CAMERA_FRAME))
        depth_pub.publish(messages.numpy_to_image(depth_mm, "16UC1", stamp, ri.CAMERA_FRAME))

    deliver(executor, frame, lambda: watcher.received[ri.HUMANS], "a camera frame")
    name = "perception_node: pipeline"
    spin_until(executor, lambda: name in watcher.statuses and int(watcher.values(name)["frames"]) >= 1)
    values = watcher.values(name)
    assert {"frames per second", "detections", "published", "without_depth_frames", "skipped"} <= set(values)
    assert level(watcher.statuses[name]) in (OK, WARN)  # processed, or a repeat of a frame skipped
