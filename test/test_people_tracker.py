"""The ground-plane people tracker (perception.people_tracker) and the lidar people pipeline
(perception.lidar_people) on hand-built scenes: confirmation, motion, coverage, fusion of the lidar
and the camera into one track, appearance through a crossing, a dead lidar, bad values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.camera import PlanarPose
from perception.lidar import LidarMount, lidar_profile
from perception.lidar_people import LidarPeoplePipeline
from perception.people_tracker import PeopleTracker, PeopleTrackerConfig, PersonDetection
from sim_bridge.synthetic_lidar import Clutter, SyntheticLidar


def lidar(p, t=0.0):
    return PersonDetection(np.asarray(p, float), 0.9, "lidar", 0.05)


def camera(p, feature, noise=0.15):
    f = np.asarray(feature, np.float32)
    return PersonDetection(np.asarray(p, float), 0.8, "camera", noise, f / np.linalg.norm(f))


def test_a_walker_is_confirmed_after_n_init_and_its_velocity_is_estimated():
    tracker = PeopleTracker(PeopleTrackerConfig(n_init=3))
    velocity = np.array([1.2, -0.4])
    for k in range(30):
        t = 0.1 * k
        tracker.update([lidar(np.array([0.0, 2.0]) + velocity * t)], t)
        if k < 2:
            assert tracker.people() == []
    people = tracker.people()
    assert len(people) == 1 and people[0].track_id == 1
    np.testing.assert_allclose(people[0].velocity, velocity, atol=0.1)
    np.testing.assert_allclose(people[0].position, [0.0 + 1.2 * 2.9, 2.0 - 0.4 * 2.9], atol=0.05)


def test_a_lost_track_lives_max_age_and_a_tentative_one_dies_at_once():
    tracker = PeopleTracker(PeopleTrackerConfig(n_init=2, max_age=0.5))
    for k in range(3):
        tracker.update([lidar([1.0, 0.0])], 0.1 * k)
    tracker.update([lidar([1.0, 0.0]), lidar([4.0, 4.0])], 0.3)  # a newcomer, tentative
    tracker.update([], 0.4)
    assert [t.track_id for t in tracker.tracks] == [1]  # the tentative one missed once: gone
    assert len(tracker.people()) == 1  # matched 0.1 s ago: still published (publish_age 0.15 s)
    tracker.update([], 0.5)
    assert tracker.people() == []  # not matched within publish_age, but alive
    tracker.update([], 0.79)
    assert [t.track_id for t in tracker.tracks] == [1]
    tracker.update([], 0.81)
    assert tracker.tracks == [] and tracker.deleted_ids == [1]


def test_a_sensor_that_cannot_see_a_track_does_not_miss_it():
    tracker = PeopleTracker(PeopleTrackerConfig(n_init=2))
    tracker.update([lidar([-2.0, 0.0])], 0.0)  # tentative, behind the robot

    def ahead(p):
        return p[:, 0] > 0.0

    tracker.update([], 0.05, covered=ahead)  # the forward camera saw nobody
    assert len(tracker.tracks) == 1
    tracker.update([], 0.06)  # a lidar, which sees all around, did not either
    assert tracker.tracks == []


def test_the_lidar_and_the_camera_see_one_person_as_one_track():
    tracker = PeopleTracker(PeopleTrackerConfig(n_init=2))
    feature = [1.0, 0.0, 0.0, 0.0]
    for k in range(10):
        t = 0.1 * k
        p = np.array([2.0 + 0.5 * t, 0.5])
        tracker.update([lidar(p + [0.03, -0.02])], t)
        tracker.update([camera(p + [-0.1, 0.08], feature)], t + 0.03, covered=lambda q: q[:, 0] > 0.0)
    assert len(tracker.tracks) == 1
    track = tracker.tracks[0]
    assert track.confirmed and set(track.sources) == {"lidar", "camera"} and len(track.gallery) == 10


def test_appearance_keeps_identities_through_a_crossing():
    """Two people cross; position alone would be ambiguous at the crossing, their looks are not."""
    tracker = PeopleTracker(PeopleTrackerConfig(n_init=2))
    looks = {"a": [1.0, 0.0, 0.0], "b": [0.0, 1.0, 0.0]}
    ids = {}
    for k in range(41):
        t = 0.1 * k
        a = np.array([-2.0 + t, 0.0 + 0.02 * math.sin(7 * t)])
        b = np.array([2.0 - t, 0.1])
        tracker.update([camera(b, looks["b"]), camera(a, looks["a"])], t)
        for person, position in (("a", a), ("b", b)):
            near = min(tracker.people(), key=lambda tr: np.linalg.norm(tr.position - position), default=None)
            if near is not None and k >= 2:
                ids.setdefault(person, set()).add(near.track_id)
    assert ids["a"] != ids["b"] and all(len(v) == 1 for v in ids.values())


def test_bad_values_are_refused_in_one_line():
    with pytest.raises(ValueError, match="finite"):
        PersonDetection(np.array([np.nan, 0.0]), 0.5, "lidar")
    with pytest.raises(ValueError, match="noise"):
        PersonDetection(np.zeros(2), 0.5, "lidar", noise=0.0)
    with pytest.raises(ValueError, match="n_init"):
        PeopleTrackerConfig(n_init=0)
    with pytest.raises(ValueError, match="gate"):
        PeopleTrackerConfig(gate=-1.0)
    tracker = PeopleTracker()
    tracker.update([], 1.0)
    with pytest.raises(ValueError, match="older"):
        tracker.update([], 0.5)


def _scan(sim_lidar, robot, theta, people, rng, stamp, clutter=None):
    people = np.asarray(people, float).reshape(-1, 2)
    return sim_lidar.render(np.asarray(robot, float), theta, people, np.zeros_like(people),
                            np.full(len(people), 0.3), clutter or Clutter.empty(), rng, stamp=stamp)


def test_the_lidar_pipeline_places_people_in_the_navigation_frame():
    """The robot at (1, 1) facing +y, the lidar 0.1 m ahead of the base; a person standing at
    (1, 3.5) (2.5 m ahead) and one at (-1, 1) (2 m to the left) are found where they are."""
    mount = LidarMount(xy=(0.1, 0.0), height=0.25)
    sim_lidar = SyntheticLidar(lidar_profile("rplidar_a2"), mount)
    pipeline = LidarPeoplePipeline.from_profile("rplidar_a2", mount)
    rng = np.random.default_rng(3)
    pose = PlanarPose(1.0, 1.0, math.pi / 2)
    truth = np.array([[1.0, 3.5], [-1.0, 1.0]])
    for k in range(5):
        result = pipeline.process(_scan(sim_lidar, (1.0, 1.0), pose.yaw, truth, rng, 0.1 * k), pose)
    assert result.valid_beams > 0 and len(result.people) == 2
    found = np.array(sorted((p.position for p in result.people), key=lambda q: q[0]))
    np.testing.assert_allclose(found, truth[np.argsort(truth[:, 0])], atol=0.15)


def test_a_dead_lidar_scan_loses_nobody_and_finds_nobody():
    mount = LidarMount(height=0.25)
    sim_lidar = SyntheticLidar(lidar_profile("rplidar_a2"), mount)
    pipeline = LidarPeoplePipeline.from_profile("rplidar_a2", mount)
    rng = np.random.default_rng(4)
    pose = PlanarPose(0.0, 0.0, 0.0)
    for k in range(4):
        pipeline.process(_scan(sim_lidar, (0.0, 0.0), 0.0, [[2.0, 0.0]], rng, 0.1 * k), pose)
    tracks = [t.track_id for t in pipeline.tracker.tracks]
    assert len(tracks) == 1 and pipeline.tracker.tracks[0].confirmed
    dead = _scan(sim_lidar, (0.0, 0.0), 0.0, [[2.0, 0.0]], rng, 0.4)
    dead.ranges[:] = np.inf
    result = pipeline.process(dead, pose)
    assert result.valid_beams == 0 and len(result.detections) == 0
    assert [t.track_id for t in pipeline.tracker.tracks] == tracks
