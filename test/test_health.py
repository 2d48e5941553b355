"""Node health without ROS (crowdnav_dsrnn.health): rates, ages, silence warnings and the levels of
the /diagnostics statuses; times are given, never read from a clock."""

from __future__ import annotations

import pytest

from crowdnav_dsrnn import health
from crowdnav_dsrnn.health import ERROR, OK, STALE, WARN, InputMonitor, NodeIOConfig, RateMeter


def test_rate_meter_counts_ages_and_averages_over_the_window():
    meter = RateMeter(start=100.0)
    assert (meter.count, meter.age(101.0), meter.silence(101.0), meter.rate(101.0)) == (0, None, 1.0, 0.0)
    for k in range(20):  # 10 Hz for 2 s
        meter.received(100.0 + 0.1 * k)
    assert meter.count == 20 and meter.age(102.0) == pytest.approx(0.1)
    assert meter.rate(102.0) == pytest.approx(20 / 2.0)  # less than a window since start
    assert meter.rate(100.0 + health.RATE_WINDOW + 1.0) == pytest.approx(9 / health.RATE_WINDOW)
    assert meter.rate(200.0) == 0.0


def test_silence_warnings_at_each_multiple_of_the_timeout_and_reset_by_a_message():
    monitor = InputMonitor("/camera/odom/sample", start=0.0)
    assert monitor.silence_warning(4.9, 5.0) is None
    assert monitor.silence_warning(5.2, 5.0) == "no messages on /camera/odom/sample for 5.2 s (none since start-up)"
    assert monitor.silence_warning(9.0, 5.0) is None  # said already for this multiple
    assert monitor.silence_warning(16.0, 5.0) == "no messages on /camera/odom/sample for 16.0 s (none since start-up)"
    monitor.received(20.0)
    assert monitor.silence_warning(24.0, 5.0) is None
    assert monitor.silence_warning(25.5, 5.0) == "no messages on /camera/odom/sample for 5.5 s"
    goal = InputMonitor("/goal_pose", start=0.0, expected=False)
    assert goal.silence_warning(1000.0, 5.0) is None


def test_input_status_levels():
    odom, humans = InputMonitor("/crowdnav/odom", 0.0), InputMonitor("/crowdnav/humans", 0.0)
    goal = InputMonitor("/goal_pose", 0.0, expected=False)
    status = health.input_status("policy_node", [odom, humans, goal], 1.0, 5.0)
    assert status.name == "policy_node: inputs" and status.level == WARN
    assert status.message == "waiting for /crowdnav/odom; waiting for /crowdnav/humans"
    for t in (1.0, 1.5, 2.0):
        odom.received(t)
        humans.received(t)
    status = health.input_status("policy_node", [odom, humans, goal], 2.5, 5.0)
    assert (status.level, status.message) == (OK, "receiving")  # the goal is not expected
    assert status.values["/crowdnav/odom messages"] == "3" and status.values["/crowdnav/odom age (s)"] == "0.50"
    assert status.values["/crowdnav/odom rate (Hz)"] == "1.20" and status.values["/goal_pose age (s)"] == "never"
    status = health.input_status("policy_node", [odom, humans, goal], 8.0, 5.0)
    assert status.level == STALE and status.message.startswith("no messages on /crowdnav/odom for 6.0 s")
    assert health.input_status("crowdsim_node", [goal], 100.0, None).level == OK


def test_policy_status_levels():
    common = dict(model="DS-RNN", goal_status="idle", commands=3, mode="lockstep")
    status = health.policy_status("policy_node", model_loaded=True, stop_reason="no goal", **common)
    assert (status.name, status.level, status.message) == ("policy_node: control", OK, "waiting for a goal")
    assert status.values["model loaded"] == "true" and status.values["commands published"] == "3"
    assert health.policy_status("p", model_loaded=True, stop_reason=None, **common).message == "driving"
    assert health.policy_status("p", model_loaded=True, stop_reason="goal reached", **common).level == OK
    stale = health.policy_status("p", model_loaded=True, stop_reason="humans missing or older than input_timeout",
                                 **common)
    assert stale.level == WARN and stale.message == "stopped: humans missing or older than input_timeout"
    assert health.policy_status("p", model_loaded=False, stop_reason=None, **common).level == ERROR


def test_perception_localization_and_simulation_status_levels():
    counts = dict(fps=14.0, totals={"frames": 30, "detections": 50, "without_depth_frames": 2},
                  skipped={"no pose": 1}, unpaired_images=0)
    assert health.perception_status("perception_node", last_frame=None, **counts).level == OK
    processed = health.perception_status("perception_node", last_frame="processed", **counts)
    assert processed.level == OK and processed.name == "perception_node: pipeline"
    assert processed.values["frames"] == "30" and processed.values["without_depth_frames"] == "2"
    assert processed.values["frames per second"] == "14.00" and processed.values["skipped: no pose"] == "1"
    assert health.perception_status("p", last_frame="no depth", **counts).level == ERROR
    skipped = health.perception_status("p", last_frame="no pose", **counts)
    assert (skipped.level, skipped.message) == (WARN, "last frame skipped: no pose")

    fine = health.localization_status("localization_node", published=5, warnings={"jump": 1}, last_warning=None)
    assert (fine.level, fine.values["warnings: jump"], fine.values["robot states published"]) == (OK, "1", "5")
    assert health.localization_status("l", published=5, warnings={}, last_warning="low confidence").level == WARN

    played = dict(phase="wait_answer", episode=2, episodes=10, outcomes={"success": 2})
    status = health.simulation_status("crowdsim_node", answer_timeouts=0, ack_timeouts=0, **played)
    assert (status.level, status.message, status.values["outcomes: success"]) == (OK, "2 of 10 episodes played", "2")
    assert health.simulation_status("c", answer_timeouts=1, ack_timeouts=0, **played).level == WARN


def test_io_config_and_start_up_line():
    assert NodeIOConfig() == NodeIOConfig(reliable_inputs=False, silence_timeout=5.0)
    with pytest.raises(ValueError, match="silence_timeout"):
        NodeIOConfig(silence_timeout=0.0)
    line = health.describe_interface("localization_node", [("/camera/odom/sample", "nav_msgs/Odometry", "best effort")],
                                     [("/crowdnav/odom", "nav_msgs/Odometry"),
                                      ("/diagnostics", "diagnostic_msgs/DiagnosticArray")])
    assert line == ("localization_node subscribes to /camera/odom/sample (nav_msgs/Odometry, best effort); "
                    "publishes /crowdnav/odom (nav_msgs/Odometry), /diagnostics (diagnostic_msgs/DiagnosticArray)")


def test_message_conversions():
    pytest.importorskip("diagnostic_msgs")
    from crowdnav_dsrnn import ros_interface as ri
    from crowdnav_dsrnn.control.controller import Command

    msg = ri.statuses_to_diagnostics([health.Status("policy_node: control", ERROR, "no model", {"a": "1"})],
                                     ri.ns_to_stamp(1_500_000_000))
    (status,) = msg.status
    assert msg.header.stamp.sec == 1 and status.level == bytes([ERROR]) and status.name == "policy_node: control"
    assert [(kv.key, kv.value) for kv in status.values] == [("a", "1")]
    command = Command(linear_x=0.4, linear_y=-0.1, angular_z=0.7)
    stamped = ri.command_to_twist_stamped(command, ri.ns_to_stamp(7), "base_footprint")
    assert stamped.twist == ri.command_to_twist(command)
    assert (stamped.header.frame_id, stamped.header.stamp.nanosec) == ("base_footprint", 7)


def test_input_qos_accepts_best_effort_unless_reliable():
    pytest.importorskip("rclpy")
    from rclpy.qos import ReliabilityPolicy

    from crowdnav_dsrnn.nodes import qos

    best_effort = qos.input_qos(qos.IMAGE_QOS, reliable=False)
    assert best_effort.reliability == ReliabilityPolicy.BEST_EFFORT
    assert (best_effort.depth, best_effort.durability, best_effort.history) == \
        (qos.IMAGE_QOS.depth, qos.IMAGE_QOS.durability, qos.IMAGE_QOS.history)
    assert qos.input_qos(qos.IMAGE_QOS, reliable=True).reliability == ReliabilityPolicy.RELIABLE


def test_the_simulated_graph_subscribes_reliable(tmp_path):
    """Lockstep needs every message: the simulated graph (crowdnav graph, sim.launch.py) sets
    reliable_inputs on every node that has it; the robot graph keeps the best-effort default."""
    import yaml

    from crowdnav_dsrnn import launch_spec
    from crowdnav_dsrnn.graph_processes import write_params

    for perception in (False, True):
        specs = launch_spec.sim_graph(perception)
        assert {spec.name for spec in specs if dict(spec.parameters).get("reliable_inputs")} == \
            {spec.name for spec in specs} - {"crowdsim_node"}
        written = yaml.safe_load(write_params(tmp_path / "params.yaml", model="orca", experiment="fov360",
                                              first_case=0, episodes=1, real_time_factor=0.0, gif_path=None,
                                              perception=perception).read_text())
        assert all(written[spec.name]["ros__parameters"]["reliable_inputs"] for spec in specs
                   if spec.name != "crowdsim_node")
    assert not any(dict(spec.parameters).get("reliable_inputs") for spec in launch_spec.turtlebot_graph())
