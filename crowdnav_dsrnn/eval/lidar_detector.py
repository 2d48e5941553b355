"""Train and measure the 2D-lidar people detector on simulated scans: ``crowdnav lidar-detector``.

Scans come from the simulator's FoV-env crowds (ORCA humans, the robot walking straight at its
goal at v_pref; :func:`simulated_scans`), rendered by :class:`sim_bridge.synthetic_lidar.SyntheticLidar`
among the clutter of a room (:class:`~sim_bridge.synthetic_lidar.Clutter`) at several clutter
densities. A segment is labelled a person's when its centre lies within :data:`LABEL_DISTANCE` of
one of the legs the beam plane cuts.

- **Training** uses the episodes of seeds :data:`TRAIN_SEEDS` (one clutter draw per episode), picks
  the threshold on those of :data:`VAL_SEEDS` (:func:`pick_threshold`) and writes
  ``models/lidar_people_<profile>.json`` (:class:`~perception.lidar_detector.LegClassifier`).
- **Measurement** uses held-out episodes (seeds :data:`TEST_SEEDS`, never trained on) and writes
  ``results/lidar_detector/<profile>.json``: precision and recall by range and by clutter density,
  false people per scan; a detection matches a person within :data:`MATCH_DISTANCE`. Recall counts
  the people the scan sees (at least one beam on a leg) and, apart, everyone.

The time per scan is measured in ``bench/lidar_detector_time.py``, not here.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

LABEL_DISTANCE = 0.15
"""m from a segment's centre to a leg's centre for the segment to be a person's."""
MATCH_DISTANCE = 0.5
"""m: a detection within this of a person finds that person."""
TRAIN_SEEDS = range(20_000, 20_060)
"""Training episodes (disjoint from validation 0..999, test 1000.., PPO's 2000+i streams' starts
and :data:`TEST_SEEDS`)."""
VAL_SEEDS = range(25_000, 25_024)
"""Validation episodes: the detector's threshold is picked on them (:func:`pick_threshold`)."""
TEST_SEEDS = range(30_000, 30_040)
"""Held-out episodes of the measurement (never trained or picked on)."""
RECALL_TARGET = 0.95
"""The threshold is the highest whose validation recall within 5 m reaches this."""
DENSITIES = (0.0, 0.5, 1.0, 2.0)
"""Clutter objects per metre of wall (0: bare walls)."""
RANGE_BINS = (2.0, 3.0, 4.0, 5.0, 7.0)
"""Upper edges (m) of the range bins of the measurement; the last bin is open."""
SCAN_EVERY = 4
"""Render a scan every this many simulator steps (1 s at dt 0.25)."""


def simulated_scans(profile_name: str, seeds, densities, *, height: float = 0.25, experiment: str = "fov360",
                    max_steps: int = 200) -> Iterator[tuple[Any, np.ndarray, float]]:
    """(scan, people (P, 2) in the laser frame, clutter density) for every :data:`SCAN_EVERY`-th
    step of each episode of ``seeds``, each episode in a room of each density in turn."""
    from perception.lidar import LidarMount, lidar_profile
    from crowdnav_dsrnn.sim.batch import BatchCrowdSim
    from crowdnav_dsrnn.sim.config import load_sim_config
    from sim_bridge.synthetic_lidar import Clutter, SyntheticLidar

    cfg = load_sim_config(experiment)
    lidar = SyntheticLidar(lidar_profile(profile_name), LidarMount(height=height))
    for k, seed in enumerate(seeds):
        density = densities[k % len(densities)]
        rng = np.random.default_rng([int(seed), 0x11DA])
        clutter = Clutter.room(rng, density=density)
        sim = BatchCrowdSim(cfg, 1)
        sim.reset(seeds=[int(seed)])
        lidar.reset()
        s = sim.state
        for step in range(max_steps):
            to_goal = s.robot_goal[0] - s.robot_pos[0]
            dist = float(np.linalg.norm(to_goal))
            action = to_goal / max(dist, 1e-9) * min(cfg.robot.v_pref, dist / cfg.time_step)
            _, _, terminated, truncated, _ = sim.step(action[None, :])
            present = s.human_present[0]
            if step % SCAN_EVERY == 0:
                theta = float(s.robot_theta[0])
                scan = lidar.render(s.robot_pos[0], theta, s.human_pos[0][present], s.human_vel[0][present],
                                    s.human_radius[0][present], clutter, rng, stamp=float(s.time[0]))
                rel = s.human_pos[0][present] - s.robot_pos[0]
                c, sn = math.cos(-theta), math.sin(-theta)
                people = np.stack([c * rel[:, 0] - sn * rel[:, 1], sn * rel[:, 0] + c * rel[:, 1]], axis=-1)
                scan.meta["people_seen"] = _people_seen(scan, len(people))
                yield scan, people, density
            if terminated[0] or truncated[0]:
                break


def _people_seen(scan, num_people: int) -> np.ndarray:
    """(P,) bool: at least one beam of ``scan`` ends on one of the person's legs."""
    pts = scan.points()
    ok = scan.valid()
    legs, owner, radius = scan.meta["legs"], scan.meta["leg_owner"], scan.meta["leg_radius"]
    seen = np.zeros(num_people, bool)
    if len(legs) == 0 or not ok.any():
        return seen
    d = np.linalg.norm(pts[ok][:, None, :] - legs[None, :, :], axis=-1) - radius[None, :]
    hit = (d < 0.03).any(axis=0)
    seen[np.unique(owner[hit])] = True
    return seen


def labelled_segments(scan) -> tuple[np.ndarray, np.ndarray]:
    """(features, labels) of ``scan``'s segments (those narrow enough to be classified)."""
    from perception.lidar_detector import MAX_SEGMENT_WIDTH, segment_features, segment_scan

    segments = [s for s in segment_scan(scan) if np.linalg.norm(s.points[-1] - s.points[0]) <= MAX_SEGMENT_WIDTH]
    features = segment_features(segments, scan)
    legs = scan.meta["legs"]
    labels = np.zeros(len(segments))
    for i, seg in enumerate(segments):
        if len(legs) and np.min(np.linalg.norm(legs - seg.centre, axis=-1)) <= LABEL_DISTANCE:
            labels[i] = 1.0
    return features, labels


def train(profile: str, *, height: float = 0.25, seeds=TRAIN_SEEDS, densities=DENSITIES, progress: bool = True):
    """The classifier of ``profile`` learned from the scans of ``seeds``."""
    from perception.lidar_detector import LegClassifier

    features, labels = [], []
    for scan, _, _ in _progress(simulated_scans(profile, seeds, densities, height=height), progress, "scans (train)"):
        f, y = labelled_segments(scan)
        features.append(f)
        labels.append(y)
    x, y = np.concatenate(features), np.concatenate(labels)
    clf = LegClassifier.fit(x, y, profile=profile)
    clf.threshold, validation = pick_threshold(clf, profile, height=height, progress=progress)
    clf.notes = {"segments": int(len(y)), "person_segments": int(y.sum()), "seeds": [seeds[0], seeds[-1]],
                 "densities": list(densities), "mount_height_m": height, "validation": validation}
    return clf


THRESHOLDS = tuple(float(t) for t in np.round(np.concatenate([np.arange(0.3, 0.95, 0.05), np.arange(0.95, 0.9991, 0.0025)]),
                                              4))
"""The thresholds :func:`pick_threshold` tries."""


def pick_threshold(clf, profile: str, *, height: float = 0.25, seeds=VAL_SEEDS, progress: bool = True):
    """The highest threshold of :data:`THRESHOLDS` whose recall within 5 m on the validation scans
    of ``seeds`` reaches :data:`RECALL_TARGET` (the lowest if none does), and what each gave."""
    from perception.lidar_detector import LidarDetector, group_people

    detector = LidarDetector(clf, 0.5)
    scored = [(detector.segment_probabilities(scan), scan, people) for scan, people, _ in
              _progress(simulated_scans(profile, seeds, DENSITIES, height=height), progress, "scans (validation)")]
    rows = []
    for threshold in THRESHOLDS:
        seen = found = false = 0
        for (segments, prob), scan, people in scored:
            det = group_people(segments, prob, float(threshold))
            hit, good = match(det, people)
            near = scan.meta["people_seen"] & (np.linalg.norm(people, axis=-1) < 5.0 if len(people) else False)
            seen += int(near.sum())
            found += int((hit & near).sum())
            false += int((~good).sum())
        rows.append({"threshold": float(threshold), "recall_within_5m": found / max(seen, 1),
                     "false_people_per_scan": false / max(len(scored), 1)})
    meeting = [r for r in rows if r["recall_within_5m"] >= RECALL_TARGET]
    best = max(meeting, key=lambda r: r["threshold"]) if meeting else rows[0]
    return best["threshold"], {"seeds": [seeds[0], seeds[-1]], "scans": len(scored), "rule":
                               f"highest threshold with recall within 5 m >= {RECALL_TARGET}", "picked": best,
                               "grid": rows}


def match(detections: np.ndarray, people: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedy nearest matching within :data:`MATCH_DISTANCE`: (P,) bool people found and (D,) bool
    detections that found someone."""
    found = np.zeros(len(people), bool)
    good = np.zeros(len(detections), bool)
    if len(people) == 0 or len(detections) == 0:
        return found, good
    d = np.linalg.norm(detections[:, None, :2] - people[None, :, :], axis=-1)
    for flat in np.argsort(d, axis=None):
        i, j = divmod(int(flat), len(people))
        if d[i, j] > MATCH_DISTANCE:
            break
        if not good[i] and not found[j]:
            good[i] = found[j] = True
    return found, good


def measure(detector, profile: str, *, height: float = 0.25, seeds=TEST_SEEDS, densities=DENSITIES,
            progress: bool = True) -> dict[str, Any]:
    """Precision / recall of ``detector`` on held-out scans, by range and by clutter density."""
    edges = np.asarray(RANGE_BINS)
    nb = len(edges) + 1
    counts = {key: np.zeros(nb) for key in ("people", "seen", "found", "found_seen", "detections", "true")}
    by_density = {d: {"scans": 0, "seen": 0, "found_seen": 0, "detections": 0, "false": 0} for d in densities}
    scans = 0
    errors = []
    for scan, people, density in _progress(simulated_scans(profile, seeds, densities, height=height), progress,
                                           "scans (held out)"):
        det = detector.detect(scan)
        found, good = match(det, people)
        seen = scan.meta["people_seen"]
        rp = np.linalg.norm(people, axis=-1) if len(people) else np.zeros(0)
        rd = np.linalg.norm(det[:, :2], axis=-1) if len(det) else np.zeros(0)
        bp, bd = np.searchsorted(edges, rp), np.searchsorted(edges, rd)
        np.add.at(counts["people"], bp, 1)
        np.add.at(counts["seen"], bp[seen], 1)
        np.add.at(counts["found"], bp[found], 1)
        np.add.at(counts["found_seen"], bp[found & seen], 1)
        np.add.at(counts["detections"], bd, 1)
        np.add.at(counts["true"], bd[good], 1)
        if found.any():
            d = np.linalg.norm(det[good][:, None, :2] - people[found][None], axis=-1).min(axis=1)
            errors += d.tolist()
        row = by_density[density]
        row["scans"] += 1
        row["seen"] += int(seen.sum())
        row["found_seen"] += int((found & seen).sum())
        row["detections"] += len(det)
        row["false"] += int((~good).sum())
        scans += 1

    def ratio(a, b):
        return float(a / b) if b else None

    labels = [f"< {edges[0]:g} m"] + [f"{lo:g}-{hi:g} m" for lo, hi in zip(edges[:-1], edges[1:])] + \
             [f">= {edges[-1]:g} m"]
    within5 = np.searchsorted(edges, 5.0, side="right")
    return {
        "profile": profile, "mount_height_m": height, "scans": scans, "seeds": [seeds[0], seeds[-1]],
        "match_distance_m": MATCH_DISTANCE, "threshold": detector.threshold,
        "recall_seen_within_5m": ratio(counts["found_seen"][:within5].sum(), counts["seen"][:within5].sum()),
        "recall_all_within_5m": ratio(counts["found"][:within5].sum(), counts["people"][:within5].sum()),
        "precision": ratio(counts["true"].sum(), counts["detections"].sum()),
        "false_people_per_scan": ratio(counts["detections"].sum() - counts["true"].sum(), scans),
        "position_error_median_m": float(np.median(errors)) if errors else None,
        "by_range": [{"range": label, "people": int(counts["people"][b]), "seen": int(counts["seen"][b]),
                      "recall_seen": ratio(counts["found_seen"][b], counts["seen"][b]),
                      "recall_all": ratio(counts["found"][b], counts["people"][b]),
                      "detections": int(counts["detections"][b]),
                      "precision": ratio(counts["true"][b], counts["detections"][b])} for b, label in enumerate(labels)],
        "by_clutter_density": [{"objects_per_m_of_wall": d, "scans": r["scans"],
                                "recall_seen": ratio(r["found_seen"], r["seen"]),
                                "false_people_per_scan": ratio(r["false"], r["scans"])}
                               for d, r in by_density.items()],
    }


def _progress(iterable, enabled: bool, what: str):
    if not enabled:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, desc=what, unit=" scans", leave=False)


def lidar_markdown(results_dir: Path) -> str:
    """The "People from a 2D lidar" section of the report ('' without results/lidar_detector/)."""
    files = sorted((results_dir / "lidar_detector").glob("*.json"))
    if not files:
        return ""
    lines = ["## People from a 2D lidar", "",
             "The lidar people detector (`perception/lidar_detector.py`: segments, their "
             "shape scored by a small neural network, legs grouped into people) on simulated scans it was not trained on, among walls and leg-like "
             "clutter (`crowdnav lidar-detector`, `results/lidar_detector/<profile>.json`). Recall of the people the "
             "scan sees (a beam on a leg), and of everyone in brackets; a detection matches a person within "
             f"{MATCH_DISTANCE} m.", ""]
    for path in files:
        r = json.loads(path.read_text())

        def pct(v):
            return "–" if v is None else f"{100 * v:.1f} %"

        lines += [f"**{r['profile']}** (mount {r['mount_height_m']} m, {r['scans']} scans): recall within 5 m "
                  f"{pct(r['recall_seen_within_5m'])} ({pct(r['recall_all_within_5m'])}), precision "
                  f"{pct(r['precision'])}, {r['false_people_per_scan']:.3f} false people per scan, median position "
                  f"error {r['position_error_median_m']:.3f} m.", "",
                  "| range | people seen (all) | recall | precision |", "|---|---|---|---|"]
        lines += [f"| {b['range']} | {b['seen']} ({b['people']}) | {pct(b['recall_seen'])} ({pct(b['recall_all'])}) | "
                  f"{pct(b['precision'])} |" for b in r["by_range"]]
        lines += ["", "| clutter (objects per m of wall) | scans | recall (every range) | false people per scan |",
                  "|---|---|---|---|"]
        lines += [f"| {d['objects_per_m_of_wall']:g} | {d['scans']} | {pct(d['recall_seen'])} | "
                  f"{d['false_people_per_scan']:.3f} |" for d in r["by_clutter_density"]]
        lines.append("")
    return "\n".join(lines).rstrip()


def main_lidar_detector(args) -> int:
    """``crowdnav lidar-detector``: train (unless --measure-only), then measure on held-out scans."""
    from perception.lidar import lidar_profile
    from perception.lidar_detector import LegClassifier, LidarDetector
    from perception.lidar_people import classifier_file

    try:
        lidar_profile(args.profile)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None
    from crowdnav_dsrnn.outputs import check_output

    model = Path(args.model) if args.model else classifier_file(args.profile)
    out = Path(args.out) if args.out else Path(args.results) / "lidar_detector" / f"{args.profile}.json"
    check_output(args.results, kind="directory", flag="--results")
    check_output(out, kind="lidar_results", inputs=[model])
    if not args.measure_only:
        check_output(model, kind="lidar_classifier", flag="--model")
    if args.measure_only:
        try:
            clf = LegClassifier.load(model)
        except ValueError as exc:
            raise SystemExit(f"error: {exc}") from None
    else:
        t0 = time.perf_counter()
        clf = train(args.profile, height=args.height, progress=not args.quiet)
        clf.notes["train_wall_s"] = round(time.perf_counter() - t0, 1)
        print(f"wrote {clf.save(model)} ({clf.notes['segments']} segments, {clf.notes['person_segments']} of people)")
    summary = measure(LidarDetector(clf, args.threshold), args.profile, height=args.height, progress=not args.quiet)
    summary["classifier"] = str(model)
    from crowdnav_dsrnn.strict_json import write_json

    write_json(out, summary)
    print(f"recall within 5 m {summary['recall_seen_within_5m']:.3f} (everyone {summary['recall_all_within_5m']:.3f}), "
          f"precision {summary['precision']:.3f}, {summary['false_people_per_scan']:.3f} false people per scan")
    print(f"wrote {out}")
    return 0


def add_lidar_detector_arguments(parser) -> None:
    from crowdnav_dsrnn.argtypes import finite_float

    from perception.lidar import LIDAR_PROFILES

    parser.add_argument("--profile", default="rplidar_a2", help=f"lidar: {', '.join(LIDAR_PROFILES)} (default rplidar_a2)")
    parser.add_argument("--height", type=finite_float, default=0.25, help="mount height (m; below 0.8 the scan cuts legs)")
    parser.add_argument("--threshold", type=finite_float,
                        help="segment probability of a person (default: the classifier's, picked on validation)")
    parser.add_argument("--model", help="the classifier file (default models/lidar_people_<profile>.json)")
    parser.add_argument("--measure-only", action="store_true", help="measure the existing classifier, do not train")
    parser.add_argument("--results", default="results", help="results directory (default results)")
    parser.add_argument("--out", help="the measurement JSON (default <results>/lidar_detector/<profile>.json)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
