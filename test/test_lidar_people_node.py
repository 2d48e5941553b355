"""lidar_people_node in-process: simulated scans and robot poses from a probe -> tracked humans.

Two people walk in front of and behind the robot; the node must publish both with stable ids from
the scans alone, fuse the camera's humans into the same tracks (one person seen by both sensors is
one track), keep going on a dead lidar (ERROR in /diagnostics, nobody published from it) and on bad
scans, and with ``publish_on_pose`` stamp its humans with the robot's poses. The executor is spun
until the awaited messages arrive; nothing sleeps to synchronise.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import LaserScan  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from crowdnav_dsrnn import ros_interface as ri  # noqa: E402
from crowdnav_dsrnn.nodes import qos  # noqa: E402
from perception import messages  # noqa: E402
from perception import lidar_people_node as ln  # noqa: E402
from perception.camera import PlanarPose  # noqa: E402
from perception.lidar import LidarMount, lidar_profile  # noqa: E402
from sim_bridge.synthetic_lidar import Clutter, SyntheticLidar  # noqa: E402
from ros_helpers import Probe, spin_until  # noqa: E402

pytestmark = [pytest.mark.ros]

ROBOT = PlanarPose(0.5, -0.5, 0.4)
PERIOD = 0.1


def people_at(t: float) -> np.ndarray:
    """One person walking across 2.5 m ahead of the robot, one standing 2 m behind it (world)."""
    ahead = ROBOT.base_to_world(np.array([[2.5, -1.0 + 0.4 * t]]))
    behind = ROBOT.base_to_world(np.array([[-2.0, 0.3]]))
    return np.concatenate([ahead, behind])


class Feeder(Probe):
    """A fake lidar driver and localization node, and recorders of the node's outputs."""

    def __init__(self, make, executor):
        super().__init__(make, "feeder")
        self.executor = executor
        self.lidar = SyntheticLidar(lidar_profile("rplidar_a2"), LidarMount(height=0.25))
        self.rng = np.random.default_rng(7)
        self.scan = self.publisher(LaserScan, ri.SCAN)
        self.odom = self.publisher(Odometry, "/" + ri.ROBOT_STATE)
        self.camera = self.publisher(MarkerArray, ri.CAMERA_HUMANS)
        self.status: list[dict] = []
        self.record(MarkerArray, ri.HUMANS)
        self.record(String, ri.LIDAR_STATUS, callback=lambda m: self.status.append(json.loads(m.data)))
        self.record(DiagnosticArray, ri.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        self.humans: list[MarkerArray] = self.received[ri.HUMANS]

    def wait_for_subscribers(self, camera: bool = False) -> None:
        pubs = (self.scan, self.odom) + ((self.camera,) if camera else ())
        spin_until(self.executor, lambda: all(p.get_subscription_count() > 0 for p in pubs))

    def publish_pose(self, t: float) -> None:
        msg = Odometry()
        msg.header.stamp, msg.header.frame_id = ri.seconds_to_stamp(t), "odom"
        msg.pose.pose.position.x, msg.pose.pose.position.y = ROBOT.x, ROBOT.y
        msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(ROBOT.yaw / 2), math.cos(ROBOT.yaw / 2)
        self.odom.publish(msg)

    def publish_scan(self, t: float, dead: bool = False, empty: bool = False, only_first: bool = False) -> None:
        people = people_at(t)[:1] if only_first else people_at(t)
        scan = self.lidar.render((ROBOT.x, ROBOT.y), ROBOT.yaw, people, np.zeros_like(people), np.full(len(people), 0.3),
                                 Clutter.room(np.random.default_rng(1), density=1.0), self.rng, stamp=t)
        if dead:
            scan.ranges[:] = np.inf
        msg = messages.scan_to_laser_scan(scan, ri.seconds_to_stamp(t), ri.LASER_FRAME, PERIOD)
        if empty:
            msg.ranges = []
        self.scan.publish(msg)

    def step(self, t: float, **kwargs) -> None:
        """A scan at t, then the pose that covers it; wait for the node's status on that scan."""
        count = len(self.status)
        skipped = sum(self.node_under_test.skipped.values())
        self.publish_scan(t, **kwargs)
        self.publish_pose(t)
        spin_until(self.executor, lambda: len(self.status) > count
                   or sum(self.node_under_test.skipped.values()) > skipped)

    def lidar_diagnostics(self) -> DiagnosticStatus | None:
        for msg in reversed(self.received[ri.DIAGNOSTICS]):
            for status in msg.status:
                if status.name.endswith("lidar people"):
                    return status
        return None


def start(make, executor, camera: bool = False, **parameters):
    overrides = [Parameter(k, value=v) for k, v in parameters.items()]
    if camera:
        overrides.append(Parameter("camera_humans_topic", value=ri.CAMERA_HUMANS))
    node = make(ln.LidarPeopleNode, parameter_overrides=overrides)
    feeder = Feeder(make, executor)
    feeder.node_under_test = node
    feeder.wait_for_subscribers(camera)
    return node, feeder


def positions(msg: MarkerArray) -> dict[int, tuple[float, float]]:
    detections = ri.markers_to_detections(msg, "odom", 0.0)
    return {int(i): tuple(p) for i, p in zip(detections.ids, detections.positions)}


def test_scans_give_both_people_all_around_with_stable_ids(ros):
    make, executor = ros
    node, feeder = start(make, executor)
    for k in range(12):
        feeder.step(PERIOD * k)
    spin_until(executor, lambda: feeder.humans and len(positions(feeder.humans[-1])) == 2)
    last = positions(feeder.humans[-1])
    truth = people_at(PERIOD * 11)
    for person in truth:  # the one ahead and the one behind, each within 0.25 m
        assert min(math.dist(person, p) for p in last.values()) < 0.25
    ids = [set(positions(m)) for m in feeder.humans if len(positions(m)) == 2]
    assert len(ids) >= 3 and all(i == ids[0] for i in ids)
    assert feeder.status[-1]["totals"]["frames"] == 12 and not node.skipped


def test_a_person_seen_by_both_sensors_is_one_track(ros):
    make, executor = ros
    node, feeder = start(make, executor, camera=True)
    for k in range(8):
        t = PERIOD * k
        feeder.step(t)
        # The camera's track 42 of the person ahead, 0.1 m off the lidar's (depth error).
        ahead = people_at(t)[0] + [0.1, -0.05]
        feeder.camera.publish(ri.tracked_humans_to_markers(ri.seconds_to_stamp(t + 0.01), "odom", [42], [ahead],
                                                           [0.6]))
        spin_until(executor, lambda: node.counts["camera_frames"] > k)
    tracks = node.pipeline.tracker.tracks
    assert len(tracks) == 2  # no third track for the camera's view of the person ahead
    ahead = min(tracks, key=lambda tr: math.dist(tr.position, people_at(0.7)[0]))
    assert set(ahead.sources) == {"lidar", "camera"} and ahead.source_ids == {"camera": 42}


def test_a_dead_lidar_publishes_nobody_and_reports_an_error(ros):
    make, executor = ros
    node, feeder = start(make, executor)
    for k in range(5):
        feeder.step(PERIOD * k)
    published = len(feeder.humans)
    assert published > 0
    for k in range(5, 8):
        feeder.step(PERIOD * k, dead=True)
    assert len(feeder.humans) == published and node.counts["dead_scans"] == 3
    spin_until(executor, lambda: (s := feeder.lidar_diagnostics()) is not None and s.level == DiagnosticStatus.ERROR)
    feeder.step(PERIOD * 8)  # it comes back: published again, the tracks kept (max_age 1 s)
    spin_until(executor, lambda: len(feeder.humans) > published)
    assert len(positions(feeder.humans[-1])) == 2


def test_bad_scans_are_skipped_and_the_node_goes_on(ros):
    make, executor = ros
    node, feeder = start(make, executor)
    feeder.step(0.0)
    feeder.step(0.1, empty=True)
    assert node.skipped == {"bad scan": 1}
    feeder.step(0.05)  # older than the last scan
    assert node.skipped.get("old stamp") == 1
    feeder.step(0.2)
    assert feeder.status[-1]["totals"]["frames"] == 2


def test_publish_on_pose_stamps_the_humans_with_the_robot_pose(ros):
    make, executor = ros
    node, feeder = start(make, executor, publish_on_pose=True)
    for k in range(6):
        feeder.step(PERIOD * k)
    feeder.publish_pose(0.55)  # a pose between scans: humans stamped with it
    spin_until(executor, lambda: any(ri.stamp_to_seconds(m.markers[0].header.stamp) == pytest.approx(0.55)
                                     for m in feeder.humans if m.markers))


def test_params_file_lists_every_parameter_with_its_default():
    import dataclasses
    from pathlib import Path

    import yaml

    from crowdnav_dsrnn.health import NodeIOConfig
    from perception.lidar_people import LidarPeopleConfig

    path = Path(__file__).resolve().parent.parent / "config" / "lidar_people_node.yaml"
    values = yaml.safe_load(path.read_text())["lidar_people_node"]["ros__parameters"]
    defaults = {**dataclasses.asdict(LidarPeopleConfig()), **dataclasses.asdict(NodeIOConfig())}
    assert set(values) == set(defaults)
    for name, value in values.items():
        default = defaults[name]
        if isinstance(default, tuple):
            assert value == list(default) and all(type(v) is float for v in value), name
        else:
            assert value == default and type(value) is type(default), name


def test_with_the_camera_fused_but_silent_the_lidar_alone_keeps_working(ros):
    """camera_humans_topic set, and nothing ever comes on it (a dead camera or perception_node):
    the lidar's people are published as without the camera."""
    make, executor = ros
    node, feeder = start(make, executor, camera=True)
    for k in range(8):
        feeder.step(PERIOD * k)
    spin_until(executor, lambda: feeder.humans and len(positions(feeder.humans[-1])) == 2)
    assert node.counts["camera_frames"] == 0 and node.counts["frames"] == 8


def test_a_track_that_ends_between_two_poses_is_still_ended(ros):
    """With publish_on_pose several scans lie between two humans messages: a track deleted at any of
    them goes out as a DELETE with the next message (the policy node frees its slot), not only one
    deleted at the last scan."""
    make, executor = ros
    node, feeder = start(make, executor, publish_on_pose=True)
    for k in range(6):
        feeder.step(PERIOD * k)
    spin_until(executor, lambda: feeder.humans and len(positions(feeder.humans[-1])) == 2)
    behind = min(positions(feeder.humans[-1]).items(), key=lambda kv: math.dist(kv[1], people_at(0.5)[1]))[0]
    # The person behind walks out of sight; 14 scans (1.4 s > max_age 1 s), then one pose after them.
    for k in range(6, 20):  # one at a time: the topic keeps the newest 10
        feeder.publish_scan(PERIOD * k, only_first=True)
        spin_until(executor, lambda: len(node._pending) == k - 5, "the scans waiting for their pose")
    feeder.publish_pose(PERIOD * 19)
    # Those more than a clock-jump window (1 s) behind the pose are dropped, those without a pose
    # within pose_tolerance (0.3 s) skipped, both counted, and none holds the others back: the last
    # four (1.6-1.9 s) are processed.
    spin_until(executor, lambda: not node._pending, "the scans processed or dropped")
    assert node.counts["frames"] == 6 + 4 and node.skipped == {"no pose": 10}
    spin_until(executor, lambda: any(m.action == m.DELETE and m.id == behind
                                     for msg in feeder.humans for m in msg.markers))
