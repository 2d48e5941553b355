"""Tests of PPO training, checkpoints and the episode runner (tiny networks, 4 envs, a few seconds)."""

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from crowdnav_dsrnn.rl.checkpoint import CheckpointError, export_model, load_checkpoint, load_policy, save_checkpoint
from crowdnav_dsrnn.rl.networks import NetworkConfig, build_network
from crowdnav_dsrnn.rl.ppo import (
    CSV_COLUMNS,
    RolloutBuffer,
    Timer,
    TrainConfig,
    collect_rollout,
    compute_gae,
    load_train_config,
    main_train,
    make_env,
    sim_config_of,
    train,
)
from crowdnav_dsrnn.rl.rollout import TorchPolicyAdapter, run_episodes, summarize_episodes
from crowdnav_dsrnn.sim.config import load_sim_config

TINY = dict(edge_rnn_size=16, node_rnn_size=16, output_size=16, head_hidden_size=16, edge_input_embedding_size=16,
            edge_embedding_size=16, attention_size=8, robot_embedding_size=16)
CONFIG_DIR = Path(__file__).resolve().parent.parent / "config" / "train"


def tiny_config(tmp_path, updates, **kwargs):
    # One torch thread: the test machine's cores are shared, and two threads then busy-wait.
    base = dict(network=NetworkConfig(**TINY), num_envs=4, num_steps=8, total_steps=updates * 32,
                validate_every=0, checkpoint_every=1, torch_threads=1, run_dir=str(tmp_path))
    base.update(kwargs)
    return TrainConfig(**base)


def read_csv(run_dir):
    with open(Path(run_dir) / "progress.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_gae_hand_computed():
    # env 0: obs[2] starts a new episode (step 1 ended one); env 1: no episode end.
    rewards = torch.tensor([[1.0, 0.0], [2.0, 0.0], [3.0, 1.0]])
    values = torch.tensor([[0.5, 0.0], [1.0, 0.0], [1.5, 0.0]])
    dones = torch.tensor([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    adv, ret = compute_gae(rewards, values, dones, torch.tensor([2.0, 0.0]), torch.tensor([0.0, 0.0]),
                           gamma=0.9, gae_lambda=0.8)
    # env 0: d2 = 3 + 0.9*2 - 1.5 = 3.3; d1 = 2 - 1 = 1 (no bootstrap across the episode end);
    # d0 = 1 + 0.9*1 - 0.5 = 1.4, A0 = 1.4 + 0.72*1 = 2.12. env 1: 1, 0.72, 0.5184.
    expected = torch.tensor([[2.12, 0.5184], [1.0, 0.72], [3.3, 1.0]])
    torch.testing.assert_close(adv, expected)
    torch.testing.assert_close(ret, expected + values)
    adv_end, _ = compute_gae(rewards, values, dones, torch.tensor([2.0, 5.0]), torch.tensor([1.0, 1.0]), 0.9, 0.8)
    assert adv_end[2, 0] == pytest.approx(1.5) and adv_end[2, 1] == pytest.approx(1.0)


def test_timeout_is_bootstrapped_collision_is_not():
    torch.manual_seed(0)
    cfg = TrainConfig(network=NetworkConfig(**TINY), num_envs=4, num_steps=12, sim={"time_limit": 1.0})
    policy = build_network(cfg.network)
    with torch.no_grad():  # V == 100 everywhere makes a bootstrapped reward stand out
        policy.critic[-1].weight.zero_()
        policy.critic[-1].bias.fill_(100.0)
    vec = make_env(cfg, sim_config_of(cfg))
    obs = vec.sim.observation
    buf = RolloutBuffer.allocate(policy, obs, cfg.num_steps, torch.device("cpu"))
    hidden = policy.initial_hidden(4, obs["spatial_edges"].shape[1])
    _, next_done, _, finished = collect_rollout(policy, vec, buf, obs, torch.ones(4), hidden, 0.99, Timer())
    ended = torch.cat([buf.dones[1:], next_done[None]]) > 0
    r = buf.rewards
    assert torch.all((r[ended] > 90) | (r[ended] < -15))  # timeout + 0.99 * 100, or a collision's -20
    assert torch.all(r[~ended].abs() < 5)
    assert int((r > 90).sum()) == sum(o == 3 for o, _, _ in finished) > 0


def test_train_writes_csv_and_checkpoints(tmp_path):
    cfg = tiny_config(tmp_path / "run", updates=3, validate_every=3, val_episodes=4, val_num_envs=4)
    run_dir = train(cfg, progress=False)
    rows = read_csv(run_dir)
    assert tuple(rows[0].keys()) == CSV_COLUMNS
    assert [int(r["global_step"]) for r in rows] == [32, 64, 96]
    assert all(r["val_success_rate"] == "" for r in rows[:2])
    rates = [float(rows[2][f"val_{k}_rate"]) for k in ("success", "collision", "timeout")]
    assert sum(rates) == pytest.approx(1.0)
    for key in ("policy_loss", "value_loss", "approx_kl", "clip_frac", "explained_variance", "env_steps_per_s"):
        assert math.isfinite(float(rows[2][key]))
    assert (run_dir / "checkpoints" / "last.pt").is_file() and (run_dir / "checkpoints" / "best.pt").is_file()
    assert (run_dir / "tb").is_dir()
    assert load_train_config(run_dir / "config.yaml") == dataclasses.replace(cfg, run_dir=str(run_dir))
    assert load_checkpoint(run_dir / "checkpoints" / "last.pt")["update"] == 3


def test_resume_is_exact(tmp_path):
    full = train(tiny_config(tmp_path / "full", updates=4), progress=False)
    cfg = tiny_config(tmp_path / "part", updates=4)
    part = train(dataclasses.replace(cfg, total_steps=2 * 32), progress=False)
    # As if killed after logging update 3 but before its checkpoint: that row must be dropped.
    with open(part / "progress.csv", "a", newline="") as fh:
        csv.writer(fh).writerow([96, 3] + [""] * (len(CSV_COLUMNS) - 2))
    with pytest.raises(ValueError, match="lr"):
        train(dataclasses.replace(cfg, lr=1e-3), resume=part, progress=False)
    train(cfg, resume=part, progress=False)

    rows = read_csv(part)
    assert [int(r["global_step"]) for r in rows] == [32, 64, 96, 128]
    assert [int(r["update"]) for r in rows] == [1, 2, 3, 4]
    assert [r["value_loss"] for r in rows] == [r["value_loss"] for r in read_csv(full)]
    a = load_checkpoint(full / "checkpoints" / "last.pt")
    b = load_checkpoint(part / "checkpoints" / "last.pt")
    assert a["global_step"] == b["global_step"] == 128
    for key, value in a["model"].items():
        assert torch.equal(value, b["model"][key]), key
    assert a["state"]["episodes"] == b["state"]["episodes"]


def test_a_run_saved_before_newer_config_fields_existed_resumes(tmp_path):
    cfg = tiny_config(tmp_path / "old", updates=2)
    run = train(dataclasses.replace(cfg, total_steps=32), progress=False)
    last = run / "checkpoints" / "last.pt"
    saved = torch.load(last, weights_only=False)
    for newer in ("init_skip", "replay_scenes", "replay_num_envs"):  # fields added after runs were shipped
        del saved["config"][newer]
    torch.save(saved, last)
    train(cfg, resume=run, progress=False)
    assert [int(r["update"]) for r in read_csv(run)] == [1, 2]
    with pytest.raises(ValueError, match="replay_num_envs"):
        train(dataclasses.replace(cfg, total_steps=3 * 32, replay_scenes=("eth",), replay_num_envs=2),
              resume=run, progress=False)


def test_fresh_start_in_a_used_run_dir_starts_the_csv_over(tmp_path):
    """A run killed before its first checkpoint leaves rows but nothing to resume; starting it again
    in the same directory must not append its updates after the old ones."""
    run_dir = tmp_path / "again"
    run_dir.mkdir()
    header = ",".join(CSV_COLUMNS)
    (run_dir / "progress.csv").write_text(header + "\n" + ",".join(["32", "1"] + [""] * (len(CSV_COLUMNS) - 2)) + "\n")
    train(tiny_config(run_dir, updates=2), progress=False)
    assert [int(r["update"]) for r in read_csv(run_dir)] == [1, 2]


def test_main_train_cli_and_resume(tmp_path):
    run_dir = tmp_path / "cli"
    tiny = [f"--set=network.{k}={v}" for k, v in TINY.items()]
    common = ["--no-progress", "--set", "num_envs=4", "--set", "num_steps=8", "--set", "torch_threads=1"] + tiny
    assert main_train(["--config", str(CONFIG_DIR / "fov90.yaml"), "--total-steps", "32", "--run-dir", str(run_dir),
                       "--set", "validate_every=0"] + common) == 0
    assert main_train(["--resume", str(run_dir), "--total-steps", "64", "--no-progress"]) == 0
    assert [int(r["global_step"]) for r in read_csv(run_dir)] == [32, 64]
    policy, meta = load_policy(run_dir / "checkpoints" / "last.pt")
    assert meta["sim_config"].robot.fov_deg == 90.0 and meta["global_step"] == 64


def test_load_train_config_overrides_and_shipped_files(tmp_path):
    cfg = load_train_config(CONFIG_DIR / "fov360.yaml",
                            ["lr=1e-4", "network.kind=rnn_attn", "sim.robot.fov_deg=90", "anneal_lr=true"])
    assert cfg.lr == 1e-4 and cfg.network.kind == "rnn_attn" and cfg.anneal_lr is True
    assert sim_config_of(cfg).robot.fov_deg == 90.0
    assert load_train_config(None) == TrainConfig()
    with pytest.raises(ValueError, match="no_such_field"):
        load_train_config(None, ["no_such_field=1"])
    with pytest.raises(ValueError, match="not_a_sim_key"):
        load_train_config(None, ["sim.robot.not_a_sim_key=1"])
    with pytest.raises(ValueError, match="divisible"):
        load_train_config(None, ["num_envs=5"])
    names = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
    for env in ("fov360", "fov180", "fov90", "group10_20"):
        assert env in names and f"{env}_rnn_attn" in names
    # The Deep V-Learning baselines' configs (crowdnav train-dvl) are not PPO configs; each must load as one.
    from crowdnav_dsrnn.rl.dvl import load_dvl_config

    dvl = [n for n in names if n.split("_fov")[0].split("_group")[0] in ("cadrl", "om_sarl", "rgl")]
    for name in dvl:
        load_dvl_config(CONFIG_DIR / f"{name}.yaml")
    for name in sorted(set(names) - set(dvl)):
        cfg = load_train_config(CONFIG_DIR / f"{name}.yaml")
        assert cfg.network.kind == ("rnn_attn" if name.endswith("_rnn_attn") else "dsrnn")


def _saved_tiny(tmp_path, **net):
    torch.manual_seed(0)
    policy = build_network(NetworkConfig(**{**TINY, **net}))
    path = save_checkpoint(tmp_path / "ckpt.pt", policy, load_sim_config("fov180"), config={"seed": 1},
                           global_step=7, update=1, state={"optimizer": {"x": torch.zeros(1000)}})
    return policy, path


def test_load_policy_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        load_policy(tmp_path / "missing.pt")
    text = tmp_path / "notes.pt"
    text.write_text("not a checkpoint")
    with pytest.raises(CheckpointError, match="notes.pt"):
        load_policy(text)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(CheckpointError, match="other.pt.*not a crowdnav_dsrnn checkpoint"):
        load_policy(other)

    _, path = _saved_tiny(tmp_path)
    payload = torch.load(path, weights_only=True)
    payload["network_config"]["edge_rnn_size"] = 32
    wrong_size = tmp_path / "wrong_size.pt"
    torch.save(payload, wrong_size)
    with pytest.raises(CheckpointError, match=r"wrong_size.pt.*shape mismatches.*spatial_rnn"):
        load_policy(wrong_size)
    payload["network_config"].update(edge_rnn_size=16, kind="rnn_attn")
    wrong_kind = tmp_path / "wrong_kind.pt"
    torch.save(payload, wrong_kind)
    with pytest.raises(CheckpointError, match=r"wrong_kind.pt.*missing keys.*unexpected keys.*spatial_rnn"):
        load_policy(wrong_kind)


def test_export_then_load_gives_identical_outputs(tmp_path):
    policy, path = _saved_tiny(tmp_path)
    out = export_model(path, tmp_path / "model.pt")
    assert out.stat().st_size < path.stat().st_size
    assert "state" not in torch.load(out, weights_only=True)
    loaded, meta = load_policy(out)
    assert meta["kind"] == "model" and meta["sim_config"] == load_sim_config("fov180")
    assert meta["network_config"] == policy.cfg and meta["global_step"] == 7
    g = torch.Generator().manual_seed(3)
    obs = {"robot_node": torch.randn(3, 7, generator=g), "temporal_edges": torch.randn(3, 2, generator=g),
           "spatial_edges": torch.randn(3, 5, 2, generator=g), "spatial_mask": torch.ones(3, 5)}
    hidden = policy.initial_hidden(3, 5)
    with torch.no_grad():
        for a, b in zip(policy(obs, hidden, torch.zeros(3)), loaded(obs, hidden, torch.zeros(3))):
            if isinstance(a, dict):
                for k in a:
                    assert torch.equal(a[k], b[k])
            else:
                assert torch.equal(a, b)

    full = build_network(NetworkConfig())  # the paper's DS-RNN exports to about 4 MB
    big = save_checkpoint(tmp_path / "big.pt", full, load_sim_config("fov360"), kind="model")
    assert 3.5e6 < big.stat().st_size < 4.5e6


class GoToGoal:
    """Walk straight at the goal at full speed (a plain EpisodePolicy)."""

    def reset(self, num_envs):
        self.num_envs = num_envs

    def act(self, obs, done_mask):
        node = obs["robot_node"]
        return (node[:, 3:5] - node[:, 0:2]) * 10.0  # the env clips the norm to v_pref


def test_run_episodes_is_independent_of_batching():
    sim_config = load_sim_config("fov360")
    a = run_episodes(GoToGoal(), sim_config, range(6), num_envs=2)
    b = run_episodes(GoToGoal, sim_config, range(6), num_envs=6)  # a class works as a factory
    assert [e["seed"] for e in a] == list(range(6))
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        assert all(x[k] == y[k] or (math.isnan(x[k]) and math.isnan(y[k])) for k in x)
    for e in a:
        assert e["outcome"] in ("success", "collision", "timeout")
        assert e["path_length"] > 0 and 0.0 <= e["time_in_discomfort"] <= 1.0
        assert e["steps"] == round(e["time"] / sim_config.time_step)
        assert (e["outcome"] == "success") == (not math.isnan(e["nav_time"]))
        if e["outcome"] == "success":  # straight line at 1 m/s: time ~ path length
            assert e["nav_time"] == pytest.approx(e["path_length"], abs=0.3)
    s = summarize_episodes(a)
    assert s["success_rate"] + s["collision_rate"] + s["timeout_rate"] == pytest.approx(1.0)


def test_run_episodes_with_a_network():
    torch.manual_seed(0)
    policy = build_network(NetworkConfig(**TINY))
    sim_config = sim_config_of(TrainConfig(sim={"time_limit": 5.0}))
    episodes = run_episodes(policy, sim_config, [3, 1, 2], num_envs=2)
    assert [e["seed"] for e in episodes] == [3, 1, 2]
    again = run_episodes(TorchPolicyAdapter(policy), sim_config, [3, 1, 2], num_envs=3)
    assert [e["outcome"] for e in again] == [e["outcome"] for e in episodes]
    s = summarize_episodes(episodes)
    assert s["success_rate"] + s["collision_rate"] + s["timeout_rate"] == pytest.approx(1.0)
    assert np.isfinite([e["return"] for e in episodes]).all()


def test_sigterm_saves_the_last_completed_update(tmp_path):
    import subprocess
    import sys
    import time

    run_dir = tmp_path / "killed"
    # The command line (`crowdnav train`), so its exit code and message are checked too.
    args = [f"network.{k}={v}" for k, v in TINY.items()] + [
        "num_envs=4", "num_steps=8", f"total_steps={32 * 10_000}", "validate_every=0", "checkpoint_every=10000",
        "torch_threads=1"]
    script = ("import sys\nfrom crowdnav_dsrnn.rl.ppo import main_train\n"
              f"sys.exit(main_train({['--run-dir', str(run_dir), '--no-progress'] + [a for x in args for a in ('--set', x)]!r}))\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE, text=True)
    try:
        # Generous: on 2 loaded cores the child's imports and numba cache loads alone can take a while.
        deadline = time.monotonic() + 300
        # 3 CSV rows: update 3's row is written after update 2's state became the boundary to
        # save, so the saved update is >= 2 whenever the signal lands (after 2 rows it could be 1).
        while time.monotonic() < deadline and (not (run_dir / "progress.csv").is_file() or len(read_csv(run_dir)) < 3):
            time.sleep(0.2)
        assert len(read_csv(run_dir)) >= 3, "the training child did not complete 3 updates in time"
        proc.terminate()
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert f"crowdnav train --resume {run_dir}" in err and "Traceback" not in err
    saved_update = load_checkpoint(run_dir / "checkpoints" / "last.pt")["update"]
    assert saved_update >= 2
    cfg = tiny_config(run_dir, updates=saved_update + 1, checkpoint_every=10_000)
    train(cfg, resume=run_dir, progress=False)
    steps = [int(r["global_step"]) for r in read_csv(run_dir)]
    assert steps == [32 * (i + 1) for i in range(saved_update + 1)]


@pytest.mark.parametrize("kind", ["dsrnn", "rnn_attn"])
def test_a_velocity_network_warm_starts_from_one_without_and_computes_the_same(tmp_path, kind):
    """``human_velocity`` widens the first per-human layer; a warm start from a model without it
    gives the velocity zero weight, so the new network computes exactly what the old one did,
    whatever the velocities, and the velocity columns then get gradients of their own."""
    from crowdnav_dsrnn.rl.ppo import warm_start

    torch.manual_seed(0)
    old = build_network(NetworkConfig(kind=kind, **TINY))
    save_checkpoint(tmp_path / "old.pt", old, load_sim_config("fov360"), config={"network": dataclasses.asdict(old.cfg)})
    new = build_network(NetworkConfig(kind=kind, human_velocity=True, **TINY))
    assert "human_velocities" in new.obs_keys and "human_velocities" not in old.obs_keys
    copied = warm_start(new, tmp_path / "old.pt", skip=(), device=torch.device("cpu"))
    assert set(copied) == set(new.state_dict())
    g = torch.Generator().manual_seed(1)
    batch, humans = 3, 4
    obs = {"robot_node": torch.randn(batch, 7, generator=g), "temporal_edges": torch.randn(batch, 2, generator=g),
           "spatial_edges": torch.randn(batch, humans, 2, generator=g) * 3,
           "spatial_mask": torch.tensor([[1.0, 1, 0, 0], [1, 1, 1, 1], [0, 0, 0, 0]]),
           "human_velocities": torch.randn(batch, humans, 2, generator=g)}
    h_old, h_new = old.initial_hidden(batch, humans), new.initial_hidden(batch, humans)
    for _ in range(3):
        v_old, m_old, _, h_old = old(obs, h_old, torch.zeros(batch))
        v_new, m_new, _, h_new = new(obs, h_new, torch.zeros(batch))
        torch.testing.assert_close(v_new, v_old, rtol=0, atol=1e-6)
        torch.testing.assert_close(m_new, m_old, rtol=0, atol=1e-6)
        obs["human_velocities"] = torch.randn(batch, humans, 2, generator=g) * 2
    v_new.sum().backward()
    first = next(p for n, p in new.named_parameters() if n in ("encoder.spatial_embed.0.weight", "encoder.mlp1.0.weight"))
    assert first.grad[:, 2:4].abs().sum() > 0  # the velocity columns learn from here
    # The models table says which input a shipped model reads.
    from crowdnav_dsrnn.eval.shipping import read_shipped_model

    config = {"experiment": "fov360", "sim": {}, "lr": 1e-4, "num_envs": 4, "init_from": "old.pt"}
    for policy, name in ((old, "plain.pt"), (new, "velocity.pt")):
        save_checkpoint(tmp_path / name, policy, load_sim_config("fov360"),
                        config=dict(config, network=dataclasses.asdict(policy.cfg)))
        export_model(tmp_path / name, tmp_path / name)
    assert "network.human_velocity" in read_shipped_model(tmp_path / "velocity.pt").training
    assert "velocit" not in read_shipped_model(tmp_path / "plain.pt").training
    # A missing start names the field and where it looked, not the policy node's parameter.
    from crowdnav_dsrnn.paths import ModelNotFoundError
    with pytest.raises(ModelNotFoundError, match=r"init_from no_such_start.pt: no such checkpoint") as missing:
        warm_start(new, "no_such_start.pt", skip=(), device=torch.device("cpu"))
    assert "policy node" not in str(missing.value) and missing.value.tried
    # A network of another shape is still refused.
    with pytest.raises(ValueError, match="not the same network"):
        warm_start(build_network(NetworkConfig(kind=kind, human_velocity=True, **dict(TINY, node_rnn_size=8))),
                   tmp_path / "old.pt", skip=(), device=torch.device("cpu"))
