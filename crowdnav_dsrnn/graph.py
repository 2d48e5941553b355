"""``crowdnav graph``: the whole ROS graph on the simulator, crowdsim_node, localization_node and
policy_node (and with ``perception``, perception_node) as processes over DDS on loopback, in an
isolated ROS domain.

:func:`run_graph` writes the nodes' params file and starts them
(:mod:`crowdnav_dsrnn.graph_processes`: lockstep at real-time factor 0, sim time, the simulator's
world frame as the navigation frame), collects one outcome per episode from ``crowdsim/episode``
with a monitor node of its own (:mod:`crowdnav_dsrnn.graph_monitor`), stops the processes and
returns the evaluation summary of :mod:`crowdnav_dsrnn.eval.evaluate` (``episodes``,
``success_rate``, ``collision_rate``, ``timeout_rate``, ``nav_time_s``, ... and the per-episode
``records``).

Where the policy's humans come from:

- ground truth (default): the policy's ``crowdnav/humans`` is remapped to ``crowdsim/humans``.
  In lockstep the graph then plays exactly the episodes
  :func:`crowdnav_dsrnn.rl.rollout.run_episodes` plays with the same policy and seeds;
  :func:`simulator_summary` runs those for comparison.
- perception: crowdsim_node publishes its synthetic RGB-D camera (``camera: true``),
  perception_node detects and tracks the humans in it (``depth_offset`` 0.3 for the renders'
  0.3 m cylinders, the camera mount of the simulator, the robot pose from the localization
  node) and publishes ``crowdnav/humans``, stamped with the image's stamp, which the policy
  reads. Lockstep still holds: perception waits for the localization pose of its frame's stamp,
  the policy for perception's humans of its state's stamp. Ground truth stays on
  ``crowdsim/humans``: the monitor records both and the summary gets ``perception`` (the node's
  frame counts and the accuracy, :mod:`crowdnav_dsrnn.eval.perception_metric`). The nodes get a
  Fast DDS profile with a shared-memory segment large enough for the images
  (:func:`crowdnav_dsrnn.graph_processes.write_fastdds_profile`).
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable

import yaml

from crowdnav_dsrnn import launch_spec
from crowdnav_dsrnn import ros_interface as ri
from crowdnav_dsrnn.graph_monitor import monitor
from crowdnav_dsrnn.graph_processes import (FASTDDS_PROFILES_ENV, GraphError, NodeProcesses, default_domain_id,
                                            write_fastdds_profile, write_params)
from crowdnav_dsrnn.methods import check_model_fits, load_method, method_source, with_model_convention
from crowdnav_dsrnn.paths import DEFAULT_MODEL, experiment_stem
from crowdnav_dsrnn.sim.config import SimConfig, from_dict, load_sim_config, to_dict, with_fidelity, with_humans

DRAIN_S = 3.0
"""Wall seconds the monitor waits at most, once the perception node has reported its frames, for
its own copies of the last messages still on their way."""


def run_graph(model: str = DEFAULT_MODEL, *, experiment: str | None = None, episodes: int = 20, first_case: int = 0,
              gif_path: str | os.PathLike | None = None, domain_id: int | None = None,
              real_time_factor: float = 0.0, timeout: float = 900.0, log_dir: str | os.PathLike | None = None,
              overrides: dict[str, dict[str, Any]] | None = None, perception: bool = False,
              on_outcome: Callable[[dict[str, Any]], None] | None = None, realtime: bool = False,
              record: str | os.PathLike | None = None, fidelity: str | None = None,
              humans: str | None = None, lidar: bool = False) -> dict[str, Any]:
    """Play test cases ``first_case .. first_case + episodes - 1`` through the graph.

    Parameters
    ----------
    model : a checkpoint (as the policy node's ``model`` parameter) or ``orca`` / ``sf``.
    experiment : what the simulator plays (name or YAML); default: the model's training
        experiment, or fov360 for a baseline.
    fidelity : the reference-code switches the simulator (and a baseline) plays with, replacing
        the experiment's (:func:`~crowdnav_dsrnn.sim.config.with_fidelity`); a model keeps its
        heading rule (:func:`~crowdnav_dsrnn.methods.with_model_convention`). None: the
        experiment's.
    humans : what the simulator's humans know of the robot (invisible, visible, attentive;
        :func:`~crowdnav_dsrnn.sim.config.with_humans`); None: the experiment's.
    gif_path : write a GIF of the first episode here.
    domain_id : ROS domain of the run (default
        :func:`~crowdnav_dsrnn.graph_processes.default_domain_id`).
    real_time_factor : the crowdsim node's pacing (0 = as fast as the policy answers).
    timeout : wall seconds for the whole run.
    log_dir : keep the nodes' logs (and the params file) here; default a temporary directory.
    overrides : extra parameters per node name, e.g. ``{"policy_node": {"max_linear_accel": 1.0}}``.
    perception : the policy gets its humans from perception_node on the simulator's synthetic
        camera instead of the ground truth (see the module docstring).
    lidar : the policy gets its humans from lidar_people_node on the simulator's lidar (with
        ``perception``, both sensors fused there; see the module docstring).
    realtime : no lockstep: the simulator runs on wall time, the nodes at their own rates
        (:func:`~crowdnav_dsrnn.graph_processes.write_params`).
    on_outcome : called with each episode's record as it arrives.
    record : record every topic the nodes publish (launch_spec.published_topics), /clock
        included, into this MCAP file (:mod:`crowdnav_dsrnn.bags`; ``crowdnav replay`` plays it);
        the summary gets ``bag`` (its path and the messages per topic).

    Raises
    ------
    GraphError
        A node died or the run took longer than ``timeout`` (with the logs' tails).
    """
    from crowdnav_dsrnn.eval.evaluate import summarize
    from crowdnav_dsrnn.eval.perception_metric import perception_summary
    from perception.camera import D435_HFOV_DEG
    from crowdnav_dsrnn.seeds import case_seeds

    case_seeds(first_case, episodes)  # validates the range
    source = method_source(str(model))
    policy_param, trained = source.spec, source.sim_config
    if experiment and trained is not None:
        # The policy node drives what the simulator plays: the model must fit it (one-line error).
        check_model_fits(source.spec, from_dict(SimConfig, trained), load_sim_config(experiment))
    label = experiment_stem(experiment) if experiment else source.experiment
    if record is not None:
        # The simulator waits for the recorder (RECORD_START_TOPIC): a state published before the
        # recorder has matched its publisher would be missing from the bag, and the wait for the
        # bag's last messages below would never end.
        overrides = dict(overrides or {})
        overrides["crowdsim_node"] = {**overrides.get("crowdsim_node", {}), "start_topic": RECORD_START_TOPIC}
    with tempfile.TemporaryDirectory(prefix="crowdnav_graph_") as tmp:
        logs = Path(log_dir) if log_dir is not None else Path(tmp)
        logs.mkdir(parents=True, exist_ok=True)
        if fidelity is not None or humans is not None:
            # Both nodes read the experiment from one file: write it resolved, switches included.
            resolved = graph_experiment(trained, experiment, fidelity, humans)
            experiment = str(logs / "experiment.yaml")
            Path(experiment).write_text(yaml.safe_dump(to_dict(resolved), sort_keys=False))
        elif experiment is None and trained is not None:
            experiment = str(logs / "experiment.yaml")
            Path(experiment).write_text(yaml.safe_dump(trained, sort_keys=False))
        experiment = experiment or "fov360"
        awareness = load_sim_config(experiment).humans.awareness
        params = write_params(logs / "params.yaml", model=policy_param, experiment=experiment,
                              first_case=first_case, episodes=episodes, real_time_factor=real_time_factor,
                              gif_path=str(Path(gif_path).resolve()) if gif_path else None, perception=perception,
                              overrides=overrides, realtime=realtime, lidar=lidar)
        sim_params = yaml.safe_load(params.read_text())["crowdsim_node"]["ros__parameters"]
        camera_yaw = float(sim_params["camera_rpy"][2])
        domain = default_domain_id() if domain_id is None else int(domain_id)
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   PYTHONUNBUFFERED="1")
        if perception and FASTDDS_PROFILES_ENV not in env:
            env[FASTDDS_PROFILES_ENV] = str(write_fastdds_profile(logs / "fastdds_profile.xml"))
        processes = NodeProcesses(params, logs, env)
        t0 = time.monotonic()
        try:
            sensed = perception or lidar
            status_topic = ri.LIDAR_STATUS if lidar else ri.PERCEPTION_STATUS
            with monitor(domain, sensed, status_topic) as (node, executor, seen), \
                    _recording(record, node, perception, lidar) as bag:
                # The launch files' node list (launch/sim.launch.py): the simulator starts last.
                specs = {spec.name: spec for spec in launch_spec.sim_graph(perception, lidar)}
                for name in ("localization_node", "perception_node", "lidar_people_node", "policy_node"):
                    if name in specs:
                        processes.start(specs[name])
                # The simulator starts once the policy is up (it has loaded its model and published
                # its status), the localization node offers the robot state and perception (its
                # network loaded) offers the humans.
                while not (seen.status and node.count_publishers("/" + ri.ROBOT_STATE) > 0
                           and (not sensed or node.count_publishers("/" + ri.HUMANS) > 0)):
                    _spin(executor, processes, t0, timeout)
                processes.start(specs["crowdsim_node"])
                if bag is not None:
                    recorded = ["/" + t.lstrip("/") for t in (ri.CLOCK, ri.GOAL, ri.CAMERA_ODOM, ri.SIM_HUMANS,
                                                              ri.SIM_SCENE, ri.SIM_EPISODE, ri.ROBOT_STATE, ri.CMD_VEL)]
                    while not bag.connected(recorded):
                        _spin(executor, processes, t0, timeout)
                    from std_msgs.msg import String

                    from crowdnav_dsrnn.nodes import qos

                    node.create_publisher(String, RECORD_START_TOPIC, qos.LATCHED_QOS).publish(String(data="start"))
                reported = 0
                while len(seen.outcomes) < episodes:
                    _spin(executor, processes, t0, timeout)
                    while on_outcome is not None and reported < len(seen.outcomes):
                        on_outcome(seen.outcomes[reported])
                        reported += 1
                records = sorted(seen.outcomes, key=lambda r: r["episode"])
                if bag is not None:
                    # Topics are not ordered between each other: the recorder may still be due the
                    # last messages. Wait for every outcome, each published state (one per step)
                    # with its robot state, and in lockstep each state's command.
                    states = sum(r["steps"] for r in records)
                    due = {ri.SIM_EPISODE: episodes, ri.CAMERA_ODOM: states, ri.SIM_HUMANS: states,
                           ri.SIM_SCENE: states, ri.ROBOT_STATE: states}
                    if not realtime:
                        due[ri.CMD_VEL] = states - sum(r.get("answer_timeouts", 0) for r in records)
                    try:
                        while any(bag.counts.get("/" + topic, 0) < n for topic, n in due.items()):
                            _spin(executor, processes, t0, timeout)
                    except GraphError as exc:
                        short = ", ".join(f"{topic} {bag.counts.get('/' + topic, 0)} of {n}"
                                          for topic, n in due.items() if bag.counts.get("/" + topic, 0) < n)
                        raise GraphError(f"the recorder is still due messages ({short}): {exc}") from None
                if perception or lidar:
                    # The last frame's humans and status can come in after the last outcome (other
                    # topics). In lockstep every answered state (one per step; the terminal state is
                    # not published) had its frame processed: wait for the node to report them all.
                    # Then give the monitor's own copies a moment (it may have missed some while it
                    # connected, and in real time frames are dropped by design).
                    states = sum(r["steps"] for r in records)
                    answered = states - sum(r.get("answer_timeouts", 0) for r in records)
                    while not realtime and not lidar and seen.perception_frames() < answered:
                        _spin(executor, processes, t0, timeout)
                    deadline = time.monotonic() + DRAIN_S
                    while time.monotonic() < deadline and not seen.perception_complete(states):
                        _spin(executor, processes, t0, timeout)
        finally:
            processes.stop()
        wall = time.monotonic() - t0
    summary = {
        "method": Path(str(model)).stem,
        "experiment": label,
        "runner": "ros_graph",
        "humans": ("lidar+camera" if perception else "lidar") if lidar else "perception" if perception else "ground_truth",
        "mode": "realtime" if realtime else "lockstep",
        "human_awareness": awareness,
        **({"policy_phase": float(sim_params.get("policy_phase", 0.5))} if realtime else {}),
        "episodes": episodes,
        "first_case": first_case,
        **summarize(records),
        "wall_time_s": round(wall, 2),
    }
    if perception or lidar:
        summary["perception"] = perception_summary(seen.perception_status, seen.ground_truth, seen.perceived,
                                                   seen.poses, camera_yaw, hfov=2.0 * math.pi if lidar else
                                                   math.radians(D435_HFOV_DEG))
    if bag is not None:
        summary["bag"] = {"path": str(record), "messages": dict(sorted(bag.counts.items()))}
    summary["records"] = records
    if gif_path:
        summary["gif"] = records[0].get("gif")
    return summary


RECORD_START_TOPIC = "crowdnav_graph/start"
"""Where a recording graph tells the simulator to start (crowdsim_node's ``start_topic``)."""


@contextmanager
def _recording(path: str | os.PathLike | None, node, perception: bool, lidar: bool = False):
    """A recorder of the graph's topics on ``node`` into the bag ``path`` (None: no recording)."""
    if path is None:
        yield None
        return
    from crowdnav_dsrnn.bags import BagWriter
    from crowdnav_dsrnn.nodes.bag import graph_recorder

    with BagWriter(path) as writer:
        recorder = graph_recorder(node, writer, launch_spec.published_topics(launch_spec.sim_graph(perception, lidar)))
        try:
            yield recorder
        finally:
            recorder.destroy()


def _spin(executor, processes: NodeProcesses, t0: float, timeout: float) -> None:
    executor.spin_once(timeout_sec=0.2)
    processes.check_alive()
    if time.monotonic() - t0 > timeout:
        raise GraphError(f"the graph did not finish within {timeout:.0f} s\n{processes.logs()}")


def graph_experiment(trained: dict[str, Any] | None, experiment: str | None, fidelity: str | None,
                     humans: str | None = None) -> SimConfig:
    """The experiment the graph's nodes play with the switches ``fidelity`` and the humans'
    awareness ``humans`` (None: the experiment's): ``experiment`` (a name or YAML path), else the
    model's training experiment ``trained`` (as its checkpoint stores it; None for a baseline:
    fov360), and for a model its own heading rule."""
    base = (load_sim_config(experiment) if experiment else
            from_dict(SimConfig, trained) if trained is not None else load_sim_config("fov360"))
    resolved = with_humans(with_fidelity(base, fidelity), humans)
    return resolved if trained is None else with_model_convention(from_dict(SimConfig, trained), resolved)


def simulator_summary(model: str, *, experiment: str | None = None, episodes: int = 20,
                      first_case: int = 0, fidelity: str | None = None, humans: str | None = None) -> dict[str, Any]:
    """The same test cases in the batched simulator (``run_episodes``), for comparison."""
    from crowdnav_dsrnn.eval.evaluate import evaluate

    method = load_method(model, experiment, fidelity=fidelity, humans=humans)
    summary = evaluate(method.policy, method.sim_config, method=Path(model).stem, experiment=method.experiment,
                       episodes=episodes, first_case=first_case, num_envs=1, progress=False)
    summary["runner"] = "simulator"
    summary.pop("sim_config", None)
    return summary


def closed_loop_summary(*, model: str, experiment: str, episodes: int, first_case: int,
                        progress: bool = True, humans: str | None = None, lidar: bool = False) -> dict[str, Any]:
    """The deployment table's closed loop (``crowdnav deploy``): ``model`` through the real-time
    graph with perception_node on the synthetic camera (``lidar``: lidar_people_node on the
    simulated lidar instead), one outcome line per case."""
    return run_graph(model, experiment=experiment, episodes=episodes, first_case=first_case, perception=not lidar,
                     lidar=lidar, realtime=True, timeout=max(900.0, 120.0 * episodes), humans=humans,
                     on_outcome=(lambda r: print(format_record(r), flush=True)) if progress else None)


def format_record(record: dict[str, Any]) -> str:
    """One line of the outcome table."""
    time_s = record.get("time")
    return f"{record['case']:6d} {record['seed']:6d} {record['outcome']:>10s} {time_s:9.2f} {record['steps']:6d}"


def format_perception(perception: dict[str, Any]) -> str:
    """One line on the perceived humans against the ground truth."""
    node, acc = perception["node"], perception["accuracy"]

    def number(value, scale: float = 1.0, unit: str = "", digits: int = 0) -> str:
        return "n/a" if value is None else f"{scale * value:.{digits}f}{unit}"

    return (f"perception: {node['frames']} frames ({number(node['seconds_per_frame_mean'], 1000, ' ms')} each), "
            f"{number(acc['perceived_per_frame'], digits=2)} humans per frame "
            f"(ground truth {number(acc['ground_truth_per_frame'], digits=2)}), "
            f"precision {number(acc['precision'], 100, '%')}, recall {number(acc['recall'], 100, '%')} "
            f"(in the sensors' view {number(acc['recall_in_view'], 100, '%')}), "
            f"median error {number(acc['error_median_m'], unit=' m', digits=2)}")


TABLE_HEADER = f"{'case':>6s} {'seed':>6s} {'outcome':>10s} {'time (s)':>9s} {'steps':>6s}"


def add_graph_arguments(parser) -> None:
    """Arguments of ``crowdnav graph``."""
    from crowdnav_dsrnn.argtypes import finite_float, nonnegative_int, positive_int
    from crowdnav_dsrnn.eval.evaluate import FIDELITY_HELP, HUMANS_HELP
    from crowdnav_dsrnn.sim.config import HUMAN_AWARENESS

    parser.add_argument("--model", default=DEFAULT_MODEL,
                        help=f"checkpoint (default models/{DEFAULT_MODEL}) or a baseline: orca, sf")
    parser.add_argument("--experiment", help="what the simulator plays (default: the model's training experiment)")
    parser.add_argument("--fidelity", help=FIDELITY_HELP)
    parser.add_argument("--humans", choices=HUMAN_AWARENESS, help=HUMANS_HELP)
    parser.add_argument("--episodes", type=positive_int, default=20, help="number of test cases (default 20)")
    parser.add_argument("--first-case", type=nonnegative_int, default=0, help="first test case K (seed 1000 + K)")
    parser.add_argument("--gif", type=Path, help="write a GIF of the first episode here")
    parser.add_argument("--out", type=Path, help="write the summary JSON here")
    parser.add_argument("--perception", action="store_true",
                        help="humans from perception_node on the simulator's synthetic RGB-D camera instead of "
                             "the ground truth")
    parser.add_argument("--lidar", action="store_true",
                        help="humans from lidar_people_node on the simulator's 2D lidar (RPLIDAR A2); with "
                             "--perception, the lidar's and the camera's people fused in lidar_people_node")
    parser.add_argument("--compare", action="store_true",
                        help="also run the same cases in the batched simulator and print both")
    parser.add_argument("--domain-id", type=int, help="ROS domain of the run (default: derived from the pid)")
    parser.add_argument("--real-time-factor", type=finite_float, default=0.0,
                        help="crowdsim pacing, 1.0 = wall clock (default 0: as fast as the policy answers; "
                             "1.0 with --realtime)")
    parser.add_argument("--realtime", action="store_true",
                        help="no lockstep: the simulator on wall time, policy and perception at their own rates")
    parser.add_argument("--log-dir", type=Path, help="keep the nodes' logs here")
    parser.add_argument("--record", type=Path, metavar="BAG.mcap",
                        help="record every topic the nodes publish, /clock included, into this MCAP file "
                             "(crowdnav replay plays it)")
    parser.add_argument("--policy-phase", type=finite_float, default=None,
                        help="with --realtime: the fraction of a step perception has for a camera frame before the "
                        "policy's tick (crowdsim_node policy_phase, multiples of 1/8; default 0.5)")
    parser.add_argument("--timeout", type=finite_float, default=900.0, help="wall seconds for the whole run")


def main_graph(args) -> int:
    """``crowdnav graph``: run the graph, print the outcome table, write the summary."""
    from crowdnav_dsrnn.eval.evaluate import format_summary, write_summary

    sensors = [name for name, on in (("camera", args.perception), ("lidar", args.lidar)) if on]
    nodes = (f"crowdsim_node ({' + '.join(sensors)}) + localization_node"
             + (" + perception_node" if args.perception else "") + (" + lidar_people_node" if args.lidar else ""))
    print(f"ROS graph: {nodes} + policy_node ({args.model}), {args.episodes} test cases")
    print(TABLE_HEADER)
    if args.policy_phase is not None and not args.realtime:
        print("error: --policy-phase needs --realtime (lockstep answers every state)", file=sys.stderr)
        return 2
    overrides = {"crowdsim_node": {"policy_phase": args.policy_phase}} if args.policy_phase is not None else None
    from crowdnav_dsrnn.outputs import check_output

    model_file = args.model if args.model not in ("orca", "sf") else None
    check_output(args.out, kind="summary", inputs=[model_file, args.experiment])
    check_output(args.record, kind="bag", inputs=[model_file, args.experiment, args.out], flag="--record")
    check_output(args.gif, kind="gif", inputs=[model_file, args.experiment, args.out, args.record], flag="--gif")
    check_output(args.log_dir, kind="directory", flag="--log-dir")
    try:
        summary = run_graph(args.model, experiment=args.experiment, episodes=args.episodes,
                            first_case=args.first_case, gif_path=args.gif, domain_id=args.domain_id,
                            real_time_factor=args.real_time_factor, timeout=args.timeout, log_dir=args.log_dir,
                            perception=args.perception, on_outcome=lambda r: print(format_record(r), flush=True),
                            realtime=args.realtime, record=args.record, fidelity=args.fidelity, overrides=overrides,
                            humans=args.humans, lidar=args.lidar)
    except (GraphError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(format_summary(summary) + f"  ({summary['wall_time_s']:.0f} s)")
    if args.perception or args.lidar:
        print(format_perception(summary["perception"]))
    if args.compare:
        reference = simulator_summary(args.model, experiment=args.experiment, episodes=args.episodes,
                                      first_case=args.first_case, fidelity=args.fidelity, humans=args.humans)
        print(format_summary(reference) + "  (batched simulator)")
        summary["simulator"] = {k: v for k, v in reference.items() if k != "records"}
    if summary.get("gif"):
        print(f"wrote {summary['gif']}")
    if summary.get("bag"):
        counts = summary["bag"]["messages"]
        print(f"wrote {summary['bag']['path']} ({sum(counts.values())} messages on {len(counts)} topics)")
    if args.out:
        print(f"wrote {write_summary(summary, args.out)}")
    return 0
