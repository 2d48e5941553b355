"""Bags (crowdnav_dsrnn.bags, crowdnav graph --record, crowdnav replay).

The files are checked with an independent ROS 2 decoder (mcap-ros2-support): it reads the schemas
the writer makes up from the message classes and decodes the CDR bytes rclpy serialised. The
player's logic (filters, remaps, clock, lockstep answers) is tested without ROS; then a recording
of two simulated episodes is replayed into a fresh policy_node, which must give the recorded
commands, and a bag without /clock plays with a clock made from its log times.
"""

from __future__ import annotations

import array
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped, Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from crowdnav_dsrnn import bags  # noqa: E402
from crowdnav_dsrnn.cli import main as cli_main  # noqa: E402

SAMPLES = {
    "/odom": Odometry(child_frame_id="base_link"),
    "/humans": MarkerArray(markers=[Marker(ns="humans", id=7, type=Marker.CYLINDER), Marker(id=8, action=3)]),
    "/camera_info": CameraInfo(width=640, height=480, d=[0.1, -0.2], k=[600.0, 0, 320, 0, 600, 240, 0, 0, 1]),
    "/image": Image(width=2, height=1, encoding="rgb8", step=6, data=bytes(range(6))),
    "/diagnostics": DiagnosticArray(status=[DiagnosticStatus(level=b"\x01", name="policy_node: inputs",
                                                             values=[KeyValue(key="rate", value="4.0")])]),
    "/clock": Clock(clock=Time(sec=3, nanosec=250_000_000)),
    "/cmd_vel": Twist(),
    "/goal_pose": PoseStamped(),
    "/status": String(data='{"status": "idle"}'),
}
SAMPLES["/odom"].pose.pose.position.x = 1.25
SAMPLES["/odom"].pose.covariance[7] = 0.5
SAMPLES["/humans"].markers[0].pose.position.y = -2.0
SAMPLES["/humans"].markers[0].points = [SAMPLES["/odom"].pose.pose.position]
SAMPLES["/cmd_vel"].linear.x, SAMPLES["/cmd_vel"].angular.z = 0.4, -0.3
LATCHED = bags.TopicQos("reliable", "transient_local", "keep_last", 1)


def _write(path, samples=SAMPLES, repeats: int = 2) -> None:
    with bags.BagWriter(path) as writer:
        for k in range(repeats):
            for i, (topic, msg) in enumerate(samples.items()):
                if k == 0:
                    writer.add_topic(topic, type(msg), [LATCHED if topic == "/goal_pose" else bags.TopicQos()])
                writer.write(topic, serialize_message(msg), log_time_ns=1_000_000_000 * k + i, publish_time_ns=5)


def _same(decoded, msg, path: str = "msg") -> None:
    """The independent decoder's ``decoded`` equals the rclpy message ``msg``, field by field."""
    if hasattr(msg, "get_fields_and_field_types"):
        for name in msg.get_fields_and_field_types():
            _same(getattr(decoded, name), getattr(msg, name), f"{path}.{name}")
    elif isinstance(msg, bytes) and len(msg) == 1 and isinstance(decoded, int):
        assert decoded == msg[0], path  # a byte field decodes as an integer
    elif isinstance(msg, (bytes, list, tuple, array.array, np.ndarray)):
        assert len(decoded) == len(msg), path
        for k, (d, m) in enumerate(zip(decoded, msg)):
            _same(d, m, f"{path}[{k}]")
    else:
        assert decoded == msg, path


def test_bag_reads_back_and_an_independent_decoder_agrees(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "all.mcap"
    _write(path)
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        decoded = list(reader.iter_decoded_messages())
    assert len(decoded) == 2 * len(SAMPLES)
    for schema, channel, _, message in decoded:
        assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
        assert schema.name == bags.type_name(type(SAMPLES[channel.topic]))
        _same(message, SAMPLES[channel.topic])

    with bags.BagReader(path) as reader:
        assert set(reader.topics) == set(SAMPLES)
        assert reader.topics["/goal_pose"].offered_qos == (LATCHED,)
        assert reader.topics["/odom"] == bags.BagTopic("/odom", "nav_msgs/msg/Odometry", (bags.TopicQos(),), 2)
        messages = list(reader.messages())
        assert [m.log_time_ns for m in messages] == sorted(m.log_time_ns for m in messages)
        for message in messages:
            msg = deserialize_message(message.data, bags.message_class(reader.topics[message.topic].type_name))
            assert msg == SAMPLES[message.topic]
        assert [m.topic for m in reader.messages(["/clock"])] == ["/clock", "/clock"]


def test_message_definition_spells_ros2msg():
    text = bags.message_definition(CameraInfo)
    first, *dependencies = text.split(bags.DEFINITION_SEPARATOR + "\n")
    assert first.splitlines()[:2] == ["std_msgs/Header header", "uint32 height"]
    assert "float64[] d" in first and "float64[9] k" in first
    assert [d.splitlines()[0] for d in dependencies] == ["MSG: std_msgs/Header", "MSG: sensor_msgs/RegionOfInterest",
                                                         "MSG: builtin_interfaces/Time"]
    assert "byte level" in bags.message_definition(DiagnosticArray)
    assert "bool do_rectify" in text


def test_qos_yaml_is_rosbag2s_and_older_integer_bags_read():
    profiles = [bags.TopicQos(), LATCHED]
    assert bags.qos_from_yaml(bags.qos_to_yaml(profiles)) == tuple(profiles)
    assert "reliability: reliable" in bags.qos_to_yaml(profiles)
    old = ("- history: 3\n  depth: 0\n  reliability: 2\n  durability: 1\n  deadline:\n    sec: 0\n    nsec: 0\n"
           "  liveliness: 1\n")
    assert bags.qos_from_yaml(old) == (bags.TopicQos("best_effort", "transient_local", "unknown", 0),)
    assert bags.qos_from_yaml("") == ()
    with pytest.raises(bags.BagError, match="reliability"):
        bags.qos_from_yaml("- reliability: sometimes\n")
    # Playback offers what all recorded publishers agreed on, else reliable / volatile.
    assert bags.playback_qos([LATCHED, LATCHED]) == LATCHED
    assert bags.playback_qos([bags.TopicQos("best_effort", "volatile", "unknown", 0)]) == \
        bags.TopicQos("best_effort", "volatile", "keep_last", 10)
    assert bags.playback_qos([LATCHED, bags.TopicQos()]) == bags.TopicQos(depth=10)


def _topics(*names, types=None):
    types = types or {}
    return {n: bags.BagTopic(n, types.get(n, "std_msgs/msg/String"), (bags.TopicQos(),), 3) for n in names}


def test_playlist_filters_remaps_and_picks_the_clock():
    topics = _topics("/clock", "/a", "/b", "/cmd_vel", types={"/clock": bags.CLOCK_TYPE})
    everything = bags.Playlist(topics)
    assert set(everything.played) == set(topics) and everything.bag_clock
    playlist = bags.Playlist(topics, exclude=["clock"], remaps=[bags.parse_remap("a:=/x/a")], answer_topics=["cmd_vel"])
    assert {s: p.name for s, p in playlist.played.items()} == {"/a": "/x/a", "/b": "/b"}
    assert not playlist.bag_clock  # the player makes /clock from the log time
    assert set(bags.Playlist(topics, only=["/b"]).played) == {"/b"}
    with pytest.raises(bags.BagError, match="not in the bag: /nope"):
        bags.Playlist(topics, only=["/nope"])
    with pytest.raises(bags.BagError, match="no topic left"):
        bags.Playlist(topics, only=["/a"], exclude=["/a"])
    with pytest.raises(bags.BagError, match="is played as /clock but is a std_msgs"):
        bags.Playlist(topics, only=["/a"], remaps=[("/a", "/clock")])
    with pytest.raises(bags.BagError, match="FROM:=TO"):
        bags.parse_remap("/a=/b")


def test_lockstep_counts_the_answers_recorded_since_the_start():
    playlist = bags.Playlist(_topics("/state", "/cmd_vel", "/status"), answer_topics=["cmd_vel", "/status"])
    assert set(playlist.played) == {"/state"}
    # A start-up status at 1; states from 10 on, each answered 5 later; a goal acknowledged at 12.
    playlist.set_answers({"/cmd_vel": [15, 25, 35], "/status": [1, 12]}, start_ns=10)
    assert [playlist.answers_due(t) for t in (10, 20, 30, 40)] == [
        {"/cmd_vel": 0, "/status": 0}, {"/cmd_vel": 1, "/status": 1}, {"/cmd_vel": 2, "/status": 1},
        {"/cmd_vel": 3, "/status": 1}]
    assert playlist.answers_total() == {"/cmd_vel": 3, "/status": 1}


def test_pacing_follows_the_log_time_at_the_rate():
    assert bags.due_wall_time(3_000_000_000, 1_000_000_000, 100.0, 2.0) == pytest.approx(101.0)
    assert bags.due_wall_time(3_000_000_000, 1_000_000_000, 100.0, 0.0) == 100.0  # as fast as possible
    assert bags.bag_time_at(101.0, 1_000_000_000, 100.0, 2.0) == 3_000_000_000


def test_message_class_names_what_is_missing():
    assert bags.message_class("nav_msgs/msg/Odometry") is Odometry
    assert bags.message_class("nav_msgs/Odometry") is Odometry
    with pytest.raises(bags.BagError, match="not installed"):
        bags.message_class("no_such_msgs/msg/Thing")
    with pytest.raises(bags.BagError, match="not a message type name"):
        bags.message_class("Odometry")


@pytest.mark.parametrize("arguments, message", [
    (["{missing}"], "No such file or directory"),
    (["{text}"], "not a readable MCAP file"),
    (["{bag}", "--topics", "/nope"], "not in the bag: /nope"),
    (["{bag}", "--remap", "/odom"], "is not FROM:=TO"),
    (["{bag}", "--rate", "-1"], "--rate must be >= 0"),
    (["{bag}", "--wait-subscribers", "/x"], "not played: /x"),
])
def test_replay_user_errors_are_one_line(arguments, message, tmp_path, capsys):
    (tmp_path / "text.mcap").write_text("not a bag\n")
    _write(tmp_path / "bag.mcap")
    paths = {"missing": tmp_path / "missing.mcap", "text": tmp_path / "text.mcap", "bag": tmp_path / "bag.mcap"}
    code = cli_main(["replay"] + [a.format(**paths) for a in arguments])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_replay_info_lists_the_topics(tmp_path, capsys):
    _write(tmp_path / "bag.mcap")
    assert cli_main(["replay", str(tmp_path / "bag.mcap"), "--info"]) == 0
    out = capsys.readouterr().out
    assert f"{2 * len(SAMPLES)} messages" in out
    assert "/goal_pose" in out and "geometry_msgs/msg/PoseStamped" in out and "reliable/transient_local" in out


# -- on a ROS graph ---------------------------------------------------------------------------------
def _replay(arguments, log: Path) -> subprocess.Popen:
    """``crowdnav replay ARGUMENTS`` as a process of its own (the nodes it plays into are in this
    one), its output in ``log``."""
    with open(log, "w") as out:
        process = subprocess.Popen([sys.executable, "-m", "crowdnav_dsrnn.cli", "replay", *arguments],
                                   stdout=out, stderr=subprocess.STDOUT, text=True)
    process.log = log
    return process


def _resume_when_connected(executor, probe, process: subprocess.Popen, connected) -> None:
    """Resume the paused player (``--start-paused``) once ``connected()``: the nodes know the
    player both ways. Counted on the player's side only, the first messages could be lost."""
    from std_srvs.srv import Trigger

    from ros_helpers import spin_until

    def ready() -> bool:
        assert process.poll() is None, process.log.read_text()
        return connected()

    spin_until(executor, ready, "the player and the nodes, matched both ways")
    client = probe.node.create_client(Trigger, "/crowdnav_replay/resume")
    spin_until(executor, client.service_is_ready, "the player's resume service")
    future = client.call_async(Trigger.Request())
    spin_until(executor, future.done, "the resume call")
    assert future.result().success


def _finish(process: subprocess.Popen, executor, done=lambda: True) -> str:
    """Spin ``executor`` until the replay process has exited and ``done()`` holds; its output."""
    from ros_helpers import spin_until

    spin_until(executor, lambda: process.poll() is not None, "crowdnav replay")
    output = process.log.read_text()
    assert process.returncode == 0, output
    spin_until(executor, done, "the replayed messages")  # sent and acknowledged before the player exited
    return output


@pytest.mark.ros
def test_replay_makes_the_clock_from_the_log_time(ros, tmp_path):
    """A bag without /clock (as recorded on a robot) plays with a /clock at each message's log
    time, before the message; a remap renames the topic."""
    from ros_helpers import Probe

    make, executor = ros
    path = tmp_path / "robot.mcap"
    with bags.BagWriter(path) as writer:
        writer.add_topic("/odom", Odometry, [bags.TopicQos()])
        for k in range(5):
            msg = Odometry()
            msg.pose.pose.position.x = float(k)
            writer.write("/odom", serialize_message(msg), log_time_ns=1_700_000_000_000_000_000 + k * 100_000_000)
    probe = Probe(make)
    order = []
    probe.record(Clock, "/clock", callback=lambda m: order.append(("clock", m.clock.sec * 10**9 + m.clock.nanosec)))
    probe.record(Odometry, "/robot/odom", callback=lambda m: order.append(("odom", m.pose.pose.position.x)))
    process = _replay([str(path), "--rate", "0", "--remap", "/odom:=/robot/odom", "--start-paused",
                       "--wait-subscribers", "/robot/odom", "/clock"], tmp_path / "replay.log")
    _resume_when_connected(executor, probe, process,
                           lambda: all(s.get_publisher_count() > 0 for s in probe.node.subscriptions))
    _finish(process, executor, lambda: len(probe.received["/robot/odom"]) == 5)
    odom = [x for kind, x in order if kind == "odom"]
    assert odom == [0.0, 1.0, 2.0, 3.0, 4.0]
    clock = [t for kind, t in order if kind == "clock"]
    assert clock == [1_700_000_000_000_000_000 + k * 100_000_000 for k in range(5)]


@pytest.mark.ros
@pytest.mark.slow
def test_recorded_episodes_replay_into_a_fresh_policy_node(ros, tmp_path, tiny_network, one_torch_thread):
    """crowdnav graph --record: two lockstep episodes of a tiny DS-RNN (a recurrent policy, so the
    order of its inputs matters); crowdnav replay in lockstep with /cmd_vel plays the bag's robot
    state, humans, goals and clock into a new policy_node, whose commands are the recorded ones."""
    import dataclasses

    from rclpy.parameter import Parameter

    from crowdnav_dsrnn.graph import run_graph
    from crowdnav_dsrnn.nodes.policy_node import PolicyNode
    from crowdnav_dsrnn.rl.checkpoint import save_checkpoint
    from crowdnav_dsrnn.sim.config import load_sim_config
    from ros_helpers import HANG_BOUND_S, PATIENT_SIM_BRIDGE, Probe

    short = dataclasses.replace(load_sim_config("fov360"), time_limit=4.0)
    model = save_checkpoint(tmp_path / "tiny.pt", tiny_network(), short, kind="model")
    bag = tmp_path / "run.mcap"
    # The policy's stale-input watchdog is on sim time; at an episode boundary the simulator's clock
    # jumps with the new goal, and whether the clock or the goal is taken first decides whether it
    # fires (one more stop command). A watchdog that never fires keeps the commands a function of
    # the inputs alone.
    patient_policy = {"input_timeout": HANG_BOUND_S}
    summary = run_graph(str(model), episodes=2, log_dir=tmp_path / "logs", timeout=HANG_BOUND_S, record=bag,
                        overrides={"crowdsim_node": PATIENT_SIM_BRIDGE, "policy_node": patient_policy})
    answered = sum(r["steps"] for r in summary["records"])
    assert all(r["answer_timeouts"] == 0 for r in summary["records"])
    counts = summary["bag"]["messages"]
    assert counts["/cmd_vel"] == counts["/crowdnav/odom"] == answered > 0
    assert counts["/clock"] >= answered and counts["/goal_pose"] >= 2 and counts["/crowdsim/episode"] == 2
    with bags.BagReader(bag) as reader:
        recorded = [deserialize_message(m.data, Twist) for m in reader.messages(["/cmd_vel"])]

    make, executor = ros
    parameters = {"model": str(model), "lockstep": True, "use_sim_time": True, "reliable_inputs": True,
                  **patient_policy}
    policy = make(PolicyNode, parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()])
    probe = Probe(make)
    probe.record(Twist, "/cmd_vel")
    process = _replay([str(bag), "--rate", "0", "--answer-topics", "/cmd_vel", "/crowdnav/goal_status",
                       "--answer-timeout", str(HANG_BOUND_S), "--start-paused",
                       "--topics", "/clock", "/crowdnav/odom", "/crowdsim/humans", "/goal_pose",
                       "--remap", "/crowdsim/humans:=/crowdnav/humans"], tmp_path / "replay.log")

    def connected() -> bool:
        """Each policy subscription sees a publisher; its commands and statuses have the player as
        a subscriber (and the probe, on /cmd_vel)."""
        subscribers = {p.topic_name: p.get_subscription_count() for p in policy.publishers}
        return (all(s.get_publisher_count() > 0 for s in policy.subscriptions)
                and subscribers["/cmd_vel"] >= 2 and subscribers["/crowdnav/goal_status"] >= 1)

    _resume_when_connected(executor, probe, process, connected)
    output = _finish(process, executor, lambda: len(probe.received["/cmd_vel"]) >= len(recorded))
    assert f"{len(recorded)} answers on /cmd_vel (bag: {len(recorded)}, missed: 0)" in output, output
    assert "on /crowdnav/goal_status" in output and "missed: 1" not in output, output
    replayed = probe.received["/cmd_vel"]
    assert len(replayed) == len(recorded)
    got = np.array([[t.linear.x, t.linear.y, t.angular.z] for t in replayed])
    want = np.array([[t.linear.x, t.linear.y, t.angular.z] for t in recorded])
    assert np.abs(want).max() > 0.1  # the robot moved
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert not any(math.isnan(v) for v in got.ravel())


@pytest.mark.ros
def test_a_recording_graphs_simulator_waits_for_its_start_signal(ros):
    """crowdsim_node with ``start_topic`` (what ``crowdnav graph --record`` sets) publishes nothing,
    not even its first goal or clock, before the signal, and starts on it: a recorder that connects
    late misses no state."""
    from rclpy.parameter import Parameter

    from crowdnav_dsrnn import ros_interface as ri
    from crowdnav_dsrnn.nodes import qos
    from ros_helpers import Probe, spin_until
    from sim_bridge.crowdsim_node import CrowdSimNode

    make, executor = ros
    probe = Probe(make)
    probe.record(PoseStamped, ri.GOAL, qos.LATCHED_QOS)
    probe.record(Clock, ri.CLOCK)
    # A connected graph (lockstep waits for it): someone on the states, someone commanding.
    probe.record(Odometry, ri.CAMERA_ODOM)
    probe.record(MarkerArray, ri.SIM_HUMANS)
    probe.publisher(Twist, ri.CMD_VEL, qos.COMMAND_QOS)
    make(CrowdSimNode, parameter_overrides=[Parameter("start_topic", value="test_graph/start"),
                                            Parameter("num_episodes", value=1),
                                            Parameter("real_time_factor", value=0.0)])
    ticks = []
    probe.node.create_timer(0.05, lambda: ticks.append(1))
    spin_until(executor, lambda: probe.node.count_publishers(ri.GOAL) > 0 and len(ticks) >= 20, "the simulator")
    assert probe.received[ri.GOAL] == [] and probe.received[ri.CLOCK] == []
    probe.publisher(String, "test_graph/start", qos.LATCHED_QOS).publish(String(data="start"))
    spin_until(executor, lambda: probe.received[ri.GOAL], "the first goal after the start signal")
