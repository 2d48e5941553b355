"""Image / CameraInfo / Odometry / MarkerArray conversions and the time alignment of the node's inputs."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Image
from visualization_msgs.msg import Marker

from crowdnav_dsrnn import ros_interface as ri
from perception import messages
from perception.camera import PlanarPose, d435_intrinsics
from perception.time_sync import PoseBuffer, StampPairer


def padded_image(pixels: np.ndarray, encoding: str, pad: int, big_endian: bool = False) -> Image:
    """An Image whose rows carry ``pad`` extra bytes, optionally big-endian."""
    height, width = pixels.shape[:2]
    dtype = pixels.dtype.newbyteorder(">" if big_endian else "<")
    rows = np.ascontiguousarray(pixels, dtype=dtype).reshape(height, -1).view(np.uint8)
    data = np.hstack([rows, np.full((height, pad), 0xAB, np.uint8)])
    return Image(height=height, width=width, encoding=encoding, is_bigendian=int(big_endian),
                 step=data.shape[1], data=data.tobytes())


@pytest.mark.parametrize("encoding, dtype, shape", [("rgb8", np.uint8, (3, 5, 3)), ("bgr8", np.uint8, (3, 5, 3)),
                                                    ("mono8", np.uint8, (3, 5)), ("16UC1", np.uint16, (3, 5)),
                                                    ("32FC1", np.float32, (3, 5))])
@pytest.mark.parametrize("pad", [0, 6])
def test_image_round_trip_respects_step(encoding, dtype, shape, pad):
    pixels = (np.arange(np.prod(shape)) * 37 % 251).astype(dtype).reshape(shape)
    np.testing.assert_array_equal(messages.image_to_numpy(padded_image(pixels, encoding, pad)), pixels)
    np.testing.assert_array_equal(messages.image_to_numpy(messages.numpy_to_image(pixels, encoding)), pixels)


def test_big_endian_depth():
    pixels = np.array([[1000, 2500]], np.uint16)
    np.testing.assert_array_equal(messages.image_to_numpy(padded_image(pixels, "16UC1", 2, big_endian=True)), pixels)


def test_colour_conversions_give_rgb():
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[..., 0] = 200  # red
    assert messages.image_to_rgb(messages.numpy_to_image(rgb, "rgb8"))[0, 0].tolist() == [200, 0, 0]
    assert messages.image_to_rgb(messages.numpy_to_image(rgb[..., ::-1], "bgr8"))[0, 0].tolist() == [200, 0, 0]
    assert messages.image_to_rgb(messages.numpy_to_image(rgb[..., 0], "mono8"))[0, 0].tolist() == [200] * 3
    with pytest.raises(ValueError, match="colour image"):
        messages.image_to_rgb(messages.numpy_to_image(np.zeros((2, 2), np.uint16), "16UC1"))


def test_depth_conversions_give_metres():
    mm = messages.numpy_to_image(np.array([[0, 1234]], np.uint16), "16UC1")
    np.testing.assert_allclose(messages.image_to_depth_metres(mm), [[np.nan, 1.234]], rtol=1e-6)
    m = messages.numpy_to_image(np.array([[np.nan, 2.5]], np.float32), "32FC1")
    np.testing.assert_allclose(messages.image_to_depth_metres(m), [[np.nan, 2.5]])
    with pytest.raises(ValueError, match="depth image"):
        messages.image_to_depth_metres(messages.numpy_to_image(np.zeros((2, 2, 3), np.uint8), "rgb8"))


def test_bad_images_rejected():
    with pytest.raises(ValueError, match="unsupported"):
        messages.image_to_numpy(Image(height=1, width=1, encoding="yuv422", step=2, data=b"\0\0"))
    with pytest.raises(ValueError, match="step"):
        messages.image_to_numpy(Image(height=1, width=4, encoding="rgb8", step=6, data=bytes(12)))
    with pytest.raises(ValueError, match="bytes"):
        messages.image_to_numpy(Image(height=2, width=2, encoding="rgb8", step=6, data=bytes(6)))


def test_camera_info_round_trip():
    k = d435_intrinsics()
    assert messages.camera_info_to_intrinsics(messages.intrinsics_to_camera_info(k)) == k


def test_odometry_to_pose():
    msg = Odometry()
    msg.pose.pose.position.x, msg.pose.pose.position.y = 1.5, -2.0
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(0.4), math.cos(0.4)
    pose = messages.odometry_to_pose(msg)
    assert (pose.x, pose.y, pose.yaw) == pytest.approx((1.5, -2.0, 0.8))
    msg.pose.pose.orientation.w = msg.pose.pose.orientation.z = 0.0
    with pytest.raises(ValueError, match="invalid pose"):
        messages.odometry_to_pose(msg)


def test_humans_to_markers():
    humans = [SimpleNamespace(track_id=4, position=np.array([1.0, 2.0])), SimpleNamespace(track_id=7, position=None)]
    stamp = ri.seconds_to_stamp(12.25)
    array = messages.humans_to_markers(humans, [2], stamp, "odom", 0.3)
    actions = [(m.action, m.id) for m in array.markers]
    assert actions == [(Marker.DELETEALL, 0), (Marker.ADD, 4), (Marker.DELETE, 2)]
    human = array.markers[1]
    assert (human.pose.position.x, human.pose.position.y, human.scale.x) == pytest.approx((1.0, 2.0, 0.6))
    assert human.header.frame_id == "odom" and ri.stamp_to_seconds(human.header.stamp) == 12.25


# -- time alignment ------------------------------------------------------------------------------------
def test_pairer_pairs_within_slop_and_drops_older():
    pairer = StampPairer(slop=0.01)
    assert pairer.add(0, 1.000, "c1") is None
    assert pairer.add(0, 1.033, "c2") is None
    assert pairer.add(1, 1.034, "d2") == ("c2", "d2", 1.033)  # c1 is older than the pair: dropped
    assert pairer.dropped == 1
    assert pairer.add(1, 1.100, "d3") is None
    assert pairer.add(0, 1.2, "c4") is None  # 0.1 s apart: no pair
    assert pairer.add(1, 1.195, "d4") == ("c4", "d4", 1.2)


def test_pose_buffer_interpolates_and_holds():
    buffer = PoseBuffer(history=1.0)
    buffer.add(0.0, PlanarPose(0.0, 0.0, math.pi - 0.1))
    buffer.add(1.0, PlanarPose(2.0, 0.0, -math.pi + 0.1))
    mid = buffer.at(0.5, tolerance=0.6)
    assert (mid.x, abs(mid.yaw)) == pytest.approx((1.0, math.pi))  # the short way round
    assert buffer.at(1.05, tolerance=0.1).x == 2.0 and buffer.at(0.9, tolerance=0.1).x == pytest.approx(1.8)
    assert buffer.at(1.5, tolerance=0.1) is None
    assert buffer.at(0.5, tolerance=0.4) is None  # both neighbours too far
    assert buffer.newest == 1.0
    assert buffer.add(0.5, PlanarPose(9.0, 9.0, 0.0)) is False  # out of order: ignored
    buffer.add(3.0, PlanarPose(5.0, 0.0, 0.0))
    assert len(buffer) == 1  # older than history


def test_pose_buffer_restarts_after_a_clock_jump():
    buffer = PoseBuffer()
    buffer.add(10.0, PlanarPose(1.0, 0.0, 0.0))
    buffer.add(1e6, PlanarPose(2.0, 0.0, 0.0))           # one pose stamped in the future
    assert not buffer.covers(10.1)                       # a frame at 10.1 waits for the next pose
    assert buffer.add(10.1, PlanarPose(3.0, 0.0, 0.0))   # the valid stream goes on
    assert buffer.covers(10.1) and buffer.covers(10.0) and not buffer.covers(10.2)
    assert buffer.jumps == 1 and buffer.newest == 10.1 and len(buffer) == 1
    assert buffer.at(10.1, tolerance=0.05).x == 3.0
    assert buffer.add(10.05, PlanarPose(9.0, 9.0, 0.0)) is False  # a reorder is still ignored
