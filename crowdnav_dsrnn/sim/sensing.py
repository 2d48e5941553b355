"""The robot's sensing of the humans: one model for every experiment, perfect sensing its identity.

Between the simulator's true human states and the observation builder sits what a camera-based
people tracker (``perception_node``: detector, SORT-style tracker, depth fusion) would publish.
Per step and per human slot, :func:`sense_batch` decides

1. **geometry**: inside the camera's horizontal FoV, centred on heading + ``camera_yaw`` (the
   same angle test as :func:`crowdnav_dsrnn.sim.observation.in_fov`), within
   [``min_range``, ``max_range``] of the camera, and not **occluded**: a person is hidden when
   more than ``occlusion_threshold`` of its angular width, seen from the camera, is covered by
   nearer people (``occlusion_rays`` rays across its width);
2. **detection**: with probability ``detection_prob`` of its range bin (``range_bins``) when it was
   detected in the previous step, ``start_prob`` when it was not (detections come in runs);
3. **tracking**: a new track is published only after ``confirm_delay`` seconds of detections in a
   row (the tracker's ``n_init``); a confirmed track missed for at most ``max_age`` seconds is
   published again at its next detection, a longer gap loses it (confirmation starts over; with
   ``forget_lost`` the slot's memory is cleared then, as perception_node ends the track);
   a published track changes identity with rate ``id_switch_rate`` per second (the slot's
   memory is forgotten, as for a new track);
4. **measurement**: the published position is the position ``latency`` seconds ago (extrapolated
   back at the human's velocity) plus Gaussian noise of the range bin's ``position_noise`` (m,
   per axis);
5. **false positives**: phantom people appear with rate ``false_positive_rate`` per second (in the
   first free human slot; none when every slot holds a human), static, for
   ``false_positive_duration`` seconds, at a uniform bearing in the FoV and a uniform range in the
   detectable band.

With the defaults (:meth:`SensingConfig.is_identity`) the result is the simulator's ground truth
inside the FoV, exactly what the paper's simulator gives. Randomness comes from a per-environment
xoshiro256** stream of its own, seeded from the episode seed, so the humans' motion does not
depend on the sensing and each test case is reproducible with and without noise.

The parameters of the shipped noisy model are fitted to ``perception_node``'s pipeline on the
synthetic camera (``crowdnav perception-fit``, :mod:`crowdnav_dsrnn.eval.perception_fit`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from crowdnav_dsrnn.sim.config import SensingConfig
from crowdnav_dsrnn.sim.kernels import rng_uniform


# Indices into the sensing parameter vector.
(S_FOV, S_CAM_YAW, S_MIN_RANGE, S_MAX_RANGE, S_OCCLUSION, S_OCC_THRESHOLD, S_OCC_RAYS, S_CONFIRM_STEPS,
 S_MAX_AGE_STEPS, S_SWITCH_PROB, S_FP_PROB, S_FP_STEPS, S_LATENCY, S_FP_FAR, S_FORGET_LOST,
 NUM_SENSING_PARAMS) = range(16)


def pack_sensing(config: SensingConfig, fov: float, camera_yaw: float, dt: float):
    """The kernel's (params, bin edges, detection prob per bin, start prob per bin, noise per bin)."""
    nb = len(config.range_bins) + 1
    sp = np.zeros(NUM_SENSING_PARAMS)
    sp[S_FOV] = fov
    sp[S_CAM_YAW] = camera_yaw
    sp[S_MIN_RANGE] = config.min_range
    sp[S_MAX_RANGE] = config.max_range
    sp[S_OCCLUSION] = 1.0 if config.occlusion else 0.0
    sp[S_OCC_THRESHOLD] = config.occlusion_threshold
    sp[S_OCC_RAYS] = config.occlusion_rays
    sp[S_CONFIRM_STEPS] = int(round(config.confirm_delay / dt))
    sp[S_MAX_AGE_STEPS] = int(round(config.max_age / dt))
    sp[S_SWITCH_PROB] = 1.0 - math.exp(-config.id_switch_rate * dt)
    sp[S_FP_PROB] = 1.0 - math.exp(-config.false_positive_rate * dt)
    sp[S_FP_STEPS] = max(1, int(round(config.false_positive_duration / dt)))
    sp[S_LATENCY] = config.latency
    sp[S_FP_FAR] = config.max_range if config.max_range > 0 else 6.0
    sp[S_FORGET_LOST] = 1.0 if config.forget_lost else 0.0
    edges = np.asarray(config.range_bins, dtype=np.float64)
    pdet = np.asarray(config.detection_prob or (1.0,) * nb, dtype=np.float64)
    pstart = np.asarray(config.start_prob or tuple(pdet), dtype=np.float64)
    noise = np.asarray(config.position_noise or (0.0,) * nb, dtype=np.float64)
    return sp, edges, pdet, pstart, noise


def sensing_seed_state(seed: int) -> np.ndarray:
    """xoshiro256** state of the sensing stream of an episode seed (independent of the sim's)."""
    state = np.random.SeedSequence([int(seed), 0x5E45]).generate_state(4, dtype=np.uint64)
    if not state.any():
        state[0] = np.uint64(0x9E3779B97F4A7C15)
    return state


@dataclass
class SensingState:
    """Per-slot tracking state of B environments (see :func:`sense_batch`)."""

    rng: np.ndarray        #: (B, 4) uint64 sensing stream
    hits: np.ndarray       #: (B, N) int, detections in a row
    misses: np.ndarray     #: (B, N) int, steps since the last detection
    confirmed: np.ndarray  #: (B, N) bool, the slot's track is confirmed
    fp_left: np.ndarray    #: (B, N) int, steps a phantom in this (free) slot stays
    fp_pos: np.ndarray     #: (B, N, 2) phantom position (world)

    @classmethod
    def zeros(cls, num_envs: int, num_slots: int) -> "SensingState":
        b, n = num_envs, num_slots
        return cls(np.zeros((b, 4), np.uint64), np.zeros((b, n), np.int64), np.zeros((b, n), np.int64),
                   np.zeros((b, n), bool), np.zeros((b, n), np.int64), np.zeros((b, n, 2)))

    def clear(self, index) -> None:
        """Forget the tracks of environments ``index`` (an episode starts)."""
        self.hits[index] = 0
        self.misses[index] = 0
        self.confirmed[index] = False
        self.fp_left[index] = 0
        self.fp_pos[index] = 0.0


@njit(cache=True)
def _normal(rng, i):
    """Standard normal draw (Box-Muller) from stream i."""
    u1 = rng_uniform(rng, i)
    u2 = rng_uniform(rng, i)
    return math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True)
def _wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


@njit(cache=True)
def occluded_fraction(cx, cy, px, py, radius, others_x, others_y, others_r, n_rays):
    """Fraction of the angular width of the person at (px, py) hidden, from the camera at
    (cx, cy), by the nearer people among ``others`` (rays across the width)."""
    dx = px - cx
    dy = py - cy
    dist = math.hypot(dx, dy)
    if dist <= radius:
        return 0.0
    bearing = math.atan2(dy, dx)
    half = math.asin(min(1.0, radius / dist))
    hidden = 0
    for m in range(n_rays):
        ray = bearing + half * (2.0 * (m + 0.5) / n_rays - 1.0)
        for k in range(others_x.shape[0]):
            ox = others_x[k] - cx
            oy = others_y[k] - cy
            od = math.hypot(ox, oy)
            if od >= dist or od <= others_r[k]:
                continue
            ohalf = math.asin(min(1.0, others_r[k] / od))
            if abs(_wrap(ray - math.atan2(oy, ox))) <= ohalf:
                hidden += 1
                break
    return hidden / n_rays


@njit(cache=True)
def sense_batch(sp, edges, pdet, pstart, noise, mask, rng, r_pos, r_theta, h_pos, h_vel, h_radius, h_present,
                hits, misses, confirmed, fp_left, fp_pos, out_pos, out_vel, out_present, out_detected,
                out_switch):
    """One step of the sensing model for every environment with ``mask[i]`` (module docstring).

    Writes out_pos/out_vel (B, N, 2), the positions and velocities the tracker publishes (the
    truth where not published), out_present (B, N) (real humans and phantoms), out_detected
    (B, N) (published this step) and out_switch (B, N) (identity switched: forget the slot).
    """
    num_envs, n = h_present.shape
    fov = sp[S_FOV]
    full_fov = fov >= 2.0 * math.pi - 1e-12
    confirm_steps = int(sp[S_CONFIRM_STEPS])
    max_age_steps = int(sp[S_MAX_AGE_STEPS])
    forget_lost = sp[S_FORGET_LOST] > 0.5
    latency = sp[S_LATENCY]
    n_rays = int(sp[S_OCC_RAYS])
    ox = np.empty(n)
    oy = np.empty(n)
    orad = np.empty(n)
    for i in range(num_envs):
        if not mask[i]:
            continue
        heading = r_theta[i] + sp[S_CAM_YAW]
        c = math.cos(heading)
        s = math.sin(heading)
        # At most one new phantom per step, into the first free slot.
        spawn = sp[S_FP_PROB] > 0.0 and rng_uniform(rng, i) < sp[S_FP_PROB]
        m = 0
        for k in range(n):
            if h_present[i, k]:
                ox[m] = h_pos[i, k, 0]
                oy[m] = h_pos[i, k, 1]
                orad[m] = h_radius[i, k]
                m += 1
        for j in range(n):
            out_switch[i, j] = False
            out_detected[i, j] = False
            out_pos[i, j, 0] = h_pos[i, j, 0]
            out_pos[i, j, 1] = h_pos[i, j, 1]
            out_vel[i, j, 0] = h_vel[i, j, 0]
            out_vel[i, j, 1] = h_vel[i, j, 1]
            out_present[i, j] = h_present[i, j]
            if not h_present[i, j]:
                hits[i, j] = 0
                misses[i, j] = 0
                confirmed[i, j] = False
                # A free slot: phantom person (false positive)?
                if fp_left[i, j] > 0:
                    fp_left[i, j] -= 1
                elif spawn:
                    spawn = False
                    fp_left[i, j] = int(sp[S_FP_STEPS])
                    b = heading + (rng_uniform(rng, i) - 0.5) * min(fov, 2.0 * math.pi)
                    near = max(sp[S_MIN_RANGE], 0.5)
                    rr = near + rng_uniform(rng, i) * max(sp[S_FP_FAR] - near, 0.0)
                    fp_pos[i, j, 0] = r_pos[i, 0] + rr * math.cos(b)
                    fp_pos[i, j, 1] = r_pos[i, 1] + rr * math.sin(b)
                    fp_left[i, j] -= 1
                    out_switch[i, j] = True  # a new (phantom) track in this slot
                else:
                    continue
                out_present[i, j] = True
                out_detected[i, j] = True
                out_pos[i, j, 0] = fp_pos[i, j, 0]
                out_pos[i, j, 1] = fp_pos[i, j, 1]
                out_vel[i, j, 0] = 0.0
                out_vel[i, j, 1] = 0.0
                continue
            rx = h_pos[i, j, 0] - r_pos[i, 0]
            ry = h_pos[i, j, 1] - r_pos[i, 1]
            visible = True
            if not full_fov:
                dot = rx * c + ry * s
                cross = c * ry - s * rx
                visible = abs(math.atan2(cross, dot)) <= fov / 2.0 + 1e-9
            dist = math.hypot(rx, ry)
            if visible and sp[S_MAX_RANGE] > 0.0 and dist > sp[S_MAX_RANGE]:
                visible = False
            if visible and dist < sp[S_MIN_RANGE]:
                visible = False
            if visible and sp[S_OCCLUSION] > 0.5:
                frac = occluded_fraction(r_pos[i, 0], r_pos[i, 1], h_pos[i, j, 0], h_pos[i, j, 1],
                                         h_radius[i, j], ox[:m], oy[:m], orad[:m], n_rays)
                visible = frac <= sp[S_OCC_THRESHOLD]
            b = 0
            while b < edges.shape[0] and dist >= edges[b]:
                b += 1
            detected = visible
            p_b = pdet[b] if (hits[i, j] > 0 and misses[i, j] == 0) else pstart[b]
            if detected and p_b < 1.0:
                detected = rng_uniform(rng, i) < p_b
            if detected:
                hits[i, j] += 1
                misses[i, j] = 0
                if hits[i, j] > confirm_steps:
                    confirmed[i, j] = True
            else:
                misses[i, j] += 1
                if not confirmed[i, j] or misses[i, j] > max_age_steps:
                    if forget_lost and confirmed[i, j]:
                        out_switch[i, j] = True  # the track ended: the slot's memory goes with it
                    confirmed[i, j] = False
                    hits[i, j] = 0
            if not (detected and confirmed[i, j]):
                continue
            out_detected[i, j] = True
            if sp[S_SWITCH_PROB] > 0.0 and rng_uniform(rng, i) < sp[S_SWITCH_PROB]:
                out_switch[i, j] = True
            sigma = noise[b]
            ex = 0.0
            ey = 0.0
            if sigma > 0.0:
                ex = sigma * _normal(rng, i)
                ey = sigma * _normal(rng, i)
            out_pos[i, j, 0] = h_pos[i, j, 0] - h_vel[i, j, 0] * latency + ex
            out_pos[i, j, 1] = h_pos[i, j, 1] - h_vel[i, j, 1] * latency + ey
