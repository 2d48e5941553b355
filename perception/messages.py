"""ROS message <-> numpy conversions of the perception node (message types only, no rclpy).

Images follow sensor_msgs/Image: ``step`` bytes per row (rows may be padded), ``is_bigendian``
for multi-byte pixels. Supported encodings: ``rgb8``, ``bgr8``, ``mono8`` (colour), ``16UC1`` /
``mono16`` (depth, mm), ``32FC1`` (depth, m). There is no cv_bridge on PyPI.

Scans follow sensor_msgs/LaserScan (REP 117: ``inf`` for no return, NaN for an invalid
measurement; beam ``i`` at ``angle_min + i * angle_increment``).

Tracked humans follow the project's convention (:mod:`crowdnav_dsrnn.ros_interface`, which also
holds the stamp conversions, topic names and QoS profiles): one MarkerArray per frame, a DELETEALL
first (clears RViz), one CYLINDER per located human with ``id`` = track id, ``pose.position`` its
position and ``scale.x`` its diameter, in the navigation frame and stamped with the image's time;
then a DELETE per track that ended.
"""

from __future__ import annotations

import math
import sys

import cv2
import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image, LaserScan
from visualization_msgs.msg import MarkerArray

from crowdnav_dsrnn import ros_interface as ri
from perception.camera import CameraIntrinsics, PlanarPose
from perception.depth_fusion import depth_to_metres
from perception.lidar import Scan

# encoding -> (numpy dtype, channels)
ENCODINGS = {
    "rgb8": (np.uint8, 3),
    "bgr8": (np.uint8, 3),
    "mono8": (np.uint8, 1),
    "16UC1": (np.uint16, 1),
    "mono16": (np.uint16, 1),
    "32FC1": (np.float32, 1),
}
COLOUR_ENCODINGS = ("rgb8", "bgr8", "mono8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")


def image_to_numpy(msg: Image) -> np.ndarray:
    """The pixels of ``msg``: (H, W, 3) or (H, W) in the encoding's dtype (a view when possible).

    Raises
    ------
    ValueError
        For an unsupported encoding, a ``step`` too small for the width, or too little data.
    """
    if msg.encoding not in ENCODINGS:
        raise ValueError(f"unsupported image encoding {msg.encoding!r} (supported: {', '.join(ENCODINGS)})")
    dtype, channels = ENCODINGS[msg.encoding]
    dtype = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    row_bytes = msg.width * channels * dtype.itemsize
    if msg.step < row_bytes:
        raise ValueError(f"image step {msg.step} is smaller than width {msg.width} x {channels * dtype.itemsize} bytes")
    if len(msg.data) < msg.step * msg.height:
        raise ValueError(f"image has {len(msg.data)} bytes, {msg.height} rows of step {msg.step} need "
                         f"{msg.step * msg.height}")
    buffer = np.frombuffer(memoryview(msg.data), dtype=np.uint8, count=msg.step * msg.height)
    rows = buffer.reshape(msg.height, msg.step)[:, :row_bytes]
    pixels = rows.view(dtype) if rows.flags.c_contiguous else np.ascontiguousarray(rows).view(dtype)
    if dtype.byteorder not in ("=", "|") and (dtype.byteorder == ">") != (sys.byteorder == "big"):
        pixels = pixels.astype(dtype.newbyteorder("="))
    return pixels.reshape(msg.height, msg.width, channels) if channels > 1 else pixels.reshape(msg.height, msg.width)


def image_to_rgb(msg: Image) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a colour image (``rgb8``, ``bgr8`` or ``mono8``)."""
    if msg.encoding not in COLOUR_ENCODINGS:
        raise ValueError(f"colour image has encoding {msg.encoding!r}, expected one of {COLOUR_ENCODINGS}")
    pixels = image_to_numpy(msg)
    if msg.encoding == "bgr8":
        return cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB)
    if msg.encoding == "mono8":
        return cv2.cvtColor(pixels, cv2.COLOR_GRAY2RGB)
    return pixels


def image_to_depth_metres(msg: Image) -> np.ndarray:
    """(H, W) float32 metres (NaN = no return) of a ``16UC1`` (mm) or ``32FC1`` (m) depth image."""
    if msg.encoding not in DEPTH_ENCODINGS:
        raise ValueError(f"depth image has encoding {msg.encoding!r}, expected one of {DEPTH_ENCODINGS}")
    return depth_to_metres(image_to_numpy(msg), msg.encoding)


def numpy_to_image(pixels: np.ndarray, encoding: str, stamp: Time | None = None, frame_id: str = "") -> Image:
    """An Image of (H, W, C) or (H, W) ``pixels`` in ``encoding`` (little-endian, unpadded rows)."""
    if encoding not in ENCODINGS:
        raise ValueError(f"unsupported image encoding {encoding!r}")
    dtype, channels = ENCODINGS[encoding]
    pixels = np.ascontiguousarray(pixels, dtype=np.dtype(dtype).newbyteorder("<"))
    if pixels.shape[2:] != ((channels,) if channels > 1 else ()) or pixels.ndim != (3 if channels > 1 else 2):
        raise ValueError(f"{encoding} needs shape (H, W{', ' + str(channels) if channels > 1 else ''}), "
                         f"got {pixels.shape}")
    msg = Image(height=pixels.shape[0], width=pixels.shape[1], encoding=encoding, is_bigendian=0,
                step=pixels.shape[1] * channels * pixels.dtype.itemsize)
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.data = pixels.tobytes()
    return msg


def camera_info_to_intrinsics(msg: CameraInfo) -> CameraIntrinsics:
    """The pinhole intrinsics of a CameraInfo (distortion is ignored: see :mod:`perception.camera`)."""
    return CameraIntrinsics.from_k(msg.width, msg.height, msg.k)


def intrinsics_to_camera_info(intrinsics: CameraIntrinsics, stamp: Time | None = None,
                              frame_id: str = ri.CAMERA_FRAME) -> CameraInfo:
    """A distortion-free CameraInfo of ``intrinsics``."""
    k = intrinsics
    msg = CameraInfo(width=k.width, height=k.height, distortion_model="plumb_bob")
    msg.k = list(k.k)
    msg.d = [0.0] * 5
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    return msg


def odometry_to_pose(msg: Odometry) -> PlanarPose:
    """The planar pose (x, y, yaw) of an Odometry's pose.

    Raises
    ------
    ValueError
        For a non-finite position or an invalid (zero / non-finite) quaternion.
    """
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    values = (p.x, p.y, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values) or q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w < 1e-12:
        raise ValueError(f"odometry has an invalid pose {values}")
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    return PlanarPose(float(p.x), float(p.y), yaw)


def humans_to_markers(humans, deleted_ids, stamp: Time, frame_id: str, radius: float) -> MarkerArray:
    """The tracked humans message (see the module docstring).

    Parameters
    ----------
    humans : objects with ``track_id`` and ``position`` ((2,) m, or None: not published).
    deleted_ids : ids of tracks that ended.
    """
    located = [human for human in humans if human.position is not None]
    return ri.tracked_humans_to_markers(stamp, frame_id, [human.track_id for human in located],
                                        [human.position for human in located], [2.0 * radius] * len(located),
                                        ended_ids=deleted_ids)


def laser_scan_to_scan(msg: LaserScan) -> Scan:
    """A LaserScan as a :class:`~perception.lidar.Scan` (angles from ``angle_min`` by
    ``angle_increment``; NaN, negative and out-of-limit ranges become ``inf``, no return).

    Raises
    ------
    ValueError
        An empty scan, a non-finite or zero angle increment, or range limits that are not
        ``0 <= range_min < range_max``.
    """
    n = len(msg.ranges)
    if n == 0:
        raise ValueError("a LaserScan without ranges")
    inc, lo = float(msg.angle_increment), float(msg.angle_min)
    if not (math.isfinite(inc) and inc != 0.0 and math.isfinite(lo)):
        raise ValueError(f"LaserScan angle_min {lo} / angle_increment {inc} must be finite, the increment non-zero")
    rmin, rmax = float(msg.range_min), float(msg.range_max)
    if not (math.isfinite(rmin) and math.isfinite(rmax) and 0.0 <= rmin < rmax):
        raise ValueError(f"LaserScan range limits must satisfy 0 <= range_min < range_max, got {rmin}, {rmax}")
    ranges = np.asarray(msg.ranges, dtype=np.float64)
    ranges = np.where(np.isfinite(ranges) & (ranges >= rmin) & (ranges <= rmax), ranges, np.inf)
    angles = lo + inc * np.arange(n)
    return Scan(angles, ranges, rmin, rmax, ri.stamp_to_seconds(msg.header.stamp))


def scan_to_laser_scan(scan: Scan, stamp: Time, frame_id: str, scan_time: float) -> LaserScan:
    """The LaserScan of ``scan`` (``scan_time``: s per revolution, the beams spread evenly over it)."""
    msg = LaserScan()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.angle_min = float(scan.angles[0])
    msg.angle_increment = float(scan.angles[1] - scan.angles[0]) if len(scan.angles) > 1 else 0.0
    msg.angle_max = float(scan.angles[-1])
    msg.scan_time = float(scan_time)
    msg.time_increment = float(scan_time) / max(len(scan.angles), 1)
    msg.range_min = float(scan.range_min)
    msg.range_max = float(scan.range_max)
    msg.ranges = np.asarray(scan.ranges, dtype=np.float32).tolist()
    return msg
