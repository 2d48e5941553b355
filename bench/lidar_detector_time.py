"""Time per scan of the 2D-lidar people detector (issue 35's goal: <= 5 ms per scan on one core).

Scans are the held-out simulated ones of ``crowdnav lidar-detector`` (FoV-env crowds in a room with
clutter, every density); the baseline in the same run is the segmentation and features alone, so
the ratio says what the classifier and the grouping add. Writes
``bench/results/lidar_detector_time.json``:
``.venv/bin/python bench/lidar_detector_time.py [--profile rplidar_a2] [--scans 100] [--rounds 5]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from crowdnav_dsrnn.eval.lidar_detector import TEST_SEEDS, DENSITIES, simulated_scans  # noqa: E402
from perception.lidar_people import classifier_file  # noqa: E402
from perception.lidar_detector import LegClassifier, LidarDetector, segment_features, segment_scan  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="rplidar_a2")
    parser.add_argument("--scans", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    detector = LidarDetector(LegClassifier.load(classifier_file(args.profile)))
    scans = []
    for scan, _, _ in simulated_scans(args.profile, TEST_SEEDS, DENSITIES):
        scans.append(scan)
        if len(scans) >= args.scans:
            break

    def segments_only():
        for scan in scans:
            segment_features(segment_scan(scan), scan)

    def full():
        for scan in scans:
            detector.detect(scan)

    timings = {"segments_and_features": [], "detector": []}
    for _ in range(args.rounds):  # interleaved, medians reported
        for name, fn in (("segments_and_features", segments_only), ("detector", full)):
            t0 = time.process_time()
            fn()
            timings[name].append(1000.0 * (time.process_time() - t0) / len(scans))
    result = {"profile": args.profile, "scans": len(scans), "rounds": args.rounds,
              "beams_per_scan": int(len(scans[0].ranges)),
              "cpu_ms_per_scan_median": {k: float(np.median(v)) for k, v in timings.items()},
              "cpu_ms_per_scan_min": {k: float(np.min(v)) for k, v in timings.items()},
              "machine": platform.processor() or platform.machine(), "threads": os.environ["OMP_NUM_THREADS"]}
    out = Path(__file__).resolve().parent / "results" / "lidar_detector_time.json"
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result["cpu_ms_per_scan_median"]), f"-> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
