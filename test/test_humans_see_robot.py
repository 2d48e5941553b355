"""Humans who see the robot (issue 34): the reference's ``robot.visible``, our attention model, the
social cost, and the ``--humans`` switch; the paper's invisible humans unchanged.

Hand-built scenes start from a reset environment whose state arrays are then overwritten.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import (AttentionConfig, HumanConfig, SimConfig, load_sim_config, replace_path,
                                       with_humans)

ROOT = Path(__file__).resolve().parents[1]


def scene(awareness: str, *, robot=(0.0, 0.0), human=(4.0, 0.2), human_goal=(-6.0, 0.2), num_envs: int = 1,
          **attention) -> BatchCrowdSim:
    """One human walking at the robot, which stands still at ``robot`` (FoV env, fixed attributes,
    no goal changes)."""
    cfg = with_humans(load_sim_config("fov360"), awareness)
    cfg = dataclasses.replace(cfg, humans=dataclasses.replace(
        cfg.humans, num_humans=1, randomize_attributes=False, goal_change_chance=0.0,
        attention=dataclasses.replace(cfg.humans.attention, **attention)))
    sim = BatchCrowdSim(cfg, num_envs)
    sim.reset(seeds=list(range(3, 3 + num_envs)))
    s = sim.state
    s.robot_pos[:] = robot
    s.robot_goal[:] = (robot[0], robot[1] + 10.0)
    s.robot_vel[:] = 0.0
    s.human_pos[:, 0] = human
    s.human_goal[:, 0] = human_goal
    s.human_vel[:, 0] = 0.0
    return sim


def walk(sim: BatchCrowdSim, steps: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """The human's positions (steps, B, 2) and the awareness before each step, the robot at rest."""
    positions, aware = [], []
    for _ in range(steps):
        sim.step(np.zeros((sim.num_envs, 2)))
        positions.append(sim.state.human_pos[:, 0].copy())
        aware.append(sim.attention.aware[:, 0].copy())
    return np.array(positions), aware


def test_a_visible_robot_is_avoided_as_the_reference_human_avoids_it():
    invisible, _ = walk(scene("invisible"), 12)
    visible, aware = walk(scene("visible"), 12)
    # The reference's human walks straight through an invisible robot...
    assert np.allclose(invisible[:, 0, 1], 0.2)
    # ...and steps aside from a visible one, keeping clear of it (ORCA with the robot as a neighbour).
    assert visible[-1, 0, 1] > 0.5
    gaps = np.linalg.norm(visible[:, 0], axis=-1) - 0.3 - 0.3
    assert gaps.min() > 0.0
    assert all(a.all() for a in aware)


def test_the_robot_is_one_more_orca_agent_with_the_humans_inflation():
    """The human's first velocity equals ORCA's for two agents: the human and the robot."""
    from crowdnav_dsrnn.sim.orca import orca_velocity

    sim = scene("visible", human=(1.6, 0.1), human_goal=(-6.0, 0.1))
    sim.state.robot_vel[:] = (0.3, 0.0)
    cfg = sim.config
    inflate = cfg.humans.orca.safety_space + cfg.humans.orca.radius_margin
    expected, _ = orca_velocity(0, np.array([[1.6, 0.1], [0.0, 0.0]]), np.array([[0.0, 0.0], [0.3, 0.0]]),
                                np.array([cfg.humans.radius + inflate, cfg.robot.radius + inflate]),
                                np.array([-1.0, 0.0]), cfg.humans.v_pref, time_step=cfg.time_step)
    sim.step(np.zeros((1, 2)))
    assert np.allclose(sim.state.human_vel[0, 0], expected)
    # Without the robot the human would have walked straight at 1 m/s: that is the counterfactual.
    assert np.allclose(sim.free_velocity[0, 0], (-1.0, 0.0))


def test_attentive_humans_see_only_ahead_and_within_range():
    ahead, _ = walk(scene("attentive", reaction_time=0.0, inattentive_fraction=0.0), 1)
    behind = scene("attentive", reaction_time=0.0, inattentive_fraction=0.0, human=(-2.0, 0.2),
                   human_goal=(-8.0, 0.2))
    far = scene("attentive", reaction_time=0.0, inattentive_fraction=0.0, human=(8.0, 0.2), human_goal=(-6.0, 0.2))
    _, aware_ahead = walk(scene("attentive", reaction_time=0.0, inattentive_fraction=0.0), 1)
    _, aware_behind = walk(behind, 4)
    _, aware_far = walk(far, 4)
    assert aware_ahead[0][0]
    assert not any(a[0] for a in aware_behind)  # the robot is behind the human's back
    assert not aware_far[0][0]  # 8 m away: beyond the 5 m noticing range
    assert AttentionConfig().range == 5.0 and AttentionConfig().fov_deg == 180.0


def test_attentive_humans_react_after_the_delay_and_forget_once_the_robot_is_behind():
    sim = scene("attentive", reaction_time=0.6, forget_time=0.5, inattentive_fraction=0.0)
    _, aware = walk(sim, 3)
    # In view from the first step; 0.6 s is 3 steps of 0.25 s, so the human reacts in the fourth.
    assert [a[0] for a in aware] == [False, False, False]
    _, aware = walk(sim, 1)
    assert aware[0][0]
    # Walk the human past the robot and keep it walking away: the robot ends up behind it.
    sim.state.human_pos[0, 0] = (-1.5, 0.2)
    _, aware = walk(sim, 4)
    assert aware[0][0]  # still remembered while out of view for less than forget_time
    assert not aware[-1][0]  # forgotten 0.5 s (2 steps) after it left the view


def test_the_inattentive_fraction_never_notices_and_is_drawn_per_human():
    sim = scene("attentive", reaction_time=0.0, inattentive_fraction=0.3, num_envs=400)
    _, aware = walk(sim, 1)
    blind = sim.attention.blind[:, 0]
    assert np.array_equal(aware[0], ~blind)
    # 400 draws at 0.3: within 4 standard deviations (sqrt(400 * 0.3 * 0.7) = 9.2).
    assert abs(int(blind.sum()) - 120) < 37
    none = scene("attentive", reaction_time=0.0, inattentive_fraction=0.0, num_envs=50)
    every = scene("attentive", reaction_time=0.0, inattentive_fraction=1.0, num_envs=50)
    assert walk(none, 1)[1][0].all() and not walk(every, 1)[1][0].any()


@pytest.mark.parametrize("experiment", ["fov360", "group10", "turtlebot"])
def test_a_case_is_a_pure_function_of_its_seed(experiment):
    """The same case alone and inside a bigger batch (another slot, other neighbours) plays the same."""
    cfg = with_humans(load_sim_config(experiment), "attentive")

    def play(seeds, index):
        sim = BatchCrowdSim(cfg, len(seeds))
        sim.reset(seeds=seeds)
        trace = []
        for _ in range(40):
            sim.step(np.tile([[0.5, 0.2]], (len(seeds), 1)))
            trace.append((sim.state.human_pos[index].copy(), sim.attention.aware[index].copy()))
        return trace

    alone, batched = play([1007], 0), play([5, 1007, 9], 1)
    for (pos_a, aware_a), (pos_b, aware_b) in zip(alone, batched):
        assert np.array_equal(pos_a, pos_b) and np.array_equal(aware_a, aware_b)


def test_group_members_stay_put_and_the_unicycle_robot_is_avoided():
    cfg = with_humans(load_sim_config("group10"), "visible")
    sim = BatchCrowdSim(cfg, 4)
    sim.reset(seeds=[1000, 1001, 1002, 1003])
    static = sim.state.human_static.copy()
    start = sim.state.human_pos.copy()
    for _ in range(20):
        sim.step(np.tile([[0.5, 0.0]], (4, 1)))
    assert static.any()
    assert np.array_equal(sim.state.human_pos[static], start[static])
    assert not sim.attention.aware[static].any()
    uni = replace_path(with_humans(load_sim_config("fov360"), "visible"), "robot.kinematics", "unicycle")
    sim = BatchCrowdSim(uni, 2)
    sim.reset(seeds=[1000, 1001])
    for _ in range(10):
        sim.step(np.tile([[0.1, 0.0]], (2, 1)))
    assert sim.attention.aware[sim.state.human_present].all()


def test_invisible_humans_replay_the_committed_paper_results_bit_for_bit():
    """The paper's protocol is untouched: ORCA-as-robot on FoV 90's first test cases gives the
    committed records exactly, with no social-cost keys."""
    from crowdnav_dsrnn.eval.evaluate import evaluate
    from crowdnav_dsrnn.methods import load_method

    committed = json.loads((ROOT / "results" / "fov90" / "orca.json").read_text())
    method = load_method("orca", "fov90")
    assert method.sim_config.humans.awareness == "invisible"
    summary = evaluate(method.policy, method.sim_config, method="orca", experiment="fov90", episodes=50,
                       num_envs=50, progress=False)
    assert summary["human_awareness"] == "invisible"
    for ours, theirs in zip(summary["records"], committed["records"][:50]):
        assert "humans_disturbed" not in ours
        # The discounted return's last bit differs on this machine from the committed run's before
        # and after this change alike (numpy's vectorised power); every other field is exact.
        exact = [k for k in theirs if k in ours and k != "discounted_return"]
        assert {k: ours[k] for k in exact} == {k: theirs[k] for k in exact}
        assert ours["discounted_return"] == pytest.approx(theirs["discounted_return"], rel=1e-12, abs=1e-12)


def test_evaluations_among_humans_who_see_the_robot_report_the_social_cost(tmp_path):
    from crowdnav_dsrnn.cli import main

    out = tmp_path / "orca_attentive.json"
    assert main(["evaluate", "--method", "orca", "--experiment", "fov90", "--humans", "attentive",
                 "--episodes", "4", "--num-envs", "4", "--quiet", "--out", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["human_awareness"] == "attentive"
    assert summary["sim_config"]["humans"]["awareness"] == "attentive"
    for key in ("humans_disturbed_per_episode", "extra_time_per_disturbed_s", "extra_path_per_disturbed_m",
                "min_dist_m"):
        assert key in summary
    assert all("humans_disturbed" in r for r in summary["records"])
    assert summary["humans_disturbed_per_episode"] > 0.0


def test_the_social_cost_of_a_hand_built_detour():
    """A visible human who steps aside is disturbed, loses time and walks extra; an invisible
    world has no such keys at all."""
    from crowdnav_dsrnn.sim.metrics import EpisodeMeter

    sim = scene("visible")
    meter = EpisodeMeter(sim)
    for _ in range(10):
        meter.before_step()
        _, reward, *_ = sim.step(np.zeros((1, 2)))
        meter.after_step(reward)
    record = meter.record(0, 3, 0)
    assert record["humans_disturbed"] == 1
    assert record["disturbed_extra_time"] > 0.0 and record["disturbed_extra_path"] > 0.0
    assert "humans_disturbed" not in EpisodeMeter(scene("invisible")).record(0, 3, 0)


def test_the_switch_reaches_the_simulator_in_every_command(tmp_path):
    import gymnasium as gym

    import crowdnav_dsrnn  # noqa: F401  (registers the ids)
    from crowdnav_dsrnn.cli import build_parser
    from crowdnav_dsrnn.eval.deploy import deploy_dir
    from crowdnav_dsrnn.graph import graph_experiment
    from crowdnav_dsrnn.methods import load_method
    from crowdnav_dsrnn.rl.ppo import load_train_config, sim_config_of

    parser = build_parser()
    for command in (["evaluate", "--method", "orca"], ["graph"], ["deploy"], ["sim"], ["real-crowds"]):
        assert parser.parse_args([*command, "--humans", "attentive"]).humans == "attentive"
        assert parser.parse_args(command).humans is None
    env = gym.make("CrowdNav-FoV90-v0", humans="visible")
    assert env.unwrapped.sim.config.humans.awareness == "visible"
    assert gym.make("CrowdNav-FoV90-v0").unwrapped.sim.config.humans.awareness == "invisible"
    assert load_method("orca", "turtlebot", humans="attentive").sim_config.humans.awareness == "attentive"
    assert load_method("dsrnn_turtlebot.pt", humans="visible").sim_config.humans.awareness == "visible"
    assert load_method("dsrnn_turtlebot.pt").sim_config.humans.awareness == "invisible"
    assert graph_experiment(None, "fov90", None, "attentive").humans.awareness == "attentive"
    assert deploy_dir("attentive") == "results/deploy/attentive" and deploy_dir(None) == "results/deploy"
    cfg = load_train_config(ROOT / "config" / "train" / "turtlebot_attentive.yaml")
    assert sim_config_of(cfg).humans.awareness == "attentive"
    assert sim_config_of(load_train_config(None)).humans.awareness == "invisible"


@pytest.mark.parametrize("field, value, message", [
    ("awareness", "sometimes", "humans.awareness must be one of invisible, visible, attentive"),
    ("attention.reaction_time", -0.5, "humans.attention.reaction_time must be a finite number >= 0"),
    ("attention.inattentive_fraction", 1.5, "humans.attention.inattentive_fraction must be in [0, 1]"),
    ("attention.fov_deg", 0.0, "humans.attention.fov_deg must be in (0, 360]"),
    ("attention.range", math.nan, "humans.attention.range must be a finite number >= 0"),
])
def test_bad_values_are_refused_with_one_line(field, value, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
                       .replace("]", r"\]")) as exc:
        replace_path(SimConfig(), f"humans.{field}", value)
    assert "\n" not in str(exc.value)


def test_bad_modes_on_the_command_line_are_one_line_errors(capsys):
    from crowdnav_dsrnn.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--method", "orca", "--humans", "sometimes"])
    assert exc.value.code == 2
    assert "invalid choice: 'sometimes'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--humans must be one of"):
        with_humans(SimConfig(), "sometimes")
    assert HumanConfig().awareness == "invisible"


def test_the_report_labels_its_tables_with_the_humans_and_lists_the_attentive_grid():
    from crowdnav_dsrnn.eval.seen import load_seen, seen_dir

    text = (ROOT / "results" / "README.md").read_text()
    assert "among humans who never see the robot (`--humans invisible`, the paper's protocol)" in text
    seen = load_seen(seen_dir(ROOT / "results", "attentive"))
    assert len(seen) == 42  # the paper's grid: 7 methods x 6 experiments
    assert "### Humans: attentive" in text
    for r in seen.values():
        assert r["human_awareness"] == "attentive" and r["episodes"] == 500
        assert f"{r['success_rate']:.3f} / {r['collision_rate']:.3f}" in text
        assert f"{r['humans_disturbed_per_episode']:.2f}, {r['extra_time_per_disturbed_s']:.2f} s" in text


def _replay_walker(tmp_path, awareness: str, **attention):
    """A recorded person walking straight along +x for 80 s, the robot standing on their path."""
    from crowdnav_dsrnn.sim.recordings import ReplayConfig
    from crowdnav_dsrnn.sim.replay import replay_sim_config

    path = tmp_path / "walker.txt"
    rows = [(10 * k, 1.0, -30.0 + 1.2 * 0.4 * k, 0.0) for k in range(200)]
    path.write_text("".join(f"{f}\t{p}\t{x}\t{y}\n" for f, p, x, y in rows))
    base = with_humans(load_sim_config("fov360"), awareness)
    base = dataclasses.replace(base, humans=dataclasses.replace(
        base.humans, attention=dataclasses.replace(base.humans.attention, **attention)))
    sim = BatchCrowdSim(replay_sim_config(base, ReplayConfig(source=str(path))), 1)
    sim.reset(seeds=[1000])
    slot = int(np.flatnonzero(sim.frames.present[0].any(axis=0))[0])
    recorded = sim.frames.position[0, :, slot]
    # The robot stands on the path 6 s ahead of the person, its goal behind it.
    sim.state.robot_pos[0] = recorded[24] + [0.0, 0.05]
    sim.state.robot_goal[0] = recorded[24] + [0.0, 9.0]
    return sim, slot, recorded


def test_recorded_people_follow_their_recording_exactly_unless_they_notice_the_robot(tmp_path):
    sim, slot, recorded = _replay_walker(tmp_path, "invisible")
    for k in range(1, 40):
        sim.step(np.zeros((1, 2)))
        if sim.outcome[0]:
            break
        assert np.array_equal(sim.state.human_pos[0, slot], recorded[k])
    assert sim.outcome[0] == 2  # walked into the robot, as the recording says


def test_a_recorded_person_who_notices_the_robot_leaves_the_recording_and_rejoins_it(tmp_path):
    sim, slot, recorded = _replay_walker(tmp_path, "attentive", reaction_time=0.0, inattentive_fraction=0.0)
    off, back = [], []
    for k in range(1, 60):
        sim.step(np.zeros((1, 2)))
        gap = float(np.linalg.norm(sim.state.human_pos[0, slot] - recorded[k]))
        off.append(gap)
        back.append(bool(sim.attention.off_path[0, slot]))
    assert sim.outcome[0] == 0  # nobody walked into the robot
    assert max(off) > 0.3 and any(back)  # stepped aside, off the recording
    assert off[-1] == 0.0 and not back[-1]  # and back on it, exactly, once past
    # The social cost is measured against the recording.
    assert sim.free_velocity.shape == sim.state.human_vel.shape
