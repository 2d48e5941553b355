"""No command writes over what it reads (issue 36): every output flag of the CLI is refused, with
one line and exit 2, when it names one of the command's inputs or an existing file of another
kind, and the file is left as it was. The table below must name every output flag the parser has."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from crowdnav_dsrnn.cli import build_parser, main
from crowdnav_dsrnn.outputs import atomic_write_text, file_kind

ROOT = Path(__file__).resolve().parents[1]
OUTPUT_FLAGS = ("--out", "--record", "--results", "--readme", "--out-dir", "--data", "--gifs", "--log-dir")
BOOLEAN_OUTPUTS = {("sim", "--gif")}  # a switch, not a path


@pytest.fixture
def files(tmp_path):
    """A checkpoint, a YAML file, an evaluation summary and two parts, a training CSV and a run dir."""
    ckpt = tmp_path / "model.pt"
    shutil.copy(ROOT / "models" / "dsrnn_fov360_anneal.pt", ckpt)
    yaml_file = tmp_path / "config.yaml"
    yaml_file.write_text("experiment: fov360\n")
    committed = json.loads((ROOT / "results" / "fov90" / "orca.json").read_text())
    parts = []
    for first in (0, 2):
        part = dict(committed, first_case=first, episodes=2, records=committed["records"][first:first + 2])
        path = tmp_path / f"part_{first}.json"
        path.write_text(json.dumps(part))
        parts.append(path)
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps(committed))
    csv = tmp_path / "progress.csv"
    shutil.copy(ROOT / "models" / "dsrnn_fov360_anneal_progress.csv", csv)
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(yaml_file, run / "config.yaml")
    return {"ckpt": ckpt, "yaml": yaml_file, "parts": parts, "summary": summary, "csv": csv, "run": run}


def cases(f):
    """(command, flag) -> list of (argv, the file that must stay as it was)."""
    c, y, s = str(f["ckpt"]), str(f["yaml"]), str(f["summary"])
    a, b = (str(p) for p in f["parts"])
    return {
        ("evaluate", "--out"): [(["evaluate", "--method", "orca", "--episodes", "1", "--quiet", "--out", c], c),
                                (["evaluate", "--model", c, "--episodes", "1", "--quiet", "--out", c], c)],
        ("merge", "--out"): [(["merge", a, b, "--out", a], a), (["merge", a, b, "--out", c], c)],
        ("failures", "--out"): [(["failures", s, "--out", s], s), (["failures", s, "--out", c], c)],
        ("failures", "--gifs"): [(["failures", s, "--gifs", c], c)],
        ("graph", "--out"): [(["graph", "--model", c, "--episodes", "1", "--out", c], c),
                             (["graph", "--model", "orca", "--episodes", "1", "--out", y], y)],
        ("graph", "--record"): [(["graph", "--model", c, "--episodes", "1", "--record", c], c),
                                (["graph", "--model", "orca", "--episodes", "1", "--record", s], s)],
        ("graph", "--gif"): [(["graph", "--model", "orca", "--episodes", "1", "--gif", c], c)],
        ("graph", "--log-dir"): [(["graph", "--model", "orca", "--episodes", "1", "--log-dir", c], c)],
        ("report", "--readme"): [(["report", "--readme", c], c)],
        ("report", "--results"): [(["report", "--results", c], c)],
        ("reference", "--results"): [(["reference", "--results", c], c)],
        ("seen", "--results"): [(["seen", "--results", c], c)],
        ("real-crowds", "--results"): [(["real-crowds", "--results", c], c)],
        ("lidar-detector", "--results"): [(["lidar-detector", "--results", c], c)],
        ("lidar-detector", "--out"): [(["lidar-detector", "--measure-only", "--out", c], c)],
        ("deploy", "--out-dir"): [(["deploy", "--out-dir", c], c)],
        ("sim", "--out"): [(["sim", "--out", c], c)],
        ("demo", "--out"): [(["demo", "--out", c], c)],
        ("curve", "--out"): [([ "curve", str(f["csv"]), "--out", str(f["csv"])], str(f["csv"])),
                             (["curve", str(f["csv"]), "--out", c], c)],
        ("export", "--out"): [(["export", str(f["run"]), "--out", y], y),
                              (["export", str(f["run"]), "--checkpoint", c, "--out", c], c)],
        ("perception-fit", "--out"): [(["perception-fit", "--out", c], c)],
        ("perception-fit", "--data"): [(["perception-fit", "--data", c], c)],
    }


def test_the_table_names_every_output_flag_of_the_parser(files):
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    flags = {(name, option) for name, sub in commands.items() for action in sub._actions
             for option in action.option_strings if option in OUTPUT_FLAGS or option == "--gif"}
    assert flags - BOOLEAN_OUTPUTS == set(cases(files)), "add the new output flag to cases()"


def test_every_output_flag_refuses_its_inputs_and_files_of_another_kind(files, capsys):
    for (command, flag), probes in cases(files).items():
        for argv, kept in probes:
            before = Path(kept).read_bytes()
            assert main(argv) == 2, (command, flag, argv)
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and flag in err and "Traceback" not in err, (command, flag, err)
            assert Path(kept).read_bytes() == before, (command, flag)


def test_a_command_may_write_over_its_own_kind_of_file(files, tmp_path):
    out = tmp_path / "again.json"
    shutil.copy(files["summary"], out)
    assert main(["evaluate", "--method", "orca", "--experiment", "fov90", "--episodes", "2", "--quiet",
                 "--out", str(out)]) == 0
    assert json.loads(out.read_text())["episodes"] == 2


def test_writes_are_atomic_and_kinds_are_told_apart(files, tmp_path, monkeypatch):
    folder = tmp_path / "atomic"
    folder.mkdir()
    target = folder / "x.json"
    target.write_text("old")

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr("crowdnav_dsrnn.outputs.os.replace", boom)
    with pytest.raises(OSError):
        atomic_write_text(target, "new")
    assert target.read_text() == "old" and sorted(p.name for p in folder.iterdir()) == ["x.json"]
    monkeypatch.undo()
    assert file_kind(files["ckpt"]) == "checkpoint" and file_kind(files["yaml"]) == "yaml"
    assert file_kind(files["summary"]) == "summary" and file_kind(files["run"]) == "directory"


def test_compressed_json_round_trips_and_keeps_its_kind(files, tmp_path):
    """A .json.gz (large measurement records) is written reproducibly, read back as written, and
    told apart by kind like its plain twin; a broken one is a one-line ValueError."""
    from crowdnav_dsrnn.strict_json import read_json, write_json

    summary = json.loads(Path(files["summary"]).read_text())
    path = write_json(tmp_path / "summary.json.gz", summary, indent=None)
    assert read_json(path) == summary and file_kind(path) == "summary"
    first = path.read_bytes()
    write_json(path, summary, indent=None)
    assert path.read_bytes() == first  # no time stamp in the gzip header
    broken = tmp_path / "broken.json.gz"
    broken.write_bytes(first[:40])
    with pytest.raises(ValueError, match="broken gzip"):
        read_json(broken)
    assert file_kind(broken) == "other"
