"""All settings of the perception pipeline and its node, one flat dataclass (one ROS parameter per field).

:class:`PerceptionConfig` builds the configs of the pieces (:class:`DetectorConfig`,
:class:`TrackerConfig`, :class:`DepthFusionConfig`, :class:`CameraMount`), so every parameter
is validated where it is used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from perception.appearance import APPEARANCE_MODELS
from perception.camera import CameraMount
from perception.depth_fusion import DepthFusionConfig
from perception.detector import DetectorConfig
from perception.fetch_weights import find_cached
from perception.kalman_filter import MotionModelConfig
from perception.tracker import TrackerConfig


@dataclass(frozen=True)
class PerceptionConfig:
    """Parameters of the detector/tracker node (one ROS parameter per field)."""

    model: str = ""
    """Darknet .cfg or .onnx file; empty: the cached yolov3-tiny (python -m perception.fetch_weights)."""
    weights: str = ""
    """Darknet .weights file (with a .cfg model)."""
    person_class: int = 0
    """Index of the person class in the network's classes (0 in COCO)."""
    confidence_threshold: float = 0.25
    """Minimum person score of a detection (0.25: Darknet's default)."""
    nms_threshold: float = 0.45
    """Non-maximum suppression IoU threshold."""
    containment_threshold: float = 0.8
    """A box more than this fraction inside a larger box is dropped, unless it scores over twice that box; 1 = off."""
    input_width: int = 416
    """Network input width (px, multiple of 32); smaller is faster, larger finds smaller people."""
    input_height: int = 416
    """Network input height (px, multiple of 32)."""
    onnx_objectness: bool = True
    """ONNX output rows have an objectness column (YOLOv5); False: YOLOv8 rows."""
    num_threads: int = 0
    """OpenCV threads (cv2.setNumThreads); 0 keeps OpenCV's default."""
    appearance: str = "hsv"
    """Appearance model in the matching cost: hsv (colour histograms), cnn (detector features) or none (SORT)."""
    cnn_feature_layer: str = "leaky_9"
    """OpenCV layer of the detector whose output the cnn appearance model pools (leaky_9: yolov3-tiny, stride 16)."""
    n_init: int = 3
    """Matched frames in a row before a track is confirmed (and published)."""
    max_age: float = 2.0
    """Seconds a confirmed track survives without a matched detection."""
    max_iou_distance: float = 0.7
    """Largest 1 - IoU of an overlap match."""
    max_appearance_distance: float = 0.25
    """Largest cosine distance of an appearance match."""
    gallery_size: int = 50
    """Appearance descriptors kept per track."""
    compensate_rotation: bool = True
    """Move every track's predicted box by the robot's yaw change since the previous frame (from the
    robot pose that comes with each frame), so that turning does not break the overlap and motion
    gate (camera motion compensation; our option: Deep SORT and the reference's pipeline have none,
    False)."""
    measurement_noise: float = 0.1
    """Std of a detected box's centre and height, as a fraction of its height."""
    acceleration_noise: float = 1.0
    """White-noise acceleration density of a box (box heights / s^2 / sqrt(Hz))."""
    central_fraction: float = 0.5
    """Central part of a box (fraction of its width and height) whose depth pixels are used."""
    min_valid_fraction: float = 0.05
    """A box with fewer valid depth pixels (fraction of that part) has no depth: tracked, not published."""
    depth_percentile: float = 50.0
    """Percentile of the valid depths taken as a box's depth (50 = median)."""
    min_depth: float = 0.2
    """Depths below this (m) are invalid."""
    max_depth: float = 10.0
    """Depths above this (m) are invalid."""
    depth_offset: float = 0.15
    """Distance (m) added along the viewing ray, from the body's visible front to its centre."""
    camera_xyz: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Position (m) of camera_link (x forward, z up) in the robot base frame."""
    camera_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Orientation (roll, pitch, yaw; rad) of camera_link in the robot base frame."""
    human_radius: float = 0.3
    """Radius (m) given to each published human (marker scale.x = diameter)."""
    nav_frame: str = "odom"
    """Frame of the published humans and of the robot pose input."""
    odom_topic: str = "/crowdnav/odom"
    """nav_msgs/Odometry with the robot pose in nav_frame (the localization node's output)."""
    sync_slop: float = 0.02
    """Colour and depth images whose stamps differ by at most this (s) are paired."""
    pose_tolerance: float = 0.3
    """A frame needs a robot pose within this time (s) of its stamp (interpolated between the poses around it)."""
    publish_annotated: bool = True
    """Publish the colour image with boxes and track ids (only while someone subscribes)."""

    def __post_init__(self) -> None:
        if self.appearance not in APPEARANCE_MODELS:
            raise ValueError(f"appearance must be one of {APPEARANCE_MODELS}, got {self.appearance!r}")
        if self.num_threads < 0:
            raise ValueError(f"num_threads must be >= 0, got {self.num_threads}")
        for name in ("human_radius", "sync_slop", "pose_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be positive, got {value}")
        if not self.nav_frame or not self.odom_topic:
            raise ValueError("nav_frame and odom_topic must not be empty")
        # The pieces validate the rest; a bad value fails here, at the parameter that holds it.
        DetectorConfig(model=self.model or "yolov3-tiny.cfg", **self._detector_fields())
        self.tracker_config()
        self.fusion_config()
        self.mount()

    def _detector_fields(self) -> dict:
        return dict(weights=self.weights, person_class=self.person_class,
                    confidence_threshold=self.confidence_threshold, nms_threshold=self.nms_threshold,
                    containment_threshold=self.containment_threshold,
                    input_width=self.input_width, input_height=self.input_height,
                    onnx_objectness=self.onnx_objectness,
                    feature_layer=self.cnn_feature_layer if self.appearance == "cnn" else "")

    def detector_config(self) -> DetectorConfig:
        """The detector's config; an empty ``model`` resolves to the cached yolov3-tiny.

        Raises
        ------
        FileNotFoundError
            When ``model`` is empty and the cache has no yolov3-tiny.
        """
        fields = self._detector_fields()
        if self.model:
            return DetectorConfig(model=self.model, **fields)
        files = find_cached(verify=False)
        if files is None:
            raise FileNotFoundError("no model given and no cached yolov3-tiny: run `python -m perception.fetch_weights`")
        fields["weights"] = str(files.weights)
        return DetectorConfig(model=str(files.cfg), **fields)

    def tracker_config(self) -> TrackerConfig:
        motion = MotionModelConfig(measurement_noise=self.measurement_noise, acceleration_noise=self.acceleration_noise)
        return TrackerConfig(n_init=self.n_init, max_age=self.max_age, max_iou_distance=self.max_iou_distance,
                             max_appearance_distance=self.max_appearance_distance, gallery_size=self.gallery_size,
                             motion=motion)

    def fusion_config(self) -> DepthFusionConfig:
        return DepthFusionConfig(central_fraction=self.central_fraction, min_valid_fraction=self.min_valid_fraction,
                                 percentile=self.depth_percentile, min_depth=self.min_depth,
                                 max_depth=self.max_depth, depth_offset=self.depth_offset)

    def mount(self) -> CameraMount:
        return CameraMount(tuple(self.camera_xyz), tuple(self.camera_rpy))
