"""crowdnav failures: collisions and timeouts re-played and classified (issue 11's loss analysis)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from crowdnav_dsrnn.eval.failures import (classify_collision, classify_timeout, collision_class, failure_counts,
                                          reclassify)

DT = 0.25


def frames_of(human_path, visible, robot_path=None, theta=0.0):
    """Snapshots of one human (positions (T, 2), visibility (T,)) and a robot (default at rest at 0)."""
    human_path = np.asarray(human_path, float)
    robot_path = np.zeros_like(human_path) if robot_path is None else np.asarray(robot_path, float)
    return [{"time": k * DT, "robot_pos": robot_path[k], "robot_theta": theta, "robot_radius": 0.2,
             "goal": np.array([0.0, 5.0]), "human_pos": np.array([human_path[k], [9.0, 9.0]]),
             "human_radius": np.array([0.3, 0.3]), "human_visible": np.array([visible[k], False])}
            for k in range(len(human_path))]


def approach(bearing, steps=12, speed=1.0):
    """A human walking straight at the robot from ``bearing`` (rad), touching it at the last step."""
    direction = np.array([np.cos(bearing), np.sin(bearing)])
    return [direction * (0.45 + speed * DT * (steps - 1 - k)) for k in range(steps)]


@pytest.mark.parametrize("visible, expected", [
    ([False] * 12, "never seen"),
    ([True] * 4 + [False] * 8, "left the view"),
    ([False] * 9 + [True] * 3, "came into view late"),
    ([False] * 4 + [True] * 8, "in view"),
])
def test_a_collision_is_classified_by_what_the_robot_saw(visible, expected):
    c = classify_collision(frames_of(approach(np.pi / 2), visible))
    assert c["class"] == expected
    assert c["closed_by"] == "human" and c["robot_speed"] == pytest.approx(0.0)
    assert c["human_speed"] == pytest.approx(1.0) and c["bearing_deg"] == pytest.approx(90.0)
    assert c["human"] == 0


def test_recorded_people_who_come_and_go_are_followed_by_their_slot():
    """Replayed crowds list only the people present (``human_slots``): the person hit (slot 3)
    enters 1.5 s before impact, seen from then on, while slot 1 leaves in between, so list
    positions shift under it."""
    path = approach(np.pi / 2)
    frames = []
    for k in range(12):
        slots = [s for s in (0, 1, 3) if (s != 1 or k < 8) and (s != 3 or k >= 6)]
        pos = {0: [9.0, 9.0], 1: [-9.0, 9.0], 3: path[k]}
        frames.append({"time": k * DT, "robot_pos": np.zeros(2), "robot_theta": 0.0, "robot_radius": 0.2,
                       "goal": np.array([0.0, 5.0]), "human_pos": np.array([pos[s] for s in slots]),
                       "human_radius": np.full(len(slots), 0.3), "human_slots": np.array(slots),
                       "human_visible": np.array([s == 3 for s in slots])})
    c = classify_collision(frames)
    assert c["human"] == 3 and c["class"] == "in view"
    assert c["present_for_s"] == pytest.approx(5 * DT) and c["seen_for_s"] == pytest.approx(5 * DT)
    assert c["human_speed"] == pytest.approx(1.0)
    frames[-4]["human_visible"][:] = False  # hidden again for the last three steps before impact
    frames[-3]["human_visible"][:] = False
    frames[-2]["human_visible"][:] = False
    assert classify_collision(frames)["class"] == "came into view late"


def recorded_entry(enter_step, steps=12):
    """Frames of a replayed crowd (``human_slots``) where the person hit (slot 3) is listed from
    ``enter_step`` on, in view whenever listed, and slot 0 stands far away throughout."""
    path = approach(np.pi / 2, steps)
    frames = []
    for k in range(steps):
        slots = [0, 3] if k >= enter_step else [0]
        pos = {0: [9.0, 9.0], 3: path[k]}
        frames.append({"time": k * DT, "robot_pos": np.zeros(2), "robot_theta": 0.0, "robot_radius": 0.2,
                       "goal": np.array([0.0, 5.0]), "human_pos": np.array([pos[s] for s in slots]),
                       "human_radius": np.full(len(slots), 0.3), "human_slots": np.array(slots),
                       "human_visible": np.array([s == 3 for s in slots])})
    return frames


def test_a_person_who_pops_up_in_a_recording_appeared_late_whatever_the_robot_saw():
    """In view from the moment it is listed, 0.75 s before impact: the recording, not the view,
    kept it from the robot."""
    c = classify_collision(recorded_entry(enter_step=8))
    assert c["class"] == "appeared late" and c["present_for_s"] == pytest.approx(3 * DT)
    assert c["seen_for_s"] == pytest.approx(3 * DT)
    assert classify_collision(recorded_entry(enter_step=7))["class"] == "in view"  # listed 1 s: seen in time


def test_a_collision_in_the_first_second_is_not_a_late_appearance():
    """Simulated humans (and recorded ones listed from the first step) are there from the start."""
    frames = frames_of(approach(np.pi / 2, steps=3), [True] * 3)
    c = classify_collision(frames)
    assert c["present_for_s"] == pytest.approx(2 * DT) and c["class"] == "came into view late"
    assert classify_collision(recorded_entry(enter_step=0, steps=3))["class"] == "came into view late"


def test_one_rule_decides_a_late_appearance_for_fresh_and_stored_cases():
    """Listed for less than 1 s of a longer episode: a pop-up; listed the whole episode, however
    short: there from the start; not kept (an old file): the view decides."""
    assert collision_class(0.0, 2.0, 0.5, 4.0) == "appeared late"
    assert collision_class(0.0, 0.5, 0.5, 0.5) == "came into view late"
    assert collision_class(0.0, 0.25, 0.25, 0.5) == "appeared late"
    assert collision_class(0.0, 2.0, None, 4.0) == "in view"


def test_reclassify_brings_a_stored_file_up_to_the_classes():
    """A failures file written before "appeared late" existed: the times it keeps decide."""
    popped = {"outcome": "collision", "class": "came into view late", "time": 4.0, "last_seen_s": 0.25,
              "seen_for_s": 0.5, "present_for_s": 0.5, "closed_by": "human"}
    from_start = {**popped, "time": 0.5}  # present the whole (short) episode
    old = {**popped, "class": "in view", "seen_for_s": 2.0}
    del old["present_for_s"]
    timeout = {"outcome": "timeout", "class": "stopped"}
    data = {"cases": [popped, from_start, old, timeout], "counts": {}}
    assert reclassify(data) == 1
    assert [c["class"] for c in data["cases"]] == ["appeared late", "came into view late", "in view", "stopped"]
    assert data["counts"]["collision"]["appeared late"] == 1 and data["counts"]["timeout"] == {"stopped": 1}


def test_a_robot_driving_into_a_standing_person_closed_the_gap_itself():
    human = [[2.0, 0.0]] * 8
    robot = [[2.0 - 0.45 - 0.7 * DT * (7 - k), 0.0] for k in range(8)]
    c = classify_collision(frames_of(human, [True] * 8, robot), camera_yaw=0.0)
    assert c["closed_by"] == "robot" and c["robot_speed"] == pytest.approx(0.7)
    assert c["bearing_deg"] == pytest.approx(0.0) and c["class"] == "in view"


def test_the_bearing_is_measured_from_the_camera_axis():
    c = classify_collision(frames_of(approach(np.pi / 2), [False] * 12, theta=np.pi / 2), camera_yaw=-np.pi / 2)
    assert c["bearing_deg"] == pytest.approx(90.0)


def test_timeouts_are_stopped_near_the_goal_or_wandering():
    still = frames_of([[5.0, 5.0]] * 60, [False] * 60)
    assert classify_timeout(still)["class"] == "stopped"
    near = frames_of([[5.0, 5.0]] * 60, [False] * 60, robot_path=[[0.0, 0.1 * k] for k in range(60)])
    near[-1]["robot_pos"] = np.array([0.0, 4.5])
    assert classify_timeout(near)["class"] == "near goal"
    circling = frames_of([[5.0, 5.0]] * 60, [False] * 60,
                         robot_path=[[np.cos(0.3 * k), np.sin(0.3 * k) - 3.0] for k in range(60)])
    assert classify_timeout(circling)["class"] == "wandering"


def test_counts_per_class_and_who_closed_the_gap():
    cases = [{"outcome": "collision", "class": "in view", "closed_by": "robot"},
             {"outcome": "collision", "class": "in view", "closed_by": "human"},
             {"outcome": "timeout", "class": "stopped"}]
    counts = failure_counts(cases)
    assert counts["collision"] == {"in view": 2, "in view, closed by human": 1, "in view, closed by robot": 1}
    assert counts["timeout"] == {"stopped": 1}


def test_the_command_replays_an_evaluations_failures(tmp_path, capsys):
    """ORCA (which ignores nobody but the robot is invisible to humans) on a few FoV 90 cases:
    every failure is re-played with its recorded outcome and classified."""
    from crowdnav_dsrnn.cli import main

    evaluation = tmp_path / "orca.json"
    assert main(["evaluate", "--method", "orca", "--experiment", "fov90", "--episodes", "12", "--out", str(evaluation),
                 "--quiet"]) == 0
    summary = json.loads(evaluation.read_text())
    failed = [r for r in summary["records"] if r["outcome"] != "success"]
    assert failed, "ORCA fails some of the first 12 FoV 90 cases"
    out = tmp_path / "deploy" / "failures" / "orca_sim.json"
    gifs = tmp_path / "gifs"
    assert main(["failures", str(evaluation), "--out", str(out), "--gifs", str(gifs), "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert [c["seed"] for c in data["cases"]] == [r["seed"] for r in failed]
    # One GIF per (outcome, class), of its first case, named after it.
    classes = list(dict.fromkeys((c["outcome"], c["class"]) for c in data["cases"] if c["class"] != "replay differs"))
    drawn = [c for c in data["cases"] if "gif" in c]
    assert [(c["outcome"], c["class"]) for c in drawn] == classes
    assert sorted(p.name for p in gifs.iterdir()) == sorted(Path(c["gif"]).name for c in drawn)
    assert all(Path(c["gif"]).name.startswith(f"fov90_orca_case{c['case']}_") for c in drawn)
    assert all(c["class"] != "replay differs" for c in data["cases"])
    assert sum(data["counts"]["collision"].get(k, 0) for k in
               ("never seen", "left the view", "came into view late", "in view")) == summary["collision_rate"] * 12
    assert "| collision |" in capsys.readouterr().out
    from crowdnav_dsrnn.eval.deploy import deploy_failures_markdown

    section = deploy_failures_markdown(tmp_path)
    assert "### What the robot knew when it failed" in section and "**orca_sim** (fov90, 12 test cases from 0" in section
    assert deploy_failures_markdown(tmp_path / "nowhere") == ""


def test_an_evaluation_without_records_is_a_one_line_error(tmp_path, capsys):
    from crowdnav_dsrnn.cli import main

    path = tmp_path / "bare.json"
    path.write_text(json.dumps({"method": "orca", "sim_config": {}}))
    assert main(["failures", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no per-episode records" in err[0]
