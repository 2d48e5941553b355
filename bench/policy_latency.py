"""Policy node latency: observation + network time per control step, on ONE core.

Times :meth:`crowdnav_dsrnn.control.controller.PolicyController.step` (human slots -> the shared
observation builder -> the paper-size DS-RNN with its hidden state -> speed limits -> base-frame
command), which is the policy node's work per control step, with 5 and 20 tracked humans, and
writes ``bench/results/policy_latency.json``::

    {"5": {"median_ms": ..., "p99_ms": ..., "wall_median_ms": ..., ...}, "20": {...}}

``median_ms`` / ``p99_ms`` are CPU time of the step (``time.thread_time``): what one dedicated
core needs, without the waits for a CPU that a shared machine adds (this one runs training
beside the benchmark); ``wall_*`` are the wall-clock times measured alongside. ``with_messages_*``
(CPU time) adds what the node does per step besides: converting the humans
MarkerArray and the robot state Odometry and updating the track slots. The network is the
shipped model when present, else an untrained one of the same size (timing does not depend on
the weights). Goal: <= 2 ms at 20 humans.

Usage: ``python bench/policy_latency.py [--steps N] [--out FILE]``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

import numpy as np  # noqa: E402
import torch  # noqa: E402

from crowdnav_dsrnn.control.controller import (  # noqa: E402
    Goal, PolicyController, PolicyNodeConfig,
)
from crowdnav_dsrnn.paths import ModelNotFoundError, resolve_model  # noqa: E402
from crowdnav_dsrnn.rl.rollout import TorchPolicyAdapter  # noqa: E402
from crowdnav_dsrnn.rl.networks import NetworkConfig, build_network, count_parameters  # noqa: E402
from crowdnav_dsrnn.sim.config import load_sim_config  # noqa: E402
from crowdnav_dsrnn.strict_json import write_json  # noqa: E402

GOAL_MS = 2.0


def network():
    """The shipped model's network, or an untrained paper-size DS-RNN; and its description."""
    try:
        from crowdnav_dsrnn.rl.checkpoint import load_policy

        policy, _ = load_policy(resolve_model(PolicyNodeConfig().model))
        return policy, "shipped model"
    except ModelNotFoundError:
        torch.manual_seed(0)
        return build_network(NetworkConfig()).eval(), "untrained paper-size DS-RNN"


def measure(net, num_humans: int, steps: int, warmup: int = 50) -> dict:
    from crowdnav_dsrnn import ros_interface as ri
    from sim_bridge import messages as sm
    from sim_bridge.episodes import SimFrame

    base = load_sim_config("fov360")
    sim_config = dataclasses.replace(base, humans=dataclasses.replace(base.humans, num_humans=num_humans))
    controller = PolicyController(TorchPolicyAdapter(net), sim_config, PolicyNodeConfig())
    controller.set_goal(Goal(0.0, (0.0, 5.0)))
    rng = np.random.default_rng(0)
    # Humans walk circles of 1-3 m around random centres; the robot sways in place.
    centres = rng.uniform(-4.0, 4.0, size=(num_humans, 2))
    radii, phases = rng.uniform(1.0, 3.0, num_humans), rng.uniform(0.0, 2 * np.pi, num_humans)
    dt = sim_config.time_step
    step_times, total_times, wall_times = [], [], []
    for k in range(warmup + steps):
        stamp_ns = int(round((k + 1) * dt * 1e9))
        angle = phases + 0.3 * k * dt
        humans = centres + radii[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
        robot = np.array([0.5 * np.sin(0.2 * k * dt), -5.0])
        frame = SimFrame(stamp_ns, robot.copy(), np.array([0.0, 0.5]), np.pi / 2, 0.0, 0.3, np.array([0.0, 5.0]),
                         np.arange(num_humans), humans.copy(), np.full(num_humans, 0.3), np.ones(num_humans, bool),
                         2 * np.pi)
        markers = sm.humans_to_markers(frame, "odom", only_visible=False)
        odometry = sm.sim_frame_to_camera_odometry(frame)
        odometry.header.frame_id = "odom"
        odometry.twist.twist.linear.x, odometry.twist.twist.linear.y = 0.0, 0.5  # world frame, as published

        t0 = time.thread_time()
        controller.update_humans(ri.markers_to_detections(markers, "odom", stamp_ns / 1e9))
        controller.update_robot(ri.odometry_to_robot_state(odometry, "odom"))
        t1, w1 = time.thread_time(), time.perf_counter()
        command = controller.step(stamp_ns / 1e9)
        ri.command_to_twist(command)
        t2, w2 = time.thread_time(), time.perf_counter()
        assert command.stop_reason is None, command.stop_reason
        if k >= warmup:
            step_times.append(t2 - t1)
            total_times.append(t2 - t0)
            wall_times.append(w2 - w1)
    step_ms, total_ms, wall_ms = (np.array(t) * 1e3 for t in (step_times, total_times, wall_times))
    return {
        "median_ms": round(float(np.median(step_ms)), 4),
        "p99_ms": round(float(np.percentile(step_ms, 99)), 4),
        "wall_median_ms": round(float(np.median(wall_ms)), 4),
        "wall_p99_ms": round(float(np.percentile(wall_ms, 99)), 4),
        "with_messages_median_ms": round(float(np.median(total_ms)), 4),
        "with_messages_p99_ms": round(float(np.percentile(total_ms, 99)), 4),
        "steps": steps,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="measured control steps per size")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "policy_latency.json")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    net, what = network()
    print(f"{what}, {count_parameters(net):,} parameters, torch {torch.__version__}, 1 thread, 1 core")
    results = {}
    with torch.inference_mode():
        for n in (5, 20):
            results[str(n)] = measure(net, n, args.steps)
            r = results[str(n)]
            print(f"{n:3d} humans: observation + network {r['median_ms']:.3f} ms median, {r['p99_ms']:.3f} ms p99 "
                  f"(CPU; wall {r['wall_median_ms']:.3f} / {r['wall_p99_ms']:.3f} ms); with message conversion and "
                  f"tracking {r['with_messages_median_ms']:.3f} ms median")
    print(f"wrote {write_json(args.out, results, indent=1)}")
    ok = results["20"]["median_ms"] <= GOAL_MS
    print(f"goal <= {GOAL_MS} ms at 20 humans: {'met' if ok else 'NOT met'} (median CPU time)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
