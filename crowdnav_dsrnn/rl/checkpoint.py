"""Checkpoint files of the DS-RNN / RNN+Attn policies and of the value networks of CADRL, OM-SARL
and RGL (:mod:`crowdnav_dsrnn.rl.value_networks`, told apart by "network_config"'s kind):
training checkpoints and exported models.

Every file is a ``torch.save`` dict with plain-python and tensor values only, so it loads with
``torch.load(weights_only=True)`` (no arbitrary unpickling):

=================  ===========================================================================
key                value
=================  ===========================================================================
"format"           ``FORMAT`` ("crowdnav_dsrnn.policy"), tells our files from other .pt files
"version"          ``VERSION`` of the layout
"kind"             "training" (``save_checkpoint``) or "model" (``export_model``)
"model"            the network's ``state_dict``
"network_config"   :class:`~crowdnav_dsrnn.rl.networks.NetworkConfig` as a dict
"sim_config"       :class:`~crowdnav_dsrnn.sim.config.SimConfig` of the training run as a dict
                   (experiment settings, kinematics, time step: what the policy was trained for;
                   its ``fidelity.heading`` is the model's observation convention, which it keeps
                   on every experiment, :func:`crowdnav_dsrnn.methods.with_model_convention`; files
                   written before the switch existed load with the default, our rule)
"config"           the full training config dict (``TrainConfig``), or None
"global_step"      env steps trained; "update": PPO updates done
"state"            training only: optimizer, RNG states, counters, env state (see ``ppo.py``)
=================  ===========================================================================

A DS-RNN export (weights + configs) is about 4 MB; a training checkpoint adds the Adam moments
(about twice the weights) and the state needed to resume.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import torch

from crowdnav_dsrnn.rl.networks import NetworkConfig, Policy, build_network
from crowdnav_dsrnn.rl.value_networks import VALUE_KINDS, ValueNetworkConfig, build_value_network
from crowdnav_dsrnn.config import config_differences, from_dict, to_dict
from crowdnav_dsrnn.sim.config import SimConfig

FORMAT = "crowdnav_dsrnn.policy"
VERSION = 1


class CheckpointError(ValueError):
    """A file is not one of our checkpoints, or its weights do not fit its network config."""


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save`` to ``path`` via a temporary file and ``os.replace``.

    A reader (or a run killed mid-write) sees either the old file or the new one, never half.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)
    return path


def checkpoint_payload(
    policy: Policy,
    sim_config: SimConfig,
    *,
    config: dict[str, Any] | None = None,
    global_step: int = 0,
    update: int = 0,
    state: dict[str, Any] | None = None,
    kind: str = "training",
) -> dict[str, Any]:
    """The dict a checkpoint file holds (weights copied to the CPU, so later training steps do
    not change it). Arguments as :func:`save_checkpoint`."""
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "kind": kind,
        "model": {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()},
        "network_config": to_dict(policy.cfg),
        "sim_config": to_dict(sim_config),
        "config": config,
        "global_step": int(global_step),
        "update": int(update),
    }
    if state is not None:
        payload["state"] = state
    return payload


def save_checkpoint(
    path: str | os.PathLike,
    policy: Policy,
    sim_config: SimConfig,
    *,
    config: dict[str, Any] | None = None,
    global_step: int = 0,
    update: int = 0,
    state: dict[str, Any] | None = None,
    kind: str = "training",
) -> Path:
    """Write a checkpoint atomically.

    Parameters
    ----------
    path : output file (parent directories are created).
    policy : the network; its ``state_dict`` and ``cfg`` are stored.
    sim_config : the simulator config the policy is trained on.
    config : the full training config as a plain dict (stored for reproduction and resume).
    global_step, update : progress counters.
    state : anything else needed to resume (optimizer state, RNG states, env state); tensors and
        plain python values only, so the file stays loadable with ``weights_only=True``.
    kind : "training" or "model".
    """
    payload = checkpoint_payload(policy, sim_config, config=config, global_step=global_step, update=update,
                                 state=state, kind=kind)
    return atomic_torch_save(payload, path)


def load_checkpoint(path: str | os.PathLike, device: torch.device | str = "cpu") -> dict[str, Any]:
    """Read one of our checkpoint files as a dict (tensors mapped to ``device``).

    Raises
    ------
    FileNotFoundError
        When ``path`` does not exist.
    CheckpointError
        When the file is not a checkpoint written by this module.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # torch raises several unrelated types for foreign files
        raise CheckpointError(f"{path} is not a crowdnav_dsrnn checkpoint (torch.load failed: {exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        what = f"keys {sorted(payload)[:8]}" if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(
            f"{path} is not a crowdnav_dsrnn checkpoint (expected a dict with format={FORMAT!r}, got {what})"
        )
    if payload.get("version") != VERSION:
        raise CheckpointError(
            f"{path}: checkpoint version {payload.get('version')} is not supported (expected {VERSION})"
        )
    return payload


def _check_fits(path: Path, policy: Policy, weights: dict[str, torch.Tensor]) -> None:
    """Raise a CheckpointError listing every way ``weights`` differ from ``policy``'s parameters."""
    expected = policy.state_dict()
    missing = sorted(set(expected) - set(weights))
    unexpected = sorted(set(weights) - set(expected))
    shapes = [
        f"{k}: checkpoint {tuple(weights[k].shape)} vs network {tuple(v.shape)}"
        for k, v in expected.items()
        if k in weights and tuple(weights[k].shape) != tuple(v.shape)
    ]
    if not (missing or unexpected or shapes):
        return
    problems = []
    if missing:
        problems.append(f"missing keys {missing}")
    if unexpected:
        problems.append(f"unexpected keys {unexpected}")
    if shapes:
        problems.append("shape mismatches: " + "; ".join(shapes))
    raise CheckpointError(
        f"{path}: the stored weights do not fit its network config "
        f"(kind={policy.cfg.kind!r}): " + "; ".join(problems)
    )


def training_scenes(meta: dict[str, Any] | None) -> tuple[str, ...]:
    """The recorded scenes a model was trained among (its training config's ``replay_scenes``;
    empty for a baseline, a model trained on simulated crowds only, or one without a config)."""
    return tuple(((meta or {}).get("config") or {}).get("replay_scenes") or ())


def load_policy(path: str | os.PathLike, device: torch.device | str = "cpu") -> tuple[Policy, dict[str, Any]]:
    """Rebuild the network from the config stored in ``path`` and load its weights.

    Works for training checkpoints (``last.pt``, ``best.pt``) and exported models alike.

    Returns
    -------
    policy : the network on ``device`` in eval mode (a DS-RNN / RNN+Attn :class:`Policy`, or a
        :class:`~crowdnav_dsrnn.rl.value_networks.ValueNetwork` for kinds cadrl, sarl, om_sarl, rgl).
    meta : dict with "path", "kind", "network_config" (NetworkConfig or ValueNetworkConfig), "sim_config" (SimConfig),
        "config" (training config dict or None), "global_step", "update".

    Raises
    ------
    FileNotFoundError, CheckpointError
        Missing file, a file that is not a checkpoint, or weights that do not fit the stored
        network config (missing / unexpected keys, shape mismatches); the message names the file.
    """
    path = Path(path)
    payload = load_checkpoint(path, device)
    try:
        # The Deep V-Learning baselines (CADRL, OM-SARL, RGL) store a value network.
        value_net = isinstance(payload["network_config"], dict) and payload["network_config"].get("kind") in VALUE_KINDS
        config_cls, build = (ValueNetworkConfig, build_value_network) if value_net else (NetworkConfig, build_network)
        net_cfg = from_dict(config_cls, payload["network_config"])
        sim_cfg = from_dict(SimConfig, payload["sim_config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: invalid stored config: {exc}") from exc
    missing = [k for k in ("model", "kind", "global_step") if k not in payload]
    if missing or not isinstance(payload["model"], dict):
        raise CheckpointError(f"{path}: no {', '.join(missing) or 'model'} entry (a crowdnav_dsrnn checkpoint "
                              "holds the weights under 'model')")
    policy = build(net_cfg).to(device)
    _check_fits(path, policy, payload["model"])
    policy.load_state_dict(payload["model"])
    policy.eval()
    meta = {
        "path": path,
        "kind": payload["kind"],
        "network_config": net_cfg,
        "sim_config": sim_cfg,
        "config": payload.get("config"),
        "global_step": payload.get("global_step", 0),
        "update": payload.get("update", 0),
    }
    return policy, meta


def export_model(checkpoint_path: str | os.PathLike, out_path: str | os.PathLike) -> Path:
    """Write a small inference file (weights + network, sim and training configs; no optimizer
    or resume state) from a training checkpoint. The result loads with :func:`load_policy`."""
    policy, meta = load_policy(checkpoint_path)
    return save_checkpoint(
        out_path, policy, meta["sim_config"], config=meta["config"],
        global_step=meta["global_step"], update=meta["update"], kind="model",
    )


# -- the kept top checkpoints of a run ---------------------------------------------------------
TOP_INDEX = "index.json"
"""The list of kept top checkpoints in ``checkpoints/top/`` (see :func:`keep_top`)."""


def top_rank(entry: dict[str, Any]) -> tuple[float, float, int]:
    """Sort key of a validated checkpoint, best first: higher success, then lower collision,
    then the earlier step."""
    return (-float(entry["success_rate"]), float(entry["collision_rate"]), int(entry["global_step"]))


def read_top_index(top_dir: Path) -> list[dict[str, Any]]:
    """The kept top checkpoints of a run, best first (empty if the run keeps none)."""
    path = Path(top_dir) / TOP_INDEX
    if not path.is_file():
        return []
    return sorted(json.loads(path.read_text(encoding="utf-8")), key=top_rank)


def _write_top_index(top_dir: Path, entries: list[dict[str, Any]]) -> None:
    tmp = top_dir / (TOP_INDEX + ".tmp")
    tmp.write_text(json.dumps(sorted(entries, key=top_rank), indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, top_dir / TOP_INDEX)


def keep_top(top_dir: Path, payload: dict[str, Any], val: dict[str, float], k: int) -> bool:
    """Add one validated checkpoint to ``top_dir`` if it ranks among the ``k`` best; drop the one
    that falls out. Files hold the weights only (kind "model", no optimizer). Returns whether it
    was kept."""
    if k <= 0:
        return False
    top_dir.mkdir(parents=True, exist_ok=True)
    entries = read_top_index(top_dir)
    step = int(payload["global_step"])
    entry = {"global_step": step, "update": int(payload["update"]), "file": f"step_{step:09d}.pt",
             **{key: float(val[key]) for key in ("success_rate", "collision_rate", "timeout_rate")},
             "nav_time": None if math.isnan(val["nav_time"]) else float(val["nav_time"])}
    ranked = sorted(entries + [entry], key=top_rank)
    kept, dropped = ranked[:k], ranked[k:]
    if entry not in kept:
        return False
    model = {key: value for key, value in payload.items() if key != "state"}
    atomic_torch_save({**model, "kind": "model"}, top_dir / entry["file"])
    _write_top_index(top_dir, kept)
    for old in dropped:
        (top_dir / old["file"]).unlink(missing_ok=True)
    return True


def trim_top(top_dir: Path, global_step: int) -> None:
    """On resume: forget top checkpoints written after the resumed step (a later run of those
    updates replaces them)."""
    entries = read_top_index(top_dir)
    stale = [e for e in entries if int(e["global_step"]) > global_step]
    if stale:
        _write_top_index(top_dir, [e for e in entries if e not in stale])
        for e in stale:
            (top_dir / e["file"]).unlink(missing_ok=True)


# -- a training run's checkpoints: resume check, the files written after an update ------------


def check_resume_config(given: dict[str, Any], stored: dict[str, Any], mutable: tuple[str, ...],
                        path: Path) -> None:
    """Refuse to resume checkpoint ``path`` with a config that differs from the one it was
    trained with, except in the top-level fields ``mutable``.

    Parameters
    ----------
    given, stored : the config to resume with and the checkpoint's, as :func:`to_dict` writes them.
    mutable : the fields a resume may change (a longer run, other logging, another device).
    path : the checkpoint, for the message.

    Raises
    ------
    ValueError
        Listing every differing dotted key with both values.
    """
    diffs = [f"{key}: checkpoint {was!r} vs given {now!r}"
             for key, was, now in config_differences(stored, given, ignore=mutable)]
    if diffs:
        raise ValueError(f"cannot resume {path}: the config differs from the checkpoint's in "
                         + "; ".join(diffs) + f" (only {', '.join(mutable)} may change)")


def save_update_checkpoints(checkpoints: Path, payload: dict[str, Any], *, last: bool, best: bool,
                            val: dict[str, float] | None, keep_top_k: int) -> None:
    """Write one update's training payload to the files of a run's ``checkpoints/`` it belongs in.

    ``best.pt`` if validation improved (``best``), ``top/`` if validated (``val``, see
    :func:`keep_top`), then ``last.pt`` if due (``last``). ``last.pt`` goes last: a run killed
    in between resumes from the previous ``last.pt`` and :func:`trim_top` forgets the newer
    top entries, which the resumed run writes again.
    """
    if best:
        atomic_torch_save(payload, checkpoints / "best.pt")
    if val is not None:
        keep_top(checkpoints / "top", payload, val, keep_top_k)
    if last:
        atomic_torch_save(payload, checkpoints / "last.pt")


__all__ = [
    "FORMAT", "VERSION", "CheckpointError", "atomic_torch_save", "checkpoint_payload", "save_checkpoint",
    "load_checkpoint", "load_policy", "export_model", "TOP_INDEX", "top_rank", "read_top_index", "keep_top",
    "trim_top", "check_resume_config", "save_update_checkpoints", "training_scenes",
]
