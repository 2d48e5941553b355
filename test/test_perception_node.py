"""The perception node in-process: synthetic RGB-D frames from fake publishers -> tracked humans.

A probe node publishes what realsense-ros and the localization node would (colour, aligned
depth, camera_info, robot odometry) for two humans walking in front of the robot, rendered by
the synthetic camera; the perception node must answer each frame with a MarkerArray whose ids
stay the same, and skip bad frames (no camera_info yet, unsupported encoding, a size that
differs from camera_info, no robot pose) without dying. The executor is spun until the awaited
messages arrive; nothing sleeps to synchronise.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from crowdnav_dsrnn import ros_interface as ri  # noqa: E402
from crowdnav_dsrnn.nodes import qos  # noqa: E402
from perception import messages  # noqa: E402
from perception import perception_node as pn  # noqa: E402
from perception.camera import PlanarPose  # noqa: E402
from sim_bridge.synthetic_camera import SyntheticCamera  # noqa: E402
from ros_helpers import Probe, spin_until  # noqa: E402

# Every perception node loads the real yolov3-tiny: skipped without it.
pytestmark = [pytest.mark.ros, pytest.mark.usefixtures("yolo_files")]

FPS = 15.0
ROBOT = PlanarPose(1.0, 0.5, 0.3)


def humans_at(t: float) -> np.ndarray:
    """Two humans walking in front of the robot (world frame), restarting every 5 s of stamp time."""
    s = t % 5.0
    local = np.array([[3.0, 0.8 - 0.3 * s], [4.0, -0.8 + 0.2 * s]])
    return ROBOT.base_to_world(local)


@pytest.fixture(scope="module")
def camera():
    return SyntheticCamera()


class Feeder(Probe):
    """Fake camera and localization publishers, and recorders of the node's outputs."""

    def __init__(self, make, executor, camera: SyntheticCamera):
        super().__init__(make, "feeder")
        self.executor, self.camera = executor, camera
        self.colour = self.publisher(Image, ri.COLOUR_IMAGE, qos.IMAGE_QOS)
        self.depth = self.publisher(Image, ri.DEPTH_IMAGE, qos.IMAGE_QOS)
        self.info = self.publisher(CameraInfo, ri.CAMERA_INFO, qos.CAMERA_INFO_QOS)
        self.odom = self.publisher(Odometry, "/" + ri.ROBOT_STATE)
        self.status: list[dict] = []
        self.record(MarkerArray, ri.HUMANS)
        self.record(String, ri.PERCEPTION_STATUS, callback=lambda m: self.status.append(json.loads(m.data)))
        self.record(Image, ri.PERCEPTION_ANNOTATED, qos.IMAGE_QOS)
        self.humans: list[MarkerArray] = self.received[ri.HUMANS]
        self.annotated: list[Image] = self.received[ri.PERCEPTION_ANNOTATED]

    def wait_for_subscribers(self) -> None:
        spin_until(self.executor, lambda: all(p.get_subscription_count() > 0
                                              for p in (self.colour, self.depth, self.info, self.odom)))

    def send_camera_info(self) -> None:
        """Publish camera_info and wait until the node has it (topics are not ordered between each other)."""
        self.info.publish(messages.intrinsics_to_camera_info(self.camera.intrinsics))
        spin_until(self.executor, lambda: self.perception.camera_info is not None)

    def publish_pose(self, t: float, pose: PlanarPose = ROBOT) -> None:
        msg = Odometry()
        msg.header.stamp, msg.header.frame_id = ri.seconds_to_stamp(t), "odom"
        msg.pose.pose.position.x, msg.pose.pose.position.y = pose.x, pose.y
        msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(pose.yaw / 2), math.cos(pose.yaw / 2)
        self.odom.publish(msg)

    def publish_frame(self, t: float, info: bool = True, colour_encoding: str = "rgb8",
                      depth_encoding: str = "16UC1", depth_size=None, depth_fill=None,
                      big_endian: bool = False) -> None:
        stamp = ri.seconds_to_stamp(t)
        rgb, depth_mm = self.camera.render(ROBOT, humans_at(t), 0.3)
        if info:
            self.info.publish(messages.intrinsics_to_camera_info(self.camera.intrinsics, stamp))
        if colour_encoding == "bgr8":
            colour = messages.numpy_to_image(rgb[..., ::-1], "bgr8", stamp, ri.CAMERA_FRAME)
        else:
            colour = messages.numpy_to_image(rgb, "rgb8", stamp, ri.CAMERA_FRAME)
            colour.encoding = colour_encoding  # a wrong label on rgb8 bytes
        if depth_size is not None:
            depth_mm = np.ascontiguousarray(depth_mm[:depth_size[1], :depth_size[0]])
        depth_m = depth_mm.astype(np.float32) / 1000.0
        if depth_fill is not None:  # a dead depth stream
            depth_m[:] = depth_fill
            depth_mm = np.zeros_like(depth_mm)
        depth = (messages.numpy_to_image(depth_m, "32FC1", stamp)
                 if depth_encoding == "32FC1" else messages.numpy_to_image(depth_mm, "16UC1", stamp))
        if big_endian:
            depth.data = (depth_m.astype(">f4") if depth_encoding == "32FC1" else depth_mm.astype(">u2")).tobytes()
            depth.is_bigendian = 1
        self.colour.publish(colour)
        self.depth.publish(depth)

    def frame(self, t: float, skipped: bool = False, **kwargs) -> dict:
        """Publish a pose and a frame at t; wait for the node's status about that frame, or for
        one more skipped frame when ``skipped``."""
        before = sum(self.skipped().values())
        self.publish_pose(t)
        self.publish_frame(t, **kwargs)
        if skipped:
            spin_until(self.executor, lambda: sum(self.skipped().values()) > before)
            return {}
        spin_until(self.executor, lambda: self.status and self.status[-1]["stamp"] == pytest.approx(t))
        return self.status[-1]

    def skipped(self) -> dict:
        return dict(self.perception.skipped)


def start(make, executor, camera, **parameters):
    overrides = [Parameter("depth_offset", value=0.3)] + [Parameter(k, value=v) for k, v in parameters.items()]
    node = make(pn.PerceptionNode, parameter_overrides=overrides)
    feeder = Feeder(make, executor, camera)
    feeder.perception = node
    feeder.wait_for_subscribers()
    return node, feeder


def test_frames_give_humans_with_stable_ids(ros, camera):
    make, executor = ros
    node, feeder = start(make, executor, camera)
    feeder.send_camera_info()
    spin_until(executor, lambda: node.count_subscribers(ri.PERCEPTION_ANNOTATED) > 0)
    ids_per_frame = []
    for i in range(12):
        t = 100.0 + i / FPS
        feeder.frame(t, colour_encoding="bgr8" if i % 2 else "rgb8", depth_encoding="32FC1" if i % 3 else "16UC1")
        markers = feeder.humans[-1].markers
        assert markers[0].action == Marker.DELETEALL
        humans = [m for m in markers if m.action == Marker.ADD]
        ids_per_frame.append(sorted(m.id for m in humans))
        for m in humans:
            assert m.header.frame_id == "odom" and ri.stamp_to_seconds(m.header.stamp) == pytest.approx(t)
            error = np.linalg.norm(humans_at(t) - [m.pose.position.x, m.pose.position.y], axis=1).min()
            assert error < 0.2
    # Tracks are confirmed at the third frame and keep their ids.
    assert ids_per_frame[:2] == [[], []]
    assert all(ids == [1, 2] for ids in ids_per_frame[3:])
    status = feeder.status[-1]
    assert status["totals"]["frames"] == 12 and status["skipped"] == {}
    assert status["located"] == 2 and set(status["seconds"]) == {"detect", "embed", "track", "fuse"}
    spin_until(executor, lambda: len(feeder.annotated) > 0)
    assert feeder.annotated[-1].encoding == "rgb8" and feeder.annotated[-1].width == 640


def test_bad_frames_are_skipped_and_the_node_goes_on(ros, camera):
    make, executor = ros
    node, feeder = start(make, executor, camera)
    feeder.frame(10.0, skipped=True, info=False)
    assert feeder.skipped() == {"no camera_info": 1}
    feeder.send_camera_info()
    feeder.frame(10.1, skipped=True, colour_encoding="rgba8")
    feeder.frame(10.2, skipped=True, depth_size=(320, 240))
    feeder.publish_frame(20.0)  # waits for a robot pose near t = 20 s; the next one is at 30 s
    status = feeder.frame(30.0)  # a good frame after all that
    assert feeder.skipped() == {"no camera_info": 1, "bad image": 1, "size mismatch": 1, "no pose": 1}
    assert status["totals"]["frames"] == 1 and len(feeder.humans) == 1
    feeder.frame(29.9, skipped=True)  # older than the last processed frame
    assert feeder.skipped()["old stamp"] == 1


def test_a_clock_jump_restarts_the_tracks_and_the_node_goes_on(ros, camera):
    make, executor = ros
    node, feeder = start(make, executor, camera)
    feeder.send_camera_info()
    for i in range(4):
        feeder.frame(100.0 + i / FPS)
    before = {m.id for m in feeder.humans[-1].markers if m.action == Marker.ADD}
    feeder.frame(1e6)                                    # one pose and frame stamped in the future
    for i in range(4, 8):
        status = feeder.frame(100.0 + i / FPS)
    assert status["totals"]["clock_jumps"] == 1 and status["skipped"] == {}
    # Tracks confirmed again (at the third frame), with ids never used before the jump.
    after = {m.id for m in feeder.humans[-1].markers if m.action == Marker.ADD}
    assert before and after and not after & before


def test_dead_depth_is_no_depth_not_an_empty_room(ros, camera):
    make, executor = ros
    node, feeder = start(make, executor, camera)
    feeder.send_camera_info()
    for i in range(4):
        assert feeder.frame(100.0 + i / FPS)["depth"] == "ok"
    dead = [100.0 + i / FPS for i in range(4, 8)]
    for t, fill, encoding in zip(dead, (0.0, math.nan, -1.0, math.inf), ("16UC1", "32FC1", "32FC1", "32FC1")):
        status = feeder.frame(t, depth_fill=fill, depth_encoding=encoding)
        assert status["depth"] == "no depth" and status["detections"] > 0
    status = feeder.frame(100.0 + 8 / FPS, big_endian=True)
    assert status["depth"] == "ok" and status["located"] >= 1 and status["big_endian_depth_frames"] == 1
    assert status["totals"]["without_depth_frames"] == 4
    spin_until(executor, lambda: feeder.humans and ri.stamp_to_seconds(
        feeder.humans[-1].markers[0].header.stamp) == pytest.approx(100.0 + 8 / FPS))
    published = [ri.stamp_to_seconds(m.markers[0].header.stamp) for m in feeder.humans]
    assert not any(t == pytest.approx(d) for t in published for d in dead)


def test_parameters_validated_on_set(ros, camera):
    make, executor = ros
    node, _ = start(make, executor, camera)
    assert node.set_parameters([Parameter("confidence_threshold", value=0.5)])[0].successful
    assert node.pipeline.detector.config.confidence_threshold == 0.5
    assert node.set_parameters([Parameter("n_init", value=1)])[0].successful
    assert node.pipeline.tracker.config.n_init == 1
    assert not node.set_parameters([Parameter("n_init", value=0)])[0].successful
    assert not node.set_parameters([Parameter("appearance", value="sift")])[0].successful
    assert not node.set_parameters([Parameter("model", value="other.cfg")])[0].successful  # read-only
    described = node.describe_parameters(["depth_offset"])[0]
    assert "front" in described.description


def test_missing_model_fails_at_start(ros, tmp_path):
    make, _ = ros
    with pytest.raises(FileNotFoundError, match="not found"):
        make(pn.PerceptionNode, parameter_overrides=[Parameter("model", value=str(tmp_path / "none.cfg"))])


def test_params_file_lists_every_parameter_with_its_default():
    import dataclasses
    from pathlib import Path

    import yaml

    from crowdnav_dsrnn.health import NodeIOConfig
    from perception.config import PerceptionConfig

    path = Path(__file__).resolve().parent.parent / "config" / "perception_node.yaml"
    values = yaml.safe_load(path.read_text())["perception_node"]["ros__parameters"]
    defaults = {**dataclasses.asdict(PerceptionConfig()), **dataclasses.asdict(NodeIOConfig())}
    assert set(values) == set(defaults)
    for name, value in values.items():
        default = defaults[name]
        if isinstance(default, tuple):  # ROS types a list by its items: floats need a decimal point
            assert value == list(default) and all(type(v) is float for v in value), name
        else:
            assert value == default and type(value) is type(default), name
