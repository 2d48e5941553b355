"""No command writes over what it reads: output paths are checked before anything runs.

Every flag that names a file a command writes (``--out``, ``--record``, ``--results``, ``--readme``)
goes through :func:`check_output` first: an output that is one of the command's inputs, or an
existing file of another kind than the command writes (a checkpoint, a YAML file, a bag, an
evaluation where the command writes something else), is refused with one line. The files
themselves are written to a temporary file beside the target and renamed into place
(:func:`atomic_write_bytes`, :func:`atomic_write_text`), so an interrupted write leaves the old
file whole.
"""

from __future__ import annotations

import gzip
import json
import os
import tempfile
from pathlib import Path
from typing import Iterable

MCAP_MAGIC = b"\x89MCAP0\r\n"
ZIP_MAGIC = b"PK\x03\x04"

KINDS = ("summary", "failures", "bag", "checkpoint", "yaml", "lidar_results", "lidar_classifier", "json", "markdown",
         "png", "gif", "directory")
"""What :func:`file_kind` tells apart."""


def file_kind(path: Path) -> str:
    """What the existing file ``path`` holds (one of :data:`KINDS`, or ``other``)."""
    if path.is_dir():
        return "directory"
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError:
        return "other"
    if head.startswith(MCAP_MAGIC):
        return "bag"
    if head.startswith(ZIP_MAGIC) or path.suffix == ".pt":
        return "checkpoint"
    if path.suffix in (".yaml", ".yml"):
        return "yaml"
    if path.suffix == ".md":
        return "markdown"
    if head.startswith(b"\x89PNG") or path.suffix == ".png":
        return "png"
    if head.startswith(b"GIF8") or path.suffix == ".gif":
        return "gif"
    try:
        raw = path.read_bytes()
        # A .json.gz of strict_json.write_json: read through the compression (strict_json imports
        # this module for its atomic writes, so its read_json is not imported here).
        data = json.loads(gzip.decompress(raw) if raw[:2] == b"\x1f\x8b" else raw)
    except (OSError, EOFError, ValueError):
        return "other"
    if isinstance(data, dict):
        if "records" in data and "episodes" in data:
            return "summary"
        if "cases" in data and "counts" in data and "source" in data:
            return "failures"
        if "by_range" in data and "profile" in data:
            return "lidar_results"
        if data.get("kind") == "lidar_people_classifier":
            return "lidar_classifier"
    return "json"


def check_output(out: str | os.PathLike | None, *, kind: str, inputs: Iterable[str | os.PathLike] = (),
                 flag: str = "--out") -> Path | None:
    """``out`` as a Path, once it is safe to write a ``kind`` file there (None passes through).

    Raises
    ------
    SystemExit
        One line: ``out`` is one of ``inputs``, or an existing file of another kind.
    """
    if out is None:
        return None
    path = Path(out)
    target = path.resolve()
    for source in inputs:
        if source is not None and Path(source).resolve() == target:
            raise SystemExit(f"error: {flag} {path} is also an input of this command; write to another file")
    if path.exists():
        found = file_kind(path)
        if found != kind:
            raise SystemExit(f"error: {flag} {path} exists and holds a {found.replace('_', ' ')}, not the "
                             f"{kind.replace('_', ' ')} this command writes; remove it or write elsewhere")
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder, renamed into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    return atomic_write_bytes(path, text.encode("utf-8"))
