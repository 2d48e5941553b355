"""Darknet network files: parse a ``.cfg``, check a ``.weights`` file against it, write synthetic ones.

OpenCV's Darknet importer reads as many floats as the cfg asks for and does not notice a short
file (the missing weights are left uninitialised), so :func:`check_weights` compares the file
size with the size the cfg implies. The weights file layout is

- header: int32 major, minor, revision, then the number of images seen, int64 when
  ``10 * major + minor >= 2`` and int32 before that;
- per ``[convolutional]`` layer, in cfg order, float32: biases (filters), then, when
  ``batch_normalize=1``, scales, rolling means and rolling variances (filters each), then the
  kernel (filters x channels / groups x size x size).

:func:`write_weights` writes such a file with random values (for tests and for timing networks
whose real weights are not at hand); :func:`yolov3_cfg` writes the cfg of the full YOLOv3
(Darknet-53 backbone, three YOLO heads), whose real weights file has 248,007,048 bytes.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field

import numpy as np

FLOAT_BYTES = 4
# Layers with no weights in the file; their output channel count is worked out in _channels().
_WEIGHTLESS = {"maxpool", "upsample", "route", "shortcut", "yolo", "dropout", "avgpool", "softmax", "region"}


@dataclass
class Section:
    """One ``[type]`` block of a cfg file, its options as strings."""

    type: str
    options: dict[str, str] = field(default_factory=dict)

    def int(self, key: str, default: int) -> int:
        return int(self.options.get(key, default))

    def ints(self, key: str) -> list[int]:
        return [int(v) for v in self.options[key].split(",") if v.strip()]


def parse_cfg(text: str) -> list[Section]:
    """The sections of a Darknet cfg (``#`` and ``;`` start comments).

    Raises
    ------
    ValueError
        When the text has no ``[net]`` section first, or an option line outside a section or
        without ``=``.
    """
    sections: list[Section] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].split(";", 1)[0].strip()
        if not line:
            continue
        if line.startswith("[") and line.endswith("]"):
            sections.append(Section(line[1:-1].strip().lower()))
        elif "=" in line and sections:
            key, value = line.split("=", 1)
            sections[-1].options[key.strip()] = value.strip()
        else:
            raise ValueError(f"line {number}: expected '[section]' or 'key=value', got {raw!r}")
    if not sections or sections[0].type not in ("net", "network"):
        raise ValueError("a Darknet cfg starts with a [net] section")
    return sections


def read_cfg(path: str | os.PathLike) -> list[Section]:
    """:func:`parse_cfg` of a file, naming the file in errors."""
    with open(path, encoding="utf-8") as f:
        text = f.read()
    try:
        return parse_cfg(text)
    except ValueError as exc:
        raise ValueError(f"{os.fspath(path)}: not a Darknet cfg: {exc}") from exc


def _resolve(index: int, current: int) -> int:
    return current + index if index < 0 else index


def conv_parameter_counts(sections: list[Section]) -> list[int]:
    """Float count in the weights file of each ``[convolutional]`` layer, in cfg order.

    Raises
    ------
    ValueError
        For a layer type that carries weights and is not supported (e.g. ``[connected]``), or a
        route / shortcut to a layer that does not exist.
    """
    net = sections[0]
    channels_in = net.int("channels", 3)
    out_channels: list[int] = []
    counts = []
    for i, section in enumerate(sections[1:]):
        kind = section.type
        previous = out_channels[-1] if out_channels else channels_in
        if kind == "convolutional":
            filters, size, groups = section.int("filters", 1), section.int("size", 1), section.int("groups", 1)
            batch_norm = section.int("batch_normalize", 0)
            counts.append(filters * (4 if batch_norm else 1) + filters * (previous // groups) * size * size)
            out_channels.append(filters)
        elif kind == "route":
            sources = [_resolve(j, i) for j in section.ints("layers")]
            if any(not 0 <= j < i for j in sources):
                raise ValueError(f"layer {i}: route to a missing layer {section.options['layers']}")
            out_channels.append(sum(out_channels[j] for j in sources))
        elif kind in _WEIGHTLESS:
            out_channels.append(previous)
        else:
            raise ValueError(f"layer {i}: unsupported layer type [{kind}]")
    return counts


def header_bytes(major: int, minor: int) -> int:
    """Size of a weights file header of version ``major.minor``."""
    return 12 + (8 if 10 * major + minor >= 2 else 4)


def expected_weights_bytes(sections: list[Section], major: int = 0, minor: int = 2) -> int:
    """Size (bytes) of the weights file of a cfg, for a header of version ``major.minor``."""
    return header_bytes(major, minor) + FLOAT_BYTES * sum(conv_parameter_counts(sections))


def check_weights(cfg_path: str | os.PathLike, weights_path: str | os.PathLike) -> None:
    """Raise unless ``weights_path`` has exactly the size that ``cfg_path`` implies.

    Raises
    ------
    FileNotFoundError
        When either file is missing.
    ValueError
        When the cfg is invalid, or the weights file is shorter or longer than the cfg implies
        (truncated download, weights of another network).
    """
    for path in (cfg_path, weights_path):
        if not os.path.isfile(path):
            raise FileNotFoundError(f"Darknet file not found: {os.fspath(path)}")
    sections = read_cfg(cfg_path)
    size = os.path.getsize(weights_path)
    if size < 16:
        raise ValueError(f"{os.fspath(weights_path)}: {size} bytes is too short for a Darknet weights file")
    with open(weights_path, "rb") as f:
        major, minor, _revision = struct.unpack("<3i", f.read(12))
    expected = expected_weights_bytes(sections, major, minor)
    if size != expected:
        problem = "truncated" if size < expected else "too long"
        raise ValueError(f"{os.fspath(weights_path)}: {size:,} bytes, but {os.fspath(cfg_path)} needs "
                         f"{expected:,} ({problem}: a partial download, or weights of another network)")


def write_weights(sections: list[Section], path: str | os.PathLike, rng: np.random.Generator | None = None,
                  conv_values: dict[int, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
    """Write a weights file (header version 0.2) for ``sections``.

    Parameters
    ----------
    sections : a parsed cfg.
    path : where to write.
    rng : random values for every layer not in ``conv_values``: He-scaled kernels, unit batch
        norm, zero biases, so that activations keep a sensible scale through a deep network.
    conv_values : ``{k: (kernel, biases)}`` exact values for the k-th convolutional layer (0-based),
        kernel (filters, channels, size, size), biases (filters,); that layer must not be batch
        normalised.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    conv_values = conv_values or {}
    convs = [s for s in sections[1:] if s.type == "convolutional"]
    counts = conv_parameter_counts(sections)
    with open(path, "wb") as f:
        f.write(struct.pack("<3iq", 0, 2, 0, 0))
        for k, (section, count) in enumerate(zip(convs, counts)):
            filters = section.int("filters", 1)
            batch_norm = section.int("batch_normalize", 0)
            n_kernel = count - filters * (4 if batch_norm else 1)
            if k in conv_values:
                if batch_norm:
                    raise ValueError(f"convolutional layer {k} is batch normalised: exact values unsupported")
                kernel, biases = conv_values[k]
                kernel = np.asarray(kernel, np.float32).reshape(-1)
                if kernel.size != n_kernel or np.size(biases) != filters:
                    raise ValueError(f"convolutional layer {k}: expected {n_kernel} kernel values and "
                                     f"{filters} biases, got {kernel.size} and {np.size(biases)}")
                f.write(np.asarray(biases, np.float32).tobytes())
                f.write(kernel.tobytes())
                continue
            f.write(np.zeros(filters, np.float32).tobytes())
            if batch_norm:
                f.write(np.ones(filters, np.float32).tobytes())   # scales
                f.write(np.zeros(filters, np.float32).tobytes())  # rolling mean
                f.write(np.ones(filters, np.float32).tobytes())   # rolling variance
            fan_in = n_kernel // filters
            f.write((rng.standard_normal(n_kernel, dtype=np.float32) * np.float32(np.sqrt(2.0 / fan_in))).tobytes())


def _conv(filters: int, size: int, stride: int = 1, batch_norm: bool = True, activation: str = "leaky") -> str:
    bn = "batch_normalize=1\n" if batch_norm else ""
    return (f"[convolutional]\n{bn}filters={filters}\nsize={size}\nstride={stride}\npad=1\n"
            f"activation={activation}\n\n")


def _yolo(mask: tuple[int, int, int], classes: int) -> str:
    anchors = "10,13, 16,30, 33,23, 30,61, 62,45, 59,119, 116,90, 156,198, 373,326"
    return (f"[yolo]\nmask={','.join(map(str, mask))}\nanchors={anchors}\nclasses={classes}\nnum=9\n"
            "jitter=.3\nignore_thresh=.7\ntruth_thresh=1\nrandom=1\n\n")


def yolov3_cfg(classes: int = 80, size: int = 416) -> str:
    """The cfg of the full YOLOv3 (Redmon & Farhadi 2018): Darknet-53, three YOLO heads.

    With 80 classes its weights file has 248,007,048 bytes (62,001,757 floats).
    """
    out = [f"[net]\nbatch=1\nsubdivisions=1\nwidth={size}\nheight={size}\nchannels=3\n\n", _conv(32, 3)]
    # Darknet-53: a stride-2 convolution, then residual blocks (1x1 halving, 3x3 restoring, shortcut).
    for filters, blocks in ((64, 1), (128, 2), (256, 8), (512, 8), (1024, 4)):
        out.append(_conv(filters, 3, stride=2))
        for _ in range(blocks):
            out += [_conv(filters // 2, 1), _conv(filters, 3), "[shortcut]\nfrom=-3\nactivation=linear\n\n"]
    head_outputs = 3 * (classes + 5)
    # Three heads at strides 32, 16, 8; the second and third upsample and join the backbone
    # outputs of layers 61 and 36 (the ends of the 512- and 256-channel stages).
    for filters, mask, skip in ((512, (6, 7, 8), None), (256, (3, 4, 5), 61), (128, (0, 1, 2), 36)):
        if skip is not None:
            out += ["[route]\nlayers=-4\n\n", _conv(filters, 1), "[upsample]\nstride=2\n\n",
                    f"[route]\nlayers=-1, {skip}\n\n"]
        for _ in range(3):
            out += [_conv(filters, 1), _conv(2 * filters, 3)]
        out += [_conv(head_outputs, 1, batch_norm=False, activation="linear"), _yolo(mask, classes)]
    return "".join(out)
