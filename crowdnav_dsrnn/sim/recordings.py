"""Recorded pedestrians: the ETH/UCY 4-column files as tracks, each with a human slot.

**Format.** Any text file with the 4 columns ``frame  ped_id  x  y`` (ids may be written as
floats). ``frame_step`` seconds pass per annotation step; the frame-id difference of one step is
the most common difference between consecutive rows of one pedestrian (10 in the community files,
6 in ``eth_original.txt``) unless ``frame_id_step`` says otherwise; positions are multiplied by
``scale`` (metres per file unit). A pedestrian whose rows skip more than one step leaves and
enters again (two tracks). A recording whose mean walking speed exceeds 2 m/s triggers a warning:
``eth.txt`` read at the benchmark's 0.4 s per 10 frames runs 10/6 too fast (2.29 m/s, the ETH
timing note of the data README); ``eth_original.txt`` at 0.4 s per 6 frames, or ``eth.txt`` at
0.667 s, gives 1.38 m/s.

**Slots.** A human is a row in arrays: each track owns one human slot for its lifetime, and a
slot takes its next occupant only after staying empty for at least one simulator step (so the
observation's memory of the last occupant is dropped, :func:`assign_slots`).

**Where the data is.** Scene names resolve in ``ReplayConfig.data_dir``, else in the directory
of the environment variable ``CROWDNAV_ETHUCY_DIR``, else in ``data/ethucy/`` of the source tree
(shipped there, with their sources and terms). The files are read from there, never installed
with the package nor downloaded;
a missing file is a one-line ``FileNotFoundError``. Cite Pellegrini et al., ICCV 2009 (eth,
hotel) and Lerner et al., Eurographics 2007 (univ, zara1, zara2) for results on these scenes.

=========  ====================  ===========  =========  ===========
scene      file                  frame step   recording  human slots
=========  ====================  ===========  =========  ===========
``eth``    ``eth_original.txt``  0.4 s / 6    773 s      27
``hotel``  ``hotel.txt``         0.4 s / 10   722 s      18
``univ``   ``univ.txt``          0.4 s / 10   216 s      52
``zara1``  ``zara1.txt``         0.4 s / 10   360 s      20
``zara2``  ``zara2.txt``         0.4 s / 10   420 s      20
=========  ====================  ===========  =========  ===========

(Human slots at dt = 0.25 s: the most people present at once, as in the data README; keeping a
slot empty for one step between two occupants costs none here.)
"""

from __future__ import annotations

import functools
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DATA_DIR_ENV = "CROWDNAV_ETHUCY_DIR"
"""Environment variable that overrides where scene names are looked up."""
DEFAULT_DATA_DIR = Path(__file__).resolve().parents[2] / "data" / "ethucy"
"""Scene files are looked up here by default: ``data/ethucy/`` of the source tree, where the five
scenes ship with their citations and terms of use (``data/ethucy/README.md``)."""
SCENES = {"eth": "eth_original.txt", "hotel": "hotel.txt", "univ": "univ.txt", "zara1": "zara1.txt",
          "zara2": "zara2.txt"}
"""Scene name -> file in the data directory (all at 0.4 s per annotation step; eth from the
original annotation, see the data README's ETH timing note)."""
FAST_MEAN_SPEED = 2.0
"""m/s; a recording whose mean speed is above this probably has the wrong frame step."""
_EPS = 1e-6


@dataclass(frozen=True)
class ReplayConfig:
    """Where a replayed crowd comes from and how the robot's test cases are drawn in it."""

    source: str = ""
    """A scene name (eth, hotel, univ, zara1, zara2) or the path of a 4-column file."""
    data_dir: str = ""
    """Directory of the scene files; empty = $CROWDNAV_ETHUCY_DIR, else data/ethucy/ of the
    source tree."""
    frame_step: float = 0.4
    """Seconds per annotation step (0.4 in every ETH/UCY file; 0.667 for eth.txt, see the data
    README's ETH timing note)."""
    frame_id_step: float = 0.0
    """Frame-id difference of one annotation step; 0 = the most common difference between
    consecutive rows of one pedestrian."""
    scale: float = 1.0
    """Metres per unit of the file's x and y."""
    crossing_length: float = 10.0
    """Distance (m) from the robot's start to its goal."""
    crossing_jitter_deg: float = 20.0
    """The robot's path crosses the main flow at 90 degrees plus a uniform angle in +-this."""
    crossing_offset: float = 1.0
    """The path's midpoint lies within +-this (m) of the window's centre, along the flow."""
    start_clear_time: float = 1.0
    """Nobody comes within the clearance of the robot's start during these first seconds."""
    goal_linger_time: float = 2.0
    """No human slot is within the clearance of the robot's goal for longer than this (s) of the
    window in all."""
    max_tries: int = 100
    """Draws per case before the last one is kept."""
    extend_tracks: float = 0.0
    """Seconds (our option; 0 = the annotated tracks only, which every committed result uses): each
    person also walks this long before their first annotated sample and after their last, straight
    on at the velocity of their first (last) annotation step, so that people walk into the arena
    instead of appearing where their annotation starts (the edge of the recorded area, or where
    tracking began late), sometimes right beside the robot. See :func:`extend_tracks`."""

    def __post_init__(self) -> None:
        for name in ("frame_step", "scale", "crossing_length", "max_tries"):
            if not getattr(self, name) > 0:
                raise ValueError(f"replay.{name} must be > 0, got {getattr(self, name)}")
        for name in ("frame_id_step", "crossing_jitter_deg", "crossing_offset", "start_clear_time",
                     "goal_linger_time", "extend_tracks"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"replay.{name} must be >= 0, got {getattr(self, name)}")

    @property
    def name(self) -> str:
        """The scene's name, or the file's stem."""
        return self.source if self.source in SCENES else Path(self.source).stem


def resolve_source(config: ReplayConfig) -> Path:
    """The file ``config.source`` names.

    Raises
    ------
    FileNotFoundError
        One line naming the path and how to point at the data.
    """
    if not config.source:
        raise FileNotFoundError("replay.source is empty: give a scene name "
                                f"({', '.join(SCENES)}) or a 4-column file")
    if config.source not in SCENES:
        path = Path(config.source)
        if not path.is_file():
            raise FileNotFoundError(f"no recording at {path} (give a 4-column file frame, id, x, y, or a "
                                    f"scene name: {', '.join(SCENES)})")
        return path
    base = Path(config.data_dir or os.environ.get(DATA_DIR_ENV) or DEFAULT_DATA_DIR)
    path = base / SCENES[config.source]
    if not path.is_file():
        raise FileNotFoundError(f"ETH/UCY scene {config.source!r} not found at {path.resolve()}; set "
                                f"{DATA_DIR_ENV} or replay.data_dir to the directory of the data files")
    return path


@dataclass(frozen=True)
class Recording:
    """The tracks of a recording, each a run of samples one annotation step apart.

    Samples of track p are rows ``offsets[p]:offsets[p + 1]``, in time order.
    """

    name: str
    """The scene or file name."""
    time: np.ndarray
    """(M,) s since the recording's first annotated frame."""
    position: np.ndarray
    """(M, 2) m, in the recording's own frame."""
    offsets: np.ndarray
    """(P + 1,) int, first row of each track."""
    ped_id: np.ndarray
    """(P,) the pedestrian id of each track in the file."""
    slot: np.ndarray
    """(P,) int, the human slot of each track."""
    num_slots: int
    """Slots the tracks need."""

    @property
    def start(self) -> np.ndarray:
        """(P,) s, each track's first sample."""
        return self.time[self.offsets[:-1]]

    @property
    def end(self) -> np.ndarray:
        """(P,) s, each track's last sample."""
        return self.time[self.offsets[1:] - 1]

    def sample_speeds(self) -> np.ndarray:
        """Speed (m/s) between each pair of consecutive samples of one track."""
        same = np.ones(len(self.time) - 1, bool) if len(self.time) > 1 else np.zeros(0, bool)
        same[self.offsets[1:-1] - 1] = False
        step = np.diff(self.time)[same]
        return np.linalg.norm(np.diff(self.position, axis=0)[same], axis=1) / step

    def mean_speed(self) -> float:
        """Mean speed (m/s) over consecutive samples of one track (NaN without any)."""
        speeds = self.sample_speeds()
        return float(np.mean(speeds)) if len(speeds) else math.nan


def _data_line(path: Path, row: int) -> int:
    """The 1-based line number of data row ``row`` (blank and ``#`` lines are not rows)."""
    seen = -1
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, text in enumerate(f, start=1):
            stripped = text.split("#", 1)[0].strip()
            if stripped:
                seen += 1
                if seen == row:
                    return number
    return row + 1


def read_recording(path: str | os.PathLike, frame_step: float = 0.4, frame_id_step: float = 0.0,
                   scale: float = 1.0, slot_gap: float = 0.25, name: str | None = None,
                   extend: float = 0.0) -> Recording:
    """Read a 4-column file (frame, ped_id, x, y) into tracks and give each track a human slot.

    Parameters
    ----------
    path : the text file (whitespace-separated; ids may be floats).
    frame_step : seconds per annotation step.
    frame_id_step : frame-id difference of one step; 0 = the most common difference between
        consecutive rows of one pedestrian.
    scale : metres per file unit.
    slot_gap : a slot takes its next occupant only more than this many seconds (the simulator's
        dt) after the last one left, so each occupant change leaves the slot empty for a step.
    name : the recording's name (default: the file's stem).
    extend : seconds each track is extended at both ends (:func:`extend_tracks`; the mean-speed
        check looks at the annotated samples only).

    Raises
    ------
    ValueError
        A file that is not 4 numeric columns.
    """
    path = Path(path)
    try:
        rows = np.loadtxt(path, ndmin=2)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a 4-column numeric file (frame, id, x, y): {exc}") from None
    if rows.shape[1] != 4 or len(rows) == 0:
        raise ValueError(f"{path}: expected rows of 4 columns (frame, id, x, y), got shape {rows.shape}")
    bad = ~np.isfinite(rows).all(axis=1)
    if bad.any():
        # The file's line of the first bad row (np.loadtxt skips blank and comment lines).
        line = _data_line(path, int(np.flatnonzero(bad)[0]))
        raise ValueError(f"{path}, line {line}: a non-finite number (NaN or inf); {int(bad.sum())} such rows in all")
    rows = rows[np.lexsort((rows[:, 0], rows[:, 1]))]  # by pedestrian, then frame
    frame, ped = rows[:, 0], rows[:, 1]
    same_ped = ped[1:] == ped[:-1]
    if frame_id_step <= 0:
        diffs = np.diff(frame)[same_ped]
        diffs = diffs[diffs > 0]
        if len(diffs) == 0:
            raise ValueError(f"{path}: no pedestrian has two frames; give frame_id_step")
        values, counts = np.unique(np.round(diffs, 6), return_counts=True)
        frame_id_step = float(values[np.argmax(counts)])
    time = (frame - frame.min()) / frame_id_step * frame_step
    # A new track where the pedestrian changes or skips more than one step.
    new_track = np.ones(len(rows), bool)
    new_track[1:] = ~same_ped | (np.diff(frame) > 1.5 * frame_id_step)
    offsets = np.append(np.flatnonzero(new_track), len(rows))
    recording = _with_slots(name or path.stem, time, rows[:, 2:4] * scale, offsets, ped[offsets[:-1]], slot_gap)
    speed = recording.mean_speed()
    if speed > FAST_MEAN_SPEED:
        warnings.warn(f"{path.name}: mean walking speed {speed:.2f} m/s at {frame_step} s per {frame_id_step:g} "
                      "frames; is the frame step right? (eth.txt needs 0.667 s per step, see the ETH timing "
                      "note of the data README)", stacklevel=2)
    return extend_tracks(recording, extend, frame_step, slot_gap) if extend > 0 else recording


def _with_slots(name: str, time: np.ndarray, position: np.ndarray, offsets: np.ndarray, ped_id: np.ndarray,
                slot_gap: float) -> Recording:
    slot, num_slots = assign_slots(time[offsets[:-1]], time[offsets[1:] - 1], slot_gap)
    return Recording(name, time, position, offsets, ped_id, slot, num_slots)


def extend_tracks(recording: Recording, seconds: float, frame_step: float, slot_gap: float = 0.25) -> Recording:
    """``recording`` with each track extended by up to ``floor(seconds / frame_step)`` samples one
    annotation step apart before its first sample and after its last, straight on at the velocity
    of its first (last) step: the person walks into and out of the recorded area instead of
    appearing and vanishing there. A one-sample track (no velocity) is not extended. Extensions
    stay within the recording's first and last annotated time, and where a pedestrian skipped
    frames (two tracks) the tail of the first and the lead of the second stop short of the gap's
    midpoint, so nobody is in two places at once. Slots are assigned anew (``slot_gap`` as in
    :func:`read_recording`).
    """
    steps = int(math.floor(seconds / frame_step + 1e-9))
    num_tracks = len(recording.offsets) - 1
    if steps == 0 or num_tracks == 0:
        return recording
    time, position, ped = recording.time, recording.position, recording.ped_id
    first, last = recording.offsets[:-1], recording.offsets[1:] - 1
    t_min, t_max = float(time.min()), float(time.max())
    k = np.arange(1, steps + 1)
    times, positions, offsets = [], [], [0]
    for p in range(num_tracks):
        t, x = time[first[p]:last[p] + 1], position[first[p]:last[p] + 1]
        pieces_t, pieces_x = [t], [x]
        if len(t) > 1:
            low, high = t_min, t_max
            if p > 0 and ped[p - 1] == ped[p]:
                low = 0.5 * (time[last[p - 1]] + t[0]) + _EPS
            if p + 1 < num_tracks and ped[p + 1] == ped[p]:
                high = 0.5 * (t[-1] + time[first[p + 1]]) - _EPS
            lead = k[::-1][t[0] - k[::-1] * frame_step >= low - _EPS]
            pieces_t.insert(0, t[0] - lead * frame_step)
            pieces_x.insert(0, x[0] - (lead * frame_step)[:, None] * ((x[1] - x[0]) / (t[1] - t[0])))
            tail = k[t[-1] + k * frame_step <= high + _EPS]
            pieces_t.append(t[-1] + tail * frame_step)
            pieces_x.append(x[-1] + (tail * frame_step)[:, None] * ((x[-1] - x[-2]) / (t[-1] - t[-2])))
        times.append(np.concatenate(pieces_t))
        positions.append(np.concatenate(pieces_x))
        offsets.append(offsets[-1] + len(times[-1]))
    return _with_slots(recording.name, np.concatenate(times), np.concatenate(positions),
                       np.asarray(offsets, np.int64), ped, slot_gap)


def assign_slots(start: np.ndarray, end: np.ndarray, gap: float) -> tuple[np.ndarray, int]:
    """Give each interval [start, end] a slot; a slot is reused only more than ``gap`` after its
    last interval ended.

    Greedy in order of start time, lowest free slot first: optimal for intervals, so the number
    of slots is the most intervals (each extended by ``gap``) that overlap at one time.

    Parameters
    ----------
    start, end : (P,) s. gap : s.

    Returns
    -------
    (P,) int slot of each interval, and the number of slots.
    """
    slot = np.zeros(len(start), np.int64)
    free_after: list[float] = []  # per slot: the end of its last interval
    for p in np.lexsort((end, start)):
        for k, busy_until in enumerate(free_after):
            if start[p] > busy_until + gap + _EPS:
                break
        else:
            k = len(free_after)
            free_after.append(0.0)
        free_after[k] = float(end[p])
        slot[p] = k
    return slot, len(free_after)


@functools.lru_cache(maxsize=16)
def _cached_recording(path: str, mtime: float, frame_step: float, frame_id_step: float, scale: float,
                      slot_gap: float, name: str, extend: float) -> Recording:
    return read_recording(path, frame_step, frame_id_step, scale, slot_gap, name, extend)


def load_recording(config: ReplayConfig, dt: float) -> Recording:
    """The recording ``config`` names, read once per file and setting (cached), with slots for
    simulator step ``dt`` (s)."""
    path = resolve_source(config)
    return _cached_recording(str(path.resolve()), path.stat().st_mtime, config.frame_step, config.frame_id_step,
                             config.scale, float(dt), config.name, config.extend_tracks)


__all__ = ["ReplayConfig", "Recording", "SCENES", "DATA_DIR_ENV", "resolve_source", "read_recording",
           "assign_slots", "extend_tracks", "load_recording"]
