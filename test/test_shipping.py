"""Shipping a run (crowdnav export) and the report's models table, training figure and findings."""

import json
import math
import shutil

import pytest
import torch
import yaml

from crowdnav_dsrnn.cli import main
from crowdnav_dsrnn.eval import readme as readme_doc
from crowdnav_dsrnn.eval.curves import read_progress
from crowdnav_dsrnn.eval.figures import plot_training_curves
from crowdnav_dsrnn.eval.registry import MODEL_FILES, load_results
from crowdnav_dsrnn.eval.shipping import (
    evaluate_shipped, export_run, read_shipped_model, revalidate, revalidation_rank, shipped_models, validation_at,
)
from crowdnav_dsrnn.eval.tables import findings_markdown, models_markdown
from crowdnav_dsrnn.seeds import REVALIDATION_SEED0
from crowdnav_dsrnn.rl.checkpoint import load_checkpoint, load_policy
from crowdnav_dsrnn.rl.networks import NetworkConfig
from crowdnav_dsrnn.rl.checkpoint import keep_top, read_top_index, trim_top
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


def _val(success, collision, nav=12.0):
    return {"success_rate": success, "collision_rate": collision, "timeout_rate": 1 - success - collision,
            "nav_time": nav}


def test_keep_top_keeps_the_k_best_validations_and_trims_on_resume(tmp_path):
    top = tmp_path / "top"
    payload = lambda step: {"global_step": step, "update": step // 10, "model": {"w": step}, "state": {"big": 1},
                            "kind": "training"}
    assert keep_top(top, payload(10), _val(0.5, 0.3), k=2)
    assert keep_top(top, payload(20), _val(0.7, 0.2, nav=float("nan")), k=2)
    assert keep_top(top, payload(30), _val(0.7, 0.1), k=2)          # same success, fewer collisions: ranks first
    assert not keep_top(top, payload(40), _val(0.5, 0.1), k=2)      # below both kept ones: nothing written
    assert not keep_top(top, payload(50), _val(0.9, 0.0), k=0)      # k = 0 keeps nothing
    index = read_top_index(top)
    assert [e["global_step"] for e in index] == [30, 20]
    assert index[1]["nav_time"] is None
    assert sorted(p.name for p in top.glob("*.pt")) == ["step_000000020.pt", "step_000000030.pt"]
    saved = torch.load(top / "step_000000030.pt")
    assert saved["kind"] == "model" and "state" not in saved and saved["model"] == {"w": 30}
    trim_top(top, 25)                                                # resumed at step 25: step 30 is gone
    assert [e["global_step"] for e in read_top_index(top)] == [20]
    assert sorted(p.name for p in top.glob("*.pt")) == ["step_000000020.pt"]


def test_training_keeps_its_top_validations(run_dir):
    cols = read_progress(run_dir / "progress.csv")
    val = {int(s): (v, c) for s, v, c in zip(cols["global_step"], cols["val_success_rate"],
                                             cols["val_collision_rate"]) if not math.isnan(v)}
    index = read_top_index(run_dir / "checkpoints" / "top")
    assert sorted(e["global_step"] for e in index) == sorted(val)   # 3 validations, keep_top_k 5: all kept
    for e in index:
        assert (e["success_rate"], e["collision_rate"]) == val[e["global_step"]]
        policy, meta = load_policy(run_dir / "checkpoints" / "top" / e["file"])
        assert meta["global_step"] == e["global_step"]
    best = load_checkpoint(run_dir / "checkpoints" / "best.pt")
    top_best = load_checkpoint(run_dir / "checkpoints" / "top" / index[0]["file"])
    assert top_best["global_step"] == best["global_step"]
    for k, v in best["model"].items():
        assert (top_best["model"][k] == v).all()


def test_revalidation_breaks_ties_on_navigation_time_then_the_earlier_step():
    def cand(step, success, collision, nav_time):
        return {"global_step": step, "revalidation": {"success_rate": success, "collision_rate": collision,
                                                      "nav_time": nav_time}}
    candidates = [cand(10, 0.974, 0.026, 10.51), cand(20, 0.974, 0.026, 9.94), cand(30, 0.98, 0.02, 12.0),
                  cand(40, 0.0, 0.0, math.nan), cand(50, 0.0, 0.0, 30.0), cand(5, 0.974, 0.026, 9.94)]
    ranked = [c["global_step"] for c in sorted(candidates, key=revalidation_rank)]
    assert ranked == [30, 5, 20, 10, 50, 40]


def test_export_revalidates_the_candidates_on_fresh_seeds(run_dir, tmp_path):
    w = export_run(run_dir, tmp_path / "dsrnn_fov90.pt", revalidate_episodes=3, num_envs=3)
    sel = json.loads((tmp_path / "dsrnn_fov90_selection.json").read_text())
    assert sel["episodes"] == 3 and sel["seeds"] == [REVALIDATION_SEED0, REVALIDATION_SEED0 + 2]
    steps = [c["global_step"] for c in sel["candidates"]]
    assert sorted(steps) == [16, 32, 48]                 # best.pt, top/ and last.pt, each step once
    # Ranked best first by re-validation, and the first one is what was shipped.
    keys = [(-c["revalidation"]["success_rate"], c["revalidation"]["collision_rate"],
             c["revalidation"]["nav_time"] if c["revalidation"]["nav_time"] is not None else math.inf, c["global_step"])
            for c in sel["candidates"]]
    assert keys == sorted(keys)
    assert sel["picked_global_step"] == steps[0] == w["global_step"]
    assert load_policy(tmp_path / "dsrnn_fov90.pt")[1]["global_step"] == steps[0]
    # Re-validation is a deterministic measurement on the seeds it names.
    again = revalidate([{"path": w["candidates"][0]["path"], "global_step": steps[0]}], 3, num_envs=1,
                       progress=False)
    assert again[0]["revalidation"] == pytest.approx(w["revalidation"], nan_ok=True)
    table = models_markdown(shipped_models(tmp_path), {})
    assert "re-validation" in table and "best of 3 checkpoints" in table
    with pytest.raises(ValueError, match="1..900"):
        export_run(run_dir, tmp_path / "x.pt", revalidate_episodes=901)
    # last / a path: measured only, nothing to choose.
    w = export_run(run_dir, tmp_path / "last.pt", checkpoint="last", revalidate_episodes=2, num_envs=2)
    assert [c["global_step"] for c in w["candidates"]] == [48]
    assert main(["export", str(run_dir), "--out", str(tmp_path / "cli.pt"), "--revalidate", "2",
                 "--no-progress"]) == 0
    assert (tmp_path / "cli_selection.json").is_file()


def test_export_can_revalidate_a_model_in_another_experiment(run_dir, tmp_path):
    from crowdnav_dsrnn.rl.rollout import run_episodes, summarize_episodes
    from crowdnav_dsrnn.methods import load_method

    # A fov90 model measured on fov360's validation episodes, e.g. beside a fov360 run's candidates.
    w = export_run(run_dir, tmp_path / "m.pt", checkpoint="last", revalidate_episodes=2, num_envs=2,
                   experiment="fov360")
    sel = json.loads((tmp_path / "m_selection.json").read_text())
    assert sel["experiment"] == "fov360"
    method = load_method(run_dir / "checkpoints" / "last.pt", "fov360")
    assert method.sim_config.robot.fov_deg == 360
    expected = summarize_episodes(run_episodes(method.policy, method.sim_config, range(REVALIDATION_SEED0,
                                                                                      REVALIDATION_SEED0 + 2),
                                               num_envs=2, deterministic=True))
    assert w["revalidation"] == pytest.approx(expected, nan_ok=True)
    own = export_run(run_dir, tmp_path / "own.pt", checkpoint="last", revalidate_episodes=2, num_envs=2)
    assert "experiment" not in json.loads((tmp_path / "own_selection.json").read_text())
    assert own["global_step"] == w["global_step"]


def test_models_table_and_training_figure_come_from_the_files(run_dir, tmp_path):
    models, name = tmp_path / "models", MODEL_FILES[("dsrnn", "fov90")]
    export_run(run_dir, models / name)
    results = {("dsrnn", "fov90"): {"success_rate": 0.9, "collision_rate": 0.08, "timeout_rate": 0.02,
                                    "nav_time_s": 12.0}}
    shipped = shipped_models(models)
    assert [m.file for m in shipped] == [name]
    m = shipped[0]
    assert m.kind == "dsrnn" and m.train_experiment == "fov90" and m.experiments == ("fov90",)
    assert m.parameters == sum(p.numel() for p in load_policy(models / name)[0].parameters())
    table = models_markdown(shipped, results)
    assert f"`models/{name}`" in table and "FoV 90°: 0.900 / 0.080 / 0.020, 12.00 s" in table
    assert f"{m.global_step / 1e6:.2f}M env steps" in table
    assert models_markdown([], results) == "No trained model shipped yet."
    png = plot_training_curves(shipped, tmp_path / "curves.png")
    assert png.stat().st_size > 1000
    assert plot_training_curves([], tmp_path / "none.png") is None
    readme = tmp_path / "README.md"
    readme.write_text(f"a\n{readme_doc.README_START}\n{readme_doc.README_END}\nb\n{readme_doc.MODELS_START}\nold\n"
                      f"{readme_doc.MODELS_END}\nc\n")
    assert readme_doc.update_readme_table(readme, results, shipped)
    text = readme.read_text()
    assert "old" not in text and f"models/{name[:-3]}_curve.png" in text and text.endswith("c\n")


def test_a_base_model_row_points_at_its_fine_tune_and_its_own_results(run_dir, tmp_path):
    from dataclasses import replace

    export_run(run_dir, tmp_path / "dsrnn_fov90_anneal.pt")
    m = read_shipped_model(tmp_path / "dsrnn_fov90_anneal.pt")
    base = replace(m, file="dsrnn_group10_20.pt", experiments=(), init_from=None)
    fine = replace(m, file="dsrnn_group10_20_anneal.pt", experiments=("group10", "group15"),
                   init_from="dsrnn_group10_20.pt")
    deployed = replace(m, file="dsrnn_fov90.pt", experiments=(), init_from=None)
    rows = models_markdown([fine, base, deployed], {}).splitlines()
    base_row = next(r for r in rows if r.startswith("| `models/dsrnn_group10_20.pt`"))
    assert "fine-tune `models/dsrnn_group10_20_anneal.pt`" in base_row
    assert "(../results/levers/group10_lr4e-4_dsrnn.json)" in base_row and "group15_lr4e-4" in base_row
    assert "deployment table" not in base_row   # not a model of the deployment tables
    # a model without a fine-tune and without experiments is a deployment model
    assert "deployment table" in next(r for r in rows if r.startswith("| `models/dsrnn_fov90.pt`"))



def test_a_model_replaced_in_one_experiment_keeps_the_others_and_points_at_its_own_results(run_dir, tmp_path):
    from dataclasses import replace

    export_run(run_dir, tmp_path / "dsrnn_fov90_anneal.pt")
    m = read_shipped_model(tmp_path / "dsrnn_fov90_anneal.pt")
    group = replace(m, file="dsrnn_group10_20_anneal.pt", experiments=("group15", "group20"),
                    init_from="dsrnn_group10_20.pt")
    ten = replace(m, file="dsrnn_group10_anneal.pt", experiments=("group10",), init_from="dsrnn_group10_20_anneal.pt")
    base = replace(m, file="dsrnn_group10_20.pt", experiments=(), init_from=None)
    rows = models_markdown([group, ten, base], {}).splitlines()
    # The base's own results stay linked for every experiment its line of fine-tunes plays.
    base_row = next(r for r in rows if r.startswith("| `models/dsrnn_group10_20.pt`"))
    assert all(f"(../results/levers/group{n}_lr4e-4_dsrnn.json)" in base_row for n in (10, 15, 20))
    row = next(r for r in rows if r.startswith("| `models/dsrnn_group10_20_anneal.pt`"))
    assert "15 humans: not evaluated yet" in row and "20 humans: not evaluated yet" in row
    assert "10 humans: replaced in the grid by its fine-tune `models/dsrnn_group10_anneal.pt`" in row
    assert "(../results/levers/group10_group10_20_anneal_dsrnn.json)" in row
    assert "replaced" not in next(r for r in rows if r.startswith("| `models/dsrnn_group10_anneal.pt`"))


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
        ("rgl", "fov90"): _r(0.98, 0.02, 0.00, 10.0), ("cadrl", "fov360"): _r(0.90, 0.10, 0.00, 11.0),
        ("dsrnn", "group15"): _r(0.98, 0.02, 0.00, 13.0), ("cadrl", "group15"): _r(0.90, 0.02, 0.08, 14.0),
    }
    assert "CADRL, OM-SARL and RGL below DS-RNN: not yet" in findings_markdown(
        {k: v for k, v in results.items() if k[0] not in ("rgl", "cadrl")})
    text = findings_markdown(results)
    assert "| FoV 360° | 0.960 | 0.020 | 11.00 (11.79) | yes |" in text
    assert "| FoV 90° | 0.960 | 0.040 | 12.50 (11.83) | no (collision, nav time) |" in text
    assert "| 10 humans | not yet |" in text
    assert "ORCA times out (freezes) more as the Group env gets denser: holds" in text
    assert "SF times out (freezes) more as the Group env gets denser: does not hold" in text
    assert "RNN+Attn below DS-RNN (success): 1 of 2 experiments" in text
    assert ("CADRL, OM-SARL and RGL below DS-RNN (success): 2 of 3 (method, experiment) pairs; at or above it: "
            "RGL FoV 90° 0.98 vs 0.96.") in text
    assert ("time out more than DS-RNN in the Group env (the paper: \"large timeout rates\"): 1 of 1 (method, "
            "density) pairs (timeout at 10 / 15 / 20 humans: CADRL 0.080; DS-RNN 0.000).") in text


def test_report_on_committed_results_is_consistent():
    """The committed results/README.md lists every committed result file's success rate."""
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    loaded = load_results(root / "results")
    text = (root / "results" / "README.md").read_text()
    for (method, experiment), r in loaded.items():
        assert json.loads((root / "results" / experiment / f"{method}.json").read_text())["episodes"] == 500
        assert f"{r['success_rate']:.2f} / {r['collision_rate']:.2f} / {r['timeout_rate']:.2f}" in text


def test_evaluate_shipped_runs_missing_or_stale_results_only(run_dir, tmp_path):
    models, results = tmp_path / "models", tmp_path / "results"
    export_run(run_dir, models / MODEL_FILES[("dsrnn", "fov90")])
    shipped = shipped_models(models)
    [written] = evaluate_shipped(shipped, results, episodes=3, progress=False)
    data = json.loads(written.read_text())
    assert written == results / "fov90" / "dsrnn.json"
    assert data["episodes"] == 3 and data["model_global_step"] == shipped[0].global_step
    assert [r["seed"] for r in data["records"]] == [1000, 1001, 1002]
    assert evaluate_shipped(shipped, results, episodes=3, progress=False) == []   # up to date
    assert len(evaluate_shipped(shipped, results, episodes=4, progress=False)) == 1  # other protocol
    data["model_global_step"] = -1                                                        # another checkpoint
    written.write_text(json.dumps(data))
    assert len(evaluate_shipped(shipped, results, episodes=4, progress=False)) == 1


def test_export_can_revalidate_a_model_in_the_runs_own_crowds(run_dir, tmp_path):
    from crowdnav_dsrnn.methods import load_method
    from crowdnav_dsrnn.rl.rollout import run_episodes, summarize_episodes
    from crowdnav_dsrnn.sim.config import load_sim_config

    # A run whose simulator config differs from its experiment's (a sim.* override, here the view):
    # --run-crowds plays the run's sim_config.yaml, --experiment only the named experiment.
    other = tmp_path / "other_run"
    other.mkdir()
    sim = yaml.safe_load((run_dir / "sim_config.yaml").read_text())
    sim["robot"]["fov_deg"] = 180.0
    (other / "sim_config.yaml").write_text(yaml.safe_dump(sim))
    (other / "config.yaml").write_text((run_dir / "config.yaml").read_text())
    (other / "checkpoints").mkdir()
    shutil.copyfile(run_dir / "checkpoints" / "last.pt", other / "checkpoints" / "last.pt")
    w = export_run(other, tmp_path / "m.pt", checkpoint="last", revalidate_episodes=2, num_envs=2,
                   on_run_crowds=True)
    assert "run's" in json.loads((tmp_path / "m_selection.json").read_text())["crowds"]
    method = load_method(other / "checkpoints" / "last.pt", load_sim_config(other / "sim_config.yaml"))
    assert method.sim_config.robot.fov_deg == 180
    seeds = range(REVALIDATION_SEED0, REVALIDATION_SEED0 + 2)
    expected = summarize_episodes(run_episodes(method.policy, method.sim_config, seeds, num_envs=2, deterministic=True))
    assert w["revalidation"] == pytest.approx(expected, nan_ok=True)
    with pytest.raises(ValueError, match="give one"):
        export_run(other, tmp_path / "n.pt", checkpoint="last", revalidate_episodes=2, experiment="fov360",
                   on_run_crowds=True)
    with pytest.raises(FileNotFoundError, match="--run-crowds needs a run directory"):
        (other / "sim_config.yaml").unlink()
        export_run(other, tmp_path / "n.pt", checkpoint="last", revalidate_episodes=2, on_run_crowds=True)
