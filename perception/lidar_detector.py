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
    # Start at a beam that does not continue from its predecessor.
    start = int(np.flatnonzero(~np.roll(joined, 1))[0]) if full else 0
    segments, current = [], []
    for offset in range(k):
        i = (start + offset) % k
        if ok[i]:
            current.append(i)
        if not joined[i] and current:
            segments.append(np.array(current))
            current = []
    if current:
        segments.append(np.array(current))
    return [Segment(idx, points[idx]) for idx in segments]


def _circle_fit(points: np.ndarray) -> tuple[float, float]:
    """Algebraic circle fit: (radius, circularity = rms residual)."""
    if len(points) < 3:
        return 0.0, 0.0
    x, y = points[:, 0], points[:, 1]
    a = np.stack([-2 * x, -2 * y, np.ones_like(x)], axis=-1)
    b = -(x * x + y * y)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    cx, cy, c = sol
    r2 = cx * cx + cy * cy - c
    if r2 <= 0:
        return 0.0, 0.0
    r = math.sqrt(r2)
    residual = np.hypot(x - cx, y - cy) - r
    return min(r, 5.0), float(np.sqrt(np.mean(residual * residual)))


def segment_features(segments: list[Segment], scan: Scan) -> np.ndarray:
    """(S, len(FEATURE_NAMES)) features of each segment."""
    out = np.zeros((len(segments), len(FEATURE_NAMES)))
    ranges = np.where(scan.valid(), scan.ranges, scan.range_max)
    k = len(ranges)
    for s, seg in enumerate(segments):
        p = seg.points
        n = len(p)
        centre = p.mean(axis=0)
        width = float(np.linalg.norm(p[-1] - p[0]))
        dev = np.linalg.norm(p - centre, axis=-1)
        median = np.median(p, axis=0)
        if n >= 2:
            u, sv, vt = np.linalg.svd(p - centre, full_matrices=False)
            linearity = float(sv[-1] / math.sqrt(n)) if len(sv) > 1 else 0.0
        else:
            linearity = 0.0
        radius, circularity = _circle_fit(p)
        steps = np.linalg.norm(np.diff(p, axis=0), axis=-1) if n >= 2 else np.zeros(1)
        if n >= 3:
            a, b, c = p[:-2], p[1:-1], p[2:]
            ab, bc, ca = (np.linalg.norm(b - a, axis=-1), np.linalg.norm(c - b, axis=-1),
                          np.linalg.norm(a - c, axis=-1))
            cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
            curvature = float(np.mean(2.0 * cross / np.maximum(ab * bc * ca, 1e-9)))
            v1, v2 = a - b, c - b
            cosang = np.sum(v1 * v2, axis=-1) / np.maximum(np.linalg.norm(v1, axis=-1) * np.linalg.norm(v2, axis=-1),
                                                          1e-9)
            angle_diff = float(np.mean(np.arccos(np.clip(cosang, -1.0, 1.0))))
        else:
            curvature, angle_diff = 0.0, math.pi
        first, last = int(seg.indices[0]), int(seg.indices[-1])
        jump_before = float(ranges[(first - 1) % k] - ranges[first])
        jump_after = float(ranges[(last + 1) % k] - ranges[last])
        out[s] = (n, width, float(dev.std()), float(np.mean(np.linalg.norm(p - median, axis=-1))), linearity,
                  circularity, radius, float(steps.sum()), float(steps.std()), min(curvature, 50.0), angle_diff,
                  float(np.linalg.norm(centre)), np.clip(jump_before, -5.0, 5.0), np.clip(jump_after, -5.0, 5.0))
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
