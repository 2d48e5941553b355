"""Depth fusion and camera geometry against hand-computed back-projections."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.camera import CameraIntrinsics, CameraMount, PlanarPose, d435_intrinsics
from perception.depth_fusion import DepthFusion, DepthFusionConfig, box_depth, depth_to_metres

K = CameraIntrinsics(640, 480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)


def flat_depth(metres: float) -> np.ndarray:
    return np.full((480, 640), metres, np.float32)


def box_at(u: float, v: float, w: float = 60.0, h: float = 120.0) -> np.ndarray:
    return np.array([[u - w / 2, v - h / 2, w, h]])


def test_back_projection_by_hand():
    # Box centre (420, 240) at 2 m: optical X = (420 - 320) x 2 / 500 = 0.4, Y = 0, Z = 2.
    # Camera 0.1 m ahead of the base, 1 m up, level: base = (0.1 + 2, -0.4, 1).
    # Robot at (1, 2) facing +y: world = (1, 2) + R(90 deg) (2.1, -0.4) = (1.4, 4.1).
    fusion = DepthFusion(DepthFusionConfig(depth_offset=0.0), CameraMount((0.1, 0.0, 1.0)))
    positions, depths = fusion.locate(box_at(420, 240), flat_depth(2.0), K, PlanarPose(1.0, 2.0, math.pi / 2))
    assert depths == pytest.approx([2.0])
    np.testing.assert_allclose(positions[0], [1.4, 4.1], atol=1e-9)


def test_depth_offset_along_the_horizontal_ray():
    fusion = DepthFusion(DepthFusionConfig(depth_offset=0.2), CameraMount((0.1, 0.0, 1.0)))
    positions, _ = fusion.locate(box_at(420, 240), flat_depth(2.0), K, PlanarPose(0.0, 0.0, 0.0))
    ray = np.array([2.0, -0.4]) / math.hypot(2.0, -0.4)  # from the camera (0.1, 0) to (2.1, -0.4)
    np.testing.assert_allclose(positions[0], np.array([2.1, -0.4]) + 0.2 * ray, atol=1e-9)


def test_pitched_and_yawed_mount():
    # Pitch 0.2 rad down: the optical axis at 2 m reaches (2 cos 0.2, 0, -2 sin 0.2) from the camera.
    pitched = DepthFusion(DepthFusionConfig(depth_offset=0.0), CameraMount((0.0, 0.0, 1.0), (0.0, 0.2, 0.0)))
    base = pitched.mount.optical_to_base(K.back_project(np.array([[320.0, 240.0]]), np.array([2.0])))
    np.testing.assert_allclose(base[0], [2 * math.cos(0.2), 0.0, 1.0 - 2 * math.sin(0.2)], atol=1e-12)
    # Camera looking left (yaw 90 deg): the optical axis points along base +y.
    left = CameraMount((0.0, 0.0, 1.0), (0.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(left.optical_to_base(np.array([[0.0, 0.0, 3.0]]))[0], [0.0, 3.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(left.base_to_optical(left.optical_to_base(np.array([[0.3, -0.2, 2.0]]))),
                               [[0.3, -0.2, 2.0]], atol=1e-12)


def test_median_ignores_zeros_nan_and_background():
    depth = np.zeros((480, 640), np.float32)  # no returns anywhere ...
    depth[200:280, 300:340] = 2.0  # ... but on the person's torso
    depth[200:210, 300:340] = np.nan
    depth[270:280, 300:340] = 9.0  # a little background inside the central region
    d = box_depth(depth_to_metres(depth, "32FC1"), box_at(320, 240, 80, 160)[0], DepthFusionConfig())
    assert d == pytest.approx(2.0)


def test_box_without_valid_depth_has_no_position():
    fusion = DepthFusion(DepthFusionConfig(), CameraMount())
    depth = np.full((480, 640), np.nan, np.float32)
    depth[:, :100] = 3.0
    positions, depths = fusion.locate(np.vstack([box_at(320, 240), box_at(50, 240)]), depth, K,
                                      PlanarPose(0.0, 0.0, 0.0))
    assert math.isnan(depths[0]) and np.all(np.isnan(positions[0]))
    assert depths[1] == pytest.approx(3.0) and np.all(np.isfinite(positions[1]))


def test_min_valid_fraction_and_range():
    config = DepthFusionConfig(min_valid_fraction=0.5, max_depth=5.0)
    depth = np.full((480, 640), np.nan, np.float32)
    depth[210:270, 305:335] = 2.0  # 60 x 30 valid pixels of the 60 x 30 central region: all
    assert box_depth(depth, box_at(320, 240)[0], config) == pytest.approx(2.0)
    depth[240:270, 305:335] = np.nan  # half of it
    assert box_depth(depth, box_at(320, 240)[0], config) == pytest.approx(2.0)
    depth[239, 305:335] = np.nan  # less than half
    assert math.isnan(box_depth(depth, box_at(320, 240)[0], config))
    assert math.isnan(box_depth(flat_depth(7.0), box_at(320, 240)[0], config))  # beyond max_depth


def test_box_outside_the_image():
    assert math.isnan(box_depth(flat_depth(2.0), np.array([700.0, 10.0, 30.0, 30.0]), DepthFusionConfig()))


def test_depth_encodings():
    mm = np.array([[0, 1500], [65535, 200]], np.uint16)
    np.testing.assert_allclose(depth_to_metres(mm, "16UC1"), [[np.nan, 1.5], [65.535, 0.2]], rtol=1e-6)
    metres = np.array([[0.0, np.nan], [1.25, -1.0]], np.float32)
    np.testing.assert_array_equal(np.isnan(depth_to_metres(metres, "32FC1")), [[True, True], [False, True]])
    with pytest.raises(ValueError, match="unsupported"):
        depth_to_metres(mm, "8UC1")


def test_depth_size_must_match_camera_info():
    fusion = DepthFusion(DepthFusionConfig(), CameraMount())
    with pytest.raises(ValueError, match="camera_info"):
        fusion.locate(box_at(10, 10), np.zeros((240, 320), np.float32), K, PlanarPose(0, 0, 0))


def test_intrinsics():
    d435 = d435_intrinsics()
    assert math.degrees(d435.hfov) == pytest.approx(69.4)
    assert d435.fx == pytest.approx(320.0 / math.tan(math.radians(34.7)))
    assert CameraIntrinsics.from_k(640, 480, d435.k) == d435
    points = np.array([[0.5, -0.2, 3.0]])
    np.testing.assert_allclose(K.back_project(K.project(points), points[:, 2]), points)
    with pytest.raises(ValueError, match="uncalibrated"):
        CameraIntrinsics.from_k(640, 480, [0.0] * 9)


def test_planar_pose_round_trip():
    pose = PlanarPose(1.0, -2.0, 0.7)
    p = np.array([[3.0, 4.0], [-1.0, 0.5]])
    np.testing.assert_allclose(pose.world_to_base(pose.base_to_world(p)), p)
