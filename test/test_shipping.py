"""Shipping a run (crowdnav export) and the report's models table, training figure and findings."""

import json
import math

import pytest
import yaml

from crowdnav_dsrnn.cli import main
from crowdnav_dsrnn.eval import report
from crowdnav_dsrnn.eval.curves import read_progress
from crowdnav_dsrnn.eval.shipping import export_run, validation_at
from crowdnav_dsrnn.rl.checkpoint import load_policy
from crowdnav_dsrnn.rl.networks import NetworkConfig
from crowdnav_dsrnn.rl.ppo import TrainConfig, train

SMALL = dict(edge_rnn_size=8, node_rnn_size=8, output_size=8, head_hidden_size=8, edge_input_embedding_size=8,
             edge_embedding_size=8, attention_size=4, robot_embedding_size=8)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 3-update run that validates after every update, so best.pt and validation rows exist."""
    out = tmp_path_factory.mktemp("run")
    cfg = TrainConfig(experiment="fov90", network=NetworkConfig(**SMALL), num_envs=2, num_steps=8, total_steps=48,
                      validate_every=1, val_episodes=2, val_num_envs=2, checkpoint_every=1, torch_threads=1,
                      run_dir=str(out))
    train(cfg, progress=False)
    return out


def test_export_writes_model_config_curve_and_picks_the_best_validation(run_dir, tmp_path):
    w = export_run(run_dir, tmp_path / "dsrnn_fov90.pt")
    for name in ("dsrnn_fov90.pt", "dsrnn_fov90_config.yaml", "dsrnn_fov90_progress.csv", "dsrnn_fov90_curve.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    policy, meta = load_policy(tmp_path / "dsrnn_fov90.pt")
    best_policy, best_meta = load_policy(run_dir / "checkpoints" / "best.pt")
    assert meta["global_step"] == best_meta["global_step"] == w["global_step"]
    for a, b in zip(policy.state_dict().values(), best_policy.state_dict().values()):
        assert (a == b).all()
    # The picked step is the first one with the highest validation success (ties keep the earlier).
    cols = read_progress(tmp_path / "dsrnn_fov90_progress.csv")
    val = [(s, v) for s, v in zip(cols["global_step"], cols["val_success_rate"]) if not math.isnan(v)]
    assert len(val) == 3
    best = max(v for _, v in val)
    assert w["global_step"] == next(int(s) for s, v in val if v == best)
    assert w["validation"]["success_rate"] == best
    cfg = yaml.safe_load((tmp_path / "dsrnn_fov90_config.yaml").read_text())
    assert cfg["experiment"] == "fov90" and cfg["network"]["edge_rnn_size"] == 8


def test_export_last_and_clear_errors(run_dir, tmp_path):
    w = export_run(run_dir, tmp_path / "m.pt", checkpoint="last")
    assert w["global_step"] == 48
    with pytest.raises(ValueError, match=r"\.pt"):
        export_run(run_dir, tmp_path / "m.onnx")
    with pytest.raises(FileNotFoundError, match="best.pt"):
        export_run(tmp_path / "no_run", tmp_path / "x.pt")
    assert main(["export", str(tmp_path / "no_run"), "--out", str(tmp_path / "x.pt")]) == 2
    assert validation_at(tmp_path / "m_progress.csv", 47) == {}


def test_models_table_and_training_figure_come_from_the_files(run_dir, tmp_path):
    models = tmp_path / "models"
    export_run(run_dir, models / "dsrnn_fov90.pt")
    results = {("dsrnn", "fov90"): {"success_rate": 0.9, "collision_rate": 0.08, "timeout_rate": 0.02,
                                    "nav_time_s": 12.0}}
    shipped = report.shipped_models(models)
    assert [m["file"] for m in shipped] == ["dsrnn_fov90.pt"]
    m = shipped[0]
    assert m["kind"] == "dsrnn" and m["train_experiment"] == "fov90" and m["experiments"] == ["fov90"]
    assert m["parameters"] == sum(p.numel() for p in load_policy(models / "dsrnn_fov90.pt")[0].parameters())
    table = report.models_markdown(shipped, results)
    assert "`models/dsrnn_fov90.pt`" in table and "FoV 90°: 0.900 / 0.080 / 0.020, 12.00 s" in table
    assert f"{m['global_step'] / 1e6:.2f}M env steps" in table
    assert report.models_markdown([], results) == "No trained model shipped yet."
    png = report.plot_training_curves(shipped, tmp_path / "curves.png")
    assert png.stat().st_size > 1000
    assert report.plot_training_curves([], tmp_path / "none.png") is None
    readme = tmp_path / "README.md"
    readme.write_text(f"a\n{report.README_START}\n{report.README_END}\nb\n{report.MODELS_START}\nold\n"
                      f"{report.MODELS_END}\nc\n")
    assert report.update_readme_table(readme, results, shipped)
    text = readme.read_text()
    assert "old" not in text and "models/dsrnn_fov90_curve.png" in text and text.endswith("c\n")


def _r(success, collision, timeout, nav):
    return {"success_rate": success, "collision_rate": collision, "timeout_rate": timeout, "nav_time_s": nav}


def test_findings_check_the_goal_and_the_papers_claims():
    results = {
        ("dsrnn", "fov360"): _r(0.96, 0.02, 0.02, 11.0),   # meets all
        ("dsrnn", "fov90"): _r(0.96, 0.04, 0.00, 12.5),    # collision and nav time miss
        ("rnn_attn", "fov90"): _r(0.97, 0.03, 0.00, 12.0),
        ("rnn_attn", "fov360"): _r(0.80, 0.20, 0.00, 11.0),
        ("orca", "group10"): _r(0.9, 0.0, 0.1, 15.0), ("orca", "group15"): _r(0.8, 0.0, 0.2, 16.0),
        ("orca", "group20"): _r(0.7, 0.0, 0.3, 18.0),
        ("sf", "group10"): _r(0.9, 0.0, 0.3, 15.0), ("sf", "group15"): _r(0.8, 0.0, 0.2, 16.0),
        ("sf", "group20"): _r(0.7, 0.0, 0.4, 18.0),
    }
    text = report.findings_markdown(results)
    assert "| FoV 360° | 0.960 | 0.020 | 11.00 (11.79) | yes |" in text
    assert "| FoV 90° | 0.960 | 0.040 | 12.50 (11.83) | no (collision, nav time) |" in text
    assert "| 10 humans | not yet |" in text
    assert "ORCA times out (freezes) more as the Group env gets denser: holds" in text
    assert "SF times out (freezes) more as the Group env gets denser: does not hold" in text
    assert "RNN+Attn below DS-RNN (success): 1 of 2 experiments" in text


def test_report_on_committed_results_is_consistent():
    """The committed results/README.md lists every committed result file's success rate."""
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    loaded = report.load_results(root / "results")
    text = (root / "results" / "README.md").read_text()
    for (method, experiment), r in loaded.items():
        assert json.loads((root / "results" / experiment / f"{method}.json").read_text())["episodes"] == 500
        assert f"{r['success_rate']:.2f} / {r['collision_rate']:.2f} / {r['timeout_rate']:.2f}" in text


def test_evaluate_shipped_runs_missing_or_stale_results_only(run_dir, tmp_path):
    models, results = tmp_path / "models", tmp_path / "results"
    export_run(run_dir, models / "dsrnn_fov90.pt")
    shipped = report.shipped_models(models)
    [written] = report.evaluate_shipped(shipped, results, episodes=3, progress=False)
    data = json.loads(written.read_text())
    assert written == results / "fov90" / "dsrnn.json"
    assert data["episodes"] == 3 and data["model_global_step"] == shipped[0]["global_step"]
    assert [r["seed"] for r in data["records"]] == [1000, 1001, 1002]
    assert report.evaluate_shipped(shipped, results, episodes=3, progress=False) == []   # up to date
    assert len(report.evaluate_shipped(shipped, results, episodes=4, progress=False)) == 1  # other protocol
    data["model_global_step"] = -1                                                        # another checkpoint
    written.write_text(json.dumps(data))
    assert len(report.evaluate_shipped(shipped, results, episodes=4, progress=False)) == 1
