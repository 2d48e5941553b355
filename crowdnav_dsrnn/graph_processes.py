"""The node processes of ``crowdnav graph``: their params file, their Fast DDS profile, and
starting and stopping them.

:func:`write_params` writes one params file for the nodes (the defaults of ``config/*.yaml``
with the run's settings: lockstep at real-time factor 0, sim time, the simulator's world frame
as the navigation frame); :class:`NodeProcesses` starts the nodes with ``python -m`` (no
``ros2 launch`` on PyPI), each with its log, and stops them (SIGINT, then SIGKILL after a grace
period). With perception in the loop the nodes get a Fast DDS profile with a shared-memory
segment large enough for the camera images (:func:`write_fastdds_profile`).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from crowdnav_dsrnn import launch_spec
from crowdnav_dsrnn.sim.config import load_sim_config

NODES = {spec.name: spec.module for spec in launch_spec.ALL_NODES}
"""Node name -> the module ``python -m`` runs (from :mod:`crowdnav_dsrnn.launch_spec`, as the launch files)."""
STOP_GRACE_S = 10.0
"""Seconds the nodes get to exit after SIGINT before they are killed (:meth:`NodeProcesses.stop`)."""
REALTIME_PERCEPTION_INPUT_TIMEOUT = 1.0
"""policy_node's input_timeout (s) with perception in the real-time loop (see write_params)."""
PERCEPTION_ANSWER_TIMEOUT = 30.0
"""crowdsim_node's lockstep answer timeout (s) when perception is in the loop."""
RENDER_DEPTH_OFFSET = 0.3
"""Perception's depth_offset for the synthetic camera: its humans are 0.3 m radius cylinders."""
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


def _node_parameters(name: str) -> dict[str, Any]:
    from crowdnav_dsrnn.paths import config_dir

    path = config_dir() / f"{name}.yaml"
    with open(path, encoding="utf-8") as fh:
        return dict((yaml.safe_load(fh) or {}).get(name, {}).get("ros__parameters", {}))


def write_params(path: Path, *, model: str, experiment: str, first_case: int, episodes: int,
                 real_time_factor: float, gif_path: str | None, perception: bool = False,
                 overrides: dict[str, dict[str, Any]] | None = None, realtime: bool = False,
                 lidar: bool = False) -> Path:
    """The params file of the nodes for one run (see the module docstring). With ``perception``,
    perception_node gets the simulator's camera mount unless ``overrides`` give it one. With
    ``realtime``, lockstep is off: the simulator steps on wall time (real-time factor 1 unless
    ``real_time_factor`` says otherwise) with the latest cmd_vel, the policy runs on its timer, and
    perception processes the frames at the rate it achieves (as on a robot). With ``lidar`` the
    simulator publishes its lidar (:data:`~crowdnav_dsrnn.launch_spec.SIM_LIDAR`) and
    lidar_people_node, at the simulator's lidar mount, gives the policy its humans (fused with
    perception_node's when both are on)."""
    from crowdnav_dsrnn import ros_interface as ri

    params = {name: _node_parameters(name) for name in NODES
              if (perception or name != "perception_node") and (lidar or name != "lidar_people_node")}
    lockstep = not realtime
    if realtime and real_time_factor <= 0.0:
        real_time_factor = 1.0
    for spec in launch_spec.sim_graph(perception, lidar):  # what the graph needs of each node (reliable inputs)
        params[spec.name].update(spec.parameters)
    params["policy_node"].update(model=model, lockstep=lockstep, use_sim_time=True)
    if realtime and perception:
        # The synthetic camera gives one frame per simulator step (4 Hz at dt 0.25 s, a D435 runs
        # at 15-30 Hz): its humans are up to a step plus the processing time old when the policy
        # reads them, so the 0.5 s default would stop the robot on every slow frame.
        params["policy_node"]["input_timeout"] = max(float(params["policy_node"]["input_timeout"]),
                                                     REALTIME_PERCEPTION_INPUT_TIMEOUT)
    # The policy drives what the simulator plays (a checkpoint must fit it, as in crowdnav evaluate).
    params["policy_node"]["experiment"] = experiment
    # The simulated robot's limits are the experiment's own: the node's hardware caps
    # (config/policy_node.yaml) are raised to them, never lowered, so the graph drives the robot the
    # batched simulator drives (a 1.5 m/s robot is not capped at the default 1.0 m/s).
    robot = load_sim_config(experiment).robot
    node = params["policy_node"]
    node["max_linear_speed"] = max(float(node["max_linear_speed"]), float(robot.v_pref))
    node["max_angular_speed"] = max(float(node["max_angular_speed"]), float(robot.max_angular_speed))
    # The simulated T265's odometry frame is the world frame: keep it as the navigation frame.
    params["localization_node"].update(zero_on_start=False, use_sim_time=True)
    params["crowdsim_node"].update(experiment=experiment, first_case=first_case, num_episodes=episodes,
                                   real_time_factor=float(real_time_factor), lockstep=lockstep,
                                   gif_path=gif_path or "", gif_episode=0, camera=perception,
                                   lidar=launch_spec.SIM_LIDAR if lidar else "")
    if perception or lidar:
        # A lost answer is replaced by a zero action, which changes the episode: with a detector in
        # the loop (and its first, slower inference) on two loaded cores, wait generously.
        params["crowdsim_node"]["answer_timeout"] = PERCEPTION_ANSWER_TIMEOUT
    if perception:
        params["perception_node"].update(depth_offset=RENDER_DEPTH_OFFSET, odom_topic="/" + ri.ROBOT_STATE,
                                         nav_frame=params["localization_node"]["nav_frame"], use_sim_time=True)
    if lidar:
        sim = params["crowdsim_node"]
        params["lidar_people_node"].update(profile=launch_spec.SIM_LIDAR, odom_topic="/" + ri.ROBOT_STATE,
                                           nav_frame=params["localization_node"]["nav_frame"], use_sim_time=True,
                                           mount_xyz=list(sim["lidar_xyz"]), mount_yaw=float(sim["lidar_yaw"]))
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


def _tail(path: Path, lines: int = 25) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


class NodeProcesses:
    """The node processes of one run, with their logs.

    Parameters
    ----------
    params : the params file every node gets (:func:`write_params`).
    log_dir : where ``<name>.log`` of each process goes.
    env : the processes' environment (None: this process's).
    """

    def __init__(self, params: Path, log_dir: Path, env: dict[str, str] | None):
        self.params, self.log_dir, self.env = params, log_dir, env
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, spec: launch_spec.NodeSpec) -> None:
        """Start the node ``spec`` with ``python -m``, the params file and its remaps."""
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
        """Raise :class:`GraphError` with its log's tail if a process has exited."""
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                raise GraphError(f"{name} exited with code {proc.returncode}:\n{_tail(self.log_dir / f'{name}.log')}")

    def logs(self) -> str:
        """The tail of every process's log."""
        return "\n".join(f"--- {name}:\n{_tail(self.log_dir / f'{name}.log')}" for name in self.procs)

    def stop(self) -> None:
        """SIGINT to every node (their main() shuts down cleanly), SIGKILL after a grace period."""
        for name in ("crowdsim_node", "policy_node", "perception_node", "lidar_people_node", "localization_node"):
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
