"""Strict JSON for results and messages: NaN and inf become null, numpy scalars plain numbers.

A path ending in ``.gz`` is gzip-compressed JSON (large measurement records: a fifth of the size
in the repository), written reproducibly (no time stamp in the gzip header) and read back by
:func:`read_json`."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path
from typing import Any

import numpy as np


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None, recursively (dict, list, tuple)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return json_safe(value.item())
    return value


def write_json(path, data: Any, indent: int | None = 1) -> Path:
    """Write ``data`` as strict JSON (:func:`json_safe`) to ``path`` (gzip-compressed if it ends in
    ``.gz``), making its folder, through a temporary file renamed into place; returns the path."""
    from crowdnav_dsrnn.outputs import atomic_write_bytes, atomic_write_text

    text = json.dumps(json_safe(data), indent=indent) + "\n"
    if str(path).endswith(".gz"):
        return atomic_write_bytes(path, gzip.compress(text.encode("utf-8"), mtime=0))
    return atomic_write_text(path, text)


def read_json(path) -> Any:
    """The JSON in ``path`` (gzip-compressed if it starts with gzip's magic bytes).

    Raises
    ------
    OSError, ValueError
        Unreadable, not gzip where it claims to be, or not JSON (``json.JSONDecodeError`` and
        ``UnicodeDecodeError`` are ValueErrors).
    """
    raw = Path(path).read_bytes()
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise ValueError(f"{path}: a broken gzip file ({exc})") from None
    return json.loads(raw.decode("utf-8"))
