"""Assignment of detections to tracks: gated minimum-cost matching and the matching cascade.

A cost function has the signature ``cost_fn(tracks, detections, track_indices,
detection_indices) -> (len(track_indices), len(detection_indices))`` array. Pairs costing more
than ``max_cost`` are never matched; :func:`gate_cost_matrix` makes pairs that the motion
model finds implausible cost more than any threshold.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from perception.detection import Detection, iou
from perception.kalman_filter import CHI2INV95, BoxMotionModel
from perception.track import Track

GATED_COST = 1e5
"""Cost of a pair outside the motion gate: larger than any threshold."""

CostFn = Callable[[Sequence[Track], Sequence[Detection], list[int], list[int]], np.ndarray]
Matches = tuple[list[tuple[int, int]], list[int], list[int]]


def min_cost_matching(cost_fn: CostFn, max_cost: float, tracks: Sequence[Track], detections: Sequence[Detection],
                      track_indices: list[int] | None = None, detection_indices: list[int] | None = None) -> Matches:
    """Minimum-cost assignment (scipy's ``linear_sum_assignment``) with a cost ceiling.

    Returns
    -------
    matches : (track index, detection index) pairs.
    unmatched_tracks, unmatched_detections : the indices left over.
    """
    track_indices = list(range(len(tracks))) if track_indices is None else list(track_indices)
    detection_indices = list(range(len(detections))) if detection_indices is None else list(detection_indices)
    if not track_indices or not detection_indices:
        return [], track_indices, detection_indices
    cost = np.array(cost_fn(tracks, detections, track_indices, detection_indices), dtype=np.float64)
    # Pairs above the ceiling are as good as impossible; the small margin keeps them from
    # displacing a cheaper feasible assignment elsewhere.
    cost[cost > max_cost] = max_cost + 1e-5
    rows, cols = linear_sum_assignment(cost)
    matches, unmatched_tracks, unmatched_detections = [], [], []
    assigned_rows, assigned_cols = set(), set()
    for row, col in zip(rows, cols):
        if cost[row, col] > max_cost:
            continue
        matches.append((track_indices[row], detection_indices[col]))
        assigned_rows.add(row)
        assigned_cols.add(col)
    unmatched_tracks = [t for row, t in enumerate(track_indices) if row not in assigned_rows]
    unmatched_detections = [d for col, d in enumerate(detection_indices) if col not in assigned_cols]
    return matches, unmatched_tracks, unmatched_detections


def matching_cascade(cost_fn: CostFn, max_cost: float, cascade_depth: int, tracks: Sequence[Track],
                     detections: Sequence[Detection], track_indices: list[int] | None = None,
                     detection_indices: list[int] | None = None) -> Matches:
    """Deep SORT's cascade: tracks matched in the previous frame choose first, then those
    missed once, and so on up to ``cascade_depth`` missed frames.

    A track that has been occluded for a while has a wide, uncertain prediction; letting it
    compete with fresh tracks on equal terms steals their detections.
    """
    track_indices = list(range(len(tracks))) if track_indices is None else list(track_indices)
    unmatched_detections = list(range(len(detections))) if detection_indices is None else list(detection_indices)
    matches: list[tuple[int, int]] = []
    for level in range(1, cascade_depth + 1):
        if not unmatched_detections:
            break
        level_tracks = [k for k in track_indices if tracks[k].misses == level]
        if not level_tracks:
            continue
        level_matches, _, unmatched_detections = min_cost_matching(
            cost_fn, max_cost, tracks, detections, level_tracks, unmatched_detections)
        matches += level_matches
    matched = {k for k, _ in matches}
    return matches, [k for k in track_indices if k not in matched], unmatched_detections


def gate_cost_matrix(model: BoxMotionModel, cost: np.ndarray, tracks: Sequence[Track],
                     detections: Sequence[Detection], track_indices: list[int], detection_indices: list[int],
                     only_position: bool = False) -> np.ndarray:
    """``cost`` with pairs outside the 95 % Mahalanobis gate of the track's prediction set to
    :data:`GATED_COST` (in place, and returned)."""
    threshold = CHI2INV95[2 if only_position else 4]
    measurements = np.array([detections[d].to_xyah() for d in detection_indices])
    for row, k in enumerate(track_indices):
        distance = model.gating_distance(tracks[k].kf, measurements, only_position)
        cost[row, distance > threshold] = GATED_COST
    return cost


def iou_cost(tracks: Sequence[Track], detections: Sequence[Detection], track_indices: list[int],
             detection_indices: list[int]) -> np.ndarray:
    """1 - IoU between each track's predicted box and each detection (a :data:`CostFn`)."""
    candidates = np.array([detections[d].tlwh for d in detection_indices])
    return np.array([1.0 - iou(tracks[k].to_tlwh(), candidates) for k in track_indices]).reshape(
        len(track_indices), len(detection_indices))
