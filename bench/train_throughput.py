"""End-to-end PPO training throughput: env-steps/s of the paper-size DS-RNN on the FoV env.

For each ``--num-envs`` value, a short :func:`crowdnav_dsrnn.rl.ppo.train` run (30-step
rollouts, the paper's 5 epochs x 2 minibatches, no validation) of 1 warm-up update plus
``--updates`` timed ones. The time split comes from train's own instrumentation (the
``time_inference_s``, ``time_env_s``, ``time_update_s`` columns of ``progress.csv``), so this
measures the real training loop, not a copy of it. Writes ``bench/results/train_throughput.json``::

    {"env_steps_per_s": {"12": v, ...},
     "breakdown": {"12": {"rollout_inference_s": s, "env_s": s, "update_s": s}, ...}}

(breakdown: mean seconds per update), and prints a table. Anchors (DESIGN.md "Compute
budget", update only, 2 threads): 12 envs ~400 env-steps/s, 64 envs ~1,300.
The numbers depend on what else runs on the machine: with 2 torch threads on 2 busy cores,
torch's thread barriers can slow every op down severalfold.

Usage: ``python bench/train_throughput.py [--num-envs 12,32,64,128] [--updates 3]
[--experiment fov360] [--kind dsrnn] [--num-minibatches 2] [--threads 2] [--out FILE]``
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
from pathlib import Path

import torch

from crowdnav_dsrnn.rl.networks import NetworkConfig
from crowdnav_dsrnn.rl.ppo import TrainConfig, train
from crowdnav_dsrnn.strict_json import write_json


def measure(num_envs: int, updates: int, experiment: str, kind: str, num_minibatches: int,
            threads: int) -> dict:
    """Env-steps/s over ``updates`` timed updates (after one warm-up) and the mean time split."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg = TrainConfig(
            experiment=experiment, network=NetworkConfig(kind=kind), num_envs=num_envs,
            num_minibatches=num_minibatches, total_steps=(updates + 1) * num_envs * 30, num_steps=30,
            validate_every=0, checkpoint_every=10**9, torch_threads=threads, run_dir=str(Path(tmp) / "run"),
        )
        run_dir = train(cfg, progress=False)
        with open(run_dir / "progress.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))[1:]
    seconds = sum(cfg.batch_size / float(r["env_steps_per_s"]) for r in rows)

    def mean(key: str) -> float:
        return round(sum(float(r[key]) for r in rows) / len(rows), 4)

    return {
        "env_steps_per_s": round(len(rows) * cfg.batch_size / seconds, 1),
        "breakdown": {"rollout_inference_s": mean("time_inference_s"), "env_s": mean("time_env_s"),
                      "update_s": mean("time_update_s")},
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", default="12,32,64,128", help="comma-separated numbers of envs")
    parser.add_argument("--updates", type=int, default=3, help="timed updates per setting (after 1 warm-up)")
    parser.add_argument("--experiment", default="fov360", help="simulator experiment (FoV env, 5 humans)")
    parser.add_argument("--kind", default="dsrnn", choices=("dsrnn", "rnn_attn"))
    parser.add_argument("--num-minibatches", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "train_throughput.json")
    args = parser.parse_args(argv)
    results: dict = {"env_steps_per_s": {}, "breakdown": {}}
    print(f"{'envs':>5s} {'env-steps/s':>12s} {'inference s':>12s} {'env s':>8s} {'update s':>9s}   (per update)")
    for n in (int(v) for v in args.num_envs.split(",")):
        r = measure(n, args.updates, args.experiment, args.kind, args.num_minibatches, args.threads)
        results["env_steps_per_s"][str(n)] = r["env_steps_per_s"]
        results["breakdown"][str(n)] = r["breakdown"]
        b = r["breakdown"]
        print(f"{n:5d} {r['env_steps_per_s']:12.0f} {b['rollout_inference_s']:12.3f} {b['env_s']:8.3f} "
              f"{b['update_s']:9.3f}", flush=True)
    results["settings"] = {
        "experiment": args.experiment, "kind": args.kind, "num_steps": 30, "update_epochs": 5,
        "num_minibatches": args.num_minibatches, "torch_threads": args.threads, "timed_updates": args.updates,
        "torch": torch.__version__,
    }
    print(f"wrote {write_json(args.out, results, indent=2)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
