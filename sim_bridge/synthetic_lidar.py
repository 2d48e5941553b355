"""A simulated 2D lidar on the robot: people as a lidar sees them, among clutter that is not people.

:meth:`SyntheticLidar.render` casts the beams of a :class:`~perception.lidar.LidarProfile` from
the lidar's pose (its :class:`~perception.lidar.LidarMount` on the robot) and returns a
:class:`~perception.lidar.Scan`:

- **people** at the scan height: below :data:`~perception.lidar.TORSO_HEIGHT` two legs (circles
  of :data:`LEG_RADIUS`, :data:`HIP_HALF_WIDTH` to each side of the body axis) that swing fore and
  aft with the walking speed (a gait phase per person, advanced by the distance walked, so a
  person standing still is two static legs); at or above it the torso (a circle of
  :data:`TORSO_FRACTION` of the body radius);
- **clutter** (:class:`Clutter`): the walls of a room around the arena, and leg-like objects
  along them (table and chair legs, bins, pillars), all outside the walking area, so no human
  walks through them;
- nearer surfaces hide farther ones (each beam returns its first hit), returns beyond the
  profile's range limits are ``inf``, ranges carry the profile's noise, and a beam drops out with
  the profile's ``dropout``.

Randomness comes from the generator the caller passes (the scene's clutter from its own seed), so
a scan is reproducible. Only numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.lidar import TORSO_HEIGHT, LidarMount, LidarProfile, Scan

LEG_RADIUS = 0.06
"""m, a leg's cross-section at shin to knee height (calf about 0.11-0.12 m across)."""
HIP_HALF_WIDTH = 0.1
"""m from the body axis to each leg's centre."""
STRIDE = 1.4
"""m walked per gait cycle (two steps of 0.7 m, a walking adult's)."""
SWING = 0.25
"""m: at full walking speed (:data:`SWING_SPEED` and above) each leg swings this far fore and aft
of the body axis at the scan height."""
SWING_SPEED = 1.2
"""m/s at which the swing reaches :data:`SWING`; slower walkers swing proportionally less."""
TORSO_FRACTION = 0.6
"""A torso's radius as a share of the body (footprint) radius."""


@dataclass
class Clutter:
    """Static objects of one scene: circles (centre, radius) and the room's walls, a square of
    half-width ``wall_half_width`` (m) centred on the arena's origin. Each circle has a ``kind``:
    ``table_leg``, ``chair_leg``, ``bin`` or ``pillar``."""

    centres: np.ndarray  #: (M, 2) m
    radii: np.ndarray  #: (M,) m
    kinds: list[str]
    wall_half_width: float

    @classmethod
    def empty(cls, wall_half_width: float = math.inf) -> "Clutter":
        return cls(np.zeros((0, 2)), np.zeros(0), [], wall_half_width)

    @classmethod
    def room(cls, rng: np.random.Generator, *, density: float = 0.5, walking_half_width: float = 7.0,
             wall_half_width: float = 8.5) -> "Clutter":
        """A room: walls at ``wall_half_width`` and, along them, about ``density`` objects per metre
        of wall in the band between ``walking_half_width`` and the wall (tables of 4 legs, chairs
        of 4 legs, bins, pillars; 0 = bare walls)."""
        if not walking_half_width < wall_half_width:
            raise ValueError("the walls must lie outside the walking area")
        centres, radii, kinds = [], [], []
        count = rng.poisson(density * 8.0 * wall_half_width) if density > 0 else 0
        band = wall_half_width - walking_half_width
        for _ in range(count):
            side = rng.integers(4)
            kind = rng.choice(["table", "chair", "bin", "pillar"], p=[0.3, 0.35, 0.2, 0.15])
            heading = rng.uniform(0.0, math.pi)
            half = {"table": (0.4, 0.3), "chair": (0.2, 0.2)}.get(kind, (0.0, 0.0))
            radius = {"table": 0.025, "chair": 0.015, "bin": rng.uniform(0.12, 0.2),
                      "pillar": rng.uniform(0.15, 0.3)}[kind]
            # The whole object lies between the walking area and the wall.
            extent = math.hypot(*half) + radius + 0.05
            if 2.0 * extent > band:
                continue
            along = rng.uniform(-wall_half_width + extent, wall_half_width - extent)
            depth = rng.uniform(walking_half_width + extent, wall_half_width - extent)
            centre = _on_side(side, along, depth)
            if kind in ("table", "chair"):
                c, s = math.cos(heading), math.sin(heading)
                for dx, dy in ((-1, -1), (-1, 1), (1, -1), (1, 1)):
                    ox, oy = dx * half[0], dy * half[1]
                    centres.append((centre[0] + c * ox - s * oy, centre[1] + s * ox + c * oy))
                    radii.append(radius)
                    kinds.append(f"{kind}_leg")
            else:
                centres.append(centre)
                radii.append(radius)
                kinds.append(str(kind))
        return cls(np.array(centres, dtype=np.float64).reshape(-1, 2), np.array(radii, dtype=np.float64), kinds,
                   wall_half_width)


def _on_side(side: int, along: float, depth: float) -> tuple[float, float]:
    return ((depth, along), (-depth, along), (along, depth), (along, -depth))[side]


class SyntheticLidar:
    """The lidar ``profile`` at ``mount`` on the robot; keeps each person's gait phase between
    :meth:`render` calls (one per scan; :meth:`reset` at a new episode)."""

    def __init__(self, profile: LidarProfile, mount: LidarMount | None = None):
        self.profile = profile
        self.mount = mount or LidarMount()
        self._angles = profile.angles()
        self._phase: np.ndarray | None = None
        self._last: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the gait phases (a new episode, or new people)."""
        self._phase = None
        self._last = None

    def leg_circles(self, positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The circles the beam plane cuts of each person: (L, 2) centres, (L,) radii and (L,) the
        person each belongs to; advances the gait phases by the distance walked since the last call."""
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        velocities = np.asarray(velocities, dtype=np.float64).reshape(-1, 2)
        radii = np.asarray(radii, dtype=np.float64).reshape(-1)
        n = len(positions)
        if self.mount.height >= TORSO_HEIGHT:
            return positions.copy(), TORSO_FRACTION * radii, np.arange(n)
        if self._phase is None or len(self._phase) != n:
            self._phase = rng.uniform(0.0, 2.0 * math.pi, n)
            self._last = positions.copy()
        walked = np.linalg.norm(positions - self._last, axis=-1)
        self._phase = (self._phase + 2.0 * math.pi * walked / STRIDE) % (2.0 * math.pi)
        self._last = positions.copy()
        speed = np.linalg.norm(velocities, axis=-1)
        forward = np.where(speed[:, None] > 1e-6, velocities / np.maximum(speed, 1e-9)[:, None], [1.0, 0.0])
        side = np.stack([-forward[:, 1], forward[:, 0]], axis=-1)
        swing = SWING * np.minimum(speed / SWING_SPEED, 1.0) * np.sin(self._phase)
        left = positions + HIP_HALF_WIDTH * side + swing[:, None] * forward
        right = positions - HIP_HALF_WIDTH * side - swing[:, None] * forward
        centres = np.concatenate([left, right])
        return centres, np.full(2 * n, LEG_RADIUS), np.concatenate([np.arange(n), np.arange(n)])

    def render(self, robot_xy, robot_theta: float, positions, velocities, radii, clutter: Clutter,
               rng: np.random.Generator, stamp: float = 0.0) -> Scan:
        """One scan from the robot at ``robot_xy`` heading ``robot_theta`` (world frame) among the
        people (world positions, velocities, body radii) and ``clutter``. ``meta`` of the scan
        holds the people's leg circles (``legs``, ``leg_owner``) in the laser frame."""
        p = self.profile
        c, s = math.cos(robot_theta), math.sin(robot_theta)
        mx, my = self.mount.xy
        origin = np.array([robot_xy[0] + c * mx - s * my, robot_xy[1] + s * mx + c * my])
        yaw = robot_theta + self.mount.yaw
        legs, leg_r, owner = self.leg_circles(positions, velocities, radii, rng)
        centres = np.concatenate([legs, clutter.centres]) - origin
        circle_r = np.concatenate([leg_r, clutter.radii])
        world = self._angles + yaw
        d = np.stack([np.cos(world), np.sin(world)], axis=-1)  # (K, 2)
        ranges = _cast_circles(d, centres, circle_r)
        if math.isfinite(clutter.wall_half_width):
            ranges = np.minimum(ranges, _cast_walls(d, origin, clutter.wall_half_width))
        hit = np.isfinite(ranges)
        noisy = ranges + np.where(hit, rng.normal(0.0, 1.0, ranges.shape) * p.noise_sigma(np.where(hit, ranges, 0.0)),
                                  0.0)
        noisy[(noisy < p.range_min) | (noisy > p.range_max)] = np.inf
        noisy[rng.random(ranges.shape) < p.dropout] = np.inf
        cl, sl = math.cos(-yaw), math.sin(-yaw)
        rel = legs - origin
        legs_laser = np.stack([cl * rel[:, 0] - sl * rel[:, 1], sl * rel[:, 0] + cl * rel[:, 1]], axis=-1)
        return Scan(self._angles.copy(), noisy, p.range_min, p.range_max, stamp,
                    {"legs": legs_laser, "leg_owner": owner, "leg_radius": leg_r})


def _cast_circles(d: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(K,) distance along each unit direction ``d`` (K, 2) from the origin to its first circle
    (``inf`` if none); a circle around the origin is ignored."""
    if len(centres) == 0:
        return np.full(len(d), np.inf)
    proj = d @ centres.T  # (K, M)
    dist2 = np.sum(centres * centres, axis=-1)  # (M,)
    disc = proj * proj - (dist2 - radii * radii)[None, :]
    t = proj - np.sqrt(np.maximum(disc, 0.0))
    t = np.where((disc >= 0.0) & (t > 0.0) & (dist2 > radii * radii)[None, :], t, np.inf)
    return t.min(axis=1)


def _cast_walls(d: np.ndarray, origin: np.ndarray, half: float) -> np.ndarray:
    """(K,) distance from ``origin`` inside the square room of half-width ``half`` to its walls."""
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(d[:, 0] > 0, (half - origin[0]) / d[:, 0], np.where(d[:, 0] < 0, (-half - origin[0]) / d[:, 0],
                                                                            np.inf))
        ty = np.where(d[:, 1] > 0, (half - origin[1]) / d[:, 1], np.where(d[:, 1] < 0, (-half - origin[1]) / d[:, 1],
                                                                            np.inf))
    return np.minimum(tx, ty)


class ScanClock:
    """Scans at the lidar's own rate from simulator states that come once per policy step.

    The simulator's humans move at a constant velocity within a step, so a scan at time ``tau``
    between two states is rendered at the positions interpolated linearly to ``tau`` (the robot's
    heading along the shorter turn): exact for the humans, within a step's curvature for the
    robot. :meth:`advance` gives the scans stamped in ``(t_prev, t]`` when the state at ``t`` has
    come; the first state of an episode gets the scan at its own time. The scan times run at
    ``1 / scan_rate_hz`` from the episode's first state, whatever the policy's step, so scans and
    policy steps drift through each other as on a robot.
    """

    def __init__(self, lidar: SyntheticLidar, clutter: Clutter, rng: np.random.Generator):
        self.lidar = lidar
        self.clutter = clutter
        self.rng = rng
        self.period = 1.0 / lidar.profile.scan_rate_hz
        self._previous: tuple[float, np.ndarray, float, np.ndarray] | None = None
        self._next = 0.0

    def reset(self, clutter: Clutter | None = None) -> None:
        """A new episode (optionally in another room): gait phases and scan times start over."""
        self.lidar.reset()
        if clutter is not None:
            self.clutter = clutter
        self._previous = None

    def advance(self, t: float, robot_xy, robot_theta: float, positions, velocities, radii) -> list[Scan]:
        """The scans with stamps in ``(t_prev, t]`` (the state at ``t``: world frame; velocities
        drive the legs' swing). Each scan's ``meta["robot_pose"]`` is the robot's (x, y, yaw) at
        its stamp."""
        robot_xy = np.asarray(robot_xy, dtype=np.float64).reshape(2)
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        if self._previous is None:
            self._next = t
        scans = []
        while self._next <= t + 1e-9:
            tau = self._next
            prev = self._previous
            if prev is None or len(prev[3]) != len(positions) or t - prev[0] <= 1e-12:
                xy, yaw, people = robot_xy, float(robot_theta), positions
            else:
                t0, xy0, th0, p0 = prev
                f = (tau - t0) / (t - t0)
                xy = xy0 + f * (robot_xy - xy0)
                yaw = th0 + f * math.remainder(float(robot_theta) - th0, 2.0 * math.pi)
                people = p0 + f * (positions - p0)
            scan = self.lidar.render(xy, yaw, people, velocities, radii, self.clutter, self.rng, stamp=tau)
            scan.meta["robot_pose"] = (float(xy[0]), float(xy[1]), float(yaw))
            scans.append(scan)
            self._next += self.period
        self._previous = (float(t), robot_xy.copy(), float(robot_theta), positions.copy())
        return scans
