"""Planar rigid-body helpers shared by the simulator's metrics, the controller, the localizer,
perception and the sim bridge.

Angles in radians, positions in metres, quaternions as ``(x, y, z, w)`` (the ROS order).
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(angle):
    """``angle`` (rad; a float or an array) wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by ``yaw`` about +z."""
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def quaternion_to_matrix(q) -> np.ndarray:
    """(3, 3) rotation matrix of quaternion ``q`` = (x, y, z, w); ``q`` need not be unit.

    Raises
    ------
    ValueError
        When ``q`` is (almost) zero or not finite.
    """
    x, y, z, w = (float(v) for v in q)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"invalid quaternion {tuple(q)}")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def quaternion_to_yaw(q) -> float:
    """Heading (rad) of quaternion ``q`` = (x, y, z, w): the angle of the rotated x axis in the xy plane."""
    x, y, z, w = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(3, 3) rotation R = Rz(yaw) Ry(pitch) Rx(roll) (the URDF / tf2 convention)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def matrix_to_yaw(rotation: np.ndarray) -> float:
    """Heading of a (3, 3) rotation: the angle of its x axis projected on the xy plane."""
    return math.atan2(rotation[1, 0], rotation[0, 0])


def rotate(vector, angle: float) -> np.ndarray:
    """2D ``vector`` (2,) rotated by ``angle``: R(angle) v."""
    c, s = math.cos(angle), math.sin(angle)
    vx, vy = float(vector[0]), float(vector[1])
    return np.array([c * vx - s * vy, s * vx + c * vy])


def world_to_base(vector, theta: float) -> np.ndarray:
    """A world-frame 2D vector expressed in the base frame of a robot with heading ``theta``."""
    return rotate(vector, -theta)


def base_to_world(vector, theta: float) -> np.ndarray:
    """A base-frame 2D vector of a robot with heading ``theta`` expressed in the world frame."""
    return rotate(vector, theta)
