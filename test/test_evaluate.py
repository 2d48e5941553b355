"""The evaluation protocol, the CLI around it and the report (baselines only: no training needed)."""

import json
import math
from pathlib import Path

import pytest

from crowdnav_dsrnn.cli import main
from crowdnav_dsrnn.eval import figures, readme as readme_doc, report
from crowdnav_dsrnn.eval.registry import FOV_EXPERIMENTS, load_results
from crowdnav_dsrnn.eval.tables import lost_cells, outcomes_markdown, table1_markdown
from crowdnav_dsrnn.eval.evaluate import evaluate, summarize
from crowdnav_dsrnn.seeds import case_seeds
from crowdnav_dsrnn.policies import make_baseline
from crowdnav_dsrnn.sim.config import load_sim_config

REQUIRED = ("method", "experiment", "episodes", "success_rate", "collision_rate", "timeout_rate", "nav_time_s")


def test_test_seeds_are_the_reference_convention_and_stay_off_training_seeds():
    assert case_seeds(0, 3) == [1000, 1001, 1002]
    assert case_seeds(42, 1) == [1042]
    with pytest.raises(ValueError, match="training"):
        case_seeds(999, 2)
    with pytest.raises(ValueError):
        case_seeds(-1, 2)


def test_evaluate_cli_writes_summary_with_required_keys(tmp_path):
    out = tmp_path / "orca.json"
    assert main(["evaluate", "--method", "orca", "--experiment", "fov90", "--episodes", "6",
                 "--first-case", "10", "--out", str(out), "--quiet"]) == 0
    data = json.loads(out.read_text())
    for key in REQUIRED:
        assert key in data
    assert data["episodes"] == 6 and data["method"] == "orca" and data["experiment"] == "fov90"
    assert math.isclose(data["success_rate"] + data["collision_rate"] + data["timeout_rate"], 1.0)
    assert [r["case"] for r in data["records"]] == list(range(10, 16))
    assert [r["seed"] for r in data["records"]] == list(range(1010, 1016))


def test_any_first_case_gives_the_same_episodes_as_a_longer_run():
    cfg = load_sim_config("group10")
    policy = make_baseline("sf", cfg)
    long = evaluate(policy, cfg, method="sf", experiment="group10", episodes=6, first_case=0,
                    num_envs=4, progress=False)["records"]
    short = evaluate(policy, cfg, method="sf", experiment="group10", episodes=3, first_case=3,
                     num_envs=2, progress=False)["records"]
    for a, b in zip(long[3:], short):
        assert a["seed"] == b["seed"]
        assert a["outcome"] == b["outcome"]
        assert a["time"] == b["time"]
        assert a["path_length"] == pytest.approx(b["path_length"], abs=1e-9)


def test_summarize_nav_time_is_over_successes_only():
    records = [
        {"outcome": "success", "time": 10.0, "path_length": 8.0, "time_in_discomfort": 0.0,
         "mean_dist_in_discomfort": math.nan, "discounted_return": 5.0, "heading_change": 1.0},
        {"outcome": "collision", "time": 3.0, "path_length": 2.0, "time_in_discomfort": 0.5,
         "mean_dist_in_discomfort": 0.1, "discounted_return": -15.0, "heading_change": 0.2},
    ]
    s = summarize(records)
    assert s["success_rate"] == 0.5 and s["collision_rate"] == 0.5 and s["timeout_rate"] == 0.0
    assert s["nav_time_s"] == 10.0 and s["path_length_m"] == 8.0
    assert s["min_dist_in_discomfort_m"] == pytest.approx(0.1)


def _orca_fov90_result(tmp_path):
    """A results directory with one summary: ORCA on FoV 90 (0.75 / 0.20 / 0.05, 9.5 s)."""
    results = tmp_path / "results"
    (results / "fov90").mkdir(parents=True)
    (results / "fov90" / "orca.json").write_text(json.dumps({
        "method": "orca", "experiment": "fov90", "episodes": 500, "success_rate": 0.75,
        "collision_rate": 0.2, "timeout_rate": 0.05, "nav_time_s": 9.5}))
    return results


def test_report_marks_missing_methods_as_not_yet_and_fills_readme(tmp_path):
    results = _orca_fov90_result(tmp_path)
    loaded = load_results(results)
    table = table1_markdown(loaded)
    assert "| ORCA | 9.50 (9.12) | not yet (9.96)" in table
    assert "| DS-RNN | not yet (11.83)" in table
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{readme_doc.README_START}\nold\n{readme_doc.README_END}\nrest\n")
    assert readme_doc.update_readme_table(readme, loaded)
    text = readme.read_text()
    assert "old" not in text and "0.75 / 0.20 / 0.05" in text and text.endswith("rest\n")
    png = figures.plot_outcome_bars(loaded, FOV_EXPERIMENTS, tmp_path / "fig5.png", "t")
    assert png.stat().st_size > 1000


def test_report_includes_the_hand_written_notes(tmp_path):
    results = _orca_fov90_result(tmp_path)
    text = report.build_report(results, None, [0]).read_text()
    assert "What we tried" not in text and "| ORCA | 9.50 (9.12)" in text
    (results / readme_doc.NOTES_FILE).write_text("- lr 4e-5 learned nothing in 0.2M steps.\n")
    text = report.build_report(results, None, [0]).read_text()
    notes_at = text.index("## What we tried and noticed")
    assert text.index("- lr 4e-5 learned nothing in 0.2M steps.") > notes_at > text.index("## Goal and findings")


def test_report_refuses_a_missing_or_empty_results_directory(tmp_path, capsys):
    from crowdnav_dsrnn.cli import main

    readme = tmp_path / "README.md"
    readme.write_text(f"{readme_doc.README_START}\nmeasured\n{readme_doc.README_END}\n")
    for results in (tmp_path / "missing", tmp_path / "empty"):
        if results.name == "empty":
            results.mkdir()
        assert main(["report", "--results", str(results), "--readme", str(readme), "--models", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"--results {results}" in err and "Traceback" not in err
        assert readme.read_text() == f"{readme_doc.README_START}\nmeasured\n{readme_doc.README_END}\n"
        assert not (results / "README.md").exists()


def test_report_refuses_a_result_file_that_is_not_json(tmp_path, capsys):
    results = _orca_fov90_result(tmp_path)
    broken = results / "fov180" / "sf.json"
    broken.parent.mkdir()
    broken.write_text('{"method": "sf", ')
    readme = tmp_path / "README.md"
    readme.write_text(f"{readme_doc.README_START}\nmeasured\n{readme_doc.README_END}\n")
    assert main(["report", "--results", str(results), "--readme", str(readme), "--models", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{broken}: not a summary JSON" in err and "Traceback" not in err
    assert readme.read_text() == f"{readme_doc.README_START}\nmeasured\n{readme_doc.README_END}\n"
    assert not (results / "README.md").exists()


def test_the_report_grid_has_one_home():
    from crowdnav_dsrnn.eval import registry
    from crowdnav_dsrnn.paths import EXPERIMENTS

    assert registry.FOV_EXPERIMENTS + registry.GROUP_EXPERIMENTS == EXPERIMENTS
    assert all(len(registry.PAPER_NAV_TIME[m]) == len(EXPERIMENTS) for m in registry.METHODS)
    assert registry.served_experiments("dsrnn_group10_20_anneal.pt") == ("group15", "group20")
    assert registry.served_experiments("dsrnn_group10_anneal.pt") == ("group10",)
    assert registry.served_experiments("dsrnn_fov90_anneal.pt") == ("fov90",)
    assert registry.served_experiments("dsrnn_fov90.pt") == ()
    assert registry.served_experiments("dsrnn_turtlebot.pt") == ()
    files = registry.SHIPPED_MODEL_FILES
    assert len(files) == len(set(files)) and set(registry.MODEL_FILES.values()) <= set(files)
    assert set(registry.DEPLOYMENT_MODEL_FILES) <= set(files) and set(registry.BASE_MODEL_FILES) <= set(files)
    assert set(registry.STEP_MODEL_FILES) <= set(files) and set(registry.HEADROOM_MODEL_FILES) <= set(files)
    # Where a fine-tune took a model's place, the model's own results keep a name of their own.
    here = Path("results")
    assert registry.replaced_result_path(here, "dsrnn_fov180.pt", "dsrnn", "fov180") == here / "levers/fov180_lr4e-4_dsrnn.json"
    assert (registry.replaced_result_path(here, "dsrnn_fov180_lr4e-5.pt", "dsrnn", "fov180")
            == here / "levers/fov180_lr4e-5_dsrnn.json")
    assert (registry.replaced_result_path(here, "rnn_attn_group10_20_anneal.pt", "rnn_attn", "group10")
            == here / "levers/group10_group10_20_anneal_rnn_attn.json")


def test_report_never_turns_a_measured_cell_into_not_yet(tmp_path, capsys):
    from crowdnav_dsrnn.cli import main

    results = _orca_fov90_result(tmp_path)
    (results / "fov180").mkdir()
    (results / "fov180" / "sf.json").write_text(json.dumps({
        "method": "sf", "experiment": "fov180", "episodes": 500, "success_rate": 0.5,
        "collision_rate": 0.5, "timeout_rate": 0.0, "nav_time_s": 12.0}))
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{readme_doc.README_START}\n{readme_doc.README_END}\n")
    assert readme_doc.update_readme_table(readme, load_results(results))
    before = readme.read_text()
    (results / "fov180" / "sf.json").unlink()
    cli = ["report", "--results", str(results), "--readme", str(readme), "--models", str(tmp_path),
           "--fig7-cases", "0"]
    assert main(cli) == 2
    err = capsys.readouterr().err
    assert "SF / FoV 180°" in err and err.count("\n") == 1
    assert readme.read_text() == before and not (results / "README.md").exists()
    # What is still measured is kept; the lost one only with --force.
    now = load_results(results)
    lost = lost_cells(before, outcomes_markdown(now) + "\n\n" + table1_markdown(now))
    assert lost == ["SF / FoV 180°"] * 2                  # the rates and the navigation time
    assert lost_cells(before, before) == []
    assert main(cli + ["--force"]) == 0
    assert "| SF | not yet | not yet" in readme.read_text()
    # A run that loses nothing writes without --force.
    assert main(cli) == 0


def test_user_errors_are_one_line_with_exit_code_2(tmp_path, capsys):
    import yaml

    from crowdnav_dsrnn.cli import main
    from crowdnav_dsrnn.sim.config import load_sim_config, to_dict

    data = to_dict(load_sim_config("fov360"))
    data["time_step"] = float("nan")
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    malformed = tmp_path / "malformed.yaml"
    malformed.write_text("humans: [1, 2\n  radius: : :\n")
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("")
    for argv, expected in [
        (["sim", "--experiment", str(bad), "--no-png"], f"{bad}: time_step: a non-finite number (nan)"),
        (["sim", "--experiment", str(malformed), "--no-png"], f"{malformed}:2: malformed YAML"),
        (["sim", "--experiment", "nosuch", "--no-png"], "unknown experiment 'nosuch'"),
        (["sim", "--policy", str(tmp_path / "none.pt"), "--no-png"], "none.pt"),
        (["curve", str(tmp_path / "none.csv")], "none.csv: No such file or directory"),
        (["sim", "--out", str(not_a_dir / "x")], "file/x: Not a directory"),
        (["train", "--set", "total_steps=10"], "total_steps must be at least one update"),
        (["train", "--set", "lr=-1.0"], "lr must be a positive number"),
    ]:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err and "Traceback" not in err, (argv, err)
    with pytest.raises(ValueError, match="time_step"):  # the traceback, on demand
        main(["--debug", "sim", "--experiment", str(bad), "--no-png"])
    for argv in (["sim", "--episodes", "0"], ["sim", "--gif-stride", "-1"], ["report", "--fig7-cases", "1,a"],
                 ["report", "--episodes", "0"], ["export", "run", "--out", "x.pt", "--num-envs", "0"],
                 ["train", "--total-steps", "-5"], ["evaluate", "--method", "orca", "--episodes", "0"],
                 ["evaluate", "--method", "orca", "--first-case", "-1"], ["graph", "--episodes", "-1"],
                 ["deploy", "--episodes", "0"], ["perception-fit", "--episodes", "0"]):
        with pytest.raises(SystemExit) as stopped:
            main(argv)
        assert stopped.value.code == 2
        err = capsys.readouterr().err
        assert f"argument {argv[-2]}:" in err and ">= " in err and "Traceback" not in err, (argv, err)


def test_every_documented_subcommand_is_registered():
    from crowdnav_dsrnn.cli import build_parser

    parser = build_parser()
    choices = parser._subparsers._group_actions[0].choices
    for name in ("sim", "train", "evaluate", "graph", "report", "curve", "export", "demo", "version"):
        assert name in choices, name


def test_merge_joins_consecutive_pieces_into_the_whole_evaluation(tmp_path, capsys):
    """crowdnav merge: ORCA on cases 0..3 and 4..9 merged equals ORCA on 0..9; pieces of another
    method, with a gap or an overlap are one-line errors."""
    paths = {}
    for name, first, n in (("a", 4, 6), ("b", 0, 4), ("whole", 0, 10), ("gap", 5, 3)):
        paths[name] = tmp_path / f"{name}.json"
        assert main(["evaluate", "--method", "orca", "--experiment", "fov90", "--episodes", str(n), "--first-case",
                     str(first), "--quiet", "--out", str(paths[name])]) == 0
    out = tmp_path / "merged.json"
    assert main(["merge", str(paths["a"]), str(paths["b"]), "--out", str(out)]) == 0
    merged, whole = json.loads(out.read_text()), json.loads(paths["whole"].read_text())
    assert merged["records"] == whole["records"] and merged["episodes"] == 10 and merged["first_case"] == 0
    for key in ("success_rate", "collision_rate", "timeout_rate", "nav_time_s", "discounted_return"):
        assert merged[key] == pytest.approx(whole[key])
    assert [p["first_case"] for p in merged["merged_from"]] == [0, 4]
    capsys.readouterr()
    assert main(["merge", str(paths["b"]), str(paths["gap"]), "--out", str(tmp_path / "x.json")]) == 2
    assert "not followed by 5" in capsys.readouterr().err
    sf = tmp_path / "sf.json"
    assert main(["evaluate", "--method", "sf", "--experiment", "fov90", "--episodes", "6", "--first-case", "4",
                 "--quiet", "--out", str(sf)]) == 0
    capsys.readouterr()
    assert main(["merge", str(paths["b"]), str(sf), "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "differ in 'method'" in err and len(err.strip().splitlines()) == 1


def test_merged_perception_adds_counts_and_weights_per_frame_figures():
    from crowdnav_dsrnn.eval.evaluate import merge_summaries

    def part(first, frames, recall, published):
        record = {"outcome": "success", "time": 10.0, "path_length": 8.0, "time_in_discomfort": 0.0,
                  "mean_dist_in_discomfort": 0.0, "discounted_return": 1.0, "heading_change": 0.5, "case": first}
        return {"method": "m", "experiment": "turtlebot", "mode": "realtime", "episodes": 1, "first_case": first,
                "wall_time_s": 5.0, "records": [record],
                "perception": {"node": {"frames": frames, "totals": {"published": published}, "skipped": {"no pose": 1},
                                        "unpaired_images": 0, "seconds_per_frame_mean": 0.1,
                                        "seconds_per_frame_p90": 0.2},
                               "accuracy": {"frames": frames, "recall_in_view": recall}}}

    merged = merge_summaries([part(1, 300, 0.5, 7), part(0, 100, 0.1, 3)])
    assert merged["perception"]["node"]["frames"] == 400 and merged["perception"]["node"]["totals"]["published"] == 10
    assert merged["perception"]["node"]["skipped"] == {"no pose": 2}
    assert merged["perception"]["accuracy"]["recall_in_view"] == pytest.approx(0.4)
    assert merged["wall_time_s"] == 10.0 and [r["case"] for r in merged["records"]] == [0, 1]


def test_the_report_states_the_protocol_its_tables_were_measured_under():
    from crowdnav_dsrnn.eval.readme import protocol_line

    ours = {("dsrnn", "fov90"): {"sim_config": {"fidelity": {"heading": False, "timeout": False}}},
            ("orca", "fov90"): {"sim_config": {}}}  # written before the switches existed
    assert "our rules" in protocol_line(ours) and "Reference protocol" in protocol_line(ours)
    mixed = {**ours, ("sf", "fov90"): {"sim_config": {"fidelity": {"heading": True, "timeout": False}}}}
    assert "mixed" in protocol_line(mixed) and protocol_line(mixed).endswith("heading.")


def test_a_table_that_gains_a_column_loses_no_cell():
    before = "| switch | ORCA | SF |\n|---|---|---|\n| `heading` | +0.001 | +0.002 |\n"
    gained = "| switch | ORCA | SF | OM-SARL |\n|---|---|---|---|\n| `heading` | +0.001 | +0.002 | +0.000 |\n"
    assert lost_cells(before, gained) == []
    emptied = "| switch | ORCA | SF | OM-SARL |\n|---|---|---|---|\n| `heading` | not yet | +0.002 | +0.000 |\n"
    assert lost_cells(before, emptied) == ["`heading` / ORCA"]
    # A column of "not yet" cells that goes away held no measurement.
    assert lost_cells("| scene | a | b |\n|---|---|---|\n| hotel | 0.5 | not yet |\n",
                      "| scene | a | c |\n|---|---|---|\n| hotel | 0.5 | 0.6 |\n") == []


def test_tables_added_under_another_caption_shift_no_cells_and_repeated_row_labels_all_count():
    failures = ("**{name}** (real-hotel, 500 test cases from 0, success {s})\n\n"
                "| failure | class | cases |\n|---|---|---|\n"
                "| collision | in view (robot closed the gap in {k}) | 37 |\n| timeout | wandering | {w} |\n"
                "| timeout | near goal | 3 |\n")
    before = "### What the failures were\n\n" + failures.format(name="hotel_orca", s=0.8, k=1, w=18)
    # A new method's table goes first; the old one's counts of robot-closed gaps and success move.
    after = ("### What the failures were\n\n" + failures.format(name="hotel_dsrnn", s=0.7, k=0, w=2) + "\n"
             + failures.format(name="hotel_orca", s=0.81, k=2, w=18))
    assert lost_cells(before, after) == []
    # Each of the two "timeout" rows is its own cell: losing the second is seen.
    dropped = before.replace("| timeout | near goal | 3 |\n", "| timeout | near goal | not yet |\n")
    assert lost_cells(before, dropped) == ["timeout / near goal / cases"]
