"""Simulator throughput: env-steps/s of CrowdSim on ONE core with a random holonomic policy.

Measures the FoV env with 5 humans and the Group env with 20 humans at batch sizes 1, 16 and
256 (``BatchCrowdSim``: compiled step + observation; random actions drawn outside the timed
region are not included), then writes ``bench/results/sim_throughput.json``::

    {"fov5": {"1": steps_per_s, "16": ..., "256": ...}, "group20": {...}, ...}

Anchors (reference code, one core of this machine, REFERENCE.md/DESIGN.md): 2,583 env-steps/s
(FoV, 5 humans) and 129.5 (Group, 20 humans); goals 50x and 100x in batched mode.

Usage: ``python bench/sim_throughput.py [--seconds S] [--out FILE] [--batches 1,16,256]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

import numpy as np  # noqa: E402

from crowdnav_dsrnn.sim.batch import BatchCrowdSim  # noqa: E402
from crowdnav_dsrnn.sim.config import load_sim_config  # noqa: E402
from crowdnav_dsrnn.strict_json import write_json  # noqa: E402

REFERENCE = {"fov5": 2583.0, "group20": 129.5}
ENVS = {"fov5": "fov360", "group20": "group20"}


def measure(experiment: str, batch: int, seconds: float, seed: int = 0) -> dict:
    """Steps/s of ``batch`` environments; finished episodes are reset (counted in the time)."""
    sim = BatchCrowdSim(load_sim_config(experiment), batch)
    rng = np.random.default_rng(seed)
    sim.reset(seeds=list(range(seed, seed + batch)))
    actions = rng.uniform(-1.0, 1.0, size=(256, batch, 2))
    sim.step(actions[0])  # warm-up (compilation is cached, but touch every code path once)
    steps = 0
    env_time = 0.0
    k = 0
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = sim.step(actions[k % 256])
        done = terminated | truncated
        if done.any():
            sim.reset(mask=done)
        env_time += time.perf_counter() - t0
        steps += batch
        k += 1
    return {"steps_per_s": steps / env_time, "steps": steps}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement (s)")
    parser.add_argument("--batches", default="1,16,256", help="comma-separated batch sizes")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "sim_throughput.json")
    args = parser.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",")]
    results: dict = {}
    print(f"{'env':8s} {'batch':>6s} {'env-steps/s':>12s} {'x reference':>12s}")
    for key, experiment in ENVS.items():
        results[key] = {}
        for b in batches:
            r = measure(experiment, b, args.seconds)
            results[key][str(b)] = round(r["steps_per_s"], 1)
            print(f"{key:8s} {b:6d} {r['steps_per_s']:12.0f} {r['steps_per_s'] / REFERENCE[key]:11.1f}x")
    results["reference_steps_per_s"] = REFERENCE
    results["cpu"] = "1 core (sched_setaffinity), NUMBA_NUM_THREADS=1"
    print(f"wrote {write_json(args.out, results, indent=2)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
