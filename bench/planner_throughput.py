"""Planner throughput of the value-network baselines: planner steps/s, batched vs one at a time.

A planner step is one decision for one episode: the observation turned into a joint state
(velocities estimated), the lookahead over the 81 actions (reward from the simulator's kernel,
every candidate through the value network) and the argmax. Batched: ``--batch`` episodes decide
together (one network call for all their candidates); one at a time: the same policy called with
one episode per call, as CrowdNav's planners run; with ``--chunk-rows R`` also the batch planned in
chunks of at most R candidate x human rows (``PlannerConfig.chunk_rows``). All in the same run, on the same observations
(simulator steps are not timed), untrained networks (the cost does not depend on the weights);
alternating rounds, the best of each kept. Planner steps/s x 81 = candidate states valued per second.
Writes ``bench/results/planner_throughput.json``::

    {"fov360": {"cadrl": {"batched": steps_per_s, "single": steps_per_s, "speedup": x}, ...}, ...}

Usage: ``python bench/planner_throughput.py [--seconds S] [--batch B] [--experiments fov360,group20]
[--chunk-rows R] [--out F]``
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

import numpy as np  # noqa: E402
import torch  # noqa: E402

from crowdnav_dsrnn.policies.value_planner import PlannerConfig, ValuePlannerPolicy  # noqa: E402
from crowdnav_dsrnn.rl.value_networks import ValueNetworkConfig, build_value_network  # noqa: E402
from crowdnav_dsrnn.sim.batch import BatchCrowdSim  # noqa: E402
from crowdnav_dsrnn.sim.config import load_sim_config  # noqa: E402
from crowdnav_dsrnn.strict_json import write_json  # noqa: E402

METHODS = {"cadrl": ("cadrl", 1), "om_sarl": ("om_sarl", 1), "rgl_d1": ("rgl", 1), "rgl_d2": ("rgl", 2)}
"""Label -> (network kind, lookahead depth); RGL's tree search has width 2."""


def observations(experiment: str, batch: int, steps: int) -> list[dict]:
    """``steps`` consecutive observations of ``batch`` environments driven by random actions."""
    sim = BatchCrowdSim(load_sim_config(experiment), batch)
    rng = np.random.default_rng(0)
    out = [sim.reset(seeds=range(batch))]
    for _ in range(steps - 1):
        obs, _, terminated, truncated, _ = sim.step(rng.uniform(-0.7, 0.7, size=(batch, 2)))
        done = terminated | truncated
        out.append(sim.reset(mask=done) if done.any() else obs)
    return out


def rate(policy: ValuePlannerPolicy, obs_seq: list[dict], batch: int, single: bool, seconds: float) -> float:
    """Planner steps/s over ``obs_seq`` (cycled) for ``seconds``."""
    policy.reset(batch)
    decisions, elapsed, k = 0, 0.0, 0
    while elapsed < seconds:
        obs = obs_seq[k % len(obs_seq)]
        done = np.full(batch, k % len(obs_seq) == 0)
        t0 = time.perf_counter()
        if single:
            for i in range(batch):
                policy.act({key: v[i:i + 1] for key, v in obs.items()}, done[i:i + 1])
        else:
            policy.act(obs, done)
        elapsed += time.perf_counter() - t0
        decisions += batch
        k += 1
    return decisions / elapsed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement (s)")
    parser.add_argument("--batch", type=int, default=32, help="episodes deciding together (batched)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds per method (best is kept)")
    parser.add_argument("--experiments", default="fov360,group20", help="comma-separated experiments")
    parser.add_argument("--chunk-rows", type=int, default=0,
                        help="also time the batched planner in chunks of this many rows (PlannerConfig.chunk_rows)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "planner_throughput.json")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    results: dict = {}
    chunk_head = f" {'chunked':>8s} {'vs batch':>8s}" if args.chunk_rows else ""
    print(f"{'experiment':10s} {'method':8s} {'batched':>9s} {'single':>8s} {'speedup':>8s}{chunk_head}  (planner steps/s)")
    for experiment in args.experiments.split(","):
        sim_config = load_sim_config(experiment)
        obs_seq = observations(experiment, args.batch, 20)
        results[experiment] = {}
        for label, (kind, depth) in METHODS.items():
            torch.manual_seed(0)
            net = build_value_network(ValueNetworkConfig(kind=kind)).eval()
            policy = ValuePlannerPolicy(net, sim_config, PlannerConfig(depth=depth, width=2))
            chunked = ValuePlannerPolicy(net, sim_config, PlannerConfig(depth=depth, width=2, chunk_rows=args.chunk_rows))
            rate(policy, obs_seq[:2], args.batch, False, 0.2)  # warm-up: compile the lookahead kernel
            # Alternating rounds, best of each: other jobs on a shared core slow all alike.
            share = args.seconds / args.rounds
            rounds = [(rate(policy, obs_seq, args.batch, False, share), rate(policy, obs_seq, args.batch, True, share),
                       rate(chunked, obs_seq, args.batch, False, share) if args.chunk_rows else math.nan)
                      for _ in range(args.rounds)]
            batched, single, in_chunks = (max(r[i] for r in rounds) for i in (0, 1, 2))
            row = {"batched": round(batched, 1), "single": round(single, 1), "speedup": round(batched / single, 1)}
            if args.chunk_rows:
                row.update(chunked=round(in_chunks, 1), chunked_vs_batched=round(in_chunks / batched, 2))
            results[experiment][label] = row
            extra = f" {in_chunks:8.0f} {in_chunks / batched:7.2f}x" if args.chunk_rows else ""
            print(f"{experiment:10s} {label:8s} {batched:9.0f} {single:8.0f} {batched / single:7.1f}x{extra}")
    results["batch"] = args.batch
    results["chunk_rows"] = args.chunk_rows
    results["cpu"] = "1 core (sched_setaffinity), torch 1 thread, NUMBA_NUM_THREADS=1"
    results["seconds_per_method"] = args.seconds
    results["load_1min"] = round(os.getloadavg()[0], 2)
    print(f"wrote {write_json(args.out, results, indent=2)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
