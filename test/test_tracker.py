"""Tracker: lifecycle, matching, Kalman filter, and id switches on synthetic crossing and occlusion sequences.

Sequences are made of image-space people (box centre moving at a constant pixel velocity,
height set by depth); a person more than half covered by nearer people's boxes is not detected,
and a partly covered person's appearance descriptor is mixed with its occluder's. Frames are
15 Hz with jittered stamps (dt comes from stamps), boxes have 3 % noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from perception.appearance import nearest_neighbor_distance
from perception.detection import Detection, iou, tlwh_to_xyah, xyah_to_tlwh
from perception.kalman_filter import CHI2INV95, BoxMotionModel
from perception.matching import GATED_COST, matching_cascade, min_cost_matching
from perception.track import TrackState
from perception.tracker import Tracker, TrackerConfig


# -- synthetic sequences -------------------------------------------------------------------------
@dataclass
class Walker:
    start: tuple[float, float]
    """Box centre (px) at t = 0."""
    velocity: tuple[float, float]
    """px / s."""
    height: float
    """Box height (px); also the depth order: taller = nearer."""


def run_sequence(walkers, tracker: Tracker, seconds: float, seed: int = 0, fps: float = 15.0,
                 hide: dict[int, tuple[float, float]] | None = None, dim: int = 16):
    """Feed a sequence; return per frame [(walker index, track id)] of the confirmed tracks matched
    in that frame (assigned to walkers by IoU), and the visible-walker count per frame."""
    rng = np.random.default_rng(seed)
    appearance = rng.normal(size=(len(walkers), dim))
    appearance /= np.linalg.norm(appearance, axis=1, keepdims=True)
    hide = hide or {}
    frames, visible_counts = [], []
    t = 0.0
    while t < seconds:
        boxes = np.array([[w.start[0] + w.velocity[0] * t, w.start[1] + w.velocity[1] * t, 0.4, w.height]
                          for w in walkers])
        tlwh = xyah_to_tlwh(boxes)
        order = np.argsort([w.height for w in walkers])  # far to near
        detections, truth = [], []
        for rank, i in enumerate(order):
            nearer = order[rank + 1:]
            covered = max([iou_fraction(tlwh[i], tlwh[j]) for j in nearer], default=0.0)
            start, end = hide.get(i, (np.inf, -np.inf))
            if covered > 0.5 or start <= t < end:
                continue
            occluder = nearer[np.argmax([iou_fraction(tlwh[i], tlwh[j]) for j in nearer])] if len(nearer) else i
            feature = (1.0 - covered) * appearance[i] + covered * appearance[occluder] + 0.05 * rng.normal(size=dim)
            noisy = tlwh[i] + rng.normal(scale=0.03 * walkers[i].height, size=4) * [1, 1, 0.4, 1]
            detections.append(Detection(noisy, 0.9, (feature / np.linalg.norm(feature)).astype(np.float32)))
            truth.append(i)
        tracker.predict(t)
        tracker.update(detections)
        frames.append(assign(tracker, tlwh))
        visible_counts.append(len(truth))
        t += 1.0 / fps * (1.0 + rng.uniform(-0.2, 0.2))
    return frames, visible_counts


def iou_fraction(box: np.ndarray, cover: np.ndarray) -> float:
    """Fraction of ``box``'s area inside ``cover``."""
    x0, y0 = max(box[0], cover[0]), max(box[1], cover[1])
    x1, y1 = min(box[0] + box[2], cover[0] + cover[2]), min(box[1] + box[3], cover[1] + cover[3])
    return max(0.0, x1 - x0) * max(0.0, y1 - y0) / (box[2] * box[3])


def assign(tracker: Tracker, truth_tlwh: np.ndarray) -> list[tuple[int, int]]:
    tracks = [t for t in tracker.tracks if t.is_confirmed and t.misses == 0]
    if not tracks:
        return []
    overlap = np.array([iou(t.to_tlwh(), truth_tlwh) for t in tracks])
    rows, cols = linear_sum_assignment(-overlap)
    return [(int(c), tracks[r].track_id) for r, c in zip(rows, cols) if overlap[r, c] >= 0.3]


def id_switches(frames) -> int:
    """Times a walker's assigned track id differs from the one it last had (MOT's IDSW)."""
    last: dict[int, int] = {}
    switches = 0
    for frame in frames:
        for walker, track_id in frame:
            if walker in last and last[walker] != track_id:
                switches += 1
            last[walker] = track_id
    return switches


def coverage(frames, visible_counts) -> float:
    return sum(map(len, frames)) / max(1, sum(visible_counts))


CROSSING_CASES = {
    # Two people crossing at different depths: the far one is hidden behind the near one.
    "cross_depths": [Walker((100, 240), (120, 0), 200), Walker((540, 250), (-120, 0), 150)],
    # Two people at the same depth passing side by side, slightly apart vertically.
    "pass_same_depth": [Walker((120, 230), (110, 0), 180), Walker((520, 250), (-110, 0), 176)],
    # One walks behind a person standing still.
    "behind_standing": [Walker((320, 240), (0, 0), 220), Walker((80, 250), (100, 0), 160)],
    # Three crossing at once.
    "three_way": [Walker((80, 240), (120, 0), 210), Walker((560, 245), (-120, 0), 170),
                  Walker((320, 120), (0, 40), 130)],
}


@pytest.mark.parametrize("case", sorted(CROSSING_CASES))
def test_no_id_switches_with_appearance(case):
    frames, visible = run_sequence(CROSSING_CASES[case], Tracker(TrackerConfig(), use_appearance=True), 4.0)
    assert id_switches(frames) == 0
    assert coverage(frames, visible) > 0.8


def test_sort_without_appearance_switches_are_counted():
    """SORT (motion and overlap only) on the same cases: counted, and never better than with appearance."""
    switches = {}
    for case, walkers in CROSSING_CASES.items():
        sort_frames, _ = run_sequence(walkers, Tracker(TrackerConfig(), use_appearance=False), 4.0)
        deep_frames, _ = run_sequence(walkers, Tracker(TrackerConfig(), use_appearance=True), 4.0)
        switches[case] = (id_switches(sort_frames), id_switches(deep_frames))
    print("id switches (SORT, with appearance):", switches)
    assert all(deep <= sort for sort, deep in switches.values())


def test_long_occlusion_keeps_id_within_max_age():
    walkers = [Walker((100, 240), (60, 0), 180)]
    tracker = Tracker(TrackerConfig(max_age=1.0), use_appearance=True)
    frames, _ = run_sequence(walkers, tracker, 4.0, hide={0: (1.5, 2.3)})
    ids = {track_id for frame in frames for _, track_id in frame}
    assert ids == {1}


def test_occlusion_longer_than_max_age_gives_new_id():
    walkers = [Walker((100, 240), (60, 0), 180)]
    tracker = Tracker(TrackerConfig(max_age=0.5), use_appearance=True)
    frames, _ = run_sequence(walkers, tracker, 4.0, hide={0: (1.0, 2.0)})
    ids = sorted({track_id for frame in frames for _, track_id in frame})
    assert ids == [1, 2]


# -- lifecycle --------------------------------------------------------------------------------------
def box(x=100.0, y=100.0, w=40.0, h=100.0, feature=None):
    return Detection(np.array([x, y, w, h]), 0.9, feature)


def test_tentative_until_n_init_then_confirmed():
    tracker = Tracker(TrackerConfig(n_init=3), use_appearance=False)
    states = []
    for k in range(4):
        tracker.predict(0.1 * k)
        tracker.update([box(100 + 2 * k)])
        states.append(tracker.tracks[0].state)
    assert states == [TrackState.TENTATIVE, TrackState.TENTATIVE, TrackState.CONFIRMED, TrackState.CONFIRMED]
    assert tracker.tracks[0].track_id == 1


def test_tentative_track_deleted_on_first_miss():
    tracker = Tracker(TrackerConfig(n_init=3), use_appearance=False)
    tracker.predict(0.0)
    tracker.update([box()])
    tracker.predict(0.1)
    tracker.update([])
    assert tracker.tracks == [] and tracker.deleted_ids == []


def test_confirmed_track_deleted_after_max_age_seconds_and_reported():
    tracker = Tracker(TrackerConfig(n_init=1, max_age=0.5), use_appearance=False)
    tracker.predict(0.0)
    tracker.update([box()])
    for t in (0.2, 0.4, 0.5):
        tracker.predict(t)
        tracker.update([])
        assert len(tracker.tracks) == 1 and tracker.deleted_ids == []
    tracker.predict(0.51)
    tracker.update([])
    assert tracker.tracks == [] and tracker.deleted_ids == [1]


def test_ids_come_from_the_instance_counter():
    a, b = Tracker(TrackerConfig(n_init=1), False), Tracker(TrackerConfig(n_init=1), False)
    for tracker in (a, b):
        tracker.predict(0.0)
        tracker.update([box(0), box(300)])
    assert [t.track_id for t in a.tracks] == [1, 2] == [t.track_id for t in b.tracks]


def test_backwards_stamp_rejected_and_update_needs_predict():
    tracker = Tracker()
    with pytest.raises(RuntimeError):
        tracker.update([])
    tracker.predict(1.0)
    with pytest.raises(ValueError, match="older"):
        tracker.predict(0.5)
    # After a reset (a clock jump) any stamp goes, and ids do not repeat.
    tracker = Tracker(TrackerConfig(n_init=1), False)
    tracker.predict(1e6)
    tracker.update([box()])
    tracker.reset()
    tracker.predict(0.5)
    tracker.update([box()])
    assert [t.track_id for t in tracker.tracks] == [2]


def test_invalid_config():
    with pytest.raises(ValueError):
        TrackerConfig(n_init=0)
    with pytest.raises(ValueError):
        TrackerConfig(max_iou_distance=1.5)


# -- Kalman filter -----------------------------------------------------------------------------------
def test_kalman_velocity_uses_dt_from_stamps():
    """The same motion sampled at 10 Hz and at irregular stamps gives the same velocity (px/s)."""
    model = BoxMotionModel()
    for stamps in (np.arange(0.0, 2.0, 0.1), np.cumsum(np.r_[0.0, np.tile([0.05, 0.15], 10)])):
        kf = model.initiate(np.array([100.0, 200.0, 0.4, 150.0]))
        previous = 0.0
        for t in stamps[1:]:
            model.predict(kf, t - previous)
            model.update(kf, np.array([100.0 + 50.0 * t, 200.0, 0.4, 150.0]))
            previous = t
        assert kf.x[4, 0] == pytest.approx(50.0, abs=3.0)


def test_gating_distance_grows_with_offset():
    model = BoxMotionModel()
    kf = model.initiate(np.array([100.0, 100.0, 0.5, 100.0]))
    d = model.gating_distance(kf, np.array([[100.0, 100.0, 0.5, 100.0], [110.0, 100.0, 0.5, 100.0],
                                            [200.0, 100.0, 0.5, 100.0]]))
    assert d[0] == pytest.approx(0.0) and d[0] < d[1] < CHI2INV95[4] < d[2]


def test_box_format_round_trip():
    tlwh = np.array([[10.0, 20.0, 30.0, 60.0]])
    assert np.allclose(tlwh_to_xyah(tlwh), [[25.0, 50.0, 0.5, 60.0]])
    assert np.allclose(xyah_to_tlwh(tlwh_to_xyah(tlwh)), tlwh)
    assert iou(tlwh[0], np.array([[10.0, 20.0, 30.0, 60.0], [40.0, 20.0, 30.0, 60.0], [25.0, 20.0, 30.0, 60.0]])) \
        == pytest.approx([1.0, 0.0, 1.0 / 3.0])


# -- matching -----------------------------------------------------------------------------------------
class FakeTrack:
    def __init__(self, misses):
        self.misses = misses


def test_min_cost_matching_respects_max_cost():
    cost = np.array([[0.1, 0.9], [0.8, 0.95]])
    matches, unmatched_tracks, unmatched_detections = min_cost_matching(
        lambda tr, de, ti, di: cost[np.ix_(ti, di)], 0.5, [0, 1], [0, 1])
    assert matches == [(0, 0)] and unmatched_tracks == [1] and unmatched_detections == [1]


def test_gated_pairs_never_match():
    cost = np.array([[GATED_COST, 0.2]])
    matches, _, unmatched = min_cost_matching(lambda *a: cost.copy(), 0.5, [0], [0, 1])
    assert matches == [(0, 1)] and unmatched == [0]


def test_cascade_gives_recent_tracks_priority():
    """Both tracks fit detection 0 best; the one seen in the previous frame gets it."""
    tracks = [FakeTrack(misses=3), FakeTrack(misses=1)]
    cost = np.array([[0.1, 0.4], [0.2, 0.3]])
    matches, _, _ = matching_cascade(lambda tr, de, ti, di: cost[np.ix_(ti, di)], 0.5, 3, tracks, [0, 1])
    assert sorted(matches) == [(0, 1), (1, 0)]


def test_nearest_neighbor_distance():
    gallery = [np.array([1.0, 0.0], np.float32), np.array([0.0, 1.0], np.float32)]
    d = nearest_neighbor_distance(gallery, np.array([[1.0, 0.0], [0.6, 0.8], [-1.0, 0.0]]))
    assert d == pytest.approx([0.0, 0.2, 1.0], abs=1e-6)
    assert nearest_neighbor_distance([], np.ones((2, 2))) == pytest.approx([1.0, 1.0])


# -- camera motion compensation ----------------------------------------------------------------
def _turning_frames(yaw_change: float):
    """Boxes of three standing people seen by the synthetic D435 before and after the robot turns
    by ``yaw_change`` (rad, left positive) on the spot."""
    from perception.camera import PlanarPose
    from sim_bridge.synthetic_camera import SyntheticCamera

    camera = SyntheticCamera()
    # Bearings 0.22, 0 and -0.2 rad: inside the 69.4 deg view, uncut by its border, before and after
    # turns of +0.3 or -0.25 rad.
    people = np.array([[r * np.cos(b), r * np.sin(b)] for r, b in ((4.0, 0.22), (3.0, 0.0), (5.0, -0.2))])
    before = camera.views(PlanarPose(0.0, 0.0, 0.0), people)
    after = camera.views(PlanarPose(0.0, 0.0, yaw_change), people)
    assert len(before) == len(after) == 3
    by_index = lambda views: [v.tlwh for v in sorted(views, key=lambda v: v.index)]  # noqa: E731
    return camera.intrinsics, by_index(before), by_index(after)


@pytest.mark.parametrize("yaw_change", [0.3, -0.25])
def test_compensate_rotation_moves_boxes_where_the_people_appear(yaw_change):
    intrinsics, before, after = _turning_frames(yaw_change)
    tracker = Tracker(TrackerConfig(n_init=1), use_appearance=False)
    tracker.predict(0.0)
    tracker.update([Detection(b, 0.9) for b in before])
    tracker.compensate_rotation(yaw_change, intrinsics.fx, intrinsics.cx, intrinsics.cy)
    for track, true_box, old_box in zip(tracker.tracks, after, before):
        moved = track.to_tlwh()
        centre, true_centre = moved[:2] + moved[2:] / 2, true_box[:2] + true_box[2:] / 2
        # The people move by about fx * yaw_change (140 px for 0.3 rad); the prediction lands within 2 px.
        assert abs(true_centre[0] - (old_box[0] + old_box[2] / 2)) > 100.0
        np.testing.assert_allclose(centre, true_centre, atol=2.0)
        assert moved[3] == pytest.approx(true_box[3], rel=0.01)
        assert moved[2] == pytest.approx(true_box[2], rel=0.01)


@pytest.mark.parametrize("compensate", [True, False])
def test_turning_keeps_identities_only_with_compensation(compensate):
    """A 0.3 rad turn between two frames (1.2 rad/s at 4 frames/s) moves everyone by ~140 px:
    SORT's overlap match fails and every person gets a new id, unless the boxes are compensated."""
    intrinsics, before, after = _turning_frames(0.3)
    tracker = Tracker(TrackerConfig(n_init=1), use_appearance=False)
    tracker.predict(0.0)
    tracker.update([Detection(b, 0.9) for b in before])
    first_ids = [t.track_id for t in tracker.tracks]  # person i's track, in order
    if compensate:
        tracker.compensate_rotation(0.3, intrinsics.fx, intrinsics.cx, intrinsics.cy)
    tracker.predict(0.25)
    tracker.update([Detection(b, 0.9) for b in after])
    ids_after = [next(t.track_id for t in tracker.tracks if t.misses == 0 and np.allclose(t.detection_tlwh, box))
                 for box in after]
    kept = [a == b for a, b in zip(ids_after, first_ids)]
    assert all(kept) if compensate else not any(kept)


def test_compensate_rotation_leaves_boxes_turned_out_of_view_finite():
    intrinsics, before, _ = _turning_frames(0.0)
    tracker = Tracker(TrackerConfig(n_init=1), use_appearance=False)
    tracker.predict(0.0)
    tracker.update([Detection(b, 0.9) for b in before])
    tracker.compensate_rotation(3.0, intrinsics.fx, intrinsics.cx, intrinsics.cy)
    assert all(np.all(np.isfinite(t.to_tlwh())) for t in tracker.tracks)
    assert all(t.to_xyah()[0] > intrinsics.width for t in tracker.tracks)
