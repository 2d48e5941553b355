"""Time alignment of the node's inputs: colour/depth pairing by stamp, and the robot pose at a stamp.

message_filters is not on PyPI, so the approximate synchronisation of the colour and the aligned
depth stream is done here (:class:`StampPairer`), as is the look-up of the robot's pose at an
image's stamp in the stream of localization outputs (:class:`PoseBuffer`). Stamps are seconds.
"""

from __future__ import annotations

import bisect
from collections import deque
from typing import Any

from crowdnav_dsrnn.control import stamps
from crowdnav_dsrnn.frames import wrap_angle
from perception.camera import PlanarPose


class StampPairer:
    """Pairs items of two streams whose stamps differ by at most ``slop`` seconds.

    Each new item is paired with the closest-stamped waiting item of the other stream when one
    lies within ``slop``; the pair is returned and every waiting item up to it is dropped (frames
    are processed in stamp order, an older frame can no longer be used). Otherwise it waits, up
    to ``queue_size`` items per stream.
    """

    def __init__(self, slop: float, queue_size: int = 5):
        if not slop >= 0.0:
            raise ValueError(f"slop must be >= 0, got {slop}")
        self.slop = slop
        self._queues: tuple[deque, deque] = (deque(maxlen=queue_size), deque(maxlen=queue_size))
        self.dropped = 0
        """Items dropped unpaired (overflow, or older than a pair)."""

    def add(self, stream: int, stamp: float, item: Any) -> tuple[Any, Any, float] | None:
        """Add ``item`` of ``stream`` (0 or 1); return ``(item0, item1, stamp of item0)`` when a pair forms."""
        own, other = self._queues[stream], self._queues[1 - stream]
        best = min(range(len(other)), key=lambda i: abs(other[i][0] - stamp), default=None)
        if best is None or abs(other[best][0] - stamp) > self.slop:
            if len(own) == own.maxlen:
                self.dropped += 1
            own.append((stamp, item))
            return None
        partner_stamp, partner = other[best]
        self.dropped += best + sum(1 for s, _ in own if s <= stamp)
        for _ in range(best + 1):
            other.popleft()
        kept = [(s, x) for s, x in own if s > stamp]
        own.clear()
        own.extend(kept)
        if stream == 0:
            return item, partner, stamp
        return partner, item, partner_stamp


def _lerp_angle(a: float, b: float, t: float) -> float:
    return a + t * wrap_angle(b - a)


class PoseBuffer:
    """Recent robot poses; :meth:`at` interpolates the pose at a stamp.

    Parameters
    ----------
    history : seconds of poses kept (behind the newest).
    """

    def __init__(self, history: float = 2.0):
        self.history = history
        self._stamps: list[float] = []
        self._poses: list[PlanarPose] = []
        self._order = stamps.StampOrder()

    @property
    def jumps(self) -> int:
        """Clock jumps seen."""
        return self._order.jumps

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp: float, pose: PlanarPose) -> bool:
        """Keep ``pose`` at ``stamp``; False (ignored) when older than the newest pose kept. A clock
        jump (a stamp more than :data:`~crowdnav_dsrnn.control.stamps.CLOCK_JUMP` older, see
        :mod:`crowdnav_dsrnn.control.stamps`) empties the buffer first, counted in ``jumps``."""
        verdict = self._order.check(stamp)
        if verdict == stamps.STALE:
            return False
        if verdict == stamps.JUMP:
            self._stamps.clear()
            self._poses.clear()
        if verdict == stamps.REPEAT and self._stamps:
            self._poses[-1] = pose
            return True
        self._stamps.append(stamp)
        self._poses.append(pose)
        cut = bisect.bisect_left(self._stamps, stamp - self.history)
        if cut:
            del self._stamps[:cut], self._poses[:cut]
        return True

    @property
    def newest(self) -> float | None:
        """Stamp (s) of the newest pose, None when empty."""
        return self._stamps[-1] if self._stamps else None

    def covers(self, stamp: float) -> bool:
        """A pose at or after ``stamp`` (s) on the same timeline has arrived: the newest is not
        older, and not so much newer that the pose stream is still on a timeline it jumped away
        from (then the next pose is awaited)."""
        newest = self.newest
        return newest is not None and 0.0 <= newest - stamp <= self._order.jump

    def at(self, stamp: float, tolerance: float) -> PlanarPose | None:
        """The pose at ``stamp``, interpolated between the poses around it (or the first / last
        pose outside the kept span); None when no pose lies within ``tolerance`` seconds of it."""
        if not self._stamps:
            return None
        j = bisect.bisect_right(self._stamps, stamp)
        if j == 0 or j == len(self._stamps):
            k = 0 if j == 0 else -1
            return self._poses[k] if abs(self._stamps[k] - stamp) <= tolerance else None
        s0, s1 = self._stamps[j - 1], self._stamps[j]
        if min(stamp - s0, s1 - stamp) > tolerance:
            return None
        p0, p1 = self._poses[j - 1], self._poses[j]
        t = (stamp - s0) / (s1 - s0)
        return PlanarPose(p0.x + t * (p1.x - p0.x), p0.y + t * (p1.y - p0.y), _lerp_angle(p0.yaw, p1.yaw, t))
