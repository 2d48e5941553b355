"""How well perception_node's humans match the simulator's ground truth (``crowdnav graph --perception``).

Both sides come as stamp -> positions maps, the stamp (ns) shared by a simulator state, its camera
frame and the humans perceived in that frame, so a stamp pairs a perceived frame with its truth.
:func:`perception_accuracy` matches them by distance; :func:`perception_summary` adds the node's
own counts from its status messages. No ROS here: the graph's monitor collects the maps.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from crowdnav_dsrnn.frames import wrap_angle
from perception.camera import D435_HFOV_DEG

MATCH_RADIUS = 0.5
"""A perceived human within this distance (m) of a ground-truth human counts as a correct one."""


def perception_accuracy(ground_truth: dict[int, np.ndarray], perceived: dict[int, np.ndarray],
                        poses: dict[int, tuple[float, float, float]] | None = None, *,
                        hfov: float = math.radians(D435_HFOV_DEG), camera_yaw: float = 0.0,
                        max_range: float = 10.0, match_radius: float = MATCH_RADIUS) -> dict[str, Any]:
    """How well the perceived humans match the ground truth, over the stamps that have both.

    Parameters
    ----------
    ground_truth, perceived : stamp (ns) -> (K, 2) positions (m, navigation frame).
    poses : stamp (ns) -> robot (x m, y m, yaw rad); with it, ``recall_in_view`` counts only the
        ground-truth humans inside the camera's horizontal FoV ``hfov`` (rad, centred on
        ``camera_yaw`` from the robot's heading) within ``max_range`` (m) of the robot.
    match_radius : a perceived human this close (m) to a ground-truth one is a match.

    Returns
    -------
    dict with ``frames``, ``ground_truth_per_frame``, ``perceived_per_frame``, ``precision``
    (perceived humans near a ground-truth one), ``recall`` (ground-truth humans near a perceived
    one), ``recall_in_view``, ``error_median_m`` and ``error_p90_m`` (distance of each matched
    perceived human to the nearest ground-truth one); None where nothing was counted.
    """
    stamps = sorted(set(ground_truth) & set(perceived))
    n_truth = n_perceived = n_precise = n_found = n_view = n_found_view = 0
    errors = []
    for stamp in stamps:
        truth, seen = ground_truth[stamp], perceived[stamp]
        n_truth, n_perceived = n_truth + len(truth), n_perceived + len(seen)
        if len(truth) == 0:
            continue
        distance = np.linalg.norm(seen[:, None, :] - truth[None, :, :], axis=-1)  # (perceived, truth)
        if len(seen):
            nearest = distance.min(axis=1)
            n_precise += int(np.sum(nearest <= match_radius))
            errors.extend(nearest[nearest <= match_radius].tolist())
        found = (distance <= match_radius).any(axis=0) if len(seen) else np.zeros(len(truth), bool)
        n_found += int(found.sum())
        if poses is not None and stamp in poses:
            x, y, yaw = poses[stamp]
            offset = truth - np.array([x, y])
            bearing = np.arctan2(offset[:, 1], offset[:, 0]) - yaw - camera_yaw
            bearing = wrap_angle(bearing)
            in_view = (np.abs(bearing) <= 0.5 * hfov) & (np.linalg.norm(offset, axis=1) <= max_range)
            n_view += int(in_view.sum())
            n_found_view += int((found & in_view).sum())

    def ratio(a: int, b: int) -> float | None:
        return round(a / b, 4) if b else None

    return {
        "frames": len(stamps),
        "ground_truth_per_frame": ratio(n_truth, len(stamps)),
        "perceived_per_frame": ratio(n_perceived, len(stamps)),
        "precision": ratio(n_precise, n_perceived),
        "recall": ratio(n_found, n_truth),
        "recall_in_view": ratio(n_found_view, n_view),
        "error_median_m": round(float(np.median(errors)), 4) if errors else None,
        "error_p90_m": round(float(np.percentile(errors, 90)), 4) if errors else None,
    }


def perception_summary(statuses: list[dict[str, Any]], ground_truth: dict[int, np.ndarray],
                       perceived: dict[int, np.ndarray], poses: dict[int, tuple[float, float, float]],
                       camera_yaw: float, hfov: float = math.radians(D435_HFOV_DEG)) -> dict[str, Any]:
    """The perception node's counts and the accuracy of its humans.

    Parameters
    ----------
    statuses : the node's status messages (decoded JSON) in arrival order; the last one holds
        its totals, each one the ``seconds`` its frame's stages took.
    ground_truth, perceived, poses, camera_yaw, hfov : as :func:`perception_accuracy`'s (the
        lidar people node: ``hfov`` 2 pi).

    Returns
    -------
    dict with ``node`` (``frames``, ``totals``, ``skipped``, ``unpaired_images``,
    ``seconds_per_frame_mean`` and ``seconds_per_frame_p90``, None without a status) and
    ``accuracy`` (:func:`perception_accuracy`).
    """
    last = statuses[-1] if statuses else {}
    per_frame = [sum(s["seconds"].values()) for s in statuses]
    return {
        "node": {"frames": last.get("totals", {}).get("frames", 0), "totals": last.get("totals", {}),
                 "skipped": last.get("skipped", {}), "unpaired_images": last.get("unpaired_images", 0),
                 "seconds_per_frame_mean": round(float(np.mean(per_frame)), 4) if per_frame else None,
                 "seconds_per_frame_p90": round(float(np.percentile(per_frame, 90)), 4) if per_frame else None},
        "accuracy": perception_accuracy(ground_truth, perceived, poses, hfov=hfov, camera_yaw=camera_yaw),
    }
