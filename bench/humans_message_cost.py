"""Policy node: CPU time per humans message by its size, before and after ``max_humans_bytes``.

Issue 14 measured 10,000 markers costing 0.64 s of rclpy deserialisation per message (policy_node at
95 % CPU, cmd_vel at 1.6 Hz). The node now subscribes to the humans serialized and drops a message
larger than ``max_humans_bytes`` (default 64 KiB, about 280 markers) before deserialising it. For
tracked-humans messages of 5 ... 10,000 markers (``ros_interface.tracked_humans_to_markers``, as
perception_node publishes them) this measures, on ONE core, in CPU time (``time.thread_time``):

- ``callback``: the node's own work: ``before_ms`` = rclpy's deserialisation + the humans callback
  (what the typed subscription did), ``after_ms`` = the serialized callback (size check, then the
  same when within the limit);
- ``through_executor``: a message published (already serialized) and taken by the executor, the
  former typed subscription against the node's serialized one: the executor's CPU time from the
  publish to the callback's end, take included.

Writes ``bench/results/humans_message_cost.json``::

    {"max_humans_bytes": ..., "sizes": {"10000": {"bytes": ..., "callback": {"before_ms": ...,
     "after_ms": ...}, "through_executor": {"before_ms": ..., "after_ms": ...}}, ...}}

Usage: ``python bench/humans_message_cost.py [--repeats N] [--out FILE]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

import numpy as np  # noqa: E402
from crowdnav_dsrnn.strict_json import write_json  # noqa: E402

SIZES = (5, 100, 280, 1000, 10000)


def _median_ms(samples: list[float]) -> float:
    return round(float(np.median(samples)) * 1e3, 4)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20, help="messages per size (at most 5 above 1,000 markers)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "humans_message_cost.json")
    args = parser.parse_args(argv)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    from crowdnav_dsrnn import ros_interface as ri
    from crowdnav_dsrnn.nodes import qos
    from crowdnav_dsrnn.nodes.policy_node import PolicyNode

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=1 + (os.getpid() + 25) % 100)
    node = PolicyNode(context=context, parameter_overrides=[Parameter("model", value="orca"),
                                                            Parameter("lockstep", value=True),
                                                            Parameter("reliable_inputs", value=True)])
    limit = node._params.config.max_humans_bytes
    bench = rclpy.create_node("humans_cost_bench", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(bench)
    humans_input = next(m for m in node._health.inputs if m.topic == "/" + ri.HUMANS)
    typed_count = [0]

    def typed(msg):  # the subscription policy_node had: rclpy deserialises, then the callback
        node._on_humans(msg)
        typed_count[0] += 1

    bench.create_subscription(MarkerArray, "bench/typed_humans", typed, qos.SENSOR_QOS)
    raw_pub = bench.create_publisher(MarkerArray, ri.HUMANS, qos.SENSOR_QOS)
    typed_pub = bench.create_publisher(MarkerArray, "bench/typed_humans", qos.SENSOR_QOS)
    while raw_pub.get_subscription_count() == 0 or typed_pub.get_subscription_count() == 0:
        executor.spin_once(timeout_sec=0.05)

    def through(publisher, data: bytes, arrived) -> float:
        before = arrived()
        cpu = time.thread_time()
        publisher.publish(data)  # serialized already: no serialisation cost in the measurement
        while arrived() == before:
            executor.spin_once(timeout_sec=0.05)
        return time.thread_time() - cpu

    results = {"max_humans_bytes": limit, "cores": 1, "sizes": {}}
    rng = np.random.default_rng(0)
    for n in SIZES:
        repeats = args.repeats if n <= 1000 else min(args.repeats, 5)
        positions = rng.uniform(-10.0, 10.0, size=(n, 2))
        msg = ri.tracked_humans_to_markers(ri.seconds_to_stamp(1.0), "odom", np.arange(n), positions, np.full(n, 0.6))
        data = serialize_message(msg)
        before, after, typed_e2e, raw_e2e = [], [], [], []
        for _ in range(repeats):
            t0 = time.thread_time()
            node._on_humans(deserialize_message(data, MarkerArray))
            t1 = time.thread_time()
            node._on_humans_data(data)
            t2 = time.thread_time()
            before.append(t1 - t0)
            after.append(t2 - t1)
            typed_e2e.append(through(typed_pub, data, lambda: typed_count[0]))
            raw_e2e.append(through(raw_pub, data, lambda: humans_input.count))
        row = {"bytes": len(data), "dropped": len(data) > limit, "messages": repeats,
               "callback": {"before_ms": _median_ms(before), "after_ms": _median_ms(after)},
               "through_executor": {"before_ms": _median_ms(typed_e2e), "after_ms": _median_ms(raw_e2e)}}
        results["sizes"][str(n)] = row
        print(f"{n:6d} markers, {len(data):8d} bytes{' (dropped)' if row['dropped'] else '          '}: callback "
              f"{row['callback']['before_ms']:9.3f} -> {row['callback']['after_ms']:9.3f} ms; through the executor "
              f"{row['through_executor']['before_ms']:9.3f} -> {row['through_executor']['after_ms']:9.3f} ms",
              flush=True)
    executor.shutdown()
    bench.destroy_node()
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    print(f"wrote {write_json(args.out, results, indent=1)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
