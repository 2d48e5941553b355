"""Perception throughput: frames/s of detect + track + fuse on 640x480 RGB-D frames.

The frames are synthetic-camera renders (``sim_bridge.synthetic_camera``) of five humans
walking 1.5-6 m in front of the robot; each frame runs the full
:class:`~perception.pipeline.PerceptionPipeline` (YOLO, HSV appearance, tracker, depth fusion)
with OpenCV limited to one and to two threads. Two networks at the same input size:

- ``yolov3-tiny`` with its real COCO weights (``python -m perception.fetch_weights``);
- ``yolov3`` (Darknet-53, three heads) with random weights of the real file size
  (248,007,048 bytes): the same compute as the real network, whose weights are not at hand.

Writes ``bench/results/perception_fps.json``: the headline figures at the first input size
(the node's default, 416), then every size measured::

    {"yolov3-tiny": {"1": fps, "2": fps}, "yolov3": {"1": fps, "2": fps},
     "by_input_size": {"416": {"yolov3-tiny": {...}, "yolov3": {...}, "cpu_fps": {...}}, "320": ...},
     "load_average": [...], ...}

``cpu_fps`` is frames per CPU-second of this process: with one thread, what the wall-clock
figure would be on an otherwise idle core (a busy machine lowers the wall-clock figures).
Goals: >= 15 FPS with yolov3-tiny on this 2-core CPU, >= 2 FPS with YOLOv3.

Usage: ``python bench/perception_fps.py [--input-sizes 416,320] [--frames 30] [--out FILE]``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from crowdnav_dsrnn.strict_json import write_json
from perception import darknet
from perception.camera import PlanarPose
from perception.config import PerceptionConfig
from perception.depth_fusion import depth_to_metres
from perception.fetch_weights import fetch
from perception.pipeline import PerceptionPipeline
from sim_bridge.synthetic_camera import SyntheticCamera

GOALS = {"yolov3-tiny": 15.0, "yolov3": 2.0}


def scene_frames(count: int, config: PerceptionConfig) -> tuple[list, SyntheticCamera]:
    """``count`` (rgb, depth_m) frames at 15 Hz of five humans walking across the view."""
    camera = SyntheticCamera(mount=config.mount())
    start = np.array([[1.5, 0.6], [2.5, -0.8], [3.5, 1.2], [4.5, -1.5], [6.0, 0.3]])
    velocity = np.array([[0.0, -0.5], [0.3, 0.6], [-0.4, -0.8], [0.2, 0.9], [-0.5, -0.3]])
    frames = []
    for i in range(count):
        rgb, depth = camera.render(PlanarPose(0.0, 0.0, 0.0), start + velocity * i / 15.0, 0.3)
        frames.append((rgb, depth_to_metres(depth, "16UC1")))
    return frames, camera


def measure(config: PerceptionConfig, frames: list, camera: SyntheticCamera, threads: int) -> tuple[float, float]:
    """(frames per wall second, frames per CPU second) of the whole pipeline."""
    cv2.setNumThreads(threads)
    pipeline = PerceptionPipeline.from_config(config)
    robot = PlanarPose(0.0, 0.0, 0.0)
    pipeline.process(*frames[0], camera.intrinsics, 0.0, robot)  # warm-up: allocations, first-run paths
    wall, cpu = time.perf_counter(), time.process_time()
    for i, (rgb, depth) in enumerate(frames, start=1):
        pipeline.process(rgb, depth, camera.intrinsics, i / 15.0, robot)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return len(frames) / wall, len(frames) / cpu


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--input-sizes", default="416,320",
                        help="network input sizes (width = height, px); the first gives the headline figures")
    parser.add_argument("--frames", type=int, default=30, help="frames timed for yolov3-tiny (YOLOv3: a fifth)")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "perception_fps.json")
    args = parser.parse_args(argv)
    sizes = [int(v) for v in args.input_sizes.split(",")]

    tiny = fetch()
    base = PerceptionConfig(model=str(tiny.cfg), weights=str(tiny.weights), depth_offset=0.3)
    frames, camera = scene_frames(args.frames, base)
    load_before = os.getloadavg()
    by_size: dict = {}
    with tempfile.TemporaryDirectory(prefix="yolov3_synthetic_") as tmp:
        cfg, weights = Path(tmp, "yolov3.cfg"), Path(tmp, "yolov3.weights")
        cfg.write_text(darknet.yolov3_cfg())
        darknet.write_weights(darknet.read_cfg(cfg), weights, np.random.default_rng(0))
        for size in sizes:
            sized = dataclasses.replace(base, input_width=size, input_height=size)
            networks = {"yolov3-tiny": (sized, frames),
                        "yolov3": (dataclasses.replace(sized, model=str(cfg), weights=str(weights)),
                                   frames[:max(3, args.frames // 5)])}
            row: dict = {"cpu_fps": {}}
            for name, (config, timed) in networks.items():
                row[name], row["cpu_fps"][name] = {}, {}
                for threads in (1, 2):
                    fps, cpu_fps = measure(config, timed, camera, threads)
                    row[name][str(threads)] = round(fps, 2)
                    row["cpu_fps"][name][str(threads)] = round(cpu_fps, 2)
                    print(f"{name:12s} {size} px, {threads} thread(s): {fps:6.2f} FPS wall, "
                          f"{cpu_fps:6.2f} frames per CPU-s (goal {GOALS[name]:g} FPS)", flush=True)
            by_size[str(size)] = row
    headline = by_size[str(sizes[0])]
    results = {"yolov3-tiny": headline["yolov3-tiny"], "yolov3": headline["yolov3"], "input_size": sizes[0],
               "by_input_size": by_size, "goals_fps": GOALS,
               "frame": "640x480 RGB + 16UC1 depth, 5 humans, appearance=hsv",
               "load_average": [round(v, 2) for v in (*load_before, *os.getloadavg())],
               "cpu": f"{os.cpu_count()} cores; load_average: 1/5/15-min load before, then after"}
    print(f"wrote {write_json(args.out, results, indent=2)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
