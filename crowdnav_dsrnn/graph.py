"""The whole ROS graph on the simulator: crowdsim_node, localization_node and policy_node as three
processes over DDS on loopback, in an isolated ROS domain.

:func:`run_graph` writes one params file for the three nodes (the defaults of ``config/*.yaml``
with the run's settings: lockstep at real-time factor 0, sim time, the simulator's world frame
as the navigation frame, perception bypassed by remapping the policy's ``crowdnav/humans`` to
``crowdsim/humans``), starts the nodes with ``python -m`` (no ``ros2 launch`` on PyPI), collects
one outcome per episode from ``crowdsim/episode`` with a monitor node of its own, stops the
processes (SIGINT, then SIGKILL after a grace period) and returns the evaluation summary of
:mod:`crowdnav_dsrnn.eval.evaluate` (``episodes``, ``success_rate``, ``collision_rate``,
``timeout_rate``, ``nav_time_s``, ... and the per-episode ``records``).

In lockstep the graph plays exactly the episodes :func:`crowdnav_dsrnn.rl.rollout.run_episodes`
plays with the same policy and seeds; :func:`simulator_summary` runs those for comparison.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable

import yaml

from crowdnav_dsrnn.control.controller import BASELINE_NAMES, DEFAULT_MODEL, resolve_model

NODES = {
    "localization_node": "crowdnav_dsrnn.nodes.localization_node",
    "policy_node": "crowdnav_dsrnn.nodes.policy_node",
    "crowdsim_node": "sim_bridge.crowdsim_node",
}
STOP_GRACE_S = 10.0


class GraphError(RuntimeError):
    """A node process died, or the run did not finish in time; the message has the logs' tails."""


def default_domain_id() -> int:
    """A ROS domain in 1..100 that differs from the one a pytest run of this process uses."""
    return 1 + (os.getpid() + 50) % 100


def _model_experiment(model: str) -> tuple[str, dict[str, Any] | None, str]:
    """(the policy parameter, the training experiment as a dict or None for a baseline, its name)."""
    if model in BASELINE_NAMES:
        return model, None, "fov360"
    from crowdnav_dsrnn.rl.checkpoint import load_checkpoint

    path = resolve_model(model).resolve()
    payload = load_checkpoint(path)
    name = Path(str((payload.get("config") or {}).get("experiment") or "model")).stem
    return str(path), payload["sim_config"], name


def _node_parameters(name: str) -> dict[str, Any]:
    from crowdnav_dsrnn.paths import config_dir

    path = config_dir() / f"{name}.yaml"
    with open(path, encoding="utf-8") as fh:
        return dict((yaml.safe_load(fh) or {}).get(name, {}).get("ros__parameters", {}))


def write_params(path: Path, *, model: str, experiment: str, first_case: int, episodes: int,
                 real_time_factor: float, gif_path: str | None,
                 overrides: dict[str, dict[str, Any]] | None = None) -> Path:
    """The params file of the three nodes for one run (see the module docstring)."""
    params = {name: _node_parameters(name) for name in NODES}
    params["policy_node"].update(model=model, lockstep=True, use_sim_time=True)
    if model in BASELINE_NAMES:
        params["policy_node"]["experiment"] = experiment
    # The simulated T265's odometry frame is the world frame: keep it as the navigation frame.
    params["localization_node"].update(zero_on_start=False, use_sim_time=True)
    params["crowdsim_node"].update(experiment=experiment, first_case=first_case, num_episodes=episodes,
                                   real_time_factor=float(real_time_factor), lockstep=True,
                                   gif_path=gif_path or "", gif_episode=0)
    for name, values in (overrides or {}).items():
        params[name].update(values)
    path.write_text(yaml.safe_dump({name: {"ros__parameters": p} for name, p in params.items()}, sort_keys=False))
    return path


@contextmanager
def _monitor(domain_id: int):
    """A node in its own context on ``domain_id`` that records episode outcomes and the policy's status."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from crowdnav_dsrnn import ros_interface as ri

    context = rclpy.Context()
    saved = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        rclpy.init(context=context, domain_id=domain_id)
    finally:
        if saved is None:
            os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE")
        else:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = saved
    node = rclpy.create_node("graph_monitor", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    seen: dict[str, list] = {"outcomes": [], "status": []}
    node.create_subscription(String, ri.SIM_EPISODE, lambda m: seen["outcomes"].append(json.loads(m.data)),
                             ri.EPISODE_QOS)
    node.create_subscription(String, ri.GOAL_STATUS, lambda m: seen["status"].append(json.loads(m.data)),
                             ri.LATCHED_QOS)
    try:
        yield node, executor, seen
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _tail(path: Path, lines: int = 25) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


class _Processes:
    """The node processes of one run, with their logs."""

    def __init__(self, params: Path, log_dir: Path, env: dict[str, str]):
        self.params, self.log_dir, self.env = params, log_dir, env
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *remaps: str) -> None:
        command = [sys.executable, "-m", NODES[name], "--ros-args", "--params-file", str(self.params)]
        for remap in remaps:
            command += ["-r", remap]
        log = open(self.log_dir / f"{name}.log", "wb")
        self.procs[name] = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=self.env)
        log.close()

    def check_alive(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                raise GraphError(f"{name} exited with code {proc.returncode}:\n{_tail(self.log_dir / f'{name}.log')}")

    def logs(self) -> str:
        return "\n".join(f"--- {name}:\n{_tail(self.log_dir / f'{name}.log')}" for name in self.procs)

    def stop(self) -> None:
        """SIGINT to every node (their main() shuts down cleanly), SIGKILL after a grace period."""
        for name in ("crowdsim_node", "policy_node", "localization_node"):
            proc = self.procs.get(name)
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + STOP_GRACE_S
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def run_graph(model: str = DEFAULT_MODEL, *, experiment: str | None = None, episodes: int = 20, first_case: int = 0,
              gif_path: str | os.PathLike | None = None, domain_id: int | None = None,
              real_time_factor: float = 0.0, timeout: float = 900.0, log_dir: str | os.PathLike | None = None,
              overrides: dict[str, dict[str, Any]] | None = None,
              on_outcome: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Play test cases ``first_case .. first_case + episodes - 1`` through the three-process graph.

    Parameters
    ----------
    model : a checkpoint (as the policy node's ``model`` parameter) or ``orca`` / ``sf``.
    experiment : what the simulator plays (name or YAML); default: the model's training
        experiment, or fov360 for a baseline.
    gif_path : write a GIF of the first episode here.
    domain_id : ROS domain of the run (default :func:`default_domain_id`).
    real_time_factor : the crowdsim node's pacing (0 = as fast as the policy answers).
    timeout : wall seconds for the whole run.
    log_dir : keep the nodes' logs (and the params file) here; default a temporary directory.
    overrides : extra parameters per node name, e.g. ``{"policy_node": {"max_linear_accel": 1.0}}``.
    on_outcome : called with each episode's record as it arrives.

    Raises
    ------
    GraphError
        A node died or the run took longer than ``timeout`` (with the logs' tails).
    """
    from crowdnav_dsrnn.eval.evaluate import case_seeds, summarize

    case_seeds(first_case, episodes)  # validates the range
    policy_param, trained, label = _model_experiment(str(model))
    label = Path(experiment).stem if experiment else label
    with tempfile.TemporaryDirectory(prefix="crowdnav_graph_") as tmp:
        logs = Path(log_dir) if log_dir is not None else Path(tmp)
        logs.mkdir(parents=True, exist_ok=True)
        if experiment is None and trained is not None:
            experiment = str(logs / "experiment.yaml")
            Path(experiment).write_text(yaml.safe_dump(trained, sort_keys=False))
        experiment = experiment or "fov360"
        params = write_params(logs / "params.yaml", model=policy_param, experiment=experiment,
                              first_case=first_case, episodes=episodes, real_time_factor=real_time_factor,
                              gif_path=str(Path(gif_path).resolve()) if gif_path else None, overrides=overrides)
        domain = default_domain_id() if domain_id is None else int(domain_id)
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   PYTHONUNBUFFERED="1")
        processes = _Processes(params, logs, env)
        t0 = time.monotonic()
        try:
            with _monitor(domain) as (node, executor, seen):
                processes.start("localization_node")
                processes.start("policy_node", "crowdnav/humans:=crowdsim/humans")
                # The simulator starts once the policy is up (it has loaded its model and published
                # its status) and the localization node offers the robot state.
                from crowdnav_dsrnn import ros_interface as ri

                while not (seen["status"] and node.count_publishers("/" + ri.ROBOT_STATE) > 0):
                    _spin(executor, processes, t0, timeout)
                processes.start("crowdsim_node")
                reported = 0
                while len(seen["outcomes"]) < episodes:
                    _spin(executor, processes, t0, timeout)
                    while on_outcome is not None and reported < len(seen["outcomes"]):
                        on_outcome(seen["outcomes"][reported])
                        reported += 1
                records = sorted(seen["outcomes"], key=lambda r: r["episode"])
        finally:
            processes.stop()
        wall = time.monotonic() - t0
    summary = {
        "method": Path(str(model)).stem,
        "experiment": label,
        "runner": "ros_graph",
        "episodes": episodes,
        "first_case": first_case,
        **summarize(records),
        "wall_time_s": round(wall, 2),
        "records": records,
    }
    if gif_path:
        summary["gif"] = records[0].get("gif")
    return summary


def _spin(executor, processes: _Processes, t0: float, timeout: float) -> None:
    executor.spin_once(timeout_sec=0.2)
    processes.check_alive()
    if time.monotonic() - t0 > timeout:
        raise GraphError(f"the graph did not finish within {timeout:.0f} s\n{processes.logs()}")


def simulator_summary(model: str, *, experiment: str | None = None, episodes: int = 20,
                      first_case: int = 0) -> dict[str, Any]:
    """The same test cases in the batched simulator (``run_episodes``), for comparison."""
    from crowdnav_dsrnn.eval.evaluate import evaluate
    from crowdnav_dsrnn.sim.config import load_sim_config

    _, _, label = _model_experiment(model)
    if model in BASELINE_NAMES:
        from crowdnav_dsrnn.policies import make_baseline

        sim_config = load_sim_config(experiment or label)
        policy = make_baseline(model, sim_config)
    else:
        from crowdnav_dsrnn.rl.checkpoint import load_policy

        policy, meta = load_policy(resolve_model(model))
        sim_config = load_sim_config(experiment) if experiment else meta["sim_config"]
    summary = evaluate(policy, sim_config, method=Path(model).stem, experiment=Path(experiment).stem if experiment
                       else label, episodes=episodes, first_case=first_case, num_envs=1, progress=False)
    summary["runner"] = "simulator"
    summary.pop("sim_config", None)
    return summary


def format_record(record: dict[str, Any]) -> str:
    """One line of the outcome table."""
    time_s = record.get("time")
    return f"{record['case']:6d} {record['seed']:6d} {record['outcome']:>10s} {time_s:9.2f} {record['steps']:6d}"


TABLE_HEADER = f"{'case':>6s} {'seed':>6s} {'outcome':>10s} {'time (s)':>9s} {'steps':>6s}"


def add_graph_arguments(parser) -> None:
    """Arguments of ``crowdnav graph``."""
    parser.add_argument("--model", default=DEFAULT_MODEL,
                        help=f"checkpoint (default models/{DEFAULT_MODEL}) or a baseline: orca, sf")
    parser.add_argument("--experiment", help="what the simulator plays (default: the model's training experiment)")
    parser.add_argument("--episodes", type=int, default=20, help="number of test cases (default 20)")
    parser.add_argument("--first-case", type=int, default=0, help="first test case K (seed 1000 + K)")
    parser.add_argument("--gif", type=Path, help="write a GIF of the first episode here")
    parser.add_argument("--out", type=Path, help="write the summary JSON here")
    parser.add_argument("--compare", action="store_true",
                        help="also run the same cases in the batched simulator and print both")
    parser.add_argument("--domain-id", type=int, help="ROS domain of the run (default: derived from the pid)")
    parser.add_argument("--real-time-factor", type=float, default=0.0,
                        help="crowdsim pacing, 1.0 = wall clock (default 0: as fast as the policy answers)")
    parser.add_argument("--log-dir", type=Path, help="keep the nodes' logs here")
    parser.add_argument("--timeout", type=float, default=900.0, help="wall seconds for the whole run")


def main_graph(args) -> int:
    """``crowdnav graph``: run the three-node graph, print the outcome table, write the summary."""
    from crowdnav_dsrnn.eval.evaluate import format_summary, write_summary

    print(f"ROS graph: crowdsim_node + localization_node + policy_node ({args.model}), {args.episodes} test cases")
    print(TABLE_HEADER)
    try:
        summary = run_graph(args.model, experiment=args.experiment, episodes=args.episodes,
                            first_case=args.first_case, gif_path=args.gif, domain_id=args.domain_id,
                            real_time_factor=args.real_time_factor, timeout=args.timeout, log_dir=args.log_dir,
                            on_outcome=lambda r: print(format_record(r), flush=True))
    except (GraphError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(format_summary(summary) + f"  ({summary['wall_time_s']:.0f} s)")
    if args.compare:
        reference = simulator_summary(args.model, experiment=args.experiment, episodes=args.episodes,
                                      first_case=args.first_case)
        print(format_summary(reference) + "  (batched simulator)")
        summary["simulator"] = {k: v for k, v in reference.items() if k != "records"}
    if summary.get("gif"):
        print(f"wrote {summary['gif']}")
    if args.out:
        print(f"wrote {write_summary(summary, args.out)}")
    return 0
