"""The perception metric of ``crowdnav graph --perception`` (crowdnav_dsrnn.eval.perception_metric),
without ROS: perceived humans matched to the ground truth by stamp and distance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crowdnav_dsrnn.eval.perception_metric import perception_accuracy, perception_summary


def test_perception_accuracy_counts_matches_by_stamp():
    truth = {1: np.array([[2.0, 0.0], [0.0, 3.0]]), 2: np.array([[2.0, 0.0]]), 3: np.array([[1.0, 1.0]])}
    perceived = {1: np.array([[2.1, 0.0], [9.0, 9.0]]), 2: np.zeros((0, 2))}
    poses = {1: (0.0, 0.0, 0.0), 2: (0.0, 0.0, math.pi)}  # looking along +x, then -x
    got = perception_accuracy(truth, perceived, poses, hfov=math.radians(69.4))
    assert got["frames"] == 2  # stamp 3 has no perceived humans message
    assert got["ground_truth_per_frame"] == 1.5 and got["perceived_per_frame"] == 1.0
    assert got["precision"] == 0.5 and got["recall"] == pytest.approx(1 / 3, abs=1e-4)
    assert got["recall_in_view"] == 1.0  # only (2, 0) at stamp 1 is in view
    assert got["error_median_m"] == pytest.approx(0.1)


def test_perception_summary_reads_the_node_counts_from_its_last_status():
    statuses = [{"seconds": {"detect": 0.02, "track": 0.01}, "totals": {"frames": 1}},
                {"seconds": {"detect": 0.04, "track": 0.02}, "totals": {"frames": 2}, "unpaired_images": 1}]
    truth = {1: np.array([[2.0, 0.0]])}
    got = perception_summary(statuses, truth, {1: np.array([[2.0, 0.1]])}, {}, camera_yaw=0.0)
    assert got["node"]["frames"] == 2 and got["node"]["unpaired_images"] == 1 and got["node"]["skipped"] == {}
    assert got["node"]["seconds_per_frame_mean"] == pytest.approx(0.045)
    assert got["accuracy"]["frames"] == 1 and got["accuracy"]["precision"] == 1.0
    empty = perception_summary([], {}, {}, {}, camera_yaw=0.0)["node"]
    assert empty["frames"] == 0 and empty["seconds_per_frame_mean"] is None
