"""Fit the simulator's sensing model to the real perception pipeline (``crowdnav perception-fit``).

The pipeline of ``perception_node`` (YOLO detector, appearance tracker, depth fusion:
:class:`perception.pipeline.PerceptionPipeline`) runs on the synthetic RGB-D camera
(:class:`sim_bridge.synthetic_camera.SyntheticCamera`) while a robot drives through episodes of an
experiment; every frame is compared with the ground truth. The same measurements are taken of the
sensing model itself (:func:`measure_model`), so one estimator (:func:`fit_sensing`) serves both:
fitted on model data it must give back the model's parameters (tested), fitted on pipeline data it
gives the shipped noisy model, ``config/sensing/d435_fitted.yaml``.

Measurements (one record per frame and ground-truth human, numpy columns):

- ``range``, ``in_view`` (inside the FoV), ``occluded`` (fraction of its angular width hidden by
  nearer people, :func:`crowdnav_dsrnn.sim.sensing.occluded_fraction`);
- ``published`` (a published track matched to this human, nearest within ``MATCH_GATE``),
  ``track`` (its id, -1 if none) and ``error`` (published position minus the true position at
  the moment the policy gets it: frame time plus processing time), ``velocity`` (true);
- for the pipeline also ``raw_detected``: a detector box overlaps the human's image extent
  (IoU >= ``RAW_IOU``), the detector's own recall before tracking.

Per frame: the ids of published tracks that match no human (false positives) and the processing
time. Estimators (``fit_sensing``):

- detection probability per range bin: P(published at t | published at t-1, in view and not
  occluded at t), which for a confirmed track is the per-step detection probability; the
  probability after a missed step (``start_prob``: detections come in runs) is then calibrated
  by simulation so that the model publishes in-view people as often as measured
  (:func:`calibrate_start_prob`);
- occlusion: the same rate for occluded humans (reported); the model hides a person above 0.5;
- confirmation delay: the most frequent number of steps from a human coming into view (after
  more than ``max_age`` unpublished) to its first publication;
- latency: least squares of error = -velocity * latency + noise; position noise per range bin:
  the RMS per axis of the rest;
- identity switches: changes of track id between consecutive publications of the same human,
  per second published; false positives: new unmatched track ids per second, and their mean
  duration.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import SensingConfig, SimConfig, load_sim_config, to_dict
from crowdnav_dsrnn.sim.sensing import occluded_fraction

FIT_SEED_OFFSET = 10_000
"""Episodes of the fit use seeds 10000.. (validation 0..999, test 1000..1999, training 2000..)."""
RANGE_BINS = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0)
"""Upper edges (m) of the fitted range bins (the last bin extends beyond 8 m)."""
MATCH_GATE = 1.0
"""A published track matches a true human within this distance (m)."""
RAW_IOU = 0.3
"""A detector box counts as a raw detection of a human at this IoU with its image extent."""
OCCLUDED = 0.5
"""A human more than this fraction hidden counts as occluded."""


@dataclass
class Measurements:
    """Per (frame, human) records and per-frame counts (see the module docstring)."""

    dt: float
    episode: np.ndarray
    step: np.ndarray
    human: np.ndarray
    range: np.ndarray
    in_view: np.ndarray
    occluded: np.ndarray
    published: np.ndarray
    track: np.ndarray
    error: np.ndarray
    velocity: np.ndarray
    raw_detected: np.ndarray | None
    fp_tracks: list[list[int]]
    """Per frame, ids of published tracks that match no human."""
    frame_seconds: np.ndarray
    """Per frame, processing time (s); 0 for the model."""
    source: str = ""
    yaw_rate: np.ndarray | None = None
    """Per record, the robot's yaw rate (rad/s) over the step that led to this frame (0 on an
    episode's first frame); None in measurements taken before it was recorded."""

    @property
    def frames(self) -> int:
        return len(self.fp_tracks)

    def to_json(self) -> dict[str, Any]:
        def col(a):
            return None if a is None else np.asarray(a).tolist()
        return {"dt": self.dt, "source": self.source, "episode": col(self.episode), "step": col(self.step),
                "human": col(self.human), "range": np.round(self.range, 4).tolist(), "in_view": col(self.in_view),
                "occluded": np.round(self.occluded, 3).tolist(), "published": col(self.published),
                "track": col(self.track), "error": np.round(self.error, 4).tolist(),
                "velocity": np.round(self.velocity, 4).tolist(), "raw_detected": col(self.raw_detected),
                "fp_tracks": self.fp_tracks, "frame_seconds": np.round(self.frame_seconds, 5).tolist(),
                "yaw_rate": None if self.yaw_rate is None else np.round(self.yaw_rate, 4).tolist()}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "Measurements":
        def arr(key, dtype=None):
            return None if data.get(key) is None else np.asarray(data[key], dtype=dtype)
        return cls(float(data["dt"]), arr("episode", np.int64), arr("step", np.int64), arr("human", np.int64),
                   arr("range", float), arr("in_view", bool), arr("occluded", float), arr("published", bool),
                   arr("track", np.int64), arr("error", float).reshape(-1, 2), arr("velocity", float).reshape(-1, 2),
                   arr("raw_detected", bool), [list(f) for f in data["fp_tracks"]], arr("frame_seconds", float),
                   data.get("source", ""), arr("yaw_rate", float))


def _track_key(episode: int, track_id: int) -> int:
    """A track id unique over the measured episodes."""
    return int(episode) * 1_000_000 + int(track_id)


class _Recorder:
    def __init__(self, dt: float, source: str):
        self.dt, self.source = dt, source
        self.rows: dict[str, list] = {k: [] for k in ("episode", "step", "human", "range", "in_view", "occluded",
                                                      "published", "track", "error", "velocity", "raw",
                                                      "yaw_rate")}
        self.fp_tracks: list[list[int]] = []
        self.frame_seconds: list[float] = []

    def frame(self, episode, step, robot_pos, heading, fov, human_pos, human_vel, human_radius, published_pos,
              published_ids, latency, raw=None, seconds=0.0, yaw_rate=0.0):
        """One frame: true humans (n, 2) and the published tracks (m, 2) with their ids."""
        n = len(human_pos)
        matched = np.full(n, -1)
        used = set()
        if n and len(published_pos):
            d = np.linalg.norm(human_pos[:, None, :] - published_pos[None, :, :], axis=-1)
            for flat in np.argsort(d, axis=None):
                i, j = divmod(int(flat), d.shape[1])
                if d[i, j] > MATCH_GATE:
                    break
                if matched[i] < 0 and j not in used:
                    matched[i] = j
                    used.add(j)
        for i in range(n):
            rel = human_pos[i] - robot_pos
            bearing = math.atan2(rel[1], rel[0]) - heading
            bearing = math.atan2(math.sin(bearing), math.cos(bearing))
            others = np.delete(np.arange(n), i)
            occ = occluded_fraction(robot_pos[0], robot_pos[1], human_pos[i, 0], human_pos[i, 1], human_radius[i],
                                    human_pos[others, 0].copy(), human_pos[others, 1].copy(),
                                    human_radius[others].copy(), 9)
            j = matched[i]
            truth_then = human_pos[i] + human_vel[i] * latency
            r = self.rows
            r["episode"].append(episode)
            r["step"].append(step)
            r["human"].append(i)
            r["range"].append(float(np.hypot(*rel)))
            r["in_view"].append(fov >= 2 * math.pi - 1e-9 or abs(bearing) <= fov / 2 + 1e-9)
            r["occluded"].append(occ)
            r["published"].append(j >= 0)
            r["track"].append(_track_key(episode, published_ids[j]) if j >= 0 else -1)
            r["error"].append(published_pos[j] - truth_then if j >= 0 else np.zeros(2))
            r["velocity"].append(human_vel[i])
            r["raw"].append(bool(raw[i]) if raw is not None else False)
            r["yaw_rate"].append(float(yaw_rate))
        self.fp_tracks.append([_track_key(episode, published_ids[j]) for j in range(len(published_pos)) if j not in used])
        self.frame_seconds.append(float(seconds))

    def result(self, has_raw: bool) -> Measurements:
        r = self.rows
        return Measurements(self.dt, np.array(r["episode"], np.int64), np.array(r["step"], np.int64),
                            np.array(r["human"], np.int64), np.array(r["range"], float), np.array(r["in_view"], bool),
                            np.array(r["occluded"], float), np.array(r["published"], bool),
                            np.array(r["track"], np.int64), np.array(r["error"], float).reshape(-1, 2),
                            np.array(r["velocity"], float).reshape(-1, 2),
                            np.array(r["raw"], bool) if has_raw else None, self.fp_tracks,
                            np.array(self.frame_seconds, float), self.source, np.array(r["yaw_rate"], float))


DEFAULT_DRIVER = "orca"
"""Who drives the robot while measuring (the committed fit: ORCA through the diff-drive adapter)."""
TURN_BINS = (0.25, 0.5, 1.0)
"""Upper edges (rad/s) of the robot's |yaw rate| bins of :func:`statistics`' ``by_turn`` rows."""


def _driver(sim_config: SimConfig, driver: str = DEFAULT_DRIVER):
    """The robot's policy while measuring: a baseline (ORCA through the diff-drive adapter where
    needed) or a model (``crowdnav_dsrnn.methods.load_method``), on perfect sensing."""
    from crowdnav_dsrnn.methods import load_method

    return load_method(driver, sim_config).policy


def _yaw_rate(theta: float, previous: float | None, dt: float) -> float:
    from crowdnav_dsrnn.frames import wrap_angle

    return 0.0 if previous is None else float(wrap_angle(theta - previous)) / dt


def _drive(sim_config: SimConfig, seed: int, policy, max_steps: int | None = None):
    """One episode of ``seed`` with ``policy`` driving (one environment): yields ``(step, sim, obs,
    yaw_rate)`` at each state before the policy acts on it (yaw rate over the step that led there,
    0 at the first), then steps, until the episode ends or ``max_steps``."""
    sim = BatchCrowdSim(sim_config, 1)
    obs = sim.reset(seeds=[seed])
    policy.reset(1)
    no_done = np.zeros(1, dtype=bool)
    previous_theta = None
    for step in range(max_steps or sim_config.max_steps):
        theta = float(sim.state.robot_theta[0])
        yaw_rate = _yaw_rate(theta, previous_theta, sim_config.time_step)
        previous_theta = theta
        yield step, sim, obs, yaw_rate
        action = policy.act(obs, no_done)
        obs, _, term, trunc, _ = sim.step(np.asarray(action, dtype=np.float64).reshape(1, 2))
        if term[0] or trunc[0]:
            return


def measure_model(sim_config: SimConfig, seeds: Sequence[int], max_steps: int | None = None,
                  driver: str = DEFAULT_DRIVER) -> Measurements:
    """Measurements of the simulator's own sensing model (``sim_config.sensing``) on ``seeds``."""
    policy = _driver(sim_config, driver)
    rec = _Recorder(sim_config.time_step, "model")
    fov = math.radians(sim_config.robot.fov_deg)
    confirm = int(round(sim_config.sensing.confirm_delay / sim_config.time_step))
    for e, seed in enumerate(seeds):
        ids = next_id = None
        for step, sim, obs, yaw_rate in _drive(sim_config, seed, policy, max_steps):
            if ids is None:
                ids = np.arange(sim.num_slots)  # track id per slot: a new id at every new track or switch
                next_id = sim.num_slots
            s = sim.state
            switched = sim.sensing_switched()
            published = obs["visible"][0] > 0.5
            # A track is new on its first publication (confirmed in this step) or on a switch.
            new = (published & (sim.sensing.hits[0] == confirm + 1) & s.human_present[0]) | switched[0]
            for j in np.flatnonzero(new):
                ids[j] = next_id
                next_id += 1
            real = s.human_present[0]
            sensed, _ = sim.published_humans(0)
            pub_pos = sensed[published]
            rec.frame(e, step, s.robot_pos[0].copy(), float(s.robot_theta[0]) + sim_config.robot.camera_yaw, fov,
                      s.human_pos[0, real], s.human_vel[0, real], s.human_radius[0, real], pub_pos,
                      ids[published], 0.0, yaw_rate=yaw_rate)
    return rec.result(has_raw=False)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[0] + a[2], b[0] + b[2]), min(a[1] + a[3], b[1] + b[3])
    inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0


def measure_pipeline(sim_config: SimConfig, seeds: Sequence[int], perception_config=None,
                     progress: bool = True, driver: str = DEFAULT_DRIVER) -> Measurements:
    """Run the perception pipeline on the synthetic camera over episodes ``seeds`` (perfect sensing
    in the simulator; the robot driven by ``driver``, ORCA by default) and measure it against the
    ground truth."""
    from tqdm import tqdm

    from perception.camera import PlanarPose
    from perception.config import PerceptionConfig
    from perception.pipeline import PerceptionPipeline
    from sim_bridge.synthetic_camera import SyntheticCamera

    sim_config = dataclasses.replace(sim_config, sensing=SensingConfig())
    pconfig = perception_config or PerceptionConfig(depth_offset=0.3)  # the renders' cylinders (graph_processes.py)
    camera = SyntheticCamera()
    policy = _driver(sim_config, driver)
    rec = _Recorder(sim_config.time_step, "perception_node pipeline on the synthetic D435")
    fov = camera.intrinsics.hfov
    bar = tqdm(total=len(seeds), desc="perception-fit episodes", unit="ep", disable=not progress)
    for e, seed in enumerate(seeds):
        pipeline = PerceptionPipeline.from_config(pconfig)
        for step, sim, obs, yaw_rate in _drive(sim_config, seed, policy):
            s = sim.state
            real = s.human_present[0]
            pos, vel, rad = s.human_pos[0, real], s.human_vel[0, real], s.human_radius[0, real]
            pose = PlanarPose(float(s.robot_pos[0, 0]), float(s.robot_pos[0, 1]), float(s.robot_theta[0]))
            rgb, depth_mm = camera.render(pose, pos, rad)
            depth = np.where(depth_mm > 0, depth_mm.astype(np.float32) / 1000.0, np.nan).astype(np.float32)
            result = pipeline.process(rgb, depth, camera.intrinsics, float(s.time[0]), pose)
            seconds = float(sum(result.seconds.values()))
            raw = np.zeros(len(pos), bool)
            for view in camera.views(pose, pos):
                raw[view.index] = any(_iou(view.tlwh, box) >= RAW_IOU for box in result.detections.tlwh)
            located = result.located
            pub_pos = np.array([h.position for h in located]).reshape(-1, 2)
            pub_ids = np.array([h.track_id for h in located], np.int64)
            rec.frame(e, step, s.robot_pos[0].copy(), pose.yaw, fov, pos, vel, rad, pub_pos, pub_ids, seconds,
                      raw=raw, seconds=seconds, yaw_rate=yaw_rate)
        bar.update(1)
    bar.close()
    return rec.result(has_raw=True)


LIDAR_HEIGHT = 0.25
"""m: the lidar's beam plane on the TurtleBot (legs; the shipped classifier's training height)."""
CLUTTER_DENSITY = 0.5
"""Clutter objects per metre of wall around the measured episodes (:meth:`Clutter.room`)."""


def measure_lidar_pipeline(sim_config: SimConfig, seeds: Sequence[int], profile: str = "rplidar_a2",
                           progress: bool = True, driver: str = DEFAULT_DRIVER,
                           clutter_density: float = CLUTTER_DENSITY) -> Measurements:
    """Run the lidar people pipeline (:class:`perception.lidar_people.LidarPeoplePipeline`) on the
    simulated lidar ``profile`` over episodes ``seeds``, in a cluttered room, and measure it against
    the ground truth at every policy step.

    The lidar scans at its own rate (``scan_rate_hz``, 10 Hz for the RPLIDAR A2), not once per
    policy step (:class:`sim_bridge.synthetic_lidar.ScanClock`, as the sim bridge). At a policy step the published people are the tracker's
    (:meth:`~perception.people_tracker.PeopleTracker.people`) after the last scan."""
    from tqdm import tqdm

    from perception.camera import PlanarPose
    from perception.lidar import LidarMount, lidar_profile
    from perception.lidar_people import LidarPeoplePipeline
    from sim_bridge.synthetic_lidar import Clutter, ScanClock, SyntheticLidar

    sim_config = dataclasses.replace(sim_config, sensing=SensingConfig())
    mount = LidarMount(height=LIDAR_HEIGHT)
    lidar = SyntheticLidar(lidar_profile(profile), mount)
    policy = _driver(sim_config, driver)
    rec = _Recorder(sim_config.time_step, f"lidar people pipeline on the simulated {profile}")
    bar = tqdm(total=len(seeds), desc="perception-fit episodes", unit="ep", disable=not progress)
    for e, seed in enumerate(seeds):
        rng = np.random.default_rng([int(seed), 0x5CA9])
        clock = ScanClock(lidar, Clutter.room(rng, density=clutter_density), rng)
        clock.reset()
        pipeline = LidarPeoplePipeline.from_profile(profile, mount)
        for step, sim, obs, yaw_rate in _drive(sim_config, seed, policy):
            s = sim.state
            now, theta = float(s.time[0]), float(s.robot_theta[0])
            real = s.human_present[0]
            pos, vel, rad = s.human_pos[0, real], s.human_vel[0, real], s.human_radius[0, real]
            seconds = 0.0
            for scan in clock.advance(now, s.robot_pos[0], theta, pos, vel, rad):
                result = pipeline.process(scan, PlanarPose(*scan.meta["robot_pose"]))
                seconds += float(sum(result.seconds.values()))
            people_now = pipeline.tracker.people(now)
            pub_pos = np.array([t.position for t in people_now]).reshape(-1, 2)
            pub_ids = np.array([t.track_id for t in people_now], np.int64)
            rec.frame(e, step, s.robot_pos[0].copy(), theta, 2.0 * math.pi, pos, vel, rad, pub_pos, pub_ids,
                      seconds, seconds=seconds, yaw_rate=yaw_rate)
        bar.update(1)
    bar.close()
    return rec.result(has_raw=False)


# ---------------------------------------------------------------------------------------------
# The estimators


def _bin_of(distance: np.ndarray, bins: Sequence[float]) -> np.ndarray:
    return np.searchsorted(np.asarray(bins, dtype=np.float64), distance, side="right")


def _previous(m: Measurements) -> np.ndarray:
    """Index of the same human's record one step earlier in the same episode (-1 if none)."""
    key = {(int(e), int(h), int(s)): k for k, (e, h, s) in enumerate(zip(m.episode, m.human, m.step))}
    return np.array([key.get((int(e), int(h), int(s) - 1), -1) for e, h, s in zip(m.episode, m.human, m.step)])


def statistics(m: Measurements, bins: Sequence[float] = RANGE_BINS) -> dict[str, Any]:
    """Per range bin rates of ``m`` (the numbers the report compares between model and pipeline)."""
    prev = _previous(m)
    has_prev = prev >= 0
    prev_pub = np.where(has_prev, m.published[np.maximum(prev, 0)], False)
    b = _bin_of(m.range, bins)
    view = m.in_view & (m.occluded <= OCCLUDED)
    rows = []
    for k in range(len(bins) + 1):
        sel = b == k
        cont = sel & view & prev_pub
        occ = sel & m.in_view & (m.occluded > OCCLUDED) & prev_pub
        pub = m.published & sel
        err = m.error[pub]
        rows.append({
            "bin": k, "range_lo": 0.0 if k == 0 else bins[k - 1], "range_hi": bins[k] if k < len(bins) else None,
            "in_view": int((sel & view).sum()),
            "published_rate": float(m.published[sel & view].mean()) if (sel & view).any() else None,
            "continuation": float(m.published[cont].mean()) if cont.any() else None,
            "continuation_n": int(cont.sum()),
            "continuation_occluded": float(m.published[occ].mean()) if occ.any() else None,
            "raw_recall": (float(m.raw_detected[sel & view].mean())
                           if m.raw_detected is not None and (sel & view).any() else None),
            "rms_error": float(np.sqrt(np.mean(err ** 2))) if len(err) else None,
        })
    turning = []
    if m.yaw_rate is not None:
        t = _bin_of(np.abs(m.yaw_rate), TURN_BINS)
        for k in range(len(TURN_BINS) + 1):
            sel = (t == k) & view
            cont = sel & prev_pub
            turning.append({
                "bin": k, "yaw_rate_lo": 0.0 if k == 0 else TURN_BINS[k - 1],
                "yaw_rate_hi": TURN_BINS[k] if k < len(TURN_BINS) else None, "in_view": int(sel.sum()),
                "published_rate": float(m.published[sel].mean()) if sel.any() else None,
                "continuation": float(m.published[cont].mean()) if cont.any() else None,
                "continuation_n": int(cont.sum()),
            })
    return {"bins": rows, "by_turn": turning,
            "published_rate": float(m.published[view].mean()) if view.any() else None,
            "mean_abs_yaw_rate": (float(np.mean(np.abs(m.yaw_rate[m.human == 0])))
                                  if m.yaw_rate is not None and len(m.yaw_rate) else None),
            "frames": m.frames}


def fit_sensing(m: Measurements, bins: Sequence[float] = RANGE_BINS, max_age: float = 2.0,
                min_samples: int = 10) -> tuple[SensingConfig, dict[str, Any]]:
    """Fit a :class:`SensingConfig` to measurements (module docstring); returns it and diagnostics.

    ``max_age`` is the tracker's (not identifiable from step-rate data; perception_node's default).
    Range bins with fewer than ``min_samples`` continuation samples borrow the nearest bin's rate.
    """
    dt = m.dt
    stats = statistics(m, bins)
    rates = [row["continuation"] if row["continuation_n"] >= min_samples else None for row in stats["bins"]]
    known = [k for k, r in enumerate(rates) if r is not None]
    if not known:
        raise ValueError("too few measurements to fit the detection probability (no human tracked twice in a row)")
    pdet = tuple(round(float(rates[k] if rates[k] is not None else rates[min(known, key=lambda q: abs(q - k))]), 4)
                 for k in range(len(rates)))

    # Latency and noise from the published errors.
    pub = m.published
    e, v = m.error[pub], m.velocity[pub]
    vv = float(np.sum(v * v))
    latency = max(0.0, -float(np.sum(e * v)) / vv) if vv > 1e-9 else 0.0
    resid = e + v * latency
    b = _bin_of(m.range[pub], bins)
    noise = []
    for k in range(len(bins) + 1):
        rk = resid[b == k]
        noise.append(float(np.sqrt(np.mean(rk ** 2))) if len(rk) >= min_samples else None)
    known_n = [k for k, s in enumerate(noise) if s is not None]
    noise_t = tuple(round(float(noise[k] if noise[k] is not None
                                else (noise[min(known_n, key=lambda q: abs(q - k))] if known_n else 0.0)), 4)
                    for k in range(len(noise)))

    # Confirmation delay: steps from coming into view (unpublished for > max_age) to publication.
    gap_steps = int(round(max_age / dt))
    delays = []
    order = np.lexsort((m.step, m.human, m.episode))
    last_key, since_pub, onset, started = None, 10 ** 9, None, False
    for k in order:
        key = (int(m.episode[k]), int(m.human[k]))
        if key != last_key:
            last_key, since_pub, onset, started = key, 10 ** 9, None, True
        view = bool(m.in_view[k] and m.occluded[k] <= OCCLUDED)
        if m.published[k]:
            if onset is not None:
                delays.append(int(m.step[k]) - onset)
            onset, since_pub = None, 0
            continue
        since_pub += 1
        if onset is None and view and (since_pub > gap_steps or started):
            onset = int(m.step[k])
        if not view and onset is not None:
            onset = None
        started = False
    delays_arr = np.array(delays, np.int64)
    confirm_steps = int(np.bincount(delays_arr).argmax()) if len(delays_arr) else 0

    # Identity switches between consecutive publications of a human.
    prev = _previous(m)
    both = pub & (prev >= 0)
    both &= np.where(prev >= 0, m.published[np.maximum(prev, 0)], False)
    switches = int((m.track[both] != m.track[np.maximum(prev, 0)][both]).sum())
    published_seconds = float(both.sum()) * dt
    switch_rate = switches / published_seconds if published_seconds > 0 else 0.0

    # False positives: unmatched track ids.
    fp_ids: dict[int, int] = {}
    for ids in m.fp_tracks:
        for t in ids:
            fp_ids[t] = fp_ids.get(t, 0) + 1
    total_time = m.frames * dt
    fp_rate = len(fp_ids) / total_time if total_time > 0 else 0.0
    fp_duration = float(np.mean(list(fp_ids.values()))) * dt if fp_ids else 0.0

    occ_rates = [row["continuation_occluded"] for row in stats["bins"] if row["continuation_occluded"] is not None]
    config = SensingConfig(
        max_range=0.0, min_range=0.0, occlusion=True, occlusion_threshold=OCCLUDED,
        range_bins=tuple(float(x) for x in bins), detection_prob=pdet, position_noise=noise_t,
        confirm_delay=round(confirm_steps * dt, 4), max_age=float(max_age),
        id_switch_rate=round(switch_rate, 5), false_positive_rate=round(fp_rate, 5),
        false_positive_duration=round(fp_duration, 4), latency=round(latency, 4),
        source=f"crowdnav perception-fit ({m.source}, {m.frames} frames)")
    diagnostics = {
        "statistics": stats,
        "confirm_delay_steps_histogram": np.bincount(delays_arr).tolist() if len(delays_arr) else [],
        "id_switches": switches, "published_seconds": round(published_seconds, 2),
        "false_positive_tracks": len(fp_ids), "seconds": round(total_time, 2),
        "latency_regression_s": round(latency, 4),
        "processing_s_mean": round(float(np.mean(m.frame_seconds)), 4) if len(m.frame_seconds) else None,
        "occluded_continuation_mean": round(float(np.mean(occ_rates)), 4) if occ_rates else None,
    }
    return config, diagnostics


def calibrate_start_prob(config: SensingConfig, measured: Measurements, sim_config: SimConfig,
                         seeds: Sequence[int], iterations: int = 12, min_records: int = 100,
                         bins: Sequence[float] = RANGE_BINS,
                         driver: str = DEFAULT_DRIVER) -> tuple[SensingConfig, list[list[float]]]:
    """Fit ``start_prob`` (the detection probability after a missed step) by simulated moments:
    run the model on the measured episodes and scale each bin's start probability until the
    model publishes in-view people as often as the measurement did. Returns the config and the
    start probabilities of each iteration. Bins with fewer than ``min_records`` in-view records
    take the nearest calibrated bin's value. ``driver`` must be the one that drove the measured
    episodes."""
    target = statistics(measured, bins)["bins"]
    start = list(config.detection_prob)
    calibrated = [k for k, row in enumerate(target) if row["in_view"] >= min_records and row["published_rate"]]
    history = []
    for _ in range(iterations):
        trial = dataclasses.replace(config, start_prob=tuple(start))
        model = statistics(measure_model(dataclasses.replace(sim_config, sensing=trial), seeds, driver=driver),
                           bins)["bins"]
        for k in calibrated:
            rate = model[k]["published_rate"]
            if rate:
                start[k] = float(np.clip(start[k] * target[k]["published_rate"] / rate, 0.01, 1.0))
        history.append([round(x, 4) for x in start])
    if calibrated:
        start = [start[min(calibrated, key=lambda q: abs(q - k))] if k not in calibrated else start[k]
                 for k in range(len(start))]
    return dataclasses.replace(config, start_prob=tuple(round(x, 4) for x in start)), history


def write_fit(config: SensingConfig, diagnostics: dict[str, Any], measurements: Measurements,
              params_path: Path, data_path: Path, command: str) -> None:
    """The fitted parameters (YAML, loadable with ``--sensing``) and the data they came from (JSON);
    the YAML's header names the pipeline (``measurements.source``)."""
    import yaml

    from crowdnav_dsrnn.outputs import atomic_write_text
    from crowdnav_dsrnn.sim.config import SENSING_PRESETS
    from crowdnav_dsrnn.strict_json import write_json

    preset = next((name for name, stem in SENSING_PRESETS.items() if stem == params_path.stem), params_path.as_posix())
    params_path.parent.mkdir(parents=True, exist_ok=True)
    data_path.parent.mkdir(parents=True, exist_ok=True)
    header = (f"# Sensing model fitted to the {measurements.source}.\n"
              f"# Written by `{command}`; the measurements are in {data_path.as_posix()}.\n"
              f"# Load with --sensing {preset} (or this path). Fields: crowdnav_dsrnn.sim.config.SensingConfig.\n")
    atomic_write_text(params_path, header + yaml.safe_dump({"sensing": to_dict(config)}, sort_keys=False))
    write_json(data_path, {"command": command, "fitted": to_dict(config), "diagnostics": diagnostics,
                           "measurements": measurements.to_json()}, indent=None)


CAMERA = "d435"
"""``--sensor`` of the camera pipeline (perception_node's); any other is a lidar profile
(:data:`perception.lidar.LIDAR_PROFILES`) measured with :func:`measure_lidar_pipeline`."""


def fit_paths(sensor: str, out: str | None, data: str | None) -> tuple[Path, Path]:
    """The fitted parameters' and the measurements' files of ``sensor`` (defaults:
    ``config/sensing/<sensor>_fitted.yaml``; ``results/perception_fit/fit.json`` for the camera,
    ``results/perception_fit/<sensor>.json.gz`` for a lidar, compressed)."""
    from crowdnav_dsrnn.paths import config_dir

    params = Path(out) if out else config_dir() / "sensing" / f"{sensor}_fitted.yaml"
    default_data = "results/perception_fit/fit.json" if sensor == CAMERA else f"results/perception_fit/{sensor}.json.gz"
    return params, Path(data or default_data)


def main_perception_fit(args) -> int:
    """``crowdnav perception-fit``: measure the pipeline, fit, compare the model with the pipeline."""
    from crowdnav_dsrnn.outputs import check_output

    sensor = args.sensor
    if sensor != CAMERA:
        from perception.lidar import lidar_profile

        try:
            lidar_profile(sensor)
        except ValueError as exc:
            raise SystemExit(f"error: --sensor: {exc} (or {CAMERA}, the camera)") from None
    params, data = fit_paths(sensor, args.out, args.data)
    check_output(data, kind="json", inputs=[args.from_data], flag="--data")
    check_output(params, kind="yaml", inputs=[args.from_data, data, args.experiment])

    sim_config = load_sim_config(args.experiment)
    seeds = [FIT_SEED_OFFSET + args.first_episode + k for k in range(args.episodes)]
    from perception.config import PerceptionConfig

    pconfig = PerceptionConfig(depth_offset=0.3, compensate_rotation=not args.no_compensate_rotation)
    options = (f" --sensor {sensor}" if sensor != CAMERA else "") + \
        (f" --driver {args.driver}" if args.driver != DEFAULT_DRIVER else "") + \
        (" --no-compensate-rotation" if args.no_compensate_rotation else "")
    if args.from_data:
        from crowdnav_dsrnn.strict_json import read_json

        measured = Measurements.from_json(read_json(args.from_data)["measurements"])
    elif sensor == CAMERA:
        measured = measure_pipeline(sim_config, seeds, pconfig, progress=not args.quiet, driver=args.driver)
    else:
        measured = measure_lidar_pipeline(sim_config, seeds, sensor, progress=not args.quiet, driver=args.driver)
    if args.stats_only:
        command = (f"crowdnav perception-fit --experiment {args.experiment} --episodes {args.episodes} "
                   f"--first-episode {args.first_episode}{options} --stats-only --data {data.as_posix()}")
        stats = statistics(measured)
        data.parent.mkdir(parents=True, exist_ok=True)
        data.write_text(json.dumps({"command": command, "driver": args.driver,
                                    "compensate_rotation": pconfig.compensate_rotation,
                                    "statistics": stats}, indent=1) + "\n")
        turn = ", ".join(f"{r['yaw_rate_lo']:g}+ rad/s: {r['published_rate']:.2f}" for r in stats["by_turn"]
                         if r["published_rate"] is not None)
        print(f"{measured.frames} frames, in-view people published {stats['published_rate']:.3f} "
              f"(mean |yaw rate| {stats['mean_abs_yaw_rate']:.2f} rad/s; by |yaw rate|: {turn})")
        print(f"wrote {data}")
        return 0
    if sensor == CAMERA:
        max_age = pconfig.tracker_config().max_age
    else:
        from perception.people_tracker import PeopleTrackerConfig

        max_age = PeopleTrackerConfig().max_age
    config, diagnostics = fit_sensing(measured, max_age=max_age)
    config, history = calibrate_start_prob(config, measured, sim_config, seeds, driver=args.driver)
    diagnostics["start_prob_iterations"] = history
    # The fitted model measured on the same episodes, for the per-bin comparison.
    model_data = measure_model(dataclasses.replace(sim_config, sensing=config), seeds, driver=args.driver)
    diagnostics["model_statistics"] = statistics(model_data)
    command = (f"crowdnav perception-fit --experiment {args.experiment} --episodes {args.episodes} "
               f"--first-episode {args.first_episode}{options}"
               + (f" --from-data {args.from_data}" if args.from_data else ""))
    write_fit(config, diagnostics, measured, params, data, command)
    print(f"fitted on {measured.frames} frames: detection {config.detection_prob}, noise {config.position_noise}, "
          f"confirm {config.confirm_delay} s, latency {config.latency} s, switches {config.id_switch_rate}/s, "
          f"false positives {config.false_positive_rate}/s")
    print(f"wrote {params} and {data}")
    return 0


def add_perception_fit_arguments(parser) -> None:
    from crowdnav_dsrnn.argtypes import nonnegative_int, positive_int

    parser.add_argument("--experiment", default="turtlebot", help="experiment whose episodes are measured")
    parser.add_argument("--episodes", type=positive_int, default=60, help="episodes to measure (seeds 10000 + k)")
    parser.add_argument("--first-episode", type=nonnegative_int, default=0, help="first episode k")
    parser.add_argument("--sensor", default=CAMERA,
                        help="the pipeline measured: d435 (perception_node's camera pipeline, the default) or a "
                        "lidar profile (rplidar_a1, rplidar_a2, rplidar_a3, lds_02: the lidar people pipeline)")
    parser.add_argument("--out", help="fitted parameters (default config/sensing/<sensor>_fitted.yaml)")
    parser.add_argument("--data", help="measurements and diagnostics (JSON; default results/perception_fit/fit.json "
                        "for the camera, results/perception_fit/<sensor>.json.gz for a lidar)")
    parser.add_argument("--from-data", help="refit from the measurements of an earlier fit.json instead of "
                        "running the pipeline (same --episodes / --first-episode)")
    parser.add_argument("--driver", default=DEFAULT_DRIVER,
                        help="who drives the robot while measuring: orca, sf or a model (default orca)")
    parser.add_argument("--no-compensate-rotation", action="store_true",
                        help="measure the tracker without camera motion compensation (perception_node's "
                        "compensate_rotation: false, as Deep SORT)")
    parser.add_argument("--stats-only", action="store_true",
                        help="measure and write only the statistics (published rate by range and by the robot's "
                        "yaw rate) to --data; no fit")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
