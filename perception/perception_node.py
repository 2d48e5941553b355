"""``ros2 run crowdnav_dsrnn perception_node``: RGB-D images -> tracked humans in the navigation frame.

Subscribes (realsense-ros default names, remappable):

- ``camera/color/image_raw`` (sensor_msgs/Image, rgb8 / bgr8 / mono8),
- ``camera/aligned_depth_to_color/image_raw`` (sensor_msgs/Image, 16UC1 mm or 32FC1 m),
- ``camera/color/camera_info`` (sensor_msgs/CameraInfo),
- the ``odom_topic`` parameter (nav_msgs/Odometry, default ``/crowdnav/odom``: the localization
  node's robot pose in ``nav_frame``).

Colour and depth are paired by stamp (``sync_slop``); a pair newer than the newest robot pose
waits for the next pose (the localization output usually arrives after the camera's frame of
the same instant), and is given up for a newer pair. The robot pose is interpolated at the
pair's stamp, and :class:`~perception.pipeline.PerceptionPipeline` detects, tracks and fuses.
Publishes ``crowdnav/humans`` (visualization_msgs/MarkerArray, marker id = track id, see
:mod:`perception.messages`), ``crowdnav/perception/annotated`` (sensor_msgs/Image rgb8, only
while subscribed) and ``crowdnav/perception/status`` (std_msgs/String, one JSON object per
frame: counts and stage timings; ``"depth": "no depth"`` for a depth image without a single
valid pixel, whose frame publishes no humans: a dead depth stream is not an empty room, and the
policy stops when its humans go stale). Frames that cannot be used (no camera_info yet, an
unsupported encoding, a size that differs from camera_info, no robot pose at the stamp, a
stamp not newer than the previous frame) are skipped with a throttled warning and counted; a
clock jump (a frame or pose stamp far behind the newest, :mod:`crowdnav_dsrnn.control.stamps`)
restarts the tracks and the pose buffer instead.

The inputs accept best-effort publishers unless ``reliable_inputs`` (:mod:`crowdnav_dsrnn.nodes.qos`;
RELIABLE loses no frame of a reliable driver); the node logs its topics at start-up, warns "no
messages on <topic> for N s" when an input is silent for ``silence_timeout``, and publishes
``/diagnostics`` at 1 Hz: input rates and ages, frames per second, the pipeline's counts, skipped
frames, ERROR for a depth image without a valid pixel (:mod:`crowdnav_dsrnn.health`). Those
parameters are :class:`crowdnav_dsrnn.health.NodeIOConfig`'s, beside PerceptionConfig's.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time

from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from crowdnav_dsrnn import ros_interface as ri
from crowdnav_dsrnn.health import NodeIOConfig, RateMeter, Status, perception_status
from crowdnav_dsrnn.nodes.common import (DataclassParameters, NodeHealth, WarningThrottle, admit_sensor_stamp,
                                         guarded, run_node)
from crowdnav_dsrnn.nodes import qos
from perception import messages
from perception.annotate import annotate
from perception.config import PerceptionConfig
from perception.pipeline import PerceptionPipeline
from perception.time_sync import PoseBuffer, StampPairer

# Fields that need the network or the subscriptions rebuilt.
READ_ONLY = ("model", "weights", "person_class", "input_width", "input_height", "onnx_objectness", "num_threads",
             "appearance", "cnn_feature_layer", "odom_topic")


class PerceptionNode(Node):
    """The detector/tracker node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("perception_node", **kwargs)
        self._throttle = WarningThrottle(self.get_logger())
        self._params = DataclassParameters(self, PerceptionConfig, read_only=READ_ONLY, on_change=self._on_parameters)
        self._io = DataclassParameters(self, NodeIOConfig, read_only=("reliable_inputs",))
        config = self._params.config
        self._pipeline = PerceptionPipeline.from_config(config)
        self._pairer = StampPairer(config.sync_slop)
        self.poses = PoseBuffer()
        """Recent robot poses."""
        self._pending: tuple[Image, Image, float] | None = None
        self.camera_info: CameraInfo | None = None
        """The latest camera_info (None until one arrives)."""
        self.skipped: dict[str, int] = {}
        """Frames skipped, by reason."""
        self._big_endian_depth = 0
        self._processed = RateMeter(time.monotonic())
        self._last_frame: str | None = None
        """What became of the newest frame ("processed", "no depth", a skip reason)."""

        self._humans_pub = self.create_publisher(MarkerArray, ri.HUMANS, qos.SENSOR_QOS)
        self._annotated_pub = self.create_publisher(Image, ri.PERCEPTION_ANNOTATED, qos.IMAGE_QOS)
        self._status_pub = self.create_publisher(String, ri.PERCEPTION_STATUS, qos.SENSOR_QOS)
        guard = self._throttle
        self._health = NodeHealth(self, guard, self._diagnostics, lambda: self._io.config.silence_timeout)
        reliable = self._io.config.reliable_inputs
        subscribe = self._health.subscribe
        subscribe(Image, ri.COLOUR_IMAGE, guarded(guard, self._on_colour), qos.input_qos(qos.IMAGE_QOS, reliable))
        subscribe(Image, ri.DEPTH_IMAGE, guarded(guard, self._on_depth), qos.input_qos(qos.IMAGE_QOS, reliable))
        subscribe(CameraInfo, ri.CAMERA_INFO, guarded(guard, self._on_camera_info),
                  qos.input_qos(qos.CAMERA_INFO_QOS, reliable))
        subscribe(Odometry, config.odom_topic, guarded(guard, self._on_odometry),
                  qos.input_qos(qos.SENSOR_QOS, reliable))
        self._health.log_interface()

    @property
    def pipeline(self) -> PerceptionPipeline:
        return self._pipeline

    def _on_parameters(self, config: PerceptionConfig) -> None:
        self._pipeline.configure(config)
        self._pairer.slop = config.sync_slop

    def _skip(self, reason: str, message: str) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + 1
        self._last_frame = reason
        self._throttle.warn(reason, f"frame skipped: {message}")

    def _on_camera_info(self, msg: CameraInfo) -> None:
        self.camera_info = msg

    def _on_odometry(self, msg: Odometry) -> None:
        nav_frame = self._params.config.nav_frame
        if msg.header.frame_id not in ("", nav_frame):
            self._throttle.warn("odom frame", f"robot pose in frame {msg.header.frame_id!r} ignored: expected {nav_frame!r}")
            return
        self.poses.add(ri.stamp_to_seconds(msg.header.stamp), messages.odometry_to_pose(msg))
        if self._pending is not None and self.poses.covers(self._pending[2]):
            pending, self._pending = self._pending, None
            self._process(*pending)

    def _on_colour(self, msg: Image) -> None:
        self._pair(0, msg)

    def _on_depth(self, msg: Image) -> None:
        self._pair(1, msg)

    def _pair(self, stream: int, msg: Image) -> None:
        pair = self._pairer.add(stream, ri.stamp_to_seconds(msg.header.stamp), msg)
        if pair is None:
            return
        if self._pending is not None:  # superseded: use whatever pose there is for it
            pending, self._pending = self._pending, None
            self._process(*pending)
        if not self.poses.covers(pair[2]):
            self._pending = pair
        else:
            self._process(*pair)

    def _process(self, colour: Image, depth: Image, stamp: float) -> None:
        config = self._params.config
        if self.camera_info is None:
            return self._skip("no camera_info", "no camera_info received yet")
        info = self.camera_info
        for name, image in (("colour", colour), ("depth", depth)):
            if (image.width, image.height) != (info.width, info.height):
                return self._skip("size mismatch", f"{name} image is {image.width}x{image.height}, camera_info "
                                                   f"says {info.width}x{info.height}")
        if not admit_sensor_stamp(self._pipeline.admit(stamp), stamp, "frame", self._skip, self._throttle):
            return
        try:
            rgb = messages.image_to_rgb(colour)
            depth_m = messages.image_to_depth_metres(depth)
            intrinsics = messages.camera_info_to_intrinsics(info)
        except ValueError as exc:
            return self._skip("bad image", str(exc))
        pose = self.poses.at(stamp, config.pose_tolerance)
        if pose is None:
            return self._skip("no pose", f"no robot pose on {config.odom_topic} near stamp {stamp:.3f} s")
        if depth.is_bigendian:
            self._big_endian_depth += 1
            self._throttle.warn("big-endian depth", f"depth image is big-endian (byte-swapped; "
                                                    f"{self._big_endian_depth} so far)")
        result = self._pipeline.process(rgb, depth_m, intrinsics, stamp, pose)
        self._processed.received(time.monotonic())
        self._last_frame = "processed" if result.has_depth else "no depth"
        if result.has_depth:
            self._humans_pub.publish(messages.humans_to_markers(result.humans, result.deleted_ids,
                                                                colour.header.stamp, config.nav_frame,
                                                                config.human_radius))
        else:
            self._throttle.warn("no depth", "no depth: the depth image has no valid pixel (all zero, NaN, inf or "
                                            "negative); humans not published (unknown, not an empty room)")
        if config.publish_annotated and self._annotated_pub.get_subscription_count() > 0:
            self._annotated_pub.publish(messages.numpy_to_image(annotate(rgb, result), "rgb8", colour.header.stamp,
                                                                colour.header.frame_id))
        self._status_pub.publish(String(data=json.dumps(self._status(result), sort_keys=True)))

    def _diagnostics(self, now: float) -> list[Status]:
        return [perception_status(self.get_name(), fps=self._processed.rate(now),
                                  totals=dataclasses.asdict(self._pipeline.stats), skipped=self.skipped,
                                  last_frame=self._last_frame, unpaired_images=self._pairer.dropped)]

    def _status(self, result) -> dict:
        return {"stamp": result.stamp, "depth": "ok" if result.has_depth else "no depth",
                "big_endian_depth_frames": self._big_endian_depth,
                "detections": len(result.detections), "humans": len(result.humans),
                "located": len(result.located), "deleted": result.deleted_ids,
                "seconds": {k: round(v, 5) for k, v in result.seconds.items()},
                "totals": dataclasses.asdict(self._pipeline.stats), "skipped": dict(self.skipped),
                "unpaired_images": self._pairer.dropped}


def main(args=None) -> int:
    return run_node(PerceptionNode, "perception_node", (ValueError, FileNotFoundError), args)


if __name__ == "__main__":
    sys.exit(main())
