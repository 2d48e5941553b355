"""The synthetic RGB-D camera: geometry by hand, occlusion, and the real yolov3-tiny finding its humans."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.camera import CameraMount, PlanarPose, d435_intrinsics
from perception.detection import iou
from perception.detector import DetectorConfig, PersonDetector
from sim_bridge.synthetic_camera import HUMAN_HEIGHT, PALETTE, SyntheticCamera

ORIGIN = PlanarPose(0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def camera():
    return SyntheticCamera()  # D435 640x480, 69.4 deg; camera_link 1 m above the base


def test_projection_and_depth_by_hand(camera):
    rgb, depth = camera.render(ORIGIN, np.array([[3.0, 0.0]]), 0.3)
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    assert depth.shape == (480, 640) and depth.dtype == np.uint16
    f = camera.intrinsics.fx
    (view,) = camera.views(ORIGIN, np.array([[3.0, 0.0]]))
    # Head top 0.75 m above the camera, feet 1 m below it, 3 m ahead.
    assert view.tlwh[1] == pytest.approx(240.0 - f * 0.75 / 3.0)
    assert view.tlwh[1] + view.tlwh[3] == pytest.approx(240.0 + f * 1.0 / 3.0)
    assert view.tlwh[0] + view.tlwh[2] / 2 == pytest.approx(320.0) and view.depth == pytest.approx(3.0)
    # The body's front on its axis: 3 m - radius.
    assert depth[240, 320] == 2700
    assert abs(int(depth[240, 320 + int(0.2 * f / 3.0)]) - round(1000 * (3.0 - math.sqrt(0.3 ** 2 - 0.2 ** 2)))) <= 5


def test_lateral_position_and_robot_pose(camera):
    # Robot at (1, 1) facing +y; the human 2 m ahead and 0.5 m to its left.
    pose = PlanarPose(1.0, 1.0, math.pi / 2)
    (view,) = camera.views(pose, np.array([[0.5, 3.0]]))
    u = view.tlwh[0] + view.tlwh[2] / 2
    assert u == pytest.approx(320.0 - camera.intrinsics.fx * 0.5 / 2.0)


def test_floor_depth(camera):
    _, depth = camera.render(ORIGIN, np.zeros((0, 2)), 0.3)
    # The bottom row's ray: 1 m high camera, (240 - 0.5) px below the axis.
    expected = 1.0 * camera.intrinsics.fy / (479.5 - 240.0)
    assert depth[479, 320] == pytest.approx(1000 * expected, abs=1)
    assert depth[100, 320] == 0  # above the horizon: the wall is beyond range


def test_nearer_human_hides_farther(camera):
    rgb, depth = camera.render(ORIGIN, np.array([[4.0, 0.0], [2.0, 0.0]]), 0.3)
    assert depth[240, 320] == 1700
    # The coat colours differ (palette order): the visible coat is the near human's (index 1).
    alone, _ = camera.render(ORIGIN, np.array([[50.0, 50.0], [2.0, 0.0]]), 0.3)
    np.testing.assert_array_equal(rgb[230:250, 300:340], alone[230:250, 300:340])


def test_humans_out_of_view_are_not_drawn(camera):
    empty_rgb, empty_depth = camera.render(ORIGIN, np.zeros((0, 2)), 0.3)
    for position in ([-3.0, 0.0], [0.2, 0.0], [1.0, 5.0]):  # behind, too near, outside the FoV
        rgb, depth = camera.render(ORIGIN, np.array([position]), 0.3)
        np.testing.assert_array_equal(rgb, empty_rgb)
        np.testing.assert_array_equal(depth, empty_depth)


def test_partly_visible_human_is_clipped(camera):
    (view,) = camera.views(ORIGIN, np.array([[2.0, 1.35]]))  # near the left edge
    assert view.tlwh[0] == 0.0 and 0.0 < view.tlwh[2] < 200.0
    camera.render(ORIGIN, np.array([[1.0, 0.0]]), 0.3)  # larger than the image: no error


def test_coat_takes_the_human_colour(camera):
    rgb, _ = camera.render(ORIGIN, np.array([[2.0, 0.0]]), 0.3)
    legs = rgb[420:470, 300:340].reshape(-1, 3).astype(float)
    hue = legs[legs.sum(axis=1) > 60].mean(axis=0)
    assert np.argmax(hue) == np.argmax(PALETTE[0])


def test_pitched_camera_and_custom_intrinsics():
    camera = SyntheticCamera(d435_intrinsics(320, 240), CameraMount((0.0, 0.0, 0.5), (0.0, -0.2, 0.0)))
    rgb, depth = camera.render(ORIGIN, np.array([[3.0, 0.0]]), 0.25)
    assert rgb.shape == (240, 320, 3) and depth.shape == (240, 320)
    (view,) = camera.views(ORIGIN, np.array([[3.0, 0.0]]))
    assert view.tlwh[1] + view.tlwh[3] > 120  # looking up a little: the feet are still below the centre
    assert HUMAN_HEIGHT == 1.75


def test_real_detector_finds_rendered_humans(camera, yolo_files):
    """Detection rate of yolov3-tiny (416, threshold 0.25) on one human at 1-6 m, across the FoV."""
    detector = PersonDetector(DetectorConfig(str(yolo_files.cfg), str(yolo_files.weights)))
    rates = {}
    for distance in (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0):
        found = 0
        laterals = (-0.5, -0.25, 0.0, 0.25, 0.5)
        for k, lateral in enumerate(laterals):
            human = np.array([[distance, lateral * distance * math.tan(camera.intrinsics.hfov / 2)]])
            camera.colors = np.roll(PALETTE, k, axis=0)
            rgb, _ = camera.render(ORIGIN, human, 0.3)
            (view,) = camera.views(ORIGIN, human)
            result = detector.detect(rgb)
            found += bool(len(result) and iou(view.tlwh, result.tlwh).max() > 0.3)
        rates[distance] = found / len(laterals)
    camera.colors = PALETTE
    print("detection rate by distance (m):", rates)
    assert np.mean(list(rates.values())) >= 0.9
    assert min(rates.values()) >= 0.6
