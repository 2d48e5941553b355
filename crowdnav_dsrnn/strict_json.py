"""Strict JSON for results and messages: NaN and inf become null, numpy scalars plain numbers."""

from __future__ import annotations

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


def write_json(path, data: Any, indent: int = 1) -> Path:
    """Write ``data`` as strict JSON (:func:`json_safe`) to ``path``, making its folder, through a
    temporary file renamed into place; returns the path."""
    from crowdnav_dsrnn.outputs import atomic_write_text

    return atomic_write_text(path, json.dumps(json_safe(data), indent=indent) + "\n")
