"""What holds for checkpoint files and must keep holding (issue 14): loading never unpickles code,
writing never leaves half a file, and a training run killed any number of times loses nothing.

The child processes are waited on for outcomes (a file that appears, a row written, an exit);
:data:`ros_helpers.HANG_BOUND_S`-like bounds only end a hang.
"""

from __future__ import annotations

import ast
import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from crowdnav_dsrnn.rl.checkpoint import FORMAT, VERSION, CheckpointError, atomic_torch_save, load_checkpoint
from crowdnav_dsrnn.rl.networks import NetworkConfig
from crowdnav_dsrnn.rl.ppo import TrainConfig, train

ROOT = Path(__file__).resolve().parent.parent
SOURCES = [p for package in ("crowdnav_dsrnn", "perception", "sim_bridge", "bench")
           for p in sorted((ROOT / package).rglob("*.py"))]
HANG_BOUND_S = 600.0
"""Wall seconds after which a wait on a child gives up: the outcome is not coming (not: it is slow)."""
TINY = dict(edge_rnn_size=16, node_rnn_size=16, output_size=16, head_hidden_size=16, edge_input_embedding_size=16,
            edge_embedding_size=16, attention_size=8, robot_embedding_size=16)


def _calls(attribute: str):
    """(path, call node, innermost enclosing function's name or None) of every
    ``torch.<attribute>(...)`` in the sources."""

    def visit(node, function):
        for child in ast.iter_child_nodes(node):
            if (isinstance(child, ast.Call) and isinstance(child.func, ast.Attribute) and child.func.attr == attribute
                    and isinstance(child.func.value, ast.Name) and child.func.value.id == "torch"):
                yield child, function
            inner = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else function
            yield from visit(child, inner)

    for path in SOURCES:
        for node, function in visit(ast.parse(path.read_text(encoding="utf-8"), str(path)), None):
            yield path, node, function


def test_every_torch_load_refuses_pickled_code():
    loads = {(path, node.lineno): node for path, node, _ in _calls("load")}
    assert loads, "no torch.load found: the check reads the wrong files"
    for (path, line), node in loads.items():
        flags = {k.arg: k.value for k in node.keywords}
        assert isinstance(flags.get("weights_only"), ast.Constant) and flags["weights_only"].value is True, \
            f"{path.relative_to(ROOT)}:{line}: torch.load without weights_only=True"


class _Payload:
    """Unpickling this runs ``os.mkdir(marker)``: what a malicious .pt file would do."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return os.mkdir, (self.marker,)


def test_a_model_file_with_pickled_code_is_refused_without_running_it(tmp_path, capsys):
    from crowdnav_dsrnn.cli import main
    from crowdnav_dsrnn.methods import load_method

    marker = tmp_path / "the_payload_ran"
    evil = tmp_path / "evil.pt"
    torch.save({"format": FORMAT, "version": VERSION, "kind": "model", "model": _Payload(marker)}, evil)
    torch.load(evil, weights_only=False)  # the file really runs its payload when unpickled
    assert marker.is_dir()
    marker.rmdir()

    with pytest.raises(CheckpointError, match="evil.pt"):
        load_checkpoint(evil)
    with pytest.raises(CheckpointError, match="evil.pt"):
        load_method(evil, "fov360")
    assert main(["evaluate", "--model", str(evil), "--episodes", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "evil.pt" in err and "Traceback" not in err
    assert not marker.exists()


def test_every_torch_save_is_the_atomic_one():
    """Checkpoints, exports and the top-k copies all go through ``atomic_torch_save``."""
    saves = [(path.relative_to(ROOT).as_posix(), function) for path, _, function in _calls("save")]
    assert saves == [("crowdnav_dsrnn/rl/checkpoint.py", "atomic_torch_save")]


def _run_child(script: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", script], cwd=cwd, capture_output=True, text=True,
                          timeout=HANG_BOUND_S)


def test_a_kill_in_the_middle_of_a_write_leaves_the_previous_file(tmp_path):
    """A child writes half of a checkpoint and is SIGKILLed before it finishes: the file keeps the
    previous checkpoint, whole; the next write replaces it."""
    path = tmp_path / "last.pt"
    atomic_torch_save({"format": FORMAT, "version": VERSION, "step": 1, "w": torch.arange(10_000.0)}, path)
    script = f"""
import io, os, signal, torch
from crowdnav_dsrnn.rl import checkpoint
real_save = torch.save
def dying_save(obj, f):
    buffer = io.BytesIO()
    real_save(obj, buffer)
    data = buffer.getvalue()
    with open(f, "wb") as fh:
        fh.write(data[: len(data) // 2])
    os.kill(os.getpid(), signal.SIGKILL)
torch.save = dying_save
checkpoint.atomic_torch_save({{"format": {FORMAT!r}, "version": {VERSION}, "step": 2,
                              "w": torch.arange(20_000.0)}}, {str(path)!r})
"""
    child = _run_child(script, tmp_path)
    assert child.returncode == -signal.SIGKILL, child.stderr
    assert path.with_name("last.pt.tmp").stat().st_size > 0  # the half-written file the kill left
    kept = load_checkpoint(path)
    assert kept["step"] == 1 and torch.equal(kept["w"], torch.arange(10_000.0))
    atomic_torch_save({"format": FORMAT, "version": VERSION, "step": 3}, path)
    assert load_checkpoint(path)["step"] == 3


def _config(run_dir: Path, updates: int) -> TrainConfig:
    return TrainConfig(network=NetworkConfig(**TINY), num_envs=4, num_steps=8, total_steps=updates * 32,
                       validate_every=0, checkpoint_every=1, torch_threads=1, run_dir=str(run_dir))


def _complete_rows(run_dir: Path) -> int:
    """Rows of progress.csv whose line is complete (a child may be writing the last one)."""
    path = run_dir / "progress.csv"
    return max(0, path.read_text(encoding="utf-8").count("\n") - 1) if path.is_file() else 0


def _saved_update(run_dir: Path) -> int:
    path = run_dir / "checkpoints" / "last.pt"
    return int(load_checkpoint(path)["update"]) if path.is_file() else 0


def test_a_sigkill_storm_during_training_loses_nothing(tmp_path):
    """``crowdnav train`` SIGKILLed again and again (after its first checkpoint, after a progress
    row past its checkpoint, after a later checkpoint, each a little later by a seeded delay),
    resumed each time with ``--resume``: the run ends exactly where one that was never killed
    ends, every update in progress.csv once."""
    run_dir = tmp_path / "stormed"
    sets = [f"network.{k}={v}" for k, v in TINY.items()] + [
        "num_envs=4", "num_steps=8", f"total_steps={32 * 10_000}", "validate_every=0", "checkpoint_every=1",
        "torch_threads=1"]
    fresh = ["--run-dir", str(run_dir), "--no-progress"] + [a for s in sets for a in ("--set", s)]
    resume = ["--resume", str(run_dir), "--no-progress"]
    rng = np.random.default_rng(14)
    # (what the child must have done before it is killed, given the saved update and the complete
    # progress rows when it started; a resumed child first drops the rows past its checkpoint)
    milestones = [
        ("its first checkpoint", lambda saved, rows: _saved_update(run_dir) >= 1),
        ("a progress row past its checkpoint", lambda saved, rows: _complete_rows(run_dir) > max(saved, rows)),
        ("a later checkpoint", lambda saved, rows: _saved_update(run_dir) > saved),
    ]
    saved = 0
    for k, (what, reached) in enumerate(milestones):
        argv = fresh if k == 0 else resume
        script = f"import sys\nfrom crowdnav_dsrnn.rl.ppo import main_train\nsys.exit(main_train({argv!r}))\n"
        log_path = tmp_path / f"child{k}.log"
        rows = _complete_rows(run_dir)
        with open(log_path, "w") as log:
            child = subprocess.Popen([sys.executable, "-c", script], stdout=log, stderr=log)
        try:
            start = time.monotonic()
            while not reached(saved, rows):
                assert child.poll() is None, f"child {k} ended before {what}: {log_path.read_text()}"
                assert time.monotonic() - start < HANG_BOUND_S, f"child {k}: {what} never came"
                time.sleep(0.02)
            time.sleep(float(rng.uniform(0.0, 0.2)))  # where the kill lands; the outcome must not depend on it
        finally:
            child.kill()
            child.wait()
        assert child.returncode == -signal.SIGKILL, log_path.read_text()
        now = _saved_update(run_dir)
        assert now >= saved, f"the kill after {what} lost saved update {saved}"
        saved = now

    final_updates = saved + 2
    train(_config(run_dir, final_updates), resume=run_dir, progress=False)
    reference = train(_config(tmp_path / "never_killed", final_updates), progress=False)

    def rows(directory):
        with open(directory / "progress.csv", newline="") as fh:
            return list(csv.DictReader(fh))

    stormed, calm = rows(run_dir), rows(reference)
    assert [int(r["update"]) for r in stormed] == list(range(1, final_updates + 1))
    for key in ("global_step", "episodes", "policy_loss", "value_loss", "approx_kl", "success_rate"):
        assert [r[key] for r in stormed] == [r[key] for r in calm], key
    a, b = load_checkpoint(run_dir / "checkpoints" / "last.pt"), load_checkpoint(reference / "checkpoints" / "last.pt")
    assert a["global_step"] == b["global_step"] == 32 * final_updates
    for key, value in b["model"].items():
        assert torch.equal(a["model"][key], value), key
    assert a["state"]["episodes"] == b["state"]["episodes"]
