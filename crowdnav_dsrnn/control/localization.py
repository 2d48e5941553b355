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
3. drops what cannot be believed. Messages with NaN / inf, with a position more than
   :data:`MAX_POSITION` from the odometry origin (which no true pose is) or with a reordered stamp
   are dropped; a clock jump (a stamp more than :data:`~crowdnav_dsrnn.control.stamps.CLOCK_JUMP`
   behind the newest) restarts the stream from it. A pose its source does not trust is dropped
   too: nav_msgs/Odometry carries the pose covariance, and a tracker that loses track says so
   with a large one (realsense-ros's T265 sets var x = var y = 0.01 x 10^(3 - confidence): 0.01 m^2
   at high confidence, 0.1 at medium, 1 at low, 10 when tracking failed; an EKF's grows while it
   dead-reckons). **The rule**: a pose whose position standard deviation
   sqrt(max(var x, var y)) is above ``max_position_std`` is low confidence ("confidence" warning,
   counted in :attr:`Localizer.low_confidence`); the default 0.5 m takes Kobuki wheel odometry
   (a fixed 0.1 m^2: 0.32 m) and a T265 at high or medium confidence, and drops a T265 at low
   confidence or lost. A zero covariance (a driver that does not fill it in) passes; a NaN or
   negative variance is no variance ("invalid"). A source whose covariance grows without bound
   (an EKF fed velocities only) needs a larger ``max_position_std``. Every dropped message leaves
   the state as it was, stamp included: without fresh poses the policy stops the robot within its
   ``input_timeout``. A silent input is the node's to report (:mod:`crowdnav_dsrnn.health`).
4. handles a pose jump: a pose farther from the last one than ``max_speed`` allows (plus
   :data:`POSITION_JUMP_SLACK`), or turned more than :data:`HEADING_JUMP` away from the heading
   the yaw rate predicts. The odometry frame itself moved: an odometry reset (a driver or a T265
   restarted, an EKF reset) or a relocalisation. As after a clock jump, the stream goes on from
   the new pose, and the result says so once, as a ``"jump"`` warning. With ``zero_on_start`` the
   navigation frame is ours and stays continuous (REP 105): it is re-anchored so that the new
   pose becomes the last one moved on by the velocity (the twist, measured on the body, does not
   jump), and a goal in the navigation frame stays where it was around the robot. Without it the
   navigation frame is the odometry frame (the sim bridge's world frame, whose robot does jump to
   the next episode's start), and the new pose is taken as it comes. A single outlier becomes a
   second jump, back, at the next valid pose.

The robot state's velocity is in the navigation frame (what the policy observes), not the
child frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from crowdnav_dsrnn.control import stamps
from crowdnav_dsrnn.frames import matrix_to_yaw, quaternion_to_matrix, rotate, rpy_to_matrix, wrap_angle

MAX_POSITION = 1.0e4
"""m from the odometry origin beyond which a position cannot be true (no robot here drives 10 km
on one odometry frame): such a message is dropped, like one with NaN."""
POSITION_JUMP_SLACK = 0.05
"""m a pose may lie beyond ``max_speed`` x dt from the last one (measurement noise, stamps close
together) before it counts as a jump."""
CLOCK_JUMP_CONFIRM = 3
"""Odometry messages in a row that must agree on a clock jump (back, or more than a second ahead)
before the stream restarts from it; an isolated outlier (one message stamped 0, or far in the
future, amid a valid stream) is dropped with a warning (:class:`~crowdnav_dsrnn.control.stamps.StampOrder`)."""
HEADING_JUMP = 1.0
"""rad between the heading and the last one turned on by the yaw rate beyond which a pose counts as
a jump (more than any heading noise or one control period's error of the gyro's prediction)."""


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
    """Consecutive poses implying a faster motion (m/s) are a pose jump (see the module docstring)."""
    max_position_std: float = 0.5
    """A pose whose x or y standard deviation (m, from the pose covariance) exceeds this is low
    tracking confidence and is dropped; 0.5 takes Kobuki wheel odometry (0.32 m) and a T265 at high
    or medium confidence (0.1 / 0.32 m), not at low (1 m)."""

    def __post_init__(self) -> None:
        for name in ("camera_xyz", "camera_rpy", "initial_pose"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(v) for v in value):
                raise ValueError(f"{name} must be 3 finite numbers, got {value}")
        if not self.nav_frame or not self.base_frame:
            raise ValueError("nav_frame and base_frame must not be empty")
        for name in ("max_speed", "max_position_std"):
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
    """max(var x, var y) of the pose covariance (m^2; 0 when the source does not fill it in)."""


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
    """(kind, message): kinds "invalid", "stamp", "confidence" (each a dropped message), "clock
    jump", "jump" (a pose jump, once, at the message that jumped)."""


class Localizer:
    """See the module docstring."""

    def __init__(self, config: LocalizationConfig):
        self.config = config
        self._offset = (0.0, 0.0, 0.0)  # nav <- odom, SE(2)
        self._rezero_pending = config.zero_on_start
        self.last: PlanarState | None = None
        self.pose_jumps = 0
        """Pose jumps seen (clock jumps: ``self._order.jumps``)."""
        self.low_confidence = 0
        """Poses dropped for their covariance (above ``max_position_std``)."""
        self._order = stamps.StampOrder(confirm=CLOCK_JUMP_CONFIRM)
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
        farthest = float(np.max(np.abs(odom.position)))
        if farthest > MAX_POSITION:
            return LocalizationResult(None, [("invalid", f"odometry position {farthest:.3g} m from its origin cannot be "
                                                         f"true (more than {MAX_POSITION:g} m); message dropped")])
        try:
            r_odom_cam = quaternion_to_matrix(odom.orientation)
        except ValueError as exc:
            return LocalizationResult(None, [("invalid", f"odometry has an {exc}; message dropped")])
        variance = float(odom.position_variance)
        if math.isnan(variance) or variance < 0.0:
            return LocalizationResult(None, [("invalid", f"odometry position variance {variance:.3g} m^2 is no "
                                                         "variance; message dropped")])
        std = math.sqrt(variance)
        if std > self.config.max_position_std:
            self.low_confidence += 1
            return LocalizationResult(None, [("confidence", f"low tracking confidence: position std {std:.3g} m > "
                                                            f"max_position_std {self.config.max_position_std:.3g} m; "
                                                            "pose dropped")])
        newest = self._order.newest
        verdict = self._order.check(odom.stamp)
        if verdict == stamps.OUTLIER:
            return LocalizationResult(None, [("stamp", f"odometry stamp {odom.stamp:.3f} s is more than "
                                                       f"{stamps.CLOCK_JUMP:g} s off the stream's {newest:.3f} s; "
                                                       f"message dropped (a clock jump needs {CLOCK_JUMP_CONFIRM} "
                                                       "messages in a row that agree)")])
        if verdict in (stamps.STALE, stamps.REPEAT) and self.last is not None and not self._rezero_pending:
            return LocalizationResult(None, [("stamp", f"odometry stamp {odom.stamp:.3f} s is not newer than "
                                                       f"{newest:.3f} s; message dropped")])
        warnings = []
        if verdict == stamps.JUMP:
            # No motion can be measured across the jump.
            self.last = None
            warnings.append(("clock jump", f"clock jump: odometry stamp {odom.stamp:.3f} s is more than "
                                           f"{stamps.CLOCK_JUMP:g} s off {newest:.3f} s, confirmed by "
                                           f"{CLOCK_JUMP_CONFIRM} messages in a row; restarted from it"))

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

        yaw_rate = float(angular[2])
        if self._rezero_pending:
            self._anchor(p_odom_base[:2], yaw, self.config.initial_pose)
            self._rezero_pending = False
            self.last = None
        state = self._state(odom.stamp, p_odom_base[:2], yaw, v_base[:2], yaw_rate)
        jump = self._jump(state)
        if jump is not None:
            self.pose_jumps += 1
            if self.config.zero_on_start:
                last, dt = self.last, state.stamp - self.last.stamp
                theta = last.theta + yaw_rate * dt
                # The twist, measured on the body, does not jump with the odometry frame.
                velocity = rotate(v_base[:2], theta - yaw)
                x, y = last.position + 0.5 * (last.velocity + velocity) * dt
                self._anchor(p_odom_base[:2], yaw, (x, y, theta))
                state = self._state(odom.stamp, p_odom_base[:2], yaw, v_base[:2], yaw_rate)
                jump += "; the navigation frame re-anchored at the last pose (odometry reset or relocalisation)"
            else:
                jump += "; taken as it comes (zero_on_start is false: the odometry frame is the navigation frame)"
            warnings.append(("jump", jump))
        self.last = state
        return LocalizationResult(state, warnings)

    def _state(self, stamp: float, position: np.ndarray, yaw: float, velocity: np.ndarray,
               yaw_rate: float) -> PlanarState:
        """The base's state in the navigation frame from its (position, yaw, velocity) in odom."""
        ox, oy, oth = self._offset
        theta = yaw + oth
        if not -math.pi <= theta < math.pi:
            theta = wrap_angle(theta)
        return PlanarState(stamp, np.array([ox, oy]) + rotate(position, oth), rotate(velocity, oth), theta, yaw_rate)

    def _jump(self, state: PlanarState) -> str | None:
        """What makes ``state`` a pose jump from the last state (None if it is not one)."""
        last = self.last
        if last is None:
            return None
        dt = state.stamp - last.stamp
        distance = float(np.hypot(*(state.position - last.position)))
        if distance > self.config.max_speed * dt + POSITION_JUMP_SLACK:
            return f"pose jumped {distance:.2f} m in {dt:.3f} s"
        turn = abs(wrap_angle(state.theta - (last.theta + state.yaw_rate * dt)))
        if turn > HEADING_JUMP:
            return f"heading jumped {turn:.2f} rad in {dt:.3f} s beyond the yaw rate's {state.yaw_rate:.2f} rad/s"
        return None

    def _anchor(self, position: np.ndarray, yaw: float, pose: tuple[float, float, float]) -> None:
        """Set nav <- odom so that the base pose (position, yaw) in odom maps to ``pose`` (x, y, yaw)."""
        x0, y0, th0 = pose
        oth = th0 - yaw
        shifted = rotate(position, oth)
        self._offset = (float(x0 - shifted[0]), float(y0 - shifted[1]), oth)
