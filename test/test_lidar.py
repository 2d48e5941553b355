"""The simulated 2D lidar and the lidar people detector (issue 35, parts 1 and 2), on hand-built scenes."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from perception.lidar import LIDAR_PROFILES, TORSO_HEIGHT, LidarMount, Scan, lidar_profile
from perception.lidar_detector import LegClassifier, LidarDetector, segment_scan
from sim_bridge.synthetic_lidar import HIP_HALF_WIDTH, LEG_RADIUS, Clutter, SyntheticLidar

ROOT = Path(__file__).resolve().parents[1]
EXACT = dataclasses.replace(LIDAR_PROFILES["rplidar_a3"], range_noise=((25.0, 0.0, 0.0),), dropout=0.0)


def beam(scan: Scan, angle: float) -> float:
    """The range of the beam nearest ``angle`` (laser frame)."""
    return float(scan.ranges[np.argmin(np.abs((scan.angles - angle + math.pi) % (2 * math.pi) - math.pi))])


@pytest.mark.parametrize("name, beams, rate", [("rplidar_a1", 360, 5.5), ("rplidar_a2", 800, 10.0),
                                               ("rplidar_a3", 1600, 10.0), ("lds_02", 360, 5.0)])
def test_each_profile_has_the_data_sheet_grid(name, beams, rate):
    p = lidar_profile(name)
    assert p.num_beams == beams and p.scan_rate_hz == rate and p.source
    angles = p.angles()
    assert angles[0] == pytest.approx(-math.pi) and np.allclose(np.diff(angles), 2 * math.pi / beams)
    with pytest.raises(ValueError, match="unknown lidar 'hokuyo'; known: rplidar_a1"):
        lidar_profile("hokuyo")


def test_ranges_to_a_standing_leg_pair_and_the_wall():
    lidar = SyntheticLidar(EXACT)
    rng = np.random.default_rng(0)
    # A person standing 3 m ahead (+x), facing +x: legs at (3, +-0.1); walls 8 m away.
    scan = lidar.render((0.0, 0.0), 0.0, [[3.0, 0.0]], [[0.0, 0.0]], [0.3], Clutter.empty(8.0), rng)
    leg_angle = math.atan2(HIP_HALF_WIDTH, 3.0)
    expected = math.hypot(3.0, HIP_HALF_WIDTH) - LEG_RADIUS
    assert beam(scan, leg_angle) == pytest.approx(expected, abs=0.005)
    assert beam(scan, -leg_angle) == pytest.approx(expected, abs=0.005)
    assert beam(scan, 0.0) == pytest.approx(8.0, abs=1e-6)  # between the legs: the wall behind
    assert beam(scan, math.pi / 2) == pytest.approx(8.0, abs=1e-6)
    assert beam(scan, math.pi / 4) == pytest.approx(8.0 * math.sqrt(2), abs=1e-3)  # the corner
    # The robot turned by 90 degrees sees the person on its right.
    turned = lidar.render((0.0, 0.0), math.pi / 2, [[3.0, 0.0]], [[0.0, 0.0]], [0.3], Clutter.empty(8.0), rng)
    assert beam(turned, -math.pi / 2 + leg_angle) == pytest.approx(expected, abs=0.005)


def test_nearer_bodies_hide_farther_ones_and_limits_give_no_return():
    lidar = SyntheticLidar(EXACT)
    rng = np.random.default_rng(0)
    scan = lidar.render((0.0, 0.0), 0.0, [[2.0, 0.0], [4.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]], [0.3, 0.3],
                        Clutter.empty(), rng)
    leg_angle = math.atan2(HIP_HALF_WIDTH, 2.0)
    assert beam(scan, leg_angle) < 2.1  # the nearer person's leg, not the farther one's
    assert np.isinf(beam(scan, math.pi / 2))  # nothing there: no return (REP 117)
    short = dataclasses.replace(EXACT, range_max=3.0)
    far = SyntheticLidar(short).render((0.0, 0.0), 0.0, [[4.0, 0.0]], [[0.0, 0.0]], [0.3], Clutter.empty(), rng)
    assert not far.valid().any()


def test_walking_legs_swing_standing_legs_do_not_and_a_high_mount_sees_the_torso():
    rng = np.random.default_rng(1)
    lidar = SyntheticLidar(EXACT)
    still = [lidar.leg_circles([[1.0, 2.0]], [[0.0, 0.0]], [0.3], rng)[0] for _ in range(3)]
    assert all(np.allclose(still[0], s) for s in still)
    lidar.reset()
    legs = []
    for k in range(8):  # walking along +x at 1.2 m/s, a scan every 0.1 s
        legs.append(lidar.leg_circles([[0.12 * k, 0.0]], [[1.2, 0.0]], [0.3], rng)[0])
    fore_aft = np.array([l[0, 0] - l[1, 0] for l in legs])  # left minus right leg along the walk
    assert fore_aft.max() - fore_aft.min() > 0.3  # the legs swing past each other
    assert np.allclose([abs(l[0, 1] - l[1, 1]) for l in legs], 2 * HIP_HALF_WIDTH)
    high = SyntheticLidar(EXACT, LidarMount(height=TORSO_HEIGHT + 0.2))
    centres, radii, owner = high.leg_circles([[1.0, 2.0]], [[1.0, 0.0]], [0.4], rng)
    assert centres.shape == (1, 2) and radii[0] == pytest.approx(0.24) and owner.tolist() == [0]


def test_clutter_stays_outside_the_walking_area():
    for seed in range(5):
        room = Clutter.room(np.random.default_rng(seed), density=2.0)
        assert len(room.kinds) > 20
        assert np.all(np.max(np.abs(room.centres), axis=1) - room.radii >= 7.0)
        assert np.all(np.max(np.abs(room.centres), axis=1) + room.radii <= room.wall_half_width)
    assert Clutter.room(np.random.default_rng(0), density=0.0).kinds == []
    with pytest.raises(ValueError, match="outside the walking area"):
        Clutter.room(np.random.default_rng(0), walking_half_width=9.0, wall_half_width=8.5)


def test_segments_split_at_jumps_and_join_across_the_scan_seam():
    angles = -math.pi + 2 * math.pi / 360 * np.arange(360)
    ranges = np.full(360, np.inf)
    ranges[:3] = 2.0  # just after -pi ...
    ranges[-3:] = 2.0  # ... and just before: one object behind the robot
    ranges[100:104] = 3.0
    ranges[104:108] = 5.0  # a jump: another object
    segments = segment_scan(Scan(angles, ranges, 0.1, 10.0))
    sizes = sorted(len(s.indices) for s in segments)
    assert sizes == [4, 4, 6]


def _shipped_detector() -> LidarDetector:
    path = ROOT / "models" / "lidar_people_rplidar_a2.json"
    return LidarDetector(LegClassifier.load(path))


def test_the_shipped_detector_finds_people_and_rejects_clutter_on_a_fixed_scene():
    detector = _shipped_detector()
    profile = dataclasses.replace(LIDAR_PROFILES["rplidar_a2"], dropout=0.0)
    lidar = SyntheticLidar(profile)
    rng = np.random.default_rng(3)
    people = np.array([[2.0, 0.5], [-1.0, 3.0], [0.5, -3.5]])
    # A room with a table, a chair, a bin and a pillar along its walls, none near the people.
    clutter = Clutter(np.array([[7.4, 1.0], [7.4, 1.6], [8.0, 1.0], [8.0, 1.6], [7.5, -3.0], [7.5, -2.6],
                                [7.9, -3.0], [7.9, -2.6], [-7.5, 0.0], [0.0, 7.6]]),
                      np.array([0.025] * 4 + [0.015] * 4 + [0.15, 0.25]),
                      ["table_leg"] * 4 + ["chair_leg"] * 4 + ["bin", "pillar"], 8.5)
    hits = 0
    false = 0
    for k in range(5):
        scan = lidar.render((0.0, 0.0), 0.0, people + [0.1 * k, 0.0], [[1.0, 0.0]] * 3, [0.3] * 3, clutter, rng)
        found = detector.detect(scan)
        d = np.linalg.norm(found[:, None, :2] - (people + [0.1 * k, 0.0])[None], axis=-1)
        hits += int((d.min(axis=0) < 0.5).sum())
        false += int((d.min(axis=1) >= 0.5).sum())
    assert hits >= 14  # of 15 person-scans
    assert false <= 1


def test_a_bad_classifier_file_is_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    with pytest.raises(ValueError, match="not a lidar classifier file") as exc:
        LegClassifier.load(bad)
    assert "\n" not in str(exc.value)
    good = json.loads((ROOT / "models" / "lidar_people_rplidar_a2.json").read_text())
    good["w2"] = good["w2"][:-1]
    (tmp_path / "short.json").write_text(json.dumps(good))
    with pytest.raises(ValueError, match="matching shapes"):
        LegClassifier.load(tmp_path / "short.json")
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match="binary.json: not a lidar classifier file"):
        LegClassifier.load(binary)


def test_the_lidar_pipeline_is_measured_at_the_lidars_own_rate_and_fitted():
    """crowdnav perception-fit --sensor <lidar>: the pipeline on scans at 10 Hz between 4 Hz policy
    steps finds the near people nearly always (the RPLIDAR A2 within 4 m), places them within
    centimetres, and the estimator fits a sensing model with a 360 deg view from it."""
    from crowdnav_dsrnn.eval.perception_fit import fit_sensing, measure_lidar_pipeline, statistics
    from crowdnav_dsrnn.sim.config import load_sim_config

    measured = measure_lidar_pipeline(load_sim_config("turtlebot_lidar"), [10_000, 10_001], progress=False)
    near = [row for row in statistics(measured)["bins"] if row["range_hi"] is not None and row["range_hi"] <= 4.0]
    assert sum(row["in_view"] for row in near) > 100
    assert all(row["published_rate"] > 0.9 and row["rms_error"] < 0.1 for row in near if row["in_view"] > 20)
    config, diagnostics = fit_sensing(measured, max_age=1.0)
    assert config.detection_prob[1] > 0.95 and config.max_age == 1.0 and diagnostics["processing_s_mean"] > 0.0


def test_perception_fit_names_an_unknown_sensor_in_one_line(capsys):
    from crowdnav_dsrnn.cli import main

    assert main(["perception-fit", "--sensor", "velodyne", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown lidar 'velodyne'" in err and "d435" in err
