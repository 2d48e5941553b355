"""The localization node's logic without ROS: T265 odometry -> robot state in the navigation frame.

A T265 reports the pose of its own body (``camera_pose_frame``) in its odometry frame, and its
twist in the body frame (REP 105; some realsense-ros versions use the odometry frame, see
``twist_in_child_frame``). :class:`Localizer`

1. moves from the camera to the robot base with the camera's mounting pose (``camera_xyz``,
   ``camera_rpy``: the camera frame in the base frame, as a URDF joint would give it), including
   the lever-arm term of the velocity (v_base = v_cam + w x r);
2. projects onto the plane (x, y, yaw) and applies the navigation frame: an SE(2) offset that
   the *re-zero* sets so that the robot's current pose becomes ``initial_pose`` (at the first
   message when ``zero_on_start``, and whenever :meth:`Localizer.request_rezero` is called);
3. reports, without stopping: jumps (consecutive poses farther apart than ``max_speed`` allows;
   the T265 jumps when it relocalises), a pose variance above ``max_position_variance`` (the
   T265's confidence drop: realsense-ros sets it to 0.01 x 10^(3 - confidence)). Messages with
   NaN / inf or a reordered stamp are dropped; a clock jump (a stamp more than
   :data:`~crowdnav_dsrnn.control.stamps.CLOCK_JUMP` behind the newest) restarts the stream from it.
   A silent input is the node's to report (:mod:`crowdnav_dsrnn.health`).

The robot state's velocity is in the navigation frame (what the policy observes), not the
child frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from crowdnav_dsrnn.control import stamps
from crowdnav_dsrnn.frames import matrix_to_yaw, quaternion_to_matrix, rotate, rpy_to_matrix, wrap_angle


@dataclass(frozen=True)
class LocalizationConfig:
    """Parameters of the localization node (one ROS parameter per field)."""

    camera_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Position (m) of the T265 body frame in the robot base frame."""
    camera_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Orientation (roll, pitch, yaw; rad) of the T265 body frame in the robot base frame."""
    twist_in_child_frame: bool = True
    """The input twist is in the camera body frame (REP 105); False = in the odometry frame."""
    zero_on_start: bool = True
    """Re-zero at the first message: the robot starts at initial_pose. False keeps the T265's
    own odometry frame (the simulator bridge, whose odometry frame is its world frame)."""
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Pose (x m, y m, yaw rad) given to the robot when the navigation frame is re-zeroed."""
    nav_frame: str = "odom"
    """frame_id of the published robot state."""
    base_frame: str = "base_link"
    """child_frame_id of the published robot state."""
    max_speed: float = 3.0
    """Consecutive poses implying a faster motion (m/s) are reported as a jump."""
    max_position_variance: float = 0.05
    """Warn when the input's x or y variance (m^2) exceeds this (low tracking confidence)."""

    def __post_init__(self) -> None:
        for name in ("camera_xyz", "camera_rpy", "initial_pose"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(v) for v in value):
                raise ValueError(f"{name} must be 3 finite numbers, got {value}")
        if not self.nav_frame or not self.base_frame:
            raise ValueError("nav_frame and base_frame must not be empty")
        for name in ("max_speed", "max_position_variance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value}")


@dataclass
class CameraOdometry:
    """One T265 odometry message."""

    stamp: float
    """s."""
    position: np.ndarray
    """(3,) camera position in the odometry frame (m)."""
    orientation: np.ndarray
    """(4,) camera orientation quaternion (x, y, z, w)."""
    linear: np.ndarray
    """(3,) linear velocity (m/s), frame per ``twist_in_child_frame``."""
    angular: np.ndarray
    """(3,) angular velocity (rad/s), same frame."""
    position_variance: float = 0.0
    """max(var x, var y) of the pose covariance (m^2)."""


@dataclass
class PlanarState:
    """The robot base in the navigation frame."""

    stamp: float
    position: np.ndarray
    """(2,) m."""
    velocity: np.ndarray
    """(2,) navigation-frame velocity (m/s)."""
    theta: float
    """Heading (rad)."""
    yaw_rate: float
    """rad/s."""


@dataclass
class LocalizationResult:
    """What one input message gives: the state (None if the message was dropped) and warnings."""

    state: PlanarState | None
    warnings: list[tuple[str, str]] = field(default_factory=list)
    """(kind, message): kinds "invalid", "stamp", "clock jump", "confidence", "jump"."""


class Localizer:
    """See the module docstring."""

    def __init__(self, config: LocalizationConfig):
        self.config = config
        self._offset = (0.0, 0.0, 0.0)  # nav <- odom, SE(2)
        self._rezero_pending = config.zero_on_start
        self.last: PlanarState | None = None
        self._order = stamps.StampOrder()
        self._set_extrinsic()

    def set_config(self, config: LocalizationConfig) -> None:
        """Apply changed parameters; a changed initial_pose applies at the next re-zero."""
        self.config = config
        self._set_extrinsic()

    def _set_extrinsic(self) -> None:
        cfg = self.config
        self._r_base_cam = rpy_to_matrix(*cfg.camera_rpy)
        self._p_base_cam = np.asarray(cfg.camera_xyz, dtype=np.float64)

    def request_rezero(self) -> None:
        """Re-zero the navigation frame at the next message (the current pose -> initial_pose)."""
        self._rezero_pending = True

    def update(self, odom: CameraOdometry) -> LocalizationResult:
        """Take one odometry message."""
        values = np.concatenate([np.ravel(odom.position), np.ravel(odom.orientation), np.ravel(odom.linear),
                                 np.ravel(odom.angular), [odom.stamp]])
        if not np.all(np.isfinite(values)):
            return LocalizationResult(None, [("invalid", "odometry contains NaN or inf; message dropped")])
        try:
            r_odom_cam = quaternion_to_matrix(odom.orientation)
        except ValueError as exc:
            return LocalizationResult(None, [("invalid", f"odometry has an {exc}; message dropped")])
        newest = self._order.newest
        verdict = self._order.check(odom.stamp)
        if verdict in (stamps.STALE, stamps.REPEAT) and self.last is not None and not self._rezero_pending:
            return LocalizationResult(None, [("stamp", f"odometry stamp {odom.stamp:.3f} s is not newer than "
                                                       f"{newest:.3f} s; message dropped")])
        warnings = []
        if verdict == stamps.JUMP:
            # No motion can be measured across the jump.
            self.last = None
            warnings.append(("clock jump", f"clock jump: odometry stamp {odom.stamp:.3f} s is more than "
                                           f"{stamps.CLOCK_JUMP:g} s behind {newest:.3f} s; restarted from it"))
        if not math.isfinite(odom.position_variance) or odom.position_variance > self.config.max_position_variance:
            warnings.append(("confidence", f"low tracking confidence: position variance {odom.position_variance:.3g}"
                                           f" m^2 > {self.config.max_position_variance:.3g}"))

        # Base pose and velocity in the odometry frame.
        r_odom_base = r_odom_cam @ self._r_base_cam.T
        p_odom_cam = np.asarray(odom.position, dtype=np.float64)
        p_odom_base = p_odom_cam - r_odom_base @ self._p_base_cam
        linear = np.asarray(odom.linear, dtype=np.float64)
        angular = np.asarray(odom.angular, dtype=np.float64)
        if self.config.twist_in_child_frame:
            linear = r_odom_cam @ linear
            angular = r_odom_cam @ angular
        v_base = linear + np.cross(angular, p_odom_base - p_odom_cam)
        yaw = matrix_to_yaw(r_odom_base)

        if self._rezero_pending:
            self._rezero(p_odom_base[:2], yaw)
            self.last = None
        ox, oy, oth = self._offset
        position = np.array([ox, oy]) + rotate(p_odom_base[:2], oth)
        theta = yaw + oth
        if not -math.pi <= theta < math.pi:
            theta = wrap_angle(theta)
        state = PlanarState(odom.stamp, position, rotate(v_base[:2], oth), theta, float(angular[2]))
        if self.last is not None:
            dt = state.stamp - self.last.stamp
            distance = float(np.hypot(*(state.position - self.last.position)))
            if distance > self.config.max_speed * dt:
                warnings.append(("jump", f"pose jumped {distance:.2f} m in {dt:.3f} s"))
        self.last = state
        return LocalizationResult(state, warnings)

    def _rezero(self, position: np.ndarray, yaw: float) -> None:
        """Set nav <- odom so that the base pose (position, yaw) in odom maps to initial_pose."""
        x0, y0, th0 = self.config.initial_pose
        oth = th0 - yaw
        shifted = rotate(position, oth)
        self._offset = (x0 - shifted[0], y0 - shifted[1], oth)
        self._rezero_pending = False
