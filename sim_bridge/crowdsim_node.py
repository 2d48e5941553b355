"""``ros2 run sim_bridge crowdsim_node``: CrowdSim publishing what the robot's drivers would.

Publishes ``/clock`` (rosgraph_msgs/Clock: run the other nodes with ``use_sim_time``),
``camera/odom/sample`` (T265-style nav_msgs/Odometry: camera = base, pose in the world frame,
twist in the body frame), ``goal_pose`` (geometry_msgs/PoseStamped, one per episode, latched;
re-sent each second while the policy's acknowledgement, or in real time any word from it, is due),
``crowdsim/humans`` (ground-truth humans as tracked humans, id = slot; remap the policy's
``crowdnav/humans`` to it to bypass perception), ``crowdsim/markers`` (RViz scene) and
``crowdsim/episode`` (std_msgs/String, one JSON record per finished episode with the keys of
:func:`crowdnav_dsrnn.rl.rollout.run_episodes` plus ``episode``, ``case``, ``gif``,
``answer_timeouts``, ``goal_acknowledged`` and ``scored``; latched, depth 1000). Subscribes
``cmd_vel`` (geometry_msgs/Twist, base frame) and
``crowdnav/goal_status`` (the policy's goal acknowledgement).

With ``camera: true`` it also publishes what a RealSense D435 on the robot (mount ``camera_xyz``,
``camera_rpy``) would, under realsense-ros's names: ``camera/color/image_raw`` (sensor_msgs/Image
rgb8), ``camera/aligned_depth_to_color/image_raw`` (16UC1 mm) and ``camera/color/camera_info``,
frame ``camera_color_optical_frame``, RELIABLE, rendered by
:class:`sim_bridge.synthetic_camera.SyntheticCamera` (humans in slot order, so each keeps its
coat colour through an episode). A frame goes out with each state, stamped like its odometry;
camera_info also goes out with each goal, so a perception node has it before the first frame.

With ``lidar: <profile>`` it also publishes a simulated 2D lidar's sensor_msgs/LaserScan on ``scan``
(frame ``laser``, mount ``lidar_xyz`` / ``lidar_yaw``, RELIABLE, depth 10) at the lidar's own rate
(10 Hz for the RPLIDAR A2): the scans with stamps since the previous state, rendered at the states
interpolated to their times (:class:`sim_bridge.synthetic_lidar.ScanClock`), go out before each
state's odometry. Each episode plays in a room whose walls and clutter come from its seed. No TF is
published (tf2_msgs has no PyPI wheel): the lidar people node takes the same mount as parameters.

The stepping scheme (lockstep or real time) is :class:`sim_bridge.episodes.Stepper`. Its
subscriptions stay RELIABLE (in lockstep a lost answer is a step with a zero action). The node
logs its topics at start-up and publishes ``/diagnostics`` at 1 Hz: the rates and ages of its
inputs, the phase, the episode, outcomes so far and answer / acknowledgement timeouts
(:func:`crowdnav_dsrnn.health.simulation_status`).

A dead policy (nothing from it for ``peer_timeout`` wall seconds while the simulator waits on it,
:class:`~sim_bridge.episodes.Stepper`; in real time that is all through an episode, the goal
re-published after each second of silence as a probe the policy answers) ends the run: the node
logs the reason once at ERROR (its /diagnostics status turns ERROR, phase ``peer_lost``), plays no
further step and exits with code 1 (:attr:`CrowdSimNode.finished`), which ``crowdnav graph``
reports as a failed run with the node's last log lines. An episode the policy did not drive
throughout (missed commands, or no goal acknowledgement: the Stepper's scoring rule) is published
with ``"scored": false``, logged at WARN with the reason and counted apart in /diagnostics.
"""

from __future__ import annotations

import dataclasses
import sys
import time

from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, LaserScan
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from crowdnav_dsrnn import ros_interface as ri
from crowdnav_dsrnn.health import Status, simulation_status
from crowdnav_dsrnn.nodes.common import DataclassParameters, NodeHealth, WarningThrottle, guarded, run_node
from crowdnav_dsrnn.nodes import qos
from crowdnav_dsrnn.seeds import case_seeds
from crowdnav_dsrnn.sim.config import load_sim_config
from perception import messages as camera_messages
from perception.camera import CameraMount
from sim_bridge import messages as sm
from sim_bridge.episodes import CrowdSimNodeConfig, EpisodeRunner, Events, SimFrame, Stepper
from sim_bridge.synthetic_camera import SyntheticCamera
from sim_bridge.synthetic_lidar import Clutter, ScanClock, SyntheticLidar


class CrowdSimNode(Node):
    """The sim bridge node (see the module docstring).

    Attributes
    ----------
    finished : done with the node's exit code (1) when the run has stopped on a dead policy;
        :func:`~crowdnav_dsrnn.nodes.common.run_node` spins until then.
    """

    def __init__(self, **kwargs):
        super().__init__("crowdsim_node", **kwargs)
        self.finished = Future()
        self._peer_lost: str | None = None
        self._throttle = WarningThrottle(self.get_logger())
        # Everything defines the episodes being played: no change after start-up.
        self._params = DataclassParameters(self, CrowdSimNodeConfig,
                                           read_only=tuple(f.name for f in dataclasses.fields(CrowdSimNodeConfig)))
        config = self._params.config
        sim_config = load_sim_config(config.experiment)
        seeds = case_seeds(config.first_case, config.num_episodes)
        cases = list(range(config.first_case, config.first_case + config.num_episodes))
        # Real time: states off the dt grid, so that the clock tick policy_phase later lands on it.
        dt_ns = int(round(sim_config.time_step * 1e9))
        offset = 0 if config.lockstep else dt_ns - round(config.policy_phase * dt_ns)
        self._runner = EpisodeRunner(sim_config, seeds, cases, gif_path=config.gif_path or None,
                                     gif_index=config.gif_episode, title=f"{config.experiment} / ROS graph / ",
                                     clock_offset_ns=offset)
        self._stepper = Stepper(config, self._runner)

        self._clock_pub = self.create_publisher(Clock, ri.CLOCK, qos.SENSOR_QOS)
        self._odom_pub = self.create_publisher(Odometry, ri.CAMERA_ODOM, qos.SENSOR_QOS)
        self._goal_pub = self.create_publisher(PoseStamped, ri.GOAL, qos.LATCHED_QOS)
        self._humans_pub = self.create_publisher(MarkerArray, ri.SIM_HUMANS, qos.SENSOR_QOS)
        self._scene_pub = self.create_publisher(MarkerArray, ri.SIM_SCENE, qos.SENSOR_QOS)
        self._episode_pub = self.create_publisher(String, ri.SIM_EPISODE, qos.EPISODE_QOS)
        self._camera = None
        if config.camera:
            self._camera = SyntheticCamera(mount=CameraMount(config.camera_xyz, config.camera_rpy))
            self._colour_pub = self.create_publisher(Image, ri.COLOUR_IMAGE, qos.IMAGE_QOS)
            self._depth_pub = self.create_publisher(Image, ri.DEPTH_IMAGE, qos.IMAGE_QOS)
            self._info_pub = self.create_publisher(CameraInfo, ri.CAMERA_INFO, qos.IMAGE_QOS)
        self._scan_clock: ScanClock | None = None
        self._scan_episode = -1
        self._seeds = seeds
        if config.lidar:
            from perception.lidar import lidar_profile

            self._lidar = SyntheticLidar(lidar_profile(config.lidar), config.lidar_mount())
            self._scan_pub = self.create_publisher(LaserScan, ri.SCAN, qos.SENSOR_QOS)
        self._outcomes: dict[str, int] = {}  # of the scored episodes
        self._unscored = 0
        self._timeouts = {"answer timeout": 0, "ack timeout": 0}
        # Nothing comes at a rate of its own here (the simulator waits): no silence warnings.
        self._health = NodeHealth(self, self._throttle, self._diagnostics, lambda: None)
        self._cmd_sub = self._health.subscribe(Twist, ri.CMD_VEL, guarded(self._throttle, self._on_cmd),
                                               qos.COMMAND_QOS)
        self._health.subscribe(String, ri.GOAL_STATUS, guarded(self._throttle, self._on_goal_status),
                               qos.LATCHED_QOS)
        self._start_signal = not config.start_topic
        if config.start_topic:
            self.create_subscription(String, config.start_topic, self._on_start_signal, qos.LATCHED_QOS)
        self.create_timer(self._stepper.timer_period, guarded(self._throttle, self._on_timer))
        self._done_logged = False
        mode = "lockstep" if config.lockstep else "real time"
        self.get_logger().info(
            f"{config.experiment}: test cases {config.first_case}..{config.first_case + config.num_episodes - 1}, "
            f"{mode}, real-time factor {config.real_time_factor:g}" + (", synthetic camera" if config.camera else "")
            + (f", simulated {config.lidar}" if config.lidar else ""))
        self._health.log_interface()

    def _graph_ready(self) -> bool:
        """The policy and localization nodes (and perception, on every camera topic, with the
        camera) are connected (lockstep waits for them: a frame lost to a late match would be a
        state without an answer)."""
        humans_sources = ((self._colour_pub, self._depth_pub, self._info_pub) if self._camera is not None
                          else () if self._params.config.lidar else (self._humans_pub,))
        if self._params.config.lidar:
            humans_sources += (self._scan_pub,)
        return (self._odom_pub.get_subscription_count() > 0 and self._cmd_sub.get_publisher_count() > 0
                and all(pub.get_subscription_count() > 0 for pub in humans_sources))

    def _on_start_signal(self, _msg: String) -> None:
        if not self._start_signal:
            self.get_logger().info(f"start signal on {self._params.config.start_topic}")
        self._start_signal = True

    def _on_timer(self) -> None:
        if not self._start_signal:
            return  # nothing has started: no goal, no clock, no timeouts running
        self._handle(self._stepper.on_timer(time.monotonic(), self._graph_ready()))

    def _on_cmd(self, msg: Twist) -> None:
        if not ri.twist_is_finite(msg):
            self._throttle.warn("cmd", "cmd_vel with NaN or inf ignored")
            return
        self._handle(self._stepper.on_cmd(msg.linear.x, msg.linear.y, msg.angular.z, time.monotonic()))

    def _on_goal_status(self, msg: String) -> None:
        try:
            stamp = ri.parse_json_message(msg).get("goal_stamp_ns")
        except ValueError as exc:
            self._throttle.warn("goal status", f"goal status ignored: {exc}")
            return
        self._handle(self._stepper.on_goal_status(stamp, time.monotonic()))

    def _handle(self, events: Events) -> None:
        if events.peer_lost is not None:
            self._peer_lost = events.peer_lost
            self.get_logger().error(events.peer_lost)
            self.finished.set_result(1)
        for kind, warning in events.warnings:
            self._timeouts[kind] = self._timeouts.get(kind, 0) + 1
            self._throttle.warn(kind, warning)
        for record in events.outcomes:
            self._episode_pub.publish(ri.json_message(record))
            played = f"case {record['case']}: {record['outcome']} after {record['time']:.2f} s"
            if record["scored"]:
                self._outcomes[record["outcome"]] = self._outcomes.get(record["outcome"], 0) + 1
                self.get_logger().info(played)
            else:
                self._unscored += 1
                self.get_logger().warning(f"{played}, not scored: {_unscored_reason(record)}")
        if events.publish_goal or events.publish_state:
            frame = self._runner.frame()
            nav_frame = self._params.config.nav_frame
            if events.publish_goal:
                self._goal_pub.publish(sm.goal_to_pose(frame.goal, self._stepper.goal_stamp_ns, nav_frame))
                if self._camera is not None:
                    self._info_pub.publish(self._camera_info(frame.stamp_ns))
            if events.publish_state:
                if self._params.config.lidar:
                    self._publish_scans(frame)
                self._odom_pub.publish(sm.sim_frame_to_camera_odometry(frame))
                if self._camera is not None:
                    self._publish_camera(frame)
                self._humans_pub.publish(sm.humans_to_markers(frame, nav_frame, self._params.config.apply_fov))
                self._scene_pub.publish(sm.scene_markers(frame, nav_frame))
            # Time t starts once its data is out: a policy timer on sim time then finds it waiting.
            self._clock_pub.publish(Clock(clock=ri.ns_to_stamp(frame.stamp_ns)))
        if events.probe_goal and not events.publish_goal:
            # The goal alone (no clock: in real time it already ticked half a step on).
            self._goal_pub.publish(sm.goal_to_pose(self._runner.frame().goal, self._stepper.goal_stamp_ns,
                                                   self._params.config.nav_frame))
        if events.clock_ns is not None:
            self._clock_pub.publish(Clock(clock=ri.ns_to_stamp(events.clock_ns)))
        if events.done and not self._done_logged:
            self._done_logged = True
            self.get_logger().info("all episodes played")

    def _diagnostics(self, now: float) -> list[Status]:
        return [simulation_status(self.get_name(), phase=self._stepper.phase, episode=self._runner.index,
                                  episodes=self._params.config.num_episodes, outcomes=self._outcomes,
                                  answer_timeouts=self._timeouts["answer timeout"],
                                  ack_timeouts=self._timeouts["ack timeout"], peer_lost=self._peer_lost,
                                  unscored=self._unscored)]

    def _camera_info(self, stamp_ns: int) -> CameraInfo:
        return camera_messages.intrinsics_to_camera_info(self._camera.intrinsics, ri.ns_to_stamp(stamp_ns),
                                                         ri.CAMERA_FRAME)

    def _publish_camera(self, frame: SimFrame) -> None:
        """The synthetic camera's view of ``frame``, stamped like its odometry."""
        pose = (float(frame.robot_position[0]), float(frame.robot_position[1]), frame.robot_theta)
        rgb, depth = self._camera.render(pose, frame.human_positions, frame.human_radii)
        stamp = ri.ns_to_stamp(frame.stamp_ns)
        self._info_pub.publish(self._camera_info(frame.stamp_ns))
        self._colour_pub.publish(camera_messages.numpy_to_image(rgb, "rgb8", stamp, ri.CAMERA_FRAME))
        self._depth_pub.publish(camera_messages.numpy_to_image(depth, "16UC1", stamp, ri.CAMERA_FRAME))


    def _publish_scans(self, frame: SimFrame) -> None:
        """The lidar's scans since the previous state (a new episode: a new room, from its seed)."""
        import numpy as np

        config = self._params.config
        if self._runner.index != self._scan_episode:
            self._scan_episode = self._runner.index
            rng = np.random.default_rng([int(self._seeds[self._runner.index]), 0x5CA9])
            room = Clutter.room(rng, density=config.lidar_clutter)
            if self._scan_clock is None:
                self._scan_clock = ScanClock(self._lidar, room, rng)
            else:
                self._scan_clock.rng = rng
            self._scan_clock.reset(room)
        period = self._scan_clock.period
        for scan in self._scan_clock.advance(frame.stamp_ns * 1e-9, frame.robot_position, frame.robot_theta,
                                             frame.human_positions, frame.human_velocities, frame.human_radii):
            self._scan_pub.publish(camera_messages.scan_to_laser_scan(scan, ri.seconds_to_stamp(scan.stamp),
                                                                      ri.LASER_FRAME, period))


def _unscored_reason(record: dict) -> str:
    reasons = [f"{record['answer_timeouts']} steps without the policy's command"] if record["answer_timeouts"] else []
    if not record["goal_acknowledged"]:
        reasons.append("started without the policy's goal acknowledgement")
    return "; ".join(reasons)


def main(args=None) -> int:
    return run_node(CrowdSimNode, "crowdsim_node", (OSError, ValueError), args)


if __name__ == "__main__":
    sys.exit(main())
