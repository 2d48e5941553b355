"""The whole ROS graph on the simulator: crowdsim_node, localization_node and policy_node (and
with ``perception``, perception_node) as processes over DDS on loopback, in an isolated ROS domain.

:func:`run_graph` writes one params file for the nodes (the defaults of ``config/*.yaml`` with
the run's settings: lockstep at real-time factor 0, sim time, the simulator's world frame as the
navigation frame), starts the nodes with ``python -m`` (no ``ros2 launch`` on PyPI), collects
one outcome per episode from ``crowdsim/episode`` with a monitor node of its own, stops the
processes (SIGINT, then SIGKILL after a grace period) and returns the evaluation summary of
:mod:`crowdnav_dsrnn.eval.evaluate` (``episodes``, ``success_rate``, ``collision_rate``,
``timeout_rate``, ``nav_time_s``, ... and the per-episode ``records``).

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
  ``crowdsim/humans``: the monitor compares the two (:func:`perception_accuracy`) and the summary
  gets ``perception`` (the node's frame counts and the accuracy). The nodes get a Fast DDS
  profile with a shared-memory segment large enough for the images
  (:func:`write_fastdds_profile`).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

from crowdnav_dsrnn import launch_spec
from crowdnav_dsrnn.methods import BASELINE_NAMES, load_method
from crowdnav_dsrnn.paths import DEFAULT_MODEL, resolve_model
from crowdnav_dsrnn.frames import wrap_angle
from perception.camera import D435_HFOV_DEG

NODES = {spec.name: spec.module for spec in launch_spec.ALL_NODES}
"""Node name -> the module ``python -m`` runs (from :mod:`crowdnav_dsrnn.launch_spec`, as the launch files)."""
STOP_GRACE_S = 10.0
DRAIN_S = 3.0
"""Wall seconds the monitor waits at most, once the perception node has reported its frames, for
its own copies of the last messages still on their way."""
REALTIME_PERCEPTION_INPUT_TIMEOUT = 1.0
"""policy_node's input_timeout (s) with perception in the real-time loop (see write_params)."""
PERCEPTION_ANSWER_TIMEOUT = 30.0
"""crowdsim_node's lockstep answer timeout (s) when perception is in the loop."""
RENDER_DEPTH_OFFSET = 0.3
"""Perception's depth_offset for the synthetic camera: its humans are 0.3 m radius cylinders."""
MATCH_RADIUS = 0.5
"""A perceived human within this distance (m) of a ground-truth human counts as a correct one."""
FASTDDS_PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
"""Where Fast DDS 2.x (ROS 2 Jazzy's) reads its default XML profiles; a value already set is kept."""
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds>
  <profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>large_shm</transport_id>
        <type>SHM</type>
        <segment_size>8388608</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="crowdnav_graph" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>large_shm</transport_id>
          <transport_id>udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
"""
"""Written by :func:`write_fastdds_profile`."""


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
                 real_time_factor: float, gif_path: str | None, perception: bool = False,
                 overrides: dict[str, dict[str, Any]] | None = None, realtime: bool = False) -> Path:
    """The params file of the nodes for one run (see the module docstring). With ``perception``,
    perception_node gets the simulator's camera mount unless ``overrides`` give it one. With
    ``realtime``, lockstep is off: the simulator steps on wall time (real-time factor 1 unless
    ``real_time_factor`` says otherwise) with the latest cmd_vel, the policy runs on its timer, and
    perception processes the frames at the rate it achieves (as on a robot)."""
    from crowdnav_dsrnn import ros_interface as ri

    params = {name: _node_parameters(name) for name in NODES if perception or name != "perception_node"}
    lockstep = not realtime
    if realtime and real_time_factor <= 0.0:
        real_time_factor = 1.0
    for spec in launch_spec.sim_graph(perception):  # what the graph needs of each node (reliable inputs)
        params[spec.name].update(spec.parameters)
    params["policy_node"].update(model=model, lockstep=lockstep, use_sim_time=True)
    if realtime and perception:
        # The synthetic camera gives one frame per simulator step (4 Hz at dt 0.25 s, a D435 runs
        # at 15-30 Hz): its humans are up to a step plus the processing time old when the policy
        # reads them, so the 0.5 s default would stop the robot on every slow frame.
        params["policy_node"]["input_timeout"] = max(float(params["policy_node"]["input_timeout"]),
                                                     REALTIME_PERCEPTION_INPUT_TIMEOUT)
    if model in BASELINE_NAMES:
        params["policy_node"]["experiment"] = experiment
    # The simulated T265's odometry frame is the world frame: keep it as the navigation frame.
    params["localization_node"].update(zero_on_start=False, use_sim_time=True)
    params["crowdsim_node"].update(experiment=experiment, first_case=first_case, num_episodes=episodes,
                                   real_time_factor=float(real_time_factor), lockstep=lockstep,
                                   gif_path=gif_path or "", gif_episode=0, camera=perception)
    if perception:
        # A lost answer is replaced by a zero action, which changes the episode: with a detector in
        # the loop (and its first, slower inference) on two loaded cores, wait generously.
        params["crowdsim_node"]["answer_timeout"] = PERCEPTION_ANSWER_TIMEOUT
        params["perception_node"].update(depth_offset=RENDER_DEPTH_OFFSET, odom_topic="/" + ri.ROBOT_STATE,
                                         nav_frame=params["localization_node"]["nav_frame"], use_sim_time=True)
    for name, values in (overrides or {}).items():
        params[name].update(values)
    if perception:
        for key in ("camera_xyz", "camera_rpy"):
            if key not in (overrides or {}).get("perception_node", {}):
                params["perception_node"][key] = list(params["crowdsim_node"][key])
    path.write_text(yaml.safe_dump({name: {"ros__parameters": p} for name, p in params.items()}, sort_keys=False))
    return path


def write_fastdds_profile(path: Path) -> Path:
    """A Fast DDS profile whose shared-memory segment holds camera images.

    Fast DDS's default segment (512 KB) is smaller than one 640x480 rgb8 image (900 KB); with it,
    about one lockstep step in five stalled for 2 to 3 s here (a heartbeat period: the image
    waited for a retransmission). With an 8 MB segment (sparse in /dev/shm) every frame arrived
    at once. UDP stays for discovery.
    """
    path.write_text(FASTDDS_PROFILE)
    return path


def _marker_positions(msg) -> tuple[int, np.ndarray]:
    """(stamp ns, (K, 2) positions) of a humans MarkerArray (its DELETEALL carries the stamp)."""
    from visualization_msgs.msg import Marker

    from crowdnav_dsrnn import ros_interface as ri

    stamp = ri.stamp_to_ns(msg.markers[0].header.stamp) if msg.markers else -1
    xy = [(m.pose.position.x, m.pose.position.y) for m in msg.markers
          if m.action == Marker.ADD and m.type != Marker.TEXT_VIEW_FACING]
    return stamp, np.reshape(np.asarray(xy, dtype=np.float64), (-1, 2))


@contextmanager
def _monitor(domain_id: int, perception: bool = False):
    """A node in its own context on ``domain_id`` that records episode outcomes and the policy's
    status; with ``perception`` also the ground-truth and the perceived humans, the robot pose
    (by stamp, ns) and perception's status messages."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    from visualization_msgs.msg import MarkerArray

    from crowdnav_dsrnn import ros_interface as ri
    from crowdnav_dsrnn.nodes import qos
    from crowdnav_dsrnn.frames import quaternion_to_yaw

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
                             qos.EPISODE_QOS)
    node.create_subscription(String, ri.GOAL_STATUS, lambda m: seen["status"].append(json.loads(m.data)),
                             qos.LATCHED_QOS)
    if perception:
        seen.update(ground_truth={}, perceived={}, poses={}, perception_status=[])

        def store(key):
            def callback(msg):
                stamp, positions = _marker_positions(msg)
                seen[key][stamp] = positions
            return callback

        def pose(msg):
            q = msg.pose.pose.orientation
            seen["poses"][ri.stamp_to_ns(msg.header.stamp)] = (
                msg.pose.pose.position.x, msg.pose.pose.position.y, quaternion_to_yaw((q.x, q.y, q.z, q.w)))

        node.create_subscription(MarkerArray, ri.SIM_HUMANS, store("ground_truth"), qos.SENSOR_QOS)
        node.create_subscription(MarkerArray, ri.HUMANS, store("perceived"), qos.SENSOR_QOS)
        # The robot pose from the localization node: a subscription to the simulator's odometry
        # would let crowdsim_node start before the localization node is connected.
        node.create_subscription(Odometry, ri.ROBOT_STATE, pose, qos.SENSOR_QOS)
        node.create_subscription(String, ri.PERCEPTION_STATUS,
                                 lambda m: seen["perception_status"].append(json.loads(m.data)), qos.SENSOR_QOS)
    try:
        yield node, executor, seen
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def perception_accuracy(ground_truth: dict[int, np.ndarray], perceived: dict[int, np.ndarray],
                        poses: dict[int, tuple[float, float, float]] | None = None, *,
                        hfov: float = math.radians(D435_HFOV_DEG), camera_yaw: float = 0.0,
                        max_range: float = 10.0, match_radius: float = MATCH_RADIUS) -> dict[str, Any]:
    """How well the perceived humans match the ground truth, over the stamps that have both.

    Parameters
    ----------
    ground_truth, perceived : stamp (ns) -> (K, 2) positions (m, navigation frame).
    poses : stamp (ns) -> robot (x m, y m, yaw rad); with it, ``recall_in_view`` counts only the
        ground-truth humans inside the camera's horizontal FoV ``hfov`` (rad, centred on
        ``camera_yaw`` from the robot's heading) within ``max_range`` (m) of the robot.
    match_radius : a perceived human this close (m) to a ground-truth one is a match.

    Returns
    -------
    dict with ``frames``, ``ground_truth_per_frame``, ``perceived_per_frame``, ``precision``
    (perceived humans near a ground-truth one), ``recall`` (ground-truth humans near a perceived
    one), ``recall_in_view``, ``error_median_m`` and ``error_p90_m`` (distance of each matched
    perceived human to the nearest ground-truth one); None where nothing was counted.
    """
    stamps = sorted(set(ground_truth) & set(perceived))
    n_truth = n_perceived = n_precise = n_found = n_view = n_found_view = 0
    errors = []
    for stamp in stamps:
        truth, seen = ground_truth[stamp], perceived[stamp]
        n_truth, n_perceived = n_truth + len(truth), n_perceived + len(seen)
        if len(truth) == 0:
            continue
        distance = np.linalg.norm(seen[:, None, :] - truth[None, :, :], axis=-1)  # (perceived, truth)
        if len(seen):
            nearest = distance.min(axis=1)
            n_precise += int(np.sum(nearest <= match_radius))
            errors.extend(nearest[nearest <= match_radius].tolist())
        found = (distance <= match_radius).any(axis=0) if len(seen) else np.zeros(len(truth), bool)
        n_found += int(found.sum())
        if poses is not None and stamp in poses:
            x, y, yaw = poses[stamp]
            offset = truth - np.array([x, y])
            bearing = np.arctan2(offset[:, 1], offset[:, 0]) - yaw - camera_yaw
            bearing = wrap_angle(bearing)
            in_view = (np.abs(bearing) <= 0.5 * hfov) & (np.linalg.norm(offset, axis=1) <= max_range)
            n_view += int(in_view.sum())
            n_found_view += int((found & in_view).sum())

    def ratio(a: int, b: int) -> float | None:
        return round(a / b, 4) if b else None

    return {
        "frames": len(stamps),
        "ground_truth_per_frame": ratio(n_truth, len(stamps)),
        "perceived_per_frame": ratio(n_perceived, len(stamps)),
        "precision": ratio(n_precise, n_perceived),
        "recall": ratio(n_found, n_truth),
        "recall_in_view": ratio(n_found_view, n_view),
        "error_median_m": round(float(np.median(errors)), 4) if errors else None,
        "error_p90_m": round(float(np.percentile(errors, 90)), 4) if errors else None,
    }


def _perception_frames(seen: dict[str, Any]) -> int:
    """Frames the perception node has reported processing (its latest status)."""
    statuses = seen["perception_status"]
    return statuses[-1].get("totals", {}).get("frames", 0) if statuses else 0


def _perception_complete(seen: dict[str, Any], states: int) -> bool:
    """The monitor has every state's ground truth, pose, perceived humans and perception status."""
    return (min(len(seen["ground_truth"]), len(seen["poses"]), len(seen["perceived"])) >= states
            and _perception_frames(seen) >= states)


def _perception_summary(seen: dict[str, Any], camera_yaw: float) -> dict[str, Any]:
    """The perception node's counts (its last status message) and the accuracy of its humans."""
    statuses = seen["perception_status"]
    last = statuses[-1] if statuses else {}
    per_frame = [sum(s["seconds"].values()) for s in statuses]
    return {
        "node": {"frames": last.get("totals", {}).get("frames", 0), "totals": last.get("totals", {}),
                 "skipped": last.get("skipped", {}), "unpaired_images": last.get("unpaired_images", 0),
                 "seconds_per_frame_mean": round(float(np.mean(per_frame)), 4) if per_frame else None,
                 "seconds_per_frame_p90": round(float(np.percentile(per_frame, 90)), 4) if per_frame else None},
        "accuracy": perception_accuracy(seen["ground_truth"], seen["perceived"], seen["poses"],
                                        camera_yaw=camera_yaw),
    }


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

    def start(self, spec: launch_spec.NodeSpec) -> None:
        command = [sys.executable, "-m", spec.module, "--ros-args", "--params-file", str(self.params)]
        for source, target in spec.remaps:
            command += ["-r", f"{source}:={target}"]
        self.start_command(spec.name, command)

    def start_command(self, name: str, command: list[str], cwd: str | os.PathLike | None = None) -> None:
        """Start ``command`` as the process ``name``, its output in ``<log_dir>/<name>.log``."""
        log = open(self.log_dir / f"{name}.log", "wb")
        self.procs[name] = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=self.env, cwd=cwd)
        log.close()

    def check_alive(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                raise GraphError(f"{name} exited with code {proc.returncode}:\n{_tail(self.log_dir / f'{name}.log')}")

    def logs(self) -> str:
        return "\n".join(f"--- {name}:\n{_tail(self.log_dir / f'{name}.log')}" for name in self.procs)

    def stop(self) -> None:
        """SIGINT to every node (their main() shuts down cleanly), SIGKILL after a grace period."""
        for name in ("crowdsim_node", "policy_node", "perception_node", "localization_node"):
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
              overrides: dict[str, dict[str, Any]] | None = None, perception: bool = False,
              on_outcome: Callable[[dict[str, Any]], None] | None = None, realtime: bool = False,
              record: str | os.PathLike | None = None) -> dict[str, Any]:
    """Play test cases ``first_case .. first_case + episodes - 1`` through the graph.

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
    perception : the policy gets its humans from perception_node on the simulator's synthetic
        camera instead of the ground truth (see the module docstring).
    realtime : no lockstep: the simulator runs on wall time, the nodes at their own rates
        (:func:`write_params`).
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
    from crowdnav_dsrnn.seeds import case_seeds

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
                              gif_path=str(Path(gif_path).resolve()) if gif_path else None, perception=perception,
                              overrides=overrides, realtime=realtime)
        camera_yaw = float(yaml.safe_load(params.read_text())["crowdsim_node"]["ros__parameters"]["camera_rpy"][2])
        domain = default_domain_id() if domain_id is None else int(domain_id)
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   PYTHONUNBUFFERED="1")
        if perception and FASTDDS_PROFILES_ENV not in env:
            env[FASTDDS_PROFILES_ENV] = str(write_fastdds_profile(logs / "fastdds_profile.xml"))
        processes = _Processes(params, logs, env)
        t0 = time.monotonic()
        try:
            with _monitor(domain, perception) as (node, executor, seen), _recording(record, node, perception) as bag:
                from crowdnav_dsrnn import ros_interface as ri

                # The launch files' node list (launch/sim.launch.py): the simulator starts last.
                specs = {spec.name: spec for spec in launch_spec.sim_graph(perception)}
                for name in ("localization_node", "perception_node", "policy_node"):
                    if name in specs:
                        processes.start(specs[name])
                # The simulator starts once the policy is up (it has loaded its model and published
                # its status), the localization node offers the robot state and perception (its
                # network loaded) offers the humans.
                while not (seen["status"] and node.count_publishers("/" + ri.ROBOT_STATE) > 0
                           and (not perception or node.count_publishers("/" + ri.HUMANS) > 0)):
                    _spin(executor, processes, t0, timeout)
                processes.start(specs["crowdsim_node"])
                reported = 0
                while len(seen["outcomes"]) < episodes:
                    _spin(executor, processes, t0, timeout)
                    while on_outcome is not None and reported < len(seen["outcomes"]):
                        on_outcome(seen["outcomes"][reported])
                        reported += 1
                records = sorted(seen["outcomes"], key=lambda r: r["episode"])
                if bag is not None:
                    # Topics are not ordered between each other: the recorder may still be due the
                    # last messages. Wait for every outcome, each published state (one per step)
                    # with its robot state, and in lockstep each state's command.
                    states = sum(r["steps"] for r in records)
                    due = {ri.SIM_EPISODE: episodes, ri.CAMERA_ODOM: states, ri.SIM_HUMANS: states,
                           ri.SIM_SCENE: states, ri.ROBOT_STATE: states}
                    if not realtime:
                        due[ri.CMD_VEL] = states - sum(r.get("answer_timeouts", 0) for r in records)
                    while any(bag.counts.get("/" + topic, 0) < n for topic, n in due.items()):
                        _spin(executor, processes, t0, timeout)
                if perception:
                    # The last frame's humans and status can come in after the last outcome (other
                    # topics). In lockstep every answered state (one per step; the terminal state is
                    # not published) had its frame processed: wait for the node to report them all.
                    # Then give the monitor's own copies a moment (it may have missed some while it
                    # connected, and in real time frames are dropped by design).
                    states = sum(r["steps"] for r in records)
                    answered = states - sum(r.get("answer_timeouts", 0) for r in records)
                    while not realtime and _perception_frames(seen) < answered:
                        _spin(executor, processes, t0, timeout)
                    deadline = time.monotonic() + DRAIN_S
                    while time.monotonic() < deadline and not _perception_complete(seen, states):
                        _spin(executor, processes, t0, timeout)
        finally:
            processes.stop()
        wall = time.monotonic() - t0
    summary = {
        "method": Path(str(model)).stem,
        "experiment": label,
        "runner": "ros_graph",
        "humans": "perception" if perception else "ground_truth",
        "mode": "realtime" if realtime else "lockstep",
        "episodes": episodes,
        "first_case": first_case,
        **summarize(records),
        "wall_time_s": round(wall, 2),
    }
    if perception:
        summary["perception"] = _perception_summary(seen, camera_yaw)
    if bag is not None:
        summary["bag"] = {"path": str(record), "messages": dict(sorted(bag.counts.items()))}
    summary["records"] = records
    if gif_path:
        summary["gif"] = records[0].get("gif")
    return summary


@contextmanager
def _recording(path: str | os.PathLike | None, node, perception: bool):
    """A recorder of the graph's topics on ``node`` into the bag ``path`` (None: no recording)."""
    if path is None:
        yield None
        return
    from crowdnav_dsrnn.bags import BagWriter
    from crowdnav_dsrnn.nodes.bag import graph_recorder

    with BagWriter(path) as writer:
        recorder = graph_recorder(node, writer, launch_spec.published_topics(launch_spec.sim_graph(perception)))
        try:
            yield recorder
        finally:
            recorder.destroy()


def _spin(executor, processes: _Processes, t0: float, timeout: float) -> None:
    executor.spin_once(timeout_sec=0.2)
    processes.check_alive()
    if time.monotonic() - t0 > timeout:
        raise GraphError(f"the graph did not finish within {timeout:.0f} s\n{processes.logs()}")


def simulator_summary(model: str, *, experiment: str | None = None, episodes: int = 20,
                      first_case: int = 0) -> dict[str, Any]:
    """The same test cases in the batched simulator (``run_episodes``), for comparison."""
    from crowdnav_dsrnn.eval.evaluate import evaluate

    _, _, label = _model_experiment(model)
    method = load_method(model, experiment)
    summary = evaluate(method.policy, method.sim_config, method=Path(model).stem,
                       experiment=Path(experiment).stem if experiment else label, episodes=episodes,
                       first_case=first_case, num_envs=1, progress=False)
    summary["runner"] = "simulator"
    summary.pop("sim_config", None)
    return summary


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
            f"(in the camera's view {number(acc['recall_in_view'], 100, '%')}), "
            f"median error {number(acc['error_median_m'], unit=' m', digits=2)}")


TABLE_HEADER = f"{'case':>6s} {'seed':>6s} {'outcome':>10s} {'time (s)':>9s} {'steps':>6s}"


def add_graph_arguments(parser) -> None:
    """Arguments of ``crowdnav graph``."""
    from crowdnav_dsrnn.argtypes import nonnegative_int, positive_int

    parser.add_argument("--model", default=DEFAULT_MODEL,
                        help=f"checkpoint (default models/{DEFAULT_MODEL}) or a baseline: orca, sf")
    parser.add_argument("--experiment", help="what the simulator plays (default: the model's training experiment)")
    parser.add_argument("--episodes", type=positive_int, default=20, help="number of test cases (default 20)")
    parser.add_argument("--first-case", type=nonnegative_int, default=0, help="first test case K (seed 1000 + K)")
    parser.add_argument("--gif", type=Path, help="write a GIF of the first episode here")
    parser.add_argument("--out", type=Path, help="write the summary JSON here")
    parser.add_argument("--perception", action="store_true",
                        help="humans from perception_node on the simulator's synthetic RGB-D camera instead of "
                             "the ground truth")
    parser.add_argument("--compare", action="store_true",
                        help="also run the same cases in the batched simulator and print both")
    parser.add_argument("--domain-id", type=int, help="ROS domain of the run (default: derived from the pid)")
    parser.add_argument("--real-time-factor", type=float, default=0.0,
                        help="crowdsim pacing, 1.0 = wall clock (default 0: as fast as the policy answers; "
                             "1.0 with --realtime)")
    parser.add_argument("--realtime", action="store_true",
                        help="no lockstep: the simulator on wall time, policy and perception at their own rates")
    parser.add_argument("--log-dir", type=Path, help="keep the nodes' logs here")
    parser.add_argument("--record", type=Path, metavar="BAG.mcap",
                        help="record every topic the nodes publish, /clock included, into this MCAP file "
                             "(crowdnav replay plays it)")
    parser.add_argument("--timeout", type=float, default=900.0, help="wall seconds for the whole run")


def main_graph(args) -> int:
    """``crowdnav graph``: run the graph, print the outcome table, write the summary."""
    from crowdnav_dsrnn.eval.evaluate import format_summary, write_summary

    nodes = "crowdsim_node (camera) + localization_node + perception_node" if args.perception else \
        "crowdsim_node + localization_node"
    print(f"ROS graph: {nodes} + policy_node ({args.model}), {args.episodes} test cases")
    print(TABLE_HEADER)
    try:
        summary = run_graph(args.model, experiment=args.experiment, episodes=args.episodes,
                            first_case=args.first_case, gif_path=args.gif, domain_id=args.domain_id,
                            real_time_factor=args.real_time_factor, timeout=args.timeout, log_dir=args.log_dir,
                            perception=args.perception, on_outcome=lambda r: print(format_record(r), flush=True),
                            realtime=args.realtime, record=args.record)
    except (GraphError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(format_summary(summary) + f"  ({summary['wall_time_s']:.0f} s)")
    if args.perception:
        print(format_perception(summary["perception"]))
    if args.compare:
        reference = simulator_summary(args.model, experiment=args.experiment, episodes=args.episodes,
                                      first_case=args.first_case)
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
