"""The 2D lidars of the TurtleBots: their data-sheet figures, the mount, and one scan.

A :class:`LidarProfile` holds what a maker's data sheet gives (angular resolution at the typical
scan rate, range limits, range accuracy) and what it does not (dropouts: our choice, stated); a
:class:`LidarMount` where the lidar sits on the robot; a :class:`Scan` one revolution as
``sensor_msgs/LaserScan`` carries it (angles counter-clockwise from the laser frame's x axis,
ranges in metres, ``inf`` where a beam returned nothing, REP 117).

The simulated lidar (:mod:`sim_bridge.synthetic_lidar`) renders scans with these figures, and the
people detector (:mod:`perception.lidar_detector`) reads them. No rclpy here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class LidarProfile:
    """One lidar model at its typical scan rate."""

    name: str
    angular_resolution_deg: float
    """Angle between consecutive beams (degrees); the beams cover 360 degrees."""
    scan_rate_hz: float
    """Revolutions per second (one scan each)."""
    range_min: float
    """Nearest return (m); nearer objects give no return."""
    range_max: float
    """Farthest return (m) on a bright target."""
    range_noise: tuple[tuple[float, float, float], ...]
    """Range error as (up to range m, absolute sigma m, relative sigma): the standard deviation of
    a return at range r is ``absolute + relative * r`` in the first band whose upper edge r does
    not exceed. The data sheets give a band (+-10 mm, +-3 %, "< 1 % of the distance"), read here
    as two standard deviations: 95 % of the returns fall within it."""
    dropout: float = 0.005
    """Probability that a beam returns nothing although it hits something (dark or glancing
    surfaces). Not in the data sheets: our choice, half a percent."""
    source: str = ""
    """Where the figures come from."""

    def __post_init__(self) -> None:
        for name in ("angular_resolution_deg", "scan_rate_hz", "range_min", "range_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"lidar {self.name}: {name} must be a positive number, got {value}")
        if self.range_min >= self.range_max:
            raise ValueError(f"lidar {self.name}: range_min must be below range_max")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"lidar {self.name}: dropout must be in [0, 1), got {self.dropout}")

    @property
    def num_beams(self) -> int:
        """Beams per scan."""
        return int(round(360.0 / self.angular_resolution_deg))

    @property
    def angle_increment(self) -> float:
        """Radians between consecutive beams."""
        return 2.0 * math.pi / self.num_beams

    def angles(self) -> np.ndarray:
        """(K,) beam angles (rad) in the laser frame, from -pi, counter-clockwise."""
        return -math.pi + self.angle_increment * np.arange(self.num_beams)

    def noise_sigma(self, ranges: np.ndarray) -> np.ndarray:
        """Standard deviation (m) of the range error at each range."""
        ranges = np.asarray(ranges, dtype=np.float64)
        sigma = np.zeros_like(ranges)
        done = np.zeros(ranges.shape, bool)
        for upper, absolute, relative in self.range_noise:
            band = ~done & (ranges <= upper)
            sigma[band] = absolute + relative * ranges[band]
            done |= band
        last = self.range_noise[-1] if self.range_noise else (0.0, 0.0, 0.0)
        sigma[~done] = last[1] + last[2] * ranges[~done]
        return sigma


LIDAR_PROFILES = {
    "rplidar_a1": LidarProfile(
        "rplidar_a1", angular_resolution_deg=1.0, scan_rate_hz=5.5, range_min=0.15, range_max=12.0,
        range_noise=((1.5, 0.00025, 0.0), (12.0, 0.0, 0.005)),
        source="Slamtec RPLIDAR A1M8 data sheet (rev. 3.0): 0.15-12 m, 1 deg at the typical 5.5 Hz (360 "
               "samples per scan), range resolution < 0.5 mm within 1.5 m and < 1 % of the distance beyond; "
               "TurtleBot 4"),
    "rplidar_a2": LidarProfile(
        "rplidar_a2", angular_resolution_deg=0.45, scan_rate_hz=10.0, range_min=0.15, range_max=12.0,
        range_noise=((1.5, 0.00025, 0.0), (12.0, 0.0, 0.005)),
        source="Slamtec RPLIDAR A2M8 data sheet (rev. 2.5): 0.15-12 m, 0.45 deg at the typical 10 Hz (8,000 "
               "samples/s); range accuracy as the A1's (the sheet's resolution figures); TurtleBot 2i"),
    "rplidar_a3": LidarProfile(
        "rplidar_a3", angular_resolution_deg=0.225, scan_rate_hz=10.0, range_min=0.2, range_max=25.0,
        range_noise=((1.5, 0.00025, 0.0), (25.0, 0.0, 0.005)),
        source="Slamtec RPLIDAR A3M1: 0.2-25 m (white targets; 10 m on black), 0.225 deg at the typical "
               "10 Hz (16 kHz); range accuracy as the A1's; the authors' own TurtleBot 2i sim2real"),
    "lds_02": LidarProfile(
        "lds_02", angular_resolution_deg=1.0, scan_rate_hz=5.0, range_min=0.16, range_max=8.0,
        range_noise=((0.3, 0.005, 0.0), (6.0, 0.0, 0.015), (8.0, 0.0, 0.025)),
        source="ROBOTIS LDS-02 e-manual: 160-8,000 mm, 1 deg at 5 Hz (2.3 kHz fixed), accuracy +-10 mm "
               "(0.16-0.3 m), +-3 % (0.3-6 m), +-5 % (6-8 m); TurtleBot 3"),
}
"""The lidars of the TurtleBots a Jazzy user owns, by name."""


@dataclass(frozen=True)
class LidarMount:
    """Where the lidar sits on the robot: its position in the base frame and its yaw; ``height``
    (m above the floor) decides what the beam plane cuts of a person (legs below
    :data:`TORSO_HEIGHT`, the torso above)."""

    xy: tuple[float, float] = (0.0, 0.0)
    yaw: float = 0.0
    height: float = 0.25

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (*self.xy, self.yaw, self.height)) or self.height <= 0.0:
            raise ValueError(f"lidar mount must be finite with a positive height, got {self}")


TORSO_HEIGHT = 0.8
"""m: a beam plane at or above this height cuts a person's torso, below it the two legs."""


@dataclass
class Scan:
    """One revolution, as a LaserScan carries it."""

    angles: np.ndarray
    """(K,) rad in the laser frame, counter-clockwise."""
    ranges: np.ndarray
    """(K,) m; ``inf`` = no return."""
    range_min: float
    range_max: float
    stamp: float = 0.0
    """s, the time of the scan."""
    meta: dict = field(default_factory=dict)

    def valid(self) -> np.ndarray:
        """(K,) bool, beams with a return inside the limits."""
        r = self.ranges
        return np.isfinite(r) & (r >= self.range_min) & (r <= self.range_max)

    def points(self) -> np.ndarray:
        """(K, 2) Cartesian points in the laser frame (NaN where a beam is not valid)."""
        ok = self.valid()
        r = np.where(ok, self.ranges, np.nan)
        return np.stack([r * np.cos(self.angles), r * np.sin(self.angles)], axis=-1)


def lidar_profile(name: str) -> LidarProfile:
    """The profile ``name`` (:data:`LIDAR_PROFILES`).

    Raises
    ------
    ValueError
        An unknown name, naming the known ones.
    """
    try:
        return LIDAR_PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown lidar {name!r}; known: {', '.join(LIDAR_PROFILES)}") from None
