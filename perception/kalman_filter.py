"""The constant-velocity Kalman filter of an image box, on filterpy's ``KalmanFilter``.

State (8,): ``(x, y, a, h, vx, vy, va, vh)``, the box centre (px), aspect ratio (width /
height), height (px) and their rates per second. Measurement (4,): ``xyah``.

Time between frames comes from the image stamps, so the model is continuous: over ``dt``
seconds, ``F = [[I, dt I], [0, I]]`` and the process noise is that of white-noise acceleration,
``Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` per coordinate. Noise scales with the box height (a
near person moves more pixels), as in Deep SORT:

- position and height: acceleration density ``(acceleration_noise * h)^2`` (px^2/s^3);
- aspect ratio: ``aspect_noise^2``;
- measurement: ``measurement_noise * h`` (px) for x, y, h and ``aspect_measurement_noise`` for a.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

# 0.95 quantiles of the chi-square distribution with 2 and 4 degrees of freedom: the gates for
# a position-only and a full box measurement.
CHI2INV95 = {2: 5.9915, 4: 9.4877}


@dataclass(frozen=True)
class MotionModelConfig:
    """Noise levels of the box motion model (fractions of the box height unless stated)."""

    measurement_noise: float = 0.1
    """Std of a detected box's centre and height, per px of height."""
    aspect_measurement_noise: float = 0.1
    """Std of a detected box's aspect ratio."""
    acceleration_noise: float = 1.0
    """White-noise acceleration density of centre and height (box heights / s^2 / sqrt(Hz))."""
    aspect_noise: float = 0.1
    """White-noise acceleration density of the aspect ratio (1 / s^2 / sqrt(Hz))."""
    initial_velocity_std: float = 1.0
    """Std of a new track's centre and height velocity (box heights / s)."""

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not value > 0.0:
                raise ValueError(f"{name} must be positive, got {value}")


class BoxMotionModel:
    """Creates, predicts and corrects the filterpy filters of box tracks (see the module docstring)."""

    def __init__(self, config: MotionModelConfig = MotionModelConfig()):
        self.config = config
        self._h = np.eye(4, 8)

    def _measurement_cov(self, height: float) -> np.ndarray:
        c = self.config
        std = np.array([c.measurement_noise * height, c.measurement_noise * height,
                        c.aspect_measurement_noise, c.measurement_noise * height])
        return np.diag(std ** 2)

    def initiate(self, xyah: np.ndarray) -> KalmanFilter:
        """A filter at measurement ``xyah`` (4,) with zero velocity."""
        c = self.config
        kf = KalmanFilter(dim_x=8, dim_z=4)
        kf.H = self._h.copy()
        kf.x = np.concatenate([np.asarray(xyah, dtype=np.float64), np.zeros(4)]).reshape(8, 1)
        height = float(xyah[3])
        velocity_std = c.initial_velocity_std * height
        std = np.concatenate([np.sqrt(np.diag(self._measurement_cov(height))),
                              [velocity_std, velocity_std, c.aspect_noise, velocity_std]])
        kf.P = np.diag(std ** 2)
        return kf

    def predict(self, kf: KalmanFilter, dt: float) -> None:
        """Advance ``kf`` by ``dt`` >= 0 seconds."""
        if dt <= 0.0:
            return
        c = self.config
        height = max(float(kf.x[3, 0]), 1.0)
        f = np.eye(8)
        f[:4, 4:] = dt * np.eye(4)
        density = np.array([c.acceleration_noise * height, c.acceleration_noise * height, c.aspect_noise,
                            c.acceleration_noise * height]) ** 2
        block = np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
        kf.predict(F=f, Q=np.kron(block, np.diag(density)))

    def update(self, kf: KalmanFilter, xyah: np.ndarray) -> None:
        """Correct ``kf`` with measurement ``xyah`` (4,)."""
        kf.update(np.asarray(xyah, dtype=np.float64).reshape(4, 1), R=self._measurement_cov(float(kf.x[3, 0])))

    def gating_distance(self, kf: KalmanFilter, measurements_xyah: np.ndarray,
                        only_position: bool = False) -> np.ndarray:
        """Squared Mahalanobis distances (M,) of measurements (M, 4) from the filter's predicted box.

        Compare with ``CHI2INV95[2 if only_position else 4]``.
        """
        z = np.asarray(measurements_xyah, dtype=np.float64).reshape(-1, 4)
        mean = (self._h @ kf.x).reshape(4)
        cov = self._h @ kf.P @ self._h.T + self._measurement_cov(float(kf.x[3, 0]))
        if only_position:
            mean, cov, z = mean[:2], cov[:2, :2], z[:, :2]
        diff = z - mean
        factor = np.linalg.cholesky(cov)
        solved = np.linalg.solve(factor, diff.T)
        return np.sum(solved * solved, axis=0)
