"""The ROS nodes in-process: each alone with fake publishers, then the three together (parity).

Every test spins a SingleThreadedExecutor until the messages it waits for have arrived
(``ros_helpers.spin_until``); time that matters is sim time the test sets itself; nothing sleeps
to synchronise.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped, Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from crowdnav_dsrnn import ros_interface as ri  # noqa: E402
from crowdnav_dsrnn.nodes import qos  # noqa: E402
from crowdnav_dsrnn.frames import base_to_world, yaw_to_quaternion  # noqa: E402
from crowdnav_dsrnn.nodes.localization_node import LocalizationNode  # noqa: E402
from crowdnav_dsrnn.nodes.policy_node import PolicyNode  # noqa: E402
from crowdnav_dsrnn.nodes.policy_node import main as policy_main  # noqa: E402
from crowdnav_dsrnn.paths import ModelNotFoundError  # noqa: E402
from crowdnav_dsrnn.rl.checkpoint import save_checkpoint  # noqa: E402
from crowdnav_dsrnn.rl.rollout import TorchPolicyAdapter  # noqa: E402
from crowdnav_dsrnn.seeds import case_seed  # noqa: E402
from crowdnav_dsrnn.sim.batch import BatchCrowdSim  # noqa: E402
from crowdnav_dsrnn.sim.config import load_sim_config, to_dict  # noqa: E402
from sim_bridge.crowdsim_node import CrowdSimNode  # noqa: E402
from ros_helpers import PATIENT_SIM_BRIDGE, Probe, spin_until  # noqa: E402

pytestmark = pytest.mark.ros

PARITY_CASE = 3
PATIENT = [Parameter(name, value=value) for name, value in PATIENT_SIM_BRIDGE.items()]
"""crowdsim_node waits for every answer: the tests depend on outcomes, not on the machine's load."""
SHORT_FOV360 = dataclasses.replace(load_sim_config("fov360"), time_limit=15.0)


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread(one_torch_thread):
    """Every test here runs with one torch thread (see conftest.one_torch_thread)."""


@pytest.fixture(scope="module")
def model_path(tmp_path_factory, tiny_network):
    """A tiny model file trained (not really) on fov360 with a 15 s time limit."""
    return save_checkpoint(tmp_path_factory.mktemp("model") / "tiny.pt", tiny_network(), SHORT_FOV360, kind="model")


@pytest.fixture(scope="module")
def short_experiment(tmp_path_factory):
    path = tmp_path_factory.mktemp("experiment") / "fov360_short.yaml"
    path.write_text(yaml.safe_dump(to_dict(SHORT_FOV360)))
    return path


def robot_state(stamp_ns, position=(0.0, 0.0), theta=0.0, velocity=(0.0, 0.0), frame="odom"):
    msg = Odometry()
    msg.header.stamp = ri.ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame
    msg.pose.pose.position.x, msg.pose.pose.position.y = position
    (msg.pose.pose.orientation.x, msg.pose.pose.orientation.y, msg.pose.pose.orientation.z,
     msg.pose.pose.orientation.w) = yaw_to_quaternion(theta)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = velocity
    return msg


def humans(stamp_ns, positions, frame="odom", ids=None):
    stamp = ri.ns_to_stamp(stamp_ns)
    markers = [Marker(action=Marker.DELETEALL)]
    markers[0].header.stamp, markers[0].header.frame_id = stamp, frame
    for i, (x, y) in enumerate(positions):
        m = Marker(id=i if ids is None else ids[i], type=Marker.CYLINDER, action=Marker.ADD)
        m.header.stamp, m.header.frame_id = stamp, frame
        m.pose.position.x, m.pose.position.y = x, y
        m.scale.x = m.scale.y = 0.6
        markers.append(m)
    return MarkerArray(markers=markers)


def goal(stamp_ns, x, y, frame="odom"):
    msg = PoseStamped()
    msg.header.stamp, msg.header.frame_id = ri.ns_to_stamp(stamp_ns), frame
    msg.pose.position.x, msg.pose.position.y = x, y
    return msg


# -- policy node ---------------------------------------------------------------------------------------
def test_policy_node_reads_a_params_file_and_validates_changes(ros, model_path, tmp_path):
    make, _ = ros
    params = tmp_path / "policy.yaml"
    params.write_text(yaml.safe_dump({"policy_node": {"ros__parameters": {
        "model": str(model_path), "lockstep": True, "goal_tolerance": 0.45, "max_linear_accel": 2.0}}}))
    node = make(PolicyNode, cli_args=["--ros-args", "--params-file", str(params)])
    config = node._controller.config
    assert (config.model, config.lockstep, config.goal_tolerance, config.max_linear_accel) == \
        (str(model_path), True, 0.45, 2.0)
    assert config.input_timeout == 0.5  # default
    described = node.describe_parameter("input_timeout")
    assert "older than this" in described.description

    rejected = node.set_parameters([Parameter("input_timeout", value=-1.0)])[0]
    assert not rejected.successful and "input_timeout" in rejected.reason
    assert not node.set_parameters([Parameter("model", value="orca")])[0].successful  # read-only
    assert node.set_parameters([Parameter("max_linear_speed", value=0.5)])[0].successful
    assert node._controller.config.max_linear_speed == 0.5


def test_shipped_config_files_declare_every_parameter():
    from crowdnav_dsrnn.control.controller import PolicyNodeConfig
    from sim_bridge.episodes import CrowdSimNodeConfig
    from crowdnav_dsrnn.control.localization import LocalizationConfig
    from crowdnav_dsrnn.health import NodeIOConfig
    from crowdnav_dsrnn.paths import config_dir

    for name, classes in (("policy_node", (PolicyNodeConfig, NodeIOConfig)),
                          ("localization_node", (LocalizationConfig, NodeIOConfig)),
                          ("crowdsim_node", (CrowdSimNodeConfig,))):
        values = yaml.safe_load((config_dir() / f"{name}.yaml").read_text())[name]["ros__parameters"]
        assert set(values) == {f.name for cls in classes for f in dataclasses.fields(cls)}, name
        converted = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        for cls in classes:
            fields = {f.name for f in dataclasses.fields(cls)}
            assert cls(**{k: v for k, v in converted.items() if k in fields}) == cls(), \
                f"config/{name}.yaml differs from the {cls.__name__} defaults"


def test_policy_node_fails_at_start_up_without_its_model(ros, tmp_path):
    make, _ = ros
    missing = tmp_path / "absent.pt"
    with pytest.raises(ModelNotFoundError, match=str(missing)):
        make(PolicyNode, parameter_overrides=[Parameter("model", value=str(missing))])
    assert policy_main(["--ros-args", "-p", f"model:={missing}"]) == 1


def test_integer_for_a_float_parameter_and_a_malformed_params_file(ros, model_path, tmp_path, capfd):
    make, _ = ros
    node = make(PolicyNode, parameter_overrides=[Parameter("model", value=str(model_path)),
                                                 Parameter("input_timeout", value=1)])
    assert node._params.config.input_timeout == 1.0 and isinstance(node._params.config.input_timeout, float)
    assert node.set_parameters([Parameter("max_linear_speed", value=2)])[0].successful
    assert node._params.config.max_linear_speed == 2.0
    rejected = node.set_parameters([Parameter("input_timeout", value="soon")])[0]
    assert not rejected.successful and "input_timeout must be a number" in rejected.reason
    malformed = tmp_path / "params.yaml"
    malformed.write_text("policy_node:\n  ros__parameters: [1, 2\n  x: : :\n")
    capfd.readouterr()
    assert policy_main(["--ros-args", "--params-file", str(malformed)]) == 1
    err = capfd.readouterr().err
    assert "Traceback" not in err and "cannot start" in err and str(malformed) in err


def test_policy_node_survives_bad_input_and_stops_safely(ros, model_path):
    make, executor = ros
    # Sim time without a /clock: "now" is the newest input stamp, the test's stamps are never stale.
    node = make(PolicyNode, parameter_overrides=[Parameter("model", value=str(model_path)),
                                                 Parameter("lockstep", value=True),
                                                 Parameter("use_sim_time", value=True)])
    probe = Probe(make)
    state_pub, humans_pub = probe.publisher(Odometry, ri.ROBOT_STATE), probe.publisher(MarkerArray, ri.HUMANS)
    goal_pub = probe.publisher(PoseStamped, ri.GOAL, qos.COMMAND_QOS)
    probe.record(Twist, ri.CMD_VEL, qos.COMMAND_QOS)
    probe.record(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
    cmds, statuses = probe.received[ri.CMD_VEL], probe.received[ri.GOAL_STATUS]
    spin_until(executor, lambda: statuses and state_pub.get_subscription_count() and humans_pub.get_subscription_count()
               and goal_pub.get_subscription_count())
    assert json.loads(statuses[-1].data)["status"] == "idle"

    def pair(stamp_ns, **kwargs):
        state_pub.publish(robot_state(stamp_ns, **kwargs))
        humans_pub.publish(humans(stamp_ns, [(3.0, 1.0)]))
        count = len(cmds)
        spin_until(executor, lambda: len(cmds) > count)
        return cmds[-1]

    no_goal = pair(1_000_000_000)
    assert (no_goal.linear.x, no_goal.linear.y) == (0.0, 0.0)

    goal_pub.publish(goal(1_500_000_000, 4.0, 0.0))
    spin_until(executor, lambda: json.loads(statuses[-1].data)["status"] == "active")
    assert json.loads(statuses[-1].data)["goal_stamp_ns"] == 1_500_000_000

    bad = robot_state(2_000_000_000)
    bad.pose.pose.position.x = math.nan
    state_pub.publish(bad)
    wrong_frame = humans(2_000_000_000, [(3.0, 1.0)], frame="map")
    humans_pub.publish(wrong_frame)
    nan_humans = humans(2_000_000_000, [(math.nan, 1.0)])
    humans_pub.publish(nan_humans)
    broken = MarkerArray(markers=[Marker(id=1, type=Marker.CYLINDER)])  # scale 0: a non-positive radius
    humans_pub.publish(broken)
    probe_stamp = 2_500_000_000
    moving = pair(probe_stamp)  # the node is alive and drives
    assert math.hypot(moving.linear.x, moving.linear.y) > 0.05

    reached = pair(3_000_000_000, position=(3.9, 0.0))
    assert (reached.linear.x, reached.linear.y, reached.angular.z) == (0.0, 0.0, 0.0)
    spin_until(executor, lambda: json.loads(statuses[-1].data)["status"] == "reached")
    assert node._controller.goal is None


def test_policy_node_stops_on_stale_input(ros, model_path):
    """Timer mode on sim time: inputs older than input_timeout at a control step give one stop,
    then silence step after step (a teleop through a cmd_vel mux is not fought); fresh inputs
    drive again. The test moves the clock a control period at a time and waits until the control
    timer has run for it."""
    from rosgraph_msgs.msg import Clock

    make, executor = ros
    node = make(PolicyNode, parameter_overrides=[Parameter("model", value=str(model_path)),
                                                 Parameter("use_sim_time", value=True)])
    probe = Probe(make)
    state_pub, humans_pub = probe.publisher(Odometry, ri.ROBOT_STATE), probe.publisher(MarkerArray, ri.HUMANS)
    goal_pub = probe.publisher(PoseStamped, ri.GOAL, qos.COMMAND_QOS)
    clock_pub = probe.publisher(Clock, ri.CLOCK)
    probe.record(Twist, ri.CMD_VEL, qos.COMMAND_QOS)
    probe.record(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
    cmds, statuses = probe.received[ri.CMD_VEL], probe.received[ri.GOAL_STATUS]
    spin_until(executor, lambda: all(p.get_subscription_count() for p in (state_pub, humans_pub, goal_pub, clock_pub)))
    period_ns = int(round(SHORT_FOV360.time_step * 1e9))
    now_ns = 10_000_000_000
    steps = []  # the times of the control steps the timer ran
    real_step = node._controller.step
    node._controller.step = lambda now: (steps.append(now), real_step(now))[1]

    def set_clock(ns):
        clock_pub.publish(Clock(clock=ri.ns_to_stamp(ns)))
        spin_until(executor, lambda: node.get_clock().now().nanoseconds == ns)
        spin_until(executor, lambda: steps and steps[-1] >= ns / 1e9)  # this period's step ran

    set_clock(now_ns)
    goal_pub.publish(goal(now_ns, 4.0, 0.0))
    spin_until(executor, lambda: statuses and json.loads(statuses[-1].data)["status"] == "active")
    old = now_ns - 2_000_000_000  # four times input_timeout
    state_pub.publish(robot_state(old))
    humans_pub.publish(humans(old, [(3.0, 1.0)]))
    spin_until(executor, lambda: node._controller.robot is not None and node._controller.humans_stamp == old / 1e9)
    def zero(cmd):
        return (cmd.linear.x, cmd.linear.y, cmd.angular.z) == (0.0, 0.0, 0.0)

    spin_until(executor, lambda: cmds)  # the stop without a goal, before it
    assert zero(cmds[-1])
    count = len(cmds)
    for k in range(1, 5):  # four control periods with a goal but stale inputs: still stopped, silent
        set_clock(now_ns + k * period_ns)
    assert len(cmds) == count and steps[-1] == (now_ns + 4 * period_ns) / 1e9
    fresh = now_ns + 5 * period_ns
    state_pub.publish(robot_state(fresh))
    humans_pub.publish(humans(fresh, [(3.0, 1.0)]))
    spin_until(executor, lambda: node._controller.humans_stamp == fresh / 1e9 and node._controller.robot.stamp == fresh / 1e9)
    set_clock(fresh)
    spin_until(executor, lambda: len(cmds) > count)
    assert math.hypot(cmds[-1].linear.x, cmds[-1].linear.y) > 0.05  # driving again
    for k in range(1, 9):  # the inputs go stale again: exactly one stop, then silence
        set_clock(fresh + k * period_ns)
    assert zero(cmds[-1]) and sum(zero(c) for c in cmds[count:]) == 1


def test_policy_node_watchdog_stops_within_input_timeout(ros, model_path):
    """Lockstep, so only the watchdog can stop the robot once the inputs end; sim time, so the
    test moves the clock itself, 50 ms at a time."""
    from rosgraph_msgs.msg import Clock

    make, executor = ros
    node = make(PolicyNode, parameter_overrides=[Parameter("model", value=str(model_path)),
                                                 Parameter("lockstep", value=True), Parameter("input_timeout", value=0.5),
                                                 Parameter("use_sim_time", value=True)])
    probe = Probe(make)
    state_pub, humans_pub = probe.publisher(Odometry, ri.ROBOT_STATE), probe.publisher(MarkerArray, ri.HUMANS)
    goal_pub = probe.publisher(PoseStamped, ri.GOAL, qos.COMMAND_QOS)
    clock_pub = probe.publisher(Clock, ri.CLOCK)
    stopped_at = []
    probe.record(Twist, ri.CMD_VEL, qos.COMMAND_QOS, callback=lambda m: stopped_at.append(
        node.get_clock().now().nanoseconds) if (m.linear.x, m.linear.y, m.angular.z) == (0.0, 0.0, 0.0) else None)
    probe.record(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
    cmds, statuses = probe.received[ri.CMD_VEL], probe.received[ri.GOAL_STATUS]
    spin_until(executor, lambda: all(p.get_subscription_count() for p in (state_pub, humans_pub, goal_pub, clock_pub)))

    def set_clock(ns):
        clock_pub.publish(Clock(clock=ri.ns_to_stamp(ns)))
        spin_until(executor, lambda: node.get_clock().now().nanoseconds == ns)
        for _ in range(3):  # whatever timer the new time makes due
            executor.spin_once(timeout_sec=0.01)

    last_input = 10_000_000_000
    set_clock(last_input)
    goal_pub.publish(goal(last_input, 4.0, 0.0))
    spin_until(executor, lambda: statuses and json.loads(statuses[-1].data)["status"] == "active")
    state_pub.publish(robot_state(last_input))
    humans_pub.publish(humans(last_input, [(3.0, 1.0)]))
    spin_until(executor, lambda: cmds)
    assert math.hypot(cmds[-1].linear.x, cmds[-1].linear.y) > 0.05 and not stopped_at
    for k in range(1, 11):
        set_clock(last_input + k * 50_000_000)
    spin_until(executor, lambda: stopped_at)             # by the deadline: the clock stands still now
    assert stopped_at[0] <= last_input + 500_000_000


# -- localization node -------------------------------------------------------------------------------------
def test_localization_node_applies_the_extrinsic_and_rezeroes(ros):
    make, executor = ros
    make(LocalizationNode, parameter_overrides=[
        Parameter("camera_xyz", value=[0.2, 0.0, 0.3]), Parameter("camera_rpy", value=[0.0, 0.0, math.pi / 2]),
        Parameter("zero_on_start", value=False), Parameter("initial_pose", value=[1.0, 2.0, 0.0])])
    probe = Probe(make)
    camera_pub = probe.publisher(Odometry, ri.CAMERA_ODOM)
    probe.record(Odometry, ri.ROBOT_STATE)
    states = probe.received[ri.ROBOT_STATE]
    client = probe.node.create_client(Trigger, "/localization_node/rezero")
    spin_until(executor, lambda: camera_pub.get_subscription_count() and client.service_is_ready())

    def camera(stamp_ns, x, y, yaw, forward=0.0):
        msg = Odometry()
        msg.header.stamp = ri.ns_to_stamp(stamp_ns)
        msg.header.frame_id, msg.child_frame_id = ri.CAMERA_ODOM_FRAME, ri.CAMERA_POSE_FRAME
        msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
        (msg.pose.pose.orientation.x, msg.pose.pose.orientation.y, msg.pose.pose.orientation.z,
         msg.pose.pose.orientation.w) = yaw_to_quaternion(yaw)
        msg.twist.twist.linear.y = -forward  # the camera looks left: the base's forward is its -y
        msg.pose.covariance[0] = msg.pose.covariance[7] = 0.01
        return msg

    # Base at (1, 0) heading +x: the camera sits 0.2 m ahead, turned 90 degrees.
    camera_pub.publish(camera(1_000_000_000, 1.2, 0.0, math.pi / 2, forward=0.5))
    spin_until(executor, lambda: len(states) == 1)
    state = states[-1]
    assert state.header.frame_id == "odom" and state.child_frame_id == "base_link"
    assert (state.pose.pose.position.x, state.pose.pose.position.y) == pytest.approx((1.0, 0.0), abs=1e-12)
    assert state.pose.pose.orientation.z == pytest.approx(0.0, abs=1e-12)
    assert (state.twist.twist.linear.x, state.twist.twist.linear.y) == pytest.approx((0.5, 0.0), abs=1e-12)

    bad = camera(1_100_000_000, math.nan, 0.0, math.pi / 2)
    camera_pub.publish(bad)
    future = client.call_async(Trigger.Request())
    spin_until(executor, future.done)
    assert future.result().success
    camera_pub.publish(camera(1_200_000_000, 3.2, 0.0, math.pi / 2))
    spin_until(executor, lambda: len(states) == 2)  # the NaN message produced nothing
    assert (states[-1].pose.pose.position.x, states[-1].pose.pose.position.y) == pytest.approx((1.0, 2.0))


# -- crowdsim node ------------------------------------------------------------------------------------------
def test_crowdsim_node_plays_episodes_in_lockstep(ros, tmp_path):
    make, executor = ros
    short = dataclasses.replace(SHORT_FOV360, time_limit=1.0)
    experiment = tmp_path / "fov360_1s.yaml"
    experiment.write_text(yaml.safe_dump(to_dict(short)))
    gif = tmp_path / "episode.gif"
    make(CrowdSimNode, parameter_overrides=[
        *PATIENT, Parameter("experiment", value=str(experiment)), Parameter("first_case", value=5),
        Parameter("num_episodes", value=2), Parameter("real_time_factor", value=0.0),
        Parameter("gif_path", value=str(gif)), Parameter("gif_episode", value=1)])

    # A fake policy: acknowledge every goal, answer every odometry message with a forward command.
    probe = Probe(make, "fake_policy")
    status_pub = probe.publisher(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
    cmd_pub = probe.publisher(Twist, ri.CMD_VEL, qos.COMMAND_QOS)
    forward = Twist()
    forward.linear.x = 0.5
    probe.record(PoseStamped, ri.GOAL, qos.COMMAND_QOS,
                 lambda g: status_pub.publish(ri.json_message({"goal_stamp_ns": ri.stamp_to_ns(g.header.stamp)})))
    probe.record(Odometry, ri.CAMERA_ODOM, callback=lambda _: cmd_pub.publish(forward))
    probe.record(MarkerArray, ri.SIM_HUMANS)
    probe.record(String, ri.SIM_EPISODE, qos.EPISODE_QOS)
    outcomes = probe.received[ri.SIM_EPISODE]
    spin_until(executor, lambda: len(outcomes) == 2)

    records = [json.loads(m.data) for m in outcomes]
    assert [(r["case"], r["seed"], r["outcome"], r["steps"]) for r in records] == \
        [(5, 1005, "timeout", 4), (6, 1006, "timeout", 4)]
    assert records[1]["gif"] == str(gif) and gif.stat().st_size > 0
    assert records[0]["path_length"] == pytest.approx(4 * 0.25 * 0.5)
    odometry, markers = probe.received[ri.CAMERA_ODOM], probe.received[ri.SIM_HUMANS]
    assert len(odometry) == len(markers) == 8  # 4 non-terminal states per episode
    stamps = [ri.stamp_to_ns(m.header.stamp) for m in odometry]
    assert stamps == sorted(set(stamps)) and stamps[0] == 250_000_000
    first = markers[0].markers
    assert first[0].action == Marker.DELETEALL and [m.id for m in first[1:]] == [0, 1, 2, 3, 4]
    assert all(m.header.frame_id == "odom" and m.scale.x > 0.5 for m in first[1:])
    assert odometry[1].twist.twist.linear.x == pytest.approx(0.5) and odometry[1].twist.twist.linear.y == \
        pytest.approx(0.0, abs=1e-12)  # body frame


def test_crowdsim_node_publishes_its_camera_with_each_state(ros, tmp_path):
    """camera: true adds realsense-ros colour, aligned depth and camera_info, stamped like the
    odometry of each state, showing what SyntheticCamera renders for that state."""
    from sensor_msgs.msg import CameraInfo, Image

    from perception import messages
    from perception.camera import CameraMount, d435_intrinsics
    from sim_bridge.synthetic_camera import SyntheticCamera

    make, executor = ros
    short = dataclasses.replace(SHORT_FOV360, time_limit=1.0)
    experiment = tmp_path / "fov360_1s.yaml"
    experiment.write_text(yaml.safe_dump(to_dict(short)))
    mount = CameraMount((0.1, 0.0, 1.2), (0.0, 0.1, 0.0))
    make(CrowdSimNode, parameter_overrides=[
        *PATIENT, Parameter("experiment", value=str(experiment)), Parameter("first_case", value=1),
        Parameter("num_episodes", value=1), Parameter("real_time_factor", value=0.0),
        Parameter("camera", value=True), Parameter("camera_xyz", value=list(mount.xyz)),
        Parameter("camera_rpy", value=list(mount.rpy))])
    probe = Probe(make, "fake_policy")
    status_pub = probe.publisher(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
    cmd_pub = probe.publisher(Twist, ri.CMD_VEL, qos.COMMAND_QOS)
    probe.record(PoseStamped, ri.GOAL, qos.COMMAND_QOS,
                 lambda g: status_pub.publish(ri.json_message({"goal_stamp_ns": ri.stamp_to_ns(g.header.stamp)})))
    # The fake policy answers once the state's depth image (the last of the camera) is in.
    probe.record(Image, ri.DEPTH_IMAGE, qos.IMAGE_QOS, callback=lambda _: cmd_pub.publish(Twist()))
    probe.record(Image, ri.COLOUR_IMAGE, qos.IMAGE_QOS)
    probe.record(CameraInfo, ri.CAMERA_INFO, qos.IMAGE_QOS)
    probe.record(Odometry, ri.CAMERA_ODOM)
    probe.record(MarkerArray, ri.SIM_HUMANS)
    probe.record(String, ri.SIM_EPISODE, qos.EPISODE_QOS)
    spin_until(executor, lambda: probe.received[ri.SIM_EPISODE])

    odometry, colour, depth = (probe.received[t] for t in (ri.CAMERA_ODOM, ri.COLOUR_IMAGE, ri.DEPTH_IMAGE))
    stamps = [ri.stamp_to_ns(m.header.stamp) for m in odometry]
    assert len(stamps) == 4
    assert [ri.stamp_to_ns(m.header.stamp) for m in colour] == stamps
    assert [ri.stamp_to_ns(m.header.stamp) for m in depth] == stamps
    infos = probe.received[ri.CAMERA_INFO]
    assert {ri.stamp_to_ns(m.header.stamp) for m in infos} == set(stamps)  # with the goal and each state
    assert messages.camera_info_to_intrinsics(infos[-1]) == d435_intrinsics()
    assert {m.header.frame_id for m in (*colour, *depth, *infos)} == {"camera_color_optical_frame"}
    assert (colour[0].encoding, depth[0].encoding, colour[0].width, colour[0].height) == ("rgb8", "16UC1", 640, 480)

    camera = SyntheticCamera(mount=mount)
    for odom, markers, rgb_msg, depth_msg in zip(odometry, probe.received[ri.SIM_HUMANS], colour, depth):
        q = odom.pose.pose.orientation
        pose = (odom.pose.pose.position.x, odom.pose.pose.position.y, 2.0 * math.atan2(q.z, q.w))
        people = [m for m in markers.markers if m.action == Marker.ADD]
        positions = [(m.pose.position.x, m.pose.position.y) for m in people]
        assert len(camera.views(pose, positions)) >= 2  # case 1 starts with humans in front of the robot
        rgb, depth_mm = camera.render(pose, positions, [0.5 * m.scale.x for m in people])
        # Equal up to the odometry's quaternion round trip of the heading.
        assert np.mean(messages.image_to_rgb(rgb_msg) != rgb) < 1e-3
        assert np.mean(messages.image_to_numpy(depth_msg) != depth_mm) < 1e-3


def test_crowdsim_node_publishes_its_lidar_at_the_lidar_rate(ros, tmp_path):
    """lidar: rplidar_a2 adds LaserScans on scan (frame laser) at 10 Hz of sim time, whatever the
    policy's step (0.25 s): the scans up to each state's stamp go out with it, in the laser frame
    with the profile's grid and limits."""
    from sensor_msgs.msg import LaserScan

    from perception import messages

    make, executor = ros
    short = dataclasses.replace(load_sim_config("turtlebot_lidar"), time_limit=1.0)
    experiment = tmp_path / "turtlebot_lidar_1s.yaml"
    experiment.write_text(yaml.safe_dump(to_dict(short)))
    make(CrowdSimNode, parameter_overrides=[
        *PATIENT, Parameter("experiment", value=str(experiment)), Parameter("first_case", value=1),
        Parameter("num_episodes", value=1), Parameter("real_time_factor", value=0.0),
        Parameter("lidar", value="rplidar_a2")])
    probe = Probe(make, "fake_policy")
    status_pub = probe.publisher(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
    cmd_pub = probe.publisher(Twist, ri.CMD_VEL, qos.COMMAND_QOS)
    probe.record(PoseStamped, ri.GOAL, qos.COMMAND_QOS,
                 lambda g: status_pub.publish(ri.json_message({"goal_stamp_ns": ri.stamp_to_ns(g.header.stamp)})))
    probe.record(LaserScan, ri.SCAN)
    probe.record(Odometry, ri.CAMERA_ODOM, callback=lambda _: cmd_pub.publish(Twist()))
    probe.record(String, ri.SIM_EPISODE, qos.EPISODE_QOS)
    spin_until(executor, lambda: probe.received[ri.SIM_EPISODE])

    scans = probe.received[ri.SCAN]
    states = [ri.stamp_to_ns(m.header.stamp) for m in probe.received[ri.CAMERA_ODOM]]
    stamps = np.array([ri.stamp_to_ns(m.header.stamp) for m in scans])
    assert len(states) == 4 and len(scans) == 8  # 0.75 s of states at 0.25 s, scans every 0.1 s from the first
    assert stamps[0] == states[0] and np.allclose(np.diff(stamps), 100_000_000, atol=2)
    assert {m.header.frame_id for m in scans} == {"laser"} and all(len(m.ranges) == 800 for m in scans)
    # The scans of a state go out with it: none is stamped after the last state (topics are not
    # ordered between each other on arrival, so the order of publication is not checked here).
    assert stamps[-1] <= states[-1]
    first = messages.laser_scan_to_scan(scans[0])
    assert first.valid().sum() > 100 and first.range_max == pytest.approx(lidar_profile_max("rplidar_a2"))


def lidar_profile_max(name: str) -> float:
    from perception.lidar import lidar_profile

    return lidar_profile(name).range_max


# -- the three nodes together -----------------------------------------------------------------------------------
def test_an_episode_through_the_nodes_matches_the_simulator_rollout(ros, model_path, short_experiment,
                                                                     tiny_network):
    """crowdsim_node -> localization_node -> policy_node -> crowdsim_node in lockstep gives the
    in-simulator rollout's actions (within 1e-5) and outcome for the same model and seed."""
    make, executor = ros
    seed = case_seed(PARITY_CASE)
    sim = BatchCrowdSim(SHORT_FOV360, 1)
    obs = sim.reset(seeds=[seed])
    adapter = TorchPolicyAdapter(tiny_network())
    adapter.reset(1)
    expected, done = [], np.ones(1, bool)
    while True:
        expected.append(adapter.act(obs, done)[0])
        done[:] = False
        obs, _, terminated, truncated, outcome = sim.step(expected[-1][None])
        if terminated[0] or truncated[0]:
            break
    expected_outcome = sim.outcome_names(outcome)[0]

    sim_time = Parameter("use_sim_time", value=True)
    reliable = Parameter("reliable_inputs", value=True)  # as in the simulated graph (launch_spec.sim_graph)
    make(CrowdSimNode, parameter_overrides=[
        *PATIENT, Parameter("experiment", value=str(short_experiment)), Parameter("first_case", value=PARITY_CASE),
        Parameter("num_episodes", value=1), Parameter("real_time_factor", value=0.0)])
    make(LocalizationNode, parameter_overrides=[Parameter("zero_on_start", value=False), sim_time, reliable])
    make(PolicyNode, parameter_overrides=[Parameter("model", value=str(model_path)),
                                          Parameter("lockstep", value=True), sim_time, reliable],
         cli_args=["--ros-args", "-r", f"{ri.HUMANS}:={ri.SIM_HUMANS}"])
    probe = Probe(make)
    probe.record(Odometry, ri.CAMERA_ODOM)
    probe.record(Twist, ri.CMD_VEL, qos.COMMAND_QOS)
    probe.record(String, ri.SIM_EPISODE, qos.EPISODE_QOS)
    spin_until(executor, lambda: probe.received[ri.SIM_EPISODE])

    record = json.loads(probe.received[ri.SIM_EPISODE][0].data)
    assert (record["seed"], record["outcome"], record["steps"]) == (seed, expected_outcome, len(expected))
    assert record["answer_timeouts"] == 0
    odometry, cmds = probe.received[ri.CAMERA_ODOM], probe.received[ri.CMD_VEL]
    assert len(odometry) == len(cmds) == len(expected)
    v_pref = SHORT_FOV360.robot.v_pref
    for k, (odom, cmd, action) in enumerate(zip(odometry, cmds, expected)):
        theta = 2.0 * math.atan2(odom.pose.pose.orientation.z, odom.pose.pose.orientation.w)
        executed = base_to_world((cmd.linear.x, cmd.linear.y), theta)
        speed = float(np.hypot(*action))
        clipped = action / speed * v_pref if speed > v_pref else action
        np.testing.assert_allclose(executed, clipped, atol=1e-5, err_msg=f"step {k}")
    assert max(float(np.hypot(*a)) for a in expected) > 0.3  # the robot really moved


def test_policy_node_message_callbacks_fuzzed(ros, model_path):
    """Any sequence of odometry, humans, goal messages and control steps: no exception escapes a
    callback, every cmd_vel is finite and within the limits, and once valid input returns (a
    goal, then robot state and humans on a timeline of its own) the robot drives again."""
    hypothesis = pytest.importorskip("hypothesis")
    from hypothesis import strategies as st

    make, _ = ros
    node = make(PolicyNode, parameter_overrides=[Parameter("model", value=str(model_path)),
                                                 Parameter("use_sim_time", value=True)])
    sent = []

    class Recorder:
        def publish(self, msg):
            sent.append(msg)

    node._cmd_pub = Recorder()
    config = node._params.config

    def callback(name):
        raw = getattr(PolicyNode, name)
        return lambda msg: raw(node, msg)  # the node's callbacks, as the executor calls them

    on_robot, on_humans, on_goal = callback("_on_robot_state"), callback("_on_humans"), callback("_on_goal")
    special = st.sampled_from([math.nan, math.inf, -math.inf, 1e39, -1e39, 1e38, 0.0])
    value = st.one_of(st.floats(-20.0, 20.0), special)
    stamp_ns = st.one_of(st.integers(0, 30 * 10**9), st.sampled_from([10**15, (2**31 - 1) * 10**9]))
    frame = st.sampled_from(["odom", "odom", "map", ""])

    @st.composite
    def odometry(draw):
        msg = robot_state(draw(stamp_ns), (draw(value), draw(value)), draw(st.floats(-7.0, 7.0)),
                          (draw(value), draw(value)), frame=draw(frame))
        if draw(st.booleans()):  # any orientation, also no rotation at all
            q = msg.pose.pose.orientation
            q.x, q.y, q.z, q.w = (draw(value) for _ in range(4))
        return msg

    @st.composite
    def marker_array(draw):
        msg = MarkerArray()
        for _ in range(draw(st.integers(0, 12))):
            m = Marker(id=draw(st.integers(-3, 6)), type=draw(st.sampled_from([Marker.CYLINDER, Marker.SPHERE,
                                                                                Marker.TEXT_VIEW_FACING])),
                       action=draw(st.sampled_from([Marker.ADD, Marker.ADD, Marker.DELETE, Marker.DELETEALL])))
            m.header.stamp, m.header.frame_id = ri.ns_to_stamp(draw(stamp_ns)), draw(frame)
            m.pose.position.x, m.pose.position.y, m.scale.x = draw(value), draw(value), draw(value)
            msg.markers.append(m)
        return msg

    goals = st.builds(lambda s, x, y, f: goal(s, x, y, frame=f), stamp_ns, value, value, frame)
    event = st.one_of(st.tuples(st.just(on_robot), odometry()), st.tuples(st.just(on_humans), marker_array()),
                      st.tuples(st.just(on_goal), goals), st.just((None, None)))

    def check_commands():
        for twist in sent:
            v = (twist.linear.x, twist.linear.y, twist.angular.z)
            assert ri.twist_is_finite(twist), v
            assert math.hypot(v[0], v[1]) <= config.max_linear_speed + 1e-9, v
            assert abs(v[2]) <= config.max_angular_speed + 1e-9, v
        sent.clear()

    @hypothesis.settings(max_examples=150, deadline=None, derandomize=True, database=None)
    @hypothesis.given(st.lists(event, max_size=25))
    def run(events):
        for handler, msg in events:
            if handler is None:
                node._control()  # what the control timer does
            else:
                handler(msg)     # raises if a bad message escapes the node's own checks
        check_commands()
        on_goal(goal(50 * 10**9, 4.125, 0.375))
        stamp = 40 * 10**9
        for _ in range(12):      # 3 s: past any reorder window of the fuzzed stamps
            stamp += 250_000_000
            on_robot(robot_state(stamp))
            on_humans(humans(stamp, [(2.0, 1.0)]))
            node._control()
        last = sent[-1]
        check_commands()
        assert math.hypot(last.linear.x, last.linear.y) > 0.0, "no recovery after valid input"

    run()
