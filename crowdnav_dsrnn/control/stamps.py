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

With ``confirm`` > 1 a jump needs confirmation: a stamp more than ``jump`` seconds behind the
newest *or ahead of it* is an ``OUTLIER`` (dropped) until ``confirm`` messages in a row agree on
the new timeline (each newer than the one before, by at most ``jump``); then the stream restarts
from the last of them (``JUMP``). A message back on the old timeline forgets the candidate. So one
message stamped 0, or 1e6 s in the future, amid a valid stream is dropped, and a real restart
costs ``confirm - 1`` messages.
"""

from __future__ import annotations

CLOCK_JUMP = 1.0
"""Seconds a stamp may lie behind its stream's newest before it counts as a clock jump (and not
as a reordered message); longer than any reorder of a healthy transport, shorter than a restart."""

NEW, REPEAT, STALE, JUMP, OUTLIER = "new", "repeat", "stale", "jump", "outlier"


class StampOrder:
    """The newest stamp of one stream, and the verdict on each next one (see the module docstring).

    Parameters
    ----------
    jump : seconds behind the newest stamp beyond which a stamp is a clock jump.
    confirm : messages in a row that must agree on a jump before it is taken (1: at once).

    Attributes
    ----------
    newest : the newest stamp taken (s), None before the first or after :meth:`reset`.
    jumps : clock jumps seen.
    """

    def __init__(self, jump: float = CLOCK_JUMP, confirm: int = 1):
        if not jump > 0.0:
            raise ValueError(f"jump must be positive, got {jump}")
        if confirm < 1:
            raise ValueError(f"confirm must be at least 1, got {confirm}")
        self.jump = jump
        self.confirm = int(confirm)
        self.newest: float | None = None
        self.jumps = 0
        self.outliers = 0
        """Messages dropped as unconfirmed jumps (``confirm`` > 1)."""
        self._candidate: float | None = None
        self._agreeing = 0

    def check(self, stamp: float) -> str:
        """The verdict on ``stamp`` (s), taken as the newest unless it is stale:

        ``NEW`` (newer than the newest), ``REPEAT`` (equal to it), ``STALE`` (older by at most
        ``jump``: a reorder, to drop) or ``JUMP`` (older by more: the stream restarts from it).
        """
        newest = self.newest
        if newest is not None and self.confirm > 1:
            if stamp < newest - self.jump or stamp > newest + self.jump:
                candidate = self._candidate
                if candidate is not None and candidate < stamp <= candidate + self.jump:
                    self._agreeing += 1
                else:
                    self._agreeing = 1
                self._candidate = stamp
                if self._agreeing < self.confirm:
                    self.outliers += 1
                    return OUTLIER
                self._candidate, self._agreeing = None, 0
                self.newest = stamp
                self.jumps += 1
                return JUMP
            self._candidate, self._agreeing = None, 0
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
        self._candidate, self._agreeing = None, 0
