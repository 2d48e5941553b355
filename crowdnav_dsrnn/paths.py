"""Where the package finds its data files (experiment configs, shipped models).

An editable install (``pip install -e .``, the Makefile's set-up) reads ``config/`` and
``models/`` from the source tree; a ``colcon build`` or a plain install reads them from
``<prefix>/share/crowdnav_dsrnn/``. ``AMENT_PREFIX_PATH`` is used when set but never required.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE_NAME = "crowdnav_dsrnn"
EXPERIMENTS = ("fov90", "fov180", "fov360", "group10", "group15", "group20")


def _candidate_share_dirs() -> list[Path]:
    dirs = [Path(__file__).resolve().parent.parent]  # source tree (editable install)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share" / PACKAGE_NAME)
    dirs.append(Path(sys.prefix) / "share" / PACKAGE_NAME)
    return dirs


def data_dir(name: str) -> Path:
    """The first existing ``config`` or ``models`` directory among the candidate locations."""
    for base in _candidate_share_dirs():
        candidate = base / name
        if candidate.is_dir():
            return candidate
    searched = ", ".join(str(b / name) for b in _candidate_share_dirs())
    raise FileNotFoundError(f"cannot find the {name!r} directory of {PACKAGE_NAME}; searched: {searched}")


def config_dir() -> Path:
    """The ``config/`` directory."""
    return data_dir("config")


def models_dir() -> Path:
    """The ``models/`` directory of shipped checkpoints."""
    return data_dir("models")


def experiment_config_path(name_or_path: str | os.PathLike) -> Path:
    """Resolve an experiment name (``fov360``) or a YAML path to an existing file."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise FileNotFoundError(f"experiment config not found: {path}")
        return path
    candidate = config_dir() / "experiments" / f"{name_or_path}.yaml"
    if not candidate.is_file():
        known = sorted(p.stem for p in (config_dir() / "experiments").glob("*.yaml"))
        raise FileNotFoundError(f"unknown experiment {str(name_or_path)!r}; known: {known}")
    return candidate


def experiment_stem(name_or_path: str | os.PathLike) -> str:
    """The name an experiment goes by: ``fov360_robot_v1.5`` for that name and for
    ``config/experiments/fov360_robot_v1.5.yaml`` alike (only a .yaml or .yml suffix is dropped,
    since a name may hold dots)."""
    path = Path(name_or_path)
    return path.stem if path.suffix in (".yaml", ".yml") else path.name


DEFAULT_MODEL = "dsrnn_fov360_anneal.pt"
"""The shipped model the policy node and ``crowdnav graph`` run by default."""


class ModelNotFoundError(FileNotFoundError):
    """A model (checkpoint) name that names no file; ``tried`` holds every path looked at."""

    def __init__(self, message: str, tried: tuple[Path, ...] = ()) -> None:
        super().__init__(message)
        self.tried = tuple(tried)


def resolve_model(model: str | os.PathLike) -> Path:
    """The checkpoint file named by ``model``: as given if it exists, else under models/.

    Raises
    ------
    ModelNotFoundError
        Naming every place looked at and how to get a model.
    """
    path = Path(model).expanduser()
    tried = [path.resolve()]
    if path.is_file():
        return path
    if not path.is_absolute():
        try:
            candidate = models_dir() / path
        except FileNotFoundError:
            candidate = None
        if candidate is not None:
            if candidate.is_file():
                return candidate
            tried.append(candidate)
    raise ModelNotFoundError(
        f"model file not found: {' or '.join(str(p) for p in tried)}. Train a model (`crowdnav train`) "
        f"and export it to models/{DEFAULT_MODEL}, or set the policy node's `model` parameter to a "
        f"checkpoint path or to a baseline name.",
        tuple(tried),
    )
