"""The ``fidelity`` switches: each of the reference code's behaviours on a hand-built case, what
the reference does (switch on) against what we do (switch off, the default).

The kernel helpers are called directly where a case needs an exact layout; their first random
draw is predicted from a copy of the environment's RNG stream (with the noise and the attribute
draws switched off, that draw alone sets a human's or the robot's angle).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import (FIDELITY_FLAGS, FIDELITY_PRESETS, FidelityConfig, SimConfig,
                                       fidelity_config, load_sim_config, replace_path, to_dict, with_fidelity)
from crowdnav_dsrnn.sim.observation import HumanMemory, build_observation, view_heading

REFERENCE = FIDELITY_PRESETS["reference"]


def switched(experiment: str, *flags: str, **fields) -> SimConfig:
    """``experiment`` with the switches ``flags`` on and the dotted ``fields`` set."""
    cfg = with_fidelity(load_sim_config(experiment), ",".join(flags) if flags else "ours")
    for dotted, value in fields.items():
        cfg = replace_path(cfg, dotted.replace("__", "."), value)
    return cfg


def first_uniform(seed: int) -> float:
    """The first uniform draw of the stream of episode ``seed`` (the stream itself is untouched)."""
    rng = K.seed_state(seed)[None].copy()
    return K.rng_uniform(rng, 0)


def empty_env(num_slots: int):
    """Arrays of one environment with ``num_slots`` empty human slots and no rings."""
    return dict(r_pos=np.zeros((1, 2)), r_goal=np.zeros((1, 2)), h_pos=np.zeros((1, num_slots, 2)),
                h_vel=np.zeros((1, num_slots, 2)), h_goal=np.zeros((1, num_slots, 2)),
                h_radius=np.full((1, num_slots), 0.3), h_vpref=np.ones((1, num_slots)),
                h_present=np.zeros((1, num_slots), bool), h_static=np.zeros((1, num_slots), bool),
                group_center=np.zeros((1, num_slots + 1, 2)), group_radius=np.zeros((1, num_slots + 1)),
                num_groups=np.zeros(1, np.int64))


def polar(radius: float, angle: float) -> np.ndarray:
    return radius * np.array([math.cos(angle), math.sin(angle)])


# ---------------------------------------------------------------------------------------------
# The switches themselves


def test_the_default_is_ours_and_the_reference_preset_turns_every_switch_on():
    assert SimConfig().fidelity == FidelityConfig() == FIDELITY_PRESETS["ours"]
    assert not any(getattr(SimConfig().fidelity, name) for name in FIDELITY_FLAGS)
    assert all(getattr(REFERENCE, name) for name in FIDELITY_FLAGS)
    for name in ("fov90", "fov180", "fov360", "group10", "group15", "group20"):
        assert load_sim_config(name).fidelity == FidelityConfig()
    assert fidelity_config("heading, timeout") == FidelityConfig(heading=True, timeout=True)
    with pytest.raises(ValueError, match="heading, group_layout"):
        fidelity_config("headings")


def test_a_config_round_trips_its_switches_and_an_old_dict_gets_ours():
    cfg = with_fidelity(load_sim_config("group10"), "reference")
    assert load_sim_config(to_dict(cfg)) == cfg
    old = to_dict(load_sim_config("group10"))
    del old["fidelity"]
    assert load_sim_config(old).fidelity == FidelityConfig()


# ---------------------------------------------------------------------------------------------
# 1. Holonomic heading


def _observe(fixed_heading, robot_vel, robot_theta=math.pi / 2):
    """One FoV-90 observation of humans straight ahead along +x, +y and -y of a robot at the origin."""
    humans = np.array([[[3.0, 0.0], [0.0, 3.0], [0.0, -3.0]]])
    obs, _ = build_observation(np.zeros((1, 2)), np.asarray(robot_vel, float)[None], np.array([robot_theta]), 0.3,
                               1.0, np.array([[5.0, 5.0]]), humans, np.zeros_like(humans), 0.3,
                               np.ones((1, 3), bool), math.radians(90.0), HumanMemory.empty((1, 3)),
                               np.zeros(1), fixed_heading=fixed_heading)
    return obs["robot_node"][0, 6], obs["visible"][0].astype(bool).tolist()


def test_heading_at_rest_reference_faces_plus_x_while_the_node_says_pi_over_2():
    # Reference: theta in the node never changes; the FoV follows atan2(0, 0) = 0.
    theta, visible = _observe(math.pi / 2, (0.0, 0.0))
    assert theta == pytest.approx(math.pi / 2) and visible == [True, False, False]
    # Ours: one heading, pi/2 at the start, for both.
    theta, visible = _observe(None, (0.0, 0.0))
    assert theta == pytest.approx(math.pi / 2) and visible == [False, True, False]


def test_heading_in_motion_reference_looks_along_the_velocity_with_the_node_unchanged():
    theta, visible = _observe(math.pi / 2, (0.0, -1.0), robot_theta=-math.pi / 2)
    assert theta == pytest.approx(math.pi / 2) and visible == [False, False, True]
    theta, visible = _observe(None, (0.0, -1.0), robot_theta=-math.pi / 2)
    assert theta == pytest.approx(-math.pi / 2) and visible == [False, False, True]
    assert view_heading(np.array([[0.0, 0.0], [0.0, 2.0]])).tolist() == pytest.approx([0.0, math.pi / 2])


def test_heading_in_the_simulator_after_a_move_and_a_stop():
    ref, ours = BatchCrowdSim(switched("fov90", "heading"), 1), BatchCrowdSim(switched("fov90"), 1)
    assert ref.fixed_heading == pytest.approx(math.pi / 2) and ours.fixed_heading is None
    thetas = {"ref": [], "ours": []}
    for name, sim in (("ref", ref), ("ours", ours)):
        sim.reset(seeds=[3])
        for action in ((1.0, 0.0), (0.0, 0.0)):
            obs = sim.step(np.array([action]))[0]
            thetas[name].append(float(obs["robot_node"][0, 6]))
        # The simulator's own heading (metrics, rendering, the ROS pose) is ours in both modes.
        assert sim.state.robot_theta[0] == pytest.approx(0.0)
    assert thetas["ref"] == pytest.approx([math.pi / 2, math.pi / 2])
    assert thetas["ours"] == pytest.approx([0.0, 0.0])
    # A unicycle's heading is its pose: the switch leaves it alone.
    assert switched("fov360_unicycle", "heading").fixed_heading is None


def test_heading_in_the_policy_node_follows_its_sim_config():
    from crowdnav_dsrnn.control.controller import PolicyController, PolicyNodeConfig, RobotState
    from crowdnav_dsrnn.control.tracks import HumanDetections

    class Recording:
        def __init__(self):
            self.observations = []

        def reset(self, num_envs):
            pass

        def act(self, obs, done_mask):
            self.observations.append(obs)
            return np.zeros(2)

    from crowdnav_dsrnn.control.controller import Goal

    seen = {}
    for name, flags in (("ref", ("heading",)), ("ours", ())):
        policy = Recording()
        ctl = PolicyController(policy, switched("fov90", *flags), PolicyNodeConfig())
        ctl.set_goal(Goal(0.0, np.array([5.0, 5.0])))
        ctl.update_humans(HumanDetections(0.0, [0, 1], np.array([[3.0, 0.0], [0.0, 3.0]]), np.full(2, 0.3)))
        ctl.update_robot(RobotState(0.0, (0.0, 0.0), (0.0, 0.0), math.pi / 2))
        ctl.step(0.0)
        obs = policy.observations[-1]
        seen[name] = (float(obs["robot_node"][0, 6]), obs["visible"][0, :2].astype(bool).tolist())
    assert seen["ref"][0] == pytest.approx(math.pi / 2) and seen["ref"][1] == [True, False]
    assert seen["ours"][0] == pytest.approx(math.pi / 2) and seen["ours"][1] == [False, True]


# ---------------------------------------------------------------------------------------------
# 2. Group env: rings, moving humans, the robot's start and goal


def _place_robot(cfg: SimConfig, seed: int, rings=(), movers=()):
    """The reference's robot placement among hand-built rings ((centre, radius), ...) and moving
    humans ((position, radius), ...); returns (start, goal, first start angle)."""
    p = K.pack_params(cfg)
    a = empty_env(8)
    for g, (centre, radius) in enumerate(rings):
        a["group_center"][0, g], a["group_radius"][0, g] = centre, radius
    a["num_groups"][0] = len(rings)
    for j, (position, radius) in enumerate(movers):
        a["h_pos"][0, j], a["h_radius"][0, j], a["h_present"][0, j] = position, radius, True
    rng = K.seed_state(seed)[None].copy()
    K._place_group_robot_reference(p, rng, 0, a["r_pos"], a["r_goal"], a["h_pos"], a["h_radius"], a["h_present"],
                                   a["h_static"], a["group_center"], a["group_radius"], a["num_groups"])
    return a["r_pos"][0], a["r_goal"][0], first_uniform(seed) * 2.0 * math.pi


def test_group_layout_reference_rotates_start_then_goal_so_they_need_not_be_antipodal():
    cfg = switched("group10", "group_layout")
    a0 = first_uniform(5) * 2.0 * math.pi
    # A ring on the first start blocks it for two 0.2 rad steps (clearance: ring + robot + 2 x 0.5 m);
    # a ring on the antipode of the start found blocks the goal for three (ring + robot + 4 x 0.5 m).
    rings = [(polar(5.5, a0), 0.5), (polar(5.5, a0 + 0.4 + math.pi), 0.5)]
    start, goal, _ = _place_robot(cfg, 5, rings)
    assert start == pytest.approx(polar(5.5, a0 + 0.4))
    assert goal == pytest.approx(polar(5.5, a0 + 0.4 + math.pi + 0.6))
    assert np.linalg.norm(goal - start) == pytest.approx(11.0 * math.cos(0.3))


def test_group_layout_reference_start_may_touch_the_discomfort_zone_of_a_moving_human():
    cfg = switched("group10", "group_layout")
    a0 = first_uniform(6) * 2.0 * math.pi
    s0 = polar(5.5, a0)
    # 0.1 m between the surfaces: inside the discomfort distance, no overlap: the start stays.
    start, _, _ = _place_robot(cfg, 6, movers=[(s0 * (1 + 0.7 / 5.5), 0.3)])
    assert start == pytest.approx(s0)
    # An overlapping human moves the start on by one step.
    start, _, _ = _place_robot(cfg, 6, movers=[(s0 * (1 + 0.5 / 5.5), 0.3)])
    assert start == pytest.approx(polar(5.5, a0 + 0.2))


def _group_layouts(cfg: SimConfig, seeds):
    sim = BatchCrowdSim(cfg, len(seeds))
    sim.reset(seeds=seeds)
    return sim.state


def _ring_gaps(s):
    """Smallest centre distance minus both radii between two rings of each environment."""
    gaps = []
    for i in range(len(s.num_groups)):
        c, r = s.group_center[i, :s.num_groups[i]], s.group_radius[i, :s.num_groups[i]]
        d = np.linalg.norm(c[:, None] - c[None], axis=-1) - r[:, None] - r[None]
        np.fill_diagonal(d, np.inf)
        gaps.append(d.min())
    return np.array(gaps)


def _movers_to_robot(s):
    """Smallest surface distance of a moving human's start to the robot's start or goal (inf: none)."""
    moving = s.human_present & ~s.human_static
    out = np.full(len(moving), np.inf)
    for i in range(len(moving)):
        pos, rad = s.human_pos[i, moving[i]], s.human_radius[i, moving[i]]
        for point in (s.robot_pos[i], s.robot_goal[i]):
            if len(pos):
                out[i] = min(out[i], (np.linalg.norm(pos - point, axis=-1) - rad - 0.3).min())
    return out


def test_group_layout_over_many_episodes_reference_against_ours():
    seeds = list(range(300))
    ref = _group_layouts(switched("group20", "group_layout"), seeds)
    ours = _group_layouts(switched("group20"), seeds)
    member = 2 * 0.3
    # Rings: the reference keeps 2 member radii between them, we add the discomfort distance.
    assert (_ring_gaps(ref) >= member - 1e-9).all() and (_ring_gaps(ref) < member + 0.25).any()
    assert (_ring_gaps(ours) >= member + 0.25 - 1e-9).all()
    # Start and goal: antipodal for us, not always for the reference.
    assert np.allclose(ours.robot_goal, -ours.robot_pos)
    assert not np.allclose(ref.robot_goal, -ref.robot_pos)
    for s, start_margin, goal_margin in ((ref, 0.3 + 1.0, 0.3 + 2.0), (ours, 0.3 + 0.3 + 0.25, 0.3 + 0.3 + 0.25)):
        for i in range(len(seeds)):
            c, r = s.group_center[i, :s.num_groups[i]], s.group_radius[i, :s.num_groups[i]]
            assert (np.linalg.norm(c - s.robot_pos[i], axis=-1) > r + start_margin - 1e-9).all()
            assert (np.linalg.norm(c - s.robot_goal[i], axis=-1) > r + goal_margin - 1e-9).all()
    # Moving humans: ours keep the discomfort distance to the robot's start and goal; the
    # reference's may come closer, only the start never overlaps one.
    assert (_movers_to_robot(ours) >= 0.25 - 1e-9).all()
    assert (_movers_to_robot(ref) < 0.25).any()


def test_group_layout_reference_moving_humans_clear_the_rings_and_each_other():
    s = _group_layouts(switched("group20", "group_layout"), list(range(100)))
    for i in range(100):
        c, r = s.group_center[i, :s.num_groups[i]], s.group_radius[i, :s.num_groups[i]]
        moving = s.human_present[i] & ~s.human_static[i]
        pos, rad = s.human_pos[i, moving], s.human_radius[i, moving]
        assert (np.linalg.norm(pos[:, None] - c[None], axis=-1) > r[None] + rad[:, None] + 2 * 0.5).all()
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) - rad[:, None] - rad[None]
        np.fill_diagonal(d, np.inf)
        assert (d > 0).all()
        assert np.allclose(s.human_goal[i, moving], -pos)


# ---------------------------------------------------------------------------------------------
# 3. FoV env: a human's first goal


@pytest.mark.parametrize("reference", [True, False])
def test_first_goal_on_the_robots_goal(reference):
    flags = ("first_goals",) if reference else ()
    cfg = switched("fov90", *flags, humans__randomize_attributes=False, humans__start_noise=0.0)
    p = K.pack_params(cfg)
    seed = 11
    candidate = polar(6.0, first_uniform(seed) * 2.0 * math.pi)
    a = empty_env(5)
    # The robot starts in the middle; its goal is exactly the opposite point of the first candidate.
    a["r_goal"][0] = -candidate
    rng = K.seed_state(seed)[None].copy()
    K._spawn_circle_crosser(p, rng, 0, 0, a["r_pos"], a["r_goal"], a["h_pos"], a["h_vel"], a["h_goal"],
                            a["h_radius"], a["h_vpref"], a["h_present"], a["h_static"])
    to_goal = np.linalg.norm(a["h_goal"][0, 0] - a["r_goal"][0]) - 0.3 - 0.3
    if reference:
        # Only the start is checked: the human aims at the robot's goal.
        assert a["h_pos"][0, 0] == pytest.approx(candidate) and to_goal == pytest.approx(-0.6)
    else:
        assert not np.allclose(a["h_pos"][0, 0], candidate) and to_goal >= 0.25


# ---------------------------------------------------------------------------------------------
# 4. Goal re-draws


def _clear(cfg: SimConfig, goal, a, j=0) -> bool:
    return bool(K._goal_is_clear(K.pack_params(cfg), 0, j, float(goal[0]), float(goal[1]), a["r_pos"], a["r_goal"],
                                 a["h_pos"], a["h_goal"], a["h_radius"], a["h_present"], a["h_static"],
                                 a["group_center"], a["group_radius"], a["num_groups"]))


def test_goal_redraws_fov_env_reference_keeps_away_from_the_robot_and_its_goal():
    ref, ours = switched("fov90", "goal_redraws"), switched("fov90")
    a = empty_env(5)
    a["r_pos"][0], a["r_goal"][0] = (6.0, 0.0), (-6.0, 0.0)
    a["h_present"][0, :2] = True
    a["h_pos"][0, 0], a["h_goal"][0, 0] = (0.0, -6.0), (0.0, 6.0)
    a["h_pos"][0, 1], a["h_goal"][0, 1] = (0.0, 5.0), (0.0, -5.0)
    # Near the robot (0.1 m of surface distance), near its goal, near another human's position.
    for goal in ((6.0, 0.7), (-6.0, -0.7), (0.5, 5.0)):
        assert not _clear(ref, goal, a) and _clear(ours, goal, a)
    # Near another human's goal: both reject; far from everything: both accept.
    assert not _clear(ref, (0.5, -5.0), a) and not _clear(ours, (0.5, -5.0), a)
    assert _clear(ref, (4.0, 4.0), a) and _clear(ours, (4.0, 4.0), a)


def test_goal_redraws_group_env_reference_clears_the_rings_and_the_movers_it_included():
    ref, ours = switched("group10", "goal_redraws"), switched("group10")
    a = empty_env(6)
    # One ring of 4 static members, radius 0.4, centred at the origin; one moving human, slot 4.
    a["group_center"][0, 0], a["group_radius"][0, 0], a["num_groups"][0] = (0.0, 0.0), 0.4, 1
    for m in range(4):
        a["h_pos"][0, m] = a["h_goal"][0, m] = polar(0.4, m * math.pi / 2)
    a["h_present"][0, :5], a["h_static"][0, :4] = True, True
    a["h_pos"][0, 4], a["h_goal"][0, 4] = (5.0, 0.0), (-5.0, 0.0)
    # 1.6 m from the centre: within ring + own radius + 2 x 0.5 m (1.7 m), yet 0.6 m of surface
    # distance from the nearest member (ours needs 0.25 m).
    assert not _clear(ref, (1.6, 0.0), a, j=4) and _clear(ours, (1.6, 0.0), a, j=4)
    # On the human's own position: the reference counts it as a mover to avoid.
    assert not _clear(ref, (5.1, 0.0), a, j=4) and _clear(ours, (5.1, 0.0), a, j=4)
    # The robot is never checked in the Group env.
    a["r_pos"][0] = (3.0, 3.0)
    assert _clear(ref, (3.0, 3.2), a, j=4)


def test_goal_redraws_change_the_episode_only_with_the_switch():
    def run(cfg):
        sim = BatchCrowdSim(cfg, 4)
        sim.reset(seeds=range(4))
        goals = []
        for _ in range(100):
            sim.step(np.zeros((4, 2)))
            goals.append(sim.state.human_goal.copy())
        return np.array(goals)

    ours, again = run(switched("fov360")), run(switched("fov360"))
    assert np.array_equal(ours, again)
    assert not np.array_equal(ours, run(switched("fov360", "goal_redraws")))


# ---------------------------------------------------------------------------------------------
# 5. Timeout


def test_timeout_reference_wins_over_collision_and_success_and_comes_at_49_s():
    ref, ours = switched("fov90", "timeout"), switched("fov90")
    p_ref, p_ours = K.pack_params(ref), K.pack_params(ours)
    # A collision on the last step, and a success on it.
    assert K.step_reward(p_ref, -0.1, 3.0, 3.2, True)[0] == K.TIMEOUT
    assert K.step_reward(p_ours, -0.1, 3.0, 3.2, True)[0] == K.COLLISION
    assert K.step_reward(p_ref, 1.0, 0.1, 0.3, True)[0] == K.TIMEOUT
    assert K.step_reward(p_ours, 1.0, 0.1, 0.3, True)[0] == K.SUCCESS
    # Before the limit the order is the same.
    assert K.step_reward(p_ref, -0.1, 3.0, 3.2, False)[0] == K.COLLISION
    assert (ref.max_steps, ours.max_steps) == (196, 200)


@pytest.mark.parametrize("flags, steps", [(("timeout",), 196), ((), 200)])
def test_timeout_of_a_robot_that_never_moves(flags, steps):
    # No humans: nothing but the clock can end the episode.
    sim = BatchCrowdSim(switched("fov360", *flags, humans__num_humans=0), 1)
    sim.reset(seeds=[0])
    outcome = K.RUNNING
    while outcome == K.RUNNING:
        outcome = int(sim.step(np.zeros((1, 2)))[4][0])
    assert outcome == K.TIMEOUT and sim.state.steps[0] == steps
    assert sim.state.time[0] == pytest.approx(steps * 0.25)


# ---------------------------------------------------------------------------------------------
# A model keeps its heading rule; the commands take --fidelity


def _model(tmp_path, tiny_network, sim_config: SimConfig, name: str, drop_fidelity: bool = False):
    import torch

    from crowdnav_dsrnn.rl.checkpoint import checkpoint_payload

    payload = checkpoint_payload(tiny_network(), sim_config, config={"experiment": "fov90"}, global_step=0,
                                 update=0, kind="model")
    if drop_fidelity:  # as written before the switches existed
        del payload["sim_config"]["fidelity"]
    torch.save(payload, tmp_path / name)
    return tmp_path / name


def test_a_model_plays_with_the_heading_rule_it_was_trained_with(tmp_path, tiny_network):
    from crowdnav_dsrnn.methods import load_method

    ours = _model(tmp_path, tiny_network, switched("fov90"), "ours.pt")
    old = _model(tmp_path, tiny_network, switched("fov90"), "old.pt", drop_fidelity=True)
    ref = _model(tmp_path, tiny_network, switched("fov90", "heading"), "ref.pt")
    for path in (ours, old):
        played = load_method(path, None, fidelity="reference").sim_config
        assert played.fidelity == dataclasses.replace(REFERENCE, heading=False)
        assert load_method(path, "fov180", fidelity="reference").sim_config.fidelity.heading is False
    assert load_method(ref, None).sim_config.fidelity == FidelityConfig(heading=True)
    assert load_method(ref, "fov90", fidelity="ours").sim_config.fidelity == FidelityConfig(heading=True)
    assert load_method(ref, switched("fov90")).sim_config.fixed_heading == pytest.approx(math.pi / 2)
    # A baseline has no convention of its own: the command line's switches hold.
    assert load_method("orca", "fov90", fidelity="heading").sim_config.fidelity == FidelityConfig(heading=True)


def test_the_graph_writes_the_switches_with_the_models_heading_rule():
    from crowdnav_dsrnn.graph import graph_experiment

    trained = to_dict(switched("fov90"))
    cfg = graph_experiment(trained, None, "reference")
    assert cfg.robot.fov_deg == 90.0 and cfg.fidelity == dataclasses.replace(REFERENCE, heading=False)
    assert graph_experiment(None, "group10", "reference").fidelity == REFERENCE
    assert graph_experiment(None, None, "timeout").scenario == "fov"


def test_train_takes_fidelity_as_a_field_and_single_switches_through_sim():
    from crowdnav_dsrnn.rl.ppo import load_train_config, sim_config_of

    assert sim_config_of(load_train_config(None, ["fidelity=reference"])).fidelity == REFERENCE
    one = sim_config_of(load_train_config(None, ["sim.fidelity.goal_redraws=true"]))
    assert one.fidelity == FidelityConfig(goal_redraws=True)
    assert sim_config_of(load_train_config(None)).fidelity == FidelityConfig()
    with pytest.raises(ValueError, match="fidelity"):
        load_train_config(None, ["fidelity=everything"])


def test_evaluate_and_sim_take_fidelity(tmp_path):
    from crowdnav_dsrnn.cli import main

    out = tmp_path / "orca.json"
    assert main(["evaluate", "--method", "orca", "--experiment", "fov90", "--fidelity", "reference", "--episodes",
                 "2", "--num-envs", "2", "--quiet", "--out", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["sim_config"]["fidelity"] == to_dict(REFERENCE)
    assert main(["sim", "--policy", "orca", "--fidelity", "timeout,heading", "--no-png", "--out",
                 str(tmp_path)]) == 0
    assert main(["evaluate", "--method", "orca", "--fidelity", "bogus", "--episodes", "1", "--quiet"]) == 2


# ---------------------------------------------------------------------------------------------
# 6. Collisions between sampled states


@pytest.mark.parametrize("reference", [True, False])
def test_a_human_grazing_the_robot_between_two_states(reference):
    flags = ("sampled_collisions",) if reference else ()
    cfg = switched("fov360", *flags, humans__num_humans=1, humans__randomize_attributes=False)
    sim = BatchCrowdSim(cfg, 1)
    sim.reset(seeds=[0])
    s = sim.state
    # Robot (0.3 m) and human (0.3 m) pass each other at 0.56 m between centres, each at 1 m/s:
    # 0.013 m apart at both ends of the step, overlapping by 0.04 m half-way through it.
    s.robot_pos[0], s.robot_goal[0], s.prev_goal_dist[0] = (0.0, 0.0), (-5.0, 0.0), 5.0
    s.human_pos[0, 0], s.human_goal[0, 0] = (-0.25, 0.56), (6.0, 0.56)
    outcome = int(sim.step(np.array([[-1.0, 0.0]]))[4][0])
    assert s.human_pos[0, 0] == pytest.approx((0.0, 0.56))
    end_gap = math.hypot(0.25, 0.56) - 0.6
    if reference:
        assert outcome == K.RUNNING and sim.min_dist[0] == pytest.approx(end_gap)
    else:
        assert outcome == K.COLLISION and sim.min_dist[0] == pytest.approx(0.56 - 0.6)


def test_reference_command_writes_the_grid_per_flag_and_the_report_section(tmp_path, capsys):
    """crowdnav reference: ORCA on fov90 under the reference rules and under each switch alone, on
    the same cases as our rules' file; the section shows the change from ours per switch."""
    import json

    from crowdnav_dsrnn.cli import main
    from crowdnav_dsrnn.eval.reference import reference_markdown
    from crowdnav_dsrnn.sim.config import FIDELITY_FLAGS

    results = tmp_path / "results"
    assert main(["evaluate", "--method", "orca", "--experiment", "fov90", "--episodes", "8", "--quiet",
                 "--out", str(results / "fov90" / "orca.json")]) == 0
    args = ["reference", "--per-flag", "--methods", "orca", "--experiments", "fov90", "--episodes", "8",
            "--results", str(results), "--quiet"]
    assert main(args) == 0
    ours = json.loads((results / "fov90" / "orca.json").read_text())
    ref = json.loads((results / "reference" / "fov90" / "orca.json").read_text())
    assert ref["sim_config"]["fidelity"] == {flag: True for flag in FIDELITY_FLAGS}
    assert ref["fidelity_preset"] == "reference" and [r["seed"] for r in ref["records"]] == list(range(1000, 1008))
    for flag in FIDELITY_FLAGS:
        alone = json.loads((results / "reference" / flag / "fov90" / "orca.json").read_text())
        assert alone["sim_config"]["fidelity"] == {f: f == flag for f in FIDELITY_FLAGS}
    capsys.readouterr()
    assert main(args) == 0
    assert "is up to date" in capsys.readouterr().out  # nothing to do, and it says so
    text = reference_markdown(results)
    row = next(line for line in text.splitlines() if line.startswith("| ORCA |"))
    assert f"{ref['success_rate']:.2f}, {ref['nav_time_s']:.2f} s ({ref['success_rate'] - ours['success_rate']:+.2f})" in row
    assert all(f"| `{flag}` |" in text for flag in FIDELITY_FLAGS)
    rows = {line.split("|")[1].strip(" `"): line for line in text.splitlines() if line.startswith("| `")}
    heading = json.loads((results / "reference" / "heading" / "fov90" / "orca.json").read_text())
    change = heading["success_rate"] - ours["success_rate"]
    assert f"{change:+.3f}, " in rows["heading"]
    assert (f"largest {change:+.3f} (FoV 90°)" in rows["heading"]) == (change != 0)
    assert "not yet" in rows["group_layout"]  # the Group env's layout cannot change a FoV case
    assert reference_markdown(tmp_path / "none") == ""


def test_a_reference_cell_is_stale_when_another_model_took_its_place_at_the_same_step(tmp_path, monkeypatch):
    import json
    from types import SimpleNamespace

    import crowdnav_dsrnn.eval.evaluate as evaluate_mod
    import crowdnav_dsrnn.methods as methods_mod
    from crowdnav_dsrnn.eval.reference import evaluate_reference

    played = []
    monkeypatch.setattr(methods_mod, "load_method", lambda spec, *a: SimpleNamespace(
        meta={"global_step": 864000}, extra={}, policy=None, sim_config=None))

    def fake_evaluate(policy, cfg, method, experiment, episodes, progress, extra):
        played.append(extra["model"])
        return {"method": method, "experiment": experiment, "episodes": episodes, "success_rate": 1.0,
                "collision_rate": 0.0, "timeout_rate": 0.0, "nav_time_s": 10.0, **extra}

    monkeypatch.setattr(evaluate_mod, "evaluate", fake_evaluate)
    cell = [("dsrnn", "fov180", "models/dsrnn_fov180_lr4e-5.pt")]
    evaluate_reference(cell, tmp_path, ["reference"], 500, progress=False)
    evaluate_reference(cell, tmp_path, ["reference"], 500, progress=False)  # current: not played again
    # The grid's new model stopped at the same step count as the one before it: played anew.
    evaluate_reference([("dsrnn", "fov180", "models/dsrnn_fov180_lr4e-5_anneal.pt")], tmp_path, ["reference"], 500,
                       progress=False)
    assert played == ["models/dsrnn_fov180_lr4e-5.pt", "models/dsrnn_fov180_lr4e-5_anneal.pt"]
    saved = json.loads((tmp_path / "reference" / "fov180" / "dsrnn.json").read_text())
    assert saved["model"] == "models/dsrnn_fov180_lr4e-5_anneal.pt"
