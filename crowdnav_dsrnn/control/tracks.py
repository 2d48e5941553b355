"""Track ids of tracked humans -> the fixed human slots of the policy's observation.

DS-RNN keeps one spatial-edge hidden state per human *slot* (``hidden["spatial"]`` (B, N, 256)),
so a human must stay in the same slot for as long as it is tracked. :class:`TrackSlots` gives
each track id a slot and keeps it:

- a track id keeps its slot while it appears in the humans messages;
- an id missing from a message is *lost*: it keeps its slot (and the policy remembers it,
  extrapolated at its last velocity) until ``timeout`` seconds after it was last seen;
- an explicitly ended id (a DELETE marker) frees its slot at once;
- with more tracks than slots, the nearest to the robot are kept (lost tracks count at their
  last position); an evicted track that comes back starts afresh in whichever slot is free;
- new ids fill the lowest free slots in message order, so a simulator that publishes its humans
  in slot order with id = slot index reproduces its own slot layout exactly.

Freed slots are reported (:meth:`TrackSlots.pop_freed`) so the caller can zero their hidden
state and memory before a new human uses them. Velocities are estimated per track from
successive positions (:func:`finite_difference_velocity`): humans are measured by position only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FREE = -1


def fits_float32(values: np.ndarray) -> bool:
    """Every value is finite also in float32, the policy's dtype (1e39 m is finite in float64 only)."""
    return bool(np.all(np.abs(values) <= np.finfo(np.float32).max))


@dataclass
class HumanDetections:
    """One humans message: the humans tracked at one instant (navigation frame)."""

    stamp: float
    """Measurement time (s)."""
    ids: np.ndarray
    """(K,) int64 track ids, unique within a message."""
    positions: np.ndarray
    """(K, 2) positions (m)."""
    radii: np.ndarray
    """(K,) body radii (m)."""
    ended: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    """(E,) ids whose tracks ended (their slots are freed at once)."""

    def __post_init__(self) -> None:
        self.ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1, 2)
        self.radii = np.asarray(self.radii, dtype=np.float64).reshape(-1)
        self.ended = np.asarray(self.ended, dtype=np.int64).reshape(-1)
        k = len(self.ids)
        if self.positions.shape[0] != k or self.radii.shape[0] != k:
            raise ValueError(f"got {k} ids, {self.positions.shape[0]} positions and {self.radii.shape[0]} radii")
        if len(np.unique(self.ids)) != k:
            raise ValueError(f"duplicate track ids in one message: {self.ids.tolist()}")
        if not (np.isfinite(self.stamp) and np.all(np.isfinite(self.positions)) and np.all(np.isfinite(self.radii))):
            raise ValueError("humans message contains NaN or inf")
        if not (fits_float32(self.positions) and fits_float32(self.radii)):
            raise ValueError("humans message is beyond the float32 range of the policy")
        if np.any(self.radii <= 0.0):
            raise ValueError(f"human radii must be positive, got {self.radii.tolist()}")


def nearest(detections: HumanDetections, k: int, robot_position) -> HumanDetections:
    """The ``k`` humans of ``detections`` nearest to ``robot_position`` (2,) (None: the origin),
    in message order; ``detections`` itself when it has no more. O(K) (``np.argpartition``), so
    that a flood of humans costs the rest of the pipeline no more than ``k`` do."""
    if len(detections.ids) <= k:
        return detections
    robot = np.zeros(2) if robot_position is None else np.asarray(robot_position, dtype=np.float64)
    distance = np.hypot(*(detections.positions - robot).T)
    keep = np.sort(np.argpartition(distance, k - 1)[:k])
    return HumanDetections(detections.stamp, detections.ids[keep], detections.positions[keep],
                           detections.radii[keep], detections.ended)


def finite_difference_velocity(previous: np.ndarray, current: np.ndarray, dt: float,
                               fallback: np.ndarray) -> np.ndarray:
    """(current - previous) / dt, or ``fallback`` when dt <= 0 (a repeated or reordered stamp)."""
    if dt <= 0.0:
        return fallback
    return (current - previous) / dt


class TrackSlots:
    """Slot assignment for up to ``num_slots`` tracked humans (see the module docstring).

    Parameters
    ----------
    num_slots : N, the policy's number of human slots.
    timeout : seconds a lost track keeps its slot after it was last seen.

    Attributes (per slot, shapes (N,) or (N, 2))
    ----------------------------------------------
    track_id : id in the slot, or -1 when free.
    position, velocity, radius : last measured state of the slot's human.
    last_seen : stamp (s) of its last measurement.
    detected : measured in the latest humans message.
    """

    def __init__(self, num_slots: int, timeout: float):
        if num_slots < 1:
            raise ValueError(f"num_slots must be >= 1, got {num_slots}")
        self.num_slots = int(num_slots)
        self.timeout = float(timeout)
        n = self.num_slots
        self.track_id = np.full(n, FREE, np.int64)
        self.position = np.zeros((n, 2))
        self.velocity = np.zeros((n, 2))
        self.radius = np.zeros(n)
        self.last_seen = np.zeros(n)
        self.detected = np.zeros(n, bool)
        self._slot_by_id: dict[int, int] = {}
        self._freed: set[int] = set()

    @property
    def occupied(self) -> np.ndarray:
        """(N,) bool, the slot holds a track (detected or lost)."""
        return self.track_id != FREE

    def slot_of(self, track_id: int) -> int | None:
        """The slot of ``track_id``, or None."""
        return self._slot_by_id.get(int(track_id))

    def reset(self) -> None:
        """Forget every track (all slots become free)."""
        for slot in np.flatnonzero(self.occupied):
            self._free(int(slot))

    def pop_freed(self) -> list[int]:
        """Slots freed since the last call (sorted); their hidden state and memory are stale."""
        freed = sorted(self._freed)
        self._freed.clear()
        return freed

    def _free(self, slot: int) -> None:
        del self._slot_by_id[int(self.track_id[slot])]
        self.track_id[slot] = FREE
        self.position[slot] = 0.0
        self.velocity[slot] = 0.0
        self.radius[slot] = 0.0
        self.detected[slot] = False
        self._freed.add(slot)

    def expire(self, now: float) -> None:
        """Free the slots of tracks not seen for more than ``timeout`` seconds before ``now``."""
        stale = self.occupied & (now - self.last_seen > self.timeout)
        for slot in np.flatnonzero(stale):
            self._free(int(slot))

    def update(self, detections: HumanDetections, robot_position) -> None:
        """Take one humans message; ``robot_position`` (2,) ranks tracks when slots run out."""
        for track in detections.ended:
            slot = self.slot_of(int(track))
            if slot is not None:
                self._free(slot)
        self.expire(detections.stamp)
        self.detected[:] = False

        robot = np.zeros(2) if robot_position is None else np.asarray(robot_position, dtype=np.float64)
        row_of_slot = {}
        new_rows = []
        for row, track in enumerate(detections.ids):
            slot = self.slot_of(int(track))
            if slot is None:
                new_rows.append(row)
            else:
                row_of_slot[slot] = row

        # Candidates: every held slot (at its measured or last position) and every new id.
        held = np.flatnonzero(self.occupied)
        candidates = [("slot", int(s)) for s in held] + [("new", r) for r in new_rows]
        if len(candidates) > self.num_slots:
            def distance(candidate):
                kind, index = candidate
                if kind == "slot":
                    row = row_of_slot.get(index)
                    p = detections.positions[row] if row is not None else self.position[index]
                else:
                    p = detections.positions[index]
                return float(np.hypot(*(p - robot)))

            # Stable sort: ties keep held slots first, then message order.
            kept = set(sorted(candidates, key=distance)[: self.num_slots])
            for kind, index in candidates:
                if (kind, index) not in kept and kind == "slot":
                    self._free(index)
                    row_of_slot.pop(index, None)
            new_rows = [r for r in new_rows if ("new", r) in kept]

        stamp = detections.stamp
        for slot, row in row_of_slot.items():
            p = detections.positions[row]
            self.velocity[slot] = finite_difference_velocity(self.position[slot], p, stamp - self.last_seen[slot],
                                                             self.velocity[slot])
            self._measure(slot, detections, row)
        free = list(np.flatnonzero(~self.occupied))
        for row, slot in zip(new_rows, free):
            self.track_id[slot] = detections.ids[row]
            self._slot_by_id[int(detections.ids[row])] = int(slot)
            self.velocity[slot] = 0.0
            self._measure(int(slot), detections, row)

    def _measure(self, slot: int, detections: HumanDetections, row: int) -> None:
        self.position[slot] = detections.positions[row]
        self.radius[slot] = detections.radii[row]
        self.last_seen[slot] = detections.stamp
        self.detected[slot] = True
