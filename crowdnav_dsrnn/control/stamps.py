"""The order of one stream of stamped messages: newer stamps pass, reorders drop, clock jumps restart.

A stream's stamps should only grow. Two things break that:

- a reordered message, delivered after a newer one: it is stale and dropped;
- a clock jump: the source's clock stepped back (a bag restarted, a simulator reset, a clock
  correction), or one message came stamped far in the future so that the valid stream after it
  looks old. Dropping everything older than the newest stamp would then drop the valid stream
  for good. So a stamp more than ``jump`` seconds older than the newest is taken for a jump: the
  stream starts afresh from it, and the caller resets whatever it derived from the old timeline.

A forward jump needs nothing: the stream goes on from the newer stamp, and a single
future-stamped message becomes a backward jump at the next valid one.
"""

from __future__ import annotations

CLOCK_JUMP = 1.0
"""Seconds a stamp may lie behind its stream's newest before it counts as a clock jump (and not
as a reordered message); longer than any reorder of a healthy transport, shorter than a restart."""

NEW, REPEAT, STALE, JUMP = "new", "repeat", "stale", "jump"


class StampOrder:
    """The newest stamp of one stream, and the verdict on each next one (see the module docstring).

    Parameters
    ----------
    jump : seconds behind the newest stamp beyond which a stamp is a clock jump.

    Attributes
    ----------
    newest : the newest stamp taken (s), None before the first or after :meth:`reset`.
    jumps : clock jumps seen.
    """

    def __init__(self, jump: float = CLOCK_JUMP):
        if not jump > 0.0:
            raise ValueError(f"jump must be positive, got {jump}")
        self.jump = jump
        self.newest: float | None = None
        self.jumps = 0

    def check(self, stamp: float) -> str:
        """The verdict on ``stamp`` (s), taken as the newest unless it is stale:

        ``NEW`` (newer than the newest), ``REPEAT`` (equal to it), ``STALE`` (older by at most
        ``jump``: a reorder, to drop) or ``JUMP`` (older by more: the stream restarts from it).
        """
        newest = self.newest
        if newest is None or stamp > newest:
            self.newest = stamp
            return NEW
        if stamp == newest:
            return REPEAT
        if newest - stamp <= self.jump:
            return STALE
        self.newest = stamp
        self.jumps += 1
        return JUMP

    def reset(self) -> None:
        """Forget the newest stamp: the next one is taken whatever it is."""
        self.newest = None
