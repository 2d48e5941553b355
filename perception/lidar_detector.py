"""People from a 2D scan: segment, classify the segments, group the people's segments into people.

1. **Segments** (:func:`segment_scan`): consecutive valid beams whose points lie within a jump
   distance of each other (:data:`JUMP_DISTANCE` plus the beam spacing at that range), the last
   and first beams of a full revolution joined; a beam without a return ends a segment.
2. **Features** (:func:`segment_features`), after Arras, Mozos and Burgard (ICRA 2007, "Using
   boosted features for the detection of people in 2D range data"): number of points, width,
   standard deviation and mean deviation from the median, linearity, circularity and the fitted
   circle's radius, boundary length and regularity, mean curvature, mean angular difference,
   the range, and the jumps to the neighbouring segments.
3. **Classification**: a small neural network on the standardised features (:class:`LegClassifier`),
   learned from simulated scans whose segments are labelled by the legs they cut
   (``crowdnav lidar-detector``, :mod:`crowdnav_dsrnn.eval.lidar_detector`), shipped as a small
   JSON file: the probability that a segment is part of a person.
4. **People** (:meth:`LidarDetector.detect`): segments above ``threshold`` within
   :data:`PERSON_GAP` of each other form a person (two legs, or one where the other is hidden),
   at the mean of their centres, with the largest probability as confidence.

Output: (x, y, confidence) per person in the laser frame. No rclpy here.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from perception.lidar import Scan

JUMP_DISTANCE = 0.1
"""m between consecutive points that still belong to one segment (plus the beam spacing)."""
PERSON_GAP = 0.55
"""m: person segments whose centres are this close form one person (legs up to ~0.5 m apart)."""
SURFACE_OFFSET = 0.06
"""m: a leg's points lie on its near surface; a person is placed this much farther along the ray."""
DUPLICATE_DISTANCE = 0.4
"""m: two detected people closer than this are one (bodies keep people's centres farther apart)."""
MAX_SEGMENT_WIDTH = 1.0
"""m: wider segments (walls) are not classified at all."""
FEATURE_NAMES = ("points", "width", "std", "median_dev", "linearity", "circularity", "radius", "boundary",
                 "regularity", "curvature", "angle_diff", "range", "jump_before", "jump_after")


@dataclass
class Segment:
    """Beams ``first..last`` (indices into the scan, wrapping at a full revolution) and their points."""

    indices: np.ndarray
    points: np.ndarray  #: (n, 2) laser frame

    @property
    def centre(self) -> np.ndarray:
        return self.points.mean(axis=0)


def segment_scan(scan: Scan, jump: float = JUMP_DISTANCE) -> list[Segment]:
    """The segments of ``scan`` (see the module docstring)."""
    points = scan.points()
    ok = scan.valid()
    k = len(points)
    if not ok.any():
        return []
    inc = float(np.median(np.diff(scan.angles))) if k > 1 else 0.0
    full = k > 1 and abs(inc * k - 2.0 * math.pi) < 1e-6
    # Where a segment may continue from beam i to beam i + 1.
    nxt = np.roll(points, -1, axis=0)
    step = np.linalg.norm(nxt - points, axis=-1)
    threshold = jump + np.where(ok, scan.ranges, 0.0) * abs(inc) * 1.5
    joined = ok & np.roll(ok, -1) & (step <= threshold)
    if not full:
        joined[-1] = False
    if joined.all():  # one closed ring (a round room with nothing in it)
        return [Segment(np.arange(k), points)]
    # Start at a beam that does not continue from its predecessor, so no segment wraps in the order.
    start = int(np.flatnonzero(~np.roll(joined, 1))[0]) if full else 0
    order = (start + np.arange(k)) % k
    ok_o, joined_o = ok[order], joined[order]
    # A segment is a run of valid beams; it ends at each beam that does not join the next.
    ends = np.flatnonzero(ok_o & ~joined_o)
    starts = np.concatenate([[0], ends[:-1] + 1]) if len(ends) else np.zeros(0, np.int64)
    segments = []
    for lo, hi in zip(starts, ends):
        run = order[lo:hi + 1]
        run = run[ok[run]]
        if len(run):
            segments.append(Segment(run, points[run]))
    return segments


@njit(cache=True)
def _features_one(p, out, jump_before, jump_after):
    """The features of one segment's points ``p`` (n, 2) into ``out`` (see :data:`FEATURE_NAMES`)."""
    n = p.shape[0]
    cx = 0.0
    cy = 0.0
    for i in range(n):
        cx += p[i, 0]
        cy += p[i, 1]
    cx /= n
    cy /= n
    width = math.hypot(p[n - 1, 0] - p[0, 0], p[n - 1, 1] - p[0, 1])
    # Spread around the centre, and mean distance to the per-axis median.
    dev = np.empty(n)
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for i in range(n):
        dx = p[i, 0] - cx
        dy = p[i, 1] - cy
        dev[i] = math.hypot(dx, dy)
        sxx += dx * dx
        syy += dy * dy
        sxy += dx * dy
    mx = np.median(p[:, 0])
    my = np.median(p[:, 1])
    median_dev = 0.0
    for i in range(n):
        median_dev += math.hypot(p[i, 0] - mx, p[i, 1] - my)
    median_dev /= n
    # Linearity: the smaller principal spread (rms distance to the best line).
    a = sxx / n
    d = syy / n
    b = sxy / n
    lam = 0.5 * (a + d) - math.sqrt(0.25 * (a - d) * (a - d) + b * b)
    linearity = math.sqrt(max(lam, 0.0)) if n >= 2 else 0.0
    # Algebraic circle fit (normal equations of x^2 + y^2 = 2 cx x + 2 cy y - c).
    radius = 0.0
    circularity = 0.0
    if n >= 3:
        m = np.zeros((3, 3))
        v = np.zeros(3)
        for i in range(n):
            row0 = -2.0 * p[i, 0]
            row1 = -2.0 * p[i, 1]
            rhs = -(p[i, 0] * p[i, 0] + p[i, 1] * p[i, 1])
            m[0, 0] += row0 * row0
            m[0, 1] += row0 * row1
            m[0, 2] += row0
            m[1, 1] += row1 * row1
            m[1, 2] += row1
            m[2, 2] += 1.0
            v[0] += row0 * rhs
            v[1] += row1 * rhs
            v[2] += rhs
        m[1, 0] = m[0, 1]
        m[2, 0] = m[0, 2]
        m[2, 1] = m[1, 2]
        det = np.linalg.det(m)
        if abs(det) > 1e-18:
            sol = np.linalg.solve(m, v)
            r2 = sol[0] * sol[0] + sol[1] * sol[1] - sol[2]
            if r2 > 0.0:
                r = math.sqrt(r2)
                acc = 0.0
                for i in range(n):
                    res = math.hypot(p[i, 0] - sol[0], p[i, 1] - sol[1]) - r
                    acc += res * res
                radius = min(r, 5.0)
                circularity = math.sqrt(acc / n)
    # Boundary length and regularity.
    boundary = 0.0
    steps_sq = 0.0
    for i in range(n - 1):
        step = math.hypot(p[i + 1, 0] - p[i, 0], p[i + 1, 1] - p[i, 1])
        boundary += step
        steps_sq += step * step
    if n >= 2:
        mean_step = boundary / (n - 1)
        regularity = math.sqrt(max(steps_sq / (n - 1) - mean_step * mean_step, 0.0))
    else:
        regularity = 0.0
    # Curvature (inverse circumradius of consecutive triples) and the angle at each inner point.
    curvature = 0.0
    angle_diff = math.pi
    if n >= 3:
        curv = 0.0
        ang = 0.0
        for i in range(n - 2):
            ax, ay = p[i, 0], p[i, 1]
            bx, by = p[i + 1, 0], p[i + 1, 1]
            qx, qy = p[i + 2, 0], p[i + 2, 1]
            ab = math.hypot(bx - ax, by - ay)
            bc = math.hypot(qx - bx, qy - by)
            ca = math.hypot(ax - qx, ay - qy)
            cross = abs((bx - ax) * (qy - ay) - (by - ay) * (qx - ax))
            curv += 2.0 * cross / max(ab * bc * ca, 1e-9)
            v1x, v1y = ax - bx, ay - by
            v2x, v2y = qx - bx, qy - by
            cosang = (v1x * v2x + v1y * v2y) / max(math.hypot(v1x, v1y) * math.hypot(v2x, v2y), 1e-9)
            ang += math.acos(min(1.0, max(-1.0, cosang)))
        curvature = min(curv / (n - 2), 50.0)
        angle_diff = ang / (n - 2)
    out[0] = n
    out[1] = width
    out[2] = np.std(dev)
    out[3] = median_dev
    out[4] = linearity
    out[5] = circularity
    out[6] = radius
    out[7] = boundary
    out[8] = regularity
    out[9] = curvature
    out[10] = angle_diff
    out[11] = math.hypot(cx, cy)
    out[12] = min(5.0, max(-5.0, jump_before))
    out[13] = min(5.0, max(-5.0, jump_after))


def segment_features(segments: list[Segment], scan: Scan) -> np.ndarray:
    """(S, len(FEATURE_NAMES)) features of each segment (compiled, one call per segment)."""
    out = np.zeros((len(segments), len(FEATURE_NAMES)))
    ranges = np.where(scan.valid(), scan.ranges, scan.range_max)
    k = len(ranges)
    for s, seg in enumerate(segments):
        first, last = int(seg.indices[0]), int(seg.indices[-1])
        _features_one(np.ascontiguousarray(seg.points, dtype=np.float64), out[s],
                      float(ranges[(first - 1) % k] - ranges[first]), float(ranges[(last + 1) % k] - ranges[last]))
    return out


def _expand(features: np.ndarray) -> np.ndarray:
    """The classifier's inputs: the features, their logs (for the scale ones) and a few products
    with the range (a segment's size depends on how far it is)."""
    f = np.asarray(features, dtype=np.float64)
    logs = np.log1p(np.abs(f[:, :11]))
    rng = f[:, 11:12]
    return np.concatenate([f, logs, logs[:, :2] * np.log1p(rng), (f[:, 12:14] > 0.3).astype(np.float64)], axis=1)


@dataclass
class LegClassifier:
    """A small neural network on :func:`_expand`-ed features (``mean`` and ``scale`` standardise
    them): one tanh hidden layer, a logistic output, the probability that a segment is a person's."""

    w1: np.ndarray  #: (H, D)
    b1: np.ndarray  #: (H,)
    w2: np.ndarray  #: (H,)
    b2: float
    mean: np.ndarray  #: (D,)
    scale: np.ndarray  #: (D,)
    profile: str = ""
    """The lidar profile it was trained on."""
    threshold: float = 0.5
    """The segment probability above which a segment counts as a person's, picked on validation
    scans when it was trained."""
    notes: dict | None = None

    def probability(self, features: np.ndarray) -> np.ndarray:
        if len(features) == 0:
            return np.zeros(0)
        z = (_expand(features) - self.mean) / self.scale
        hidden = np.tanh(z @ self.w1.T + self.b1)
        return 1.0 / (1.0 + np.exp(-np.clip(hidden @ self.w2 + self.b2, -40.0, 40.0)))

    @classmethod
    def fit(cls, features: np.ndarray, labels: np.ndarray, *, hidden: int = 32, epochs: int = 300, lr: float = 0.01,
            weight_decay: float = 1e-4, seed: int = 0, profile: str = "") -> "LegClassifier":
        """Adam on the class-balanced cross-entropy, full batch (torch, on the CPU)."""
        import torch

        x = _expand(features)
        mean, scale = x.mean(axis=0), x.std(axis=0) + 1e-9
        gen = torch.Generator().manual_seed(seed)
        z = torch.tensor((x - mean) / scale, dtype=torch.float32)
        y = torch.tensor(np.asarray(labels), dtype=torch.float32)
        pos = float(y.mean().clamp(1e-6, 1 - 1e-6))
        weight = torch.where(y > 0.5, 0.5 / pos, 0.5 / (1.0 - pos))
        net = torch.nn.Sequential(torch.nn.Linear(z.shape[1], hidden), torch.nn.Tanh(), torch.nn.Linear(hidden, 1))
        with torch.no_grad():
            for param in net.parameters():
                param.copy_(torch.randn(param.shape, generator=gen) * (1.0 / math.sqrt(max(param.shape[-1], 1))))
        opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
        for _ in range(epochs):
            opt.zero_grad()
            loss = torch.nn.functional.binary_cross_entropy_with_logits(net(z).squeeze(-1), y, weight=weight)
            loss.backward()
            opt.step()
        first, last = net[0], net[2]
        return cls(first.weight.detach().numpy().astype(np.float64), first.bias.detach().numpy().astype(np.float64),
                   last.weight.detach().numpy()[0].astype(np.float64), float(last.bias.detach()[0]), mean, scale,
                   profile)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        data = {"kind": "lidar_people_classifier", "features": list(FEATURE_NAMES), "profile": self.profile,
                "threshold": self.threshold, "w1": self.w1.tolist(), "b1": self.b1.tolist(), "w2": self.w2.tolist(),
                "b2": self.b2, "mean": self.mean.tolist(), "scale": self.scale.tolist(), "notes": self.notes or {}}
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(json.dumps(data) + "\n")
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "LegClassifier":
        """Read a classifier file.

        Raises
        ------
        ValueError
            Not a classifier file, naming it and what is wrong.
        """
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: not a lidar classifier file ({exc})") from None
        if not isinstance(data, dict) or data.get("kind") != "lidar_people_classifier":
            raise ValueError(f"{path}: not a lidar classifier file (no kind 'lidar_people_classifier')")
        if data.get("features") != list(FEATURE_NAMES):
            raise ValueError(f"{path}: trained on other features ({data.get('features')}); train it again")
        try:
            w1, b1, w2, mean, scale = (np.asarray(data[k], dtype=np.float64) for k in ("w1", "b1", "w2", "mean", "scale"))
            b2, threshold = float(data["b2"]), float(data.get("threshold", 0.5))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: not a lidar classifier file (missing or bad {exc})") from None
        shapes_ok = (w1.ndim == 2 and b1.shape == (w1.shape[0],) and w2.shape == (w1.shape[0],)
                     and mean.shape == scale.shape == (w1.shape[1],))
        finite = all(np.isfinite(a).all() for a in (w1, b1, w2, mean, scale)) and math.isfinite(b2)
        if not shapes_ok or not finite or not 0.0 < threshold < 1.0:
            raise ValueError(f"{path}: the weights must be finite and of matching shapes, the threshold in (0, 1)")
        return cls(w1, b1, w2, b2, mean, scale, str(data.get("profile", "")), threshold, data.get("notes"))


@dataclass
class LidarDetector:
    """Scan in, people out: (P, 3) rows of x, y (laser frame, m) and confidence."""

    classifier: LegClassifier
    threshold: float | None = None
    """Segment probability of a person; None: the classifier's own (picked on validation)."""

    def __post_init__(self) -> None:
        if self.threshold is None:
            self.threshold = self.classifier.threshold

    def segment_probabilities(self, scan: Scan) -> tuple[list[Segment], np.ndarray]:
        segments = [s for s in segment_scan(scan) if np.linalg.norm(s.points[-1] - s.points[0]) <= MAX_SEGMENT_WIDTH]
        return segments, self.classifier.probability(segment_features(segments, scan))

    def detect(self, scan: Scan) -> np.ndarray:
        segments, prob = self.segment_probabilities(scan)
        return group_people(segments, prob, self.threshold)


def group_people(segments: list[Segment], prob: np.ndarray, threshold: float) -> np.ndarray:
    """People (P, 3: x, y, confidence) from scored segments: those at or above ``threshold``, the
    most probable first, each joined with one other within :data:`PERSON_GAP` (the other leg)."""
    keep = [i for i in np.argsort(-prob) if prob[i] >= threshold]
    people: list[list[int]] = []
    for i in keep:
        c = segments[i].centre
        for group in people:
            if len(group) < 2 and np.linalg.norm(segments[group[0]].centre - c) <= PERSON_GAP:
                group.append(i)
                break
        else:
            people.append([i])
    out = np.zeros((len(people), 3))
    for row, group in enumerate(people):
        centre = np.mean([segments[i].centre for i in group], axis=0)
        out[row, :2] = centre * (1.0 + SURFACE_OFFSET / max(float(np.linalg.norm(centre)), 1e-6))
        out[row, 2] = max(prob[i] for i in group)
    # Two groups this close are one person seen in pieces (two people's centres keep their bodies apart).
    kept: list[int] = []
    for row in range(len(out)):  # most confident first
        if all(np.linalg.norm(out[row, :2] - out[k, :2]) > DUPLICATE_DISTANCE for k in kept):
            kept.append(row)
    return out[kept]
