"""The Deep V-Learning baselines (issue 15): planner core, value networks, imitation and RL."""

from __future__ import annotations

import csv
import dataclasses
import math
import pickle

import numpy as np
import pytest
import torch

from crowdnav_dsrnn.methods import load_method
from crowdnav_dsrnn.policies.value_planner import (JointState, PlannerConfig, ValuePlanner, ValuePlannerPolicy,
                                                   VelocityEstimator, constant_velocity, holonomic_actions,
                                                   monte_carlo_values)
from crowdnav_dsrnn.rl import dvl
from crowdnav_dsrnn.rl.checkpoint import load_policy, save_checkpoint
from crowdnav_dsrnn.rl.value_networks import (ValueNetworkConfig, build_value_network, linear_of_concat,
                                              occupancy_maps)
from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import load_sim_config, replace_path

KINDS = ("cadrl", "om_sarl", "rgl")


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def one_human(**overrides):
    cfg = replace_path(load_sim_config("fov360"), "humans.num_humans", 1)
    for key, value in overrides.items():
        cfg = replace_path(cfg, key, value)
    return cfg


def random_state(rng, b=3, a=4, n=5) -> JointState:
    """Candidates (b, a) against crowds (b, 1) with some slots unknown."""
    robot = np.concatenate([rng.uniform(-4, 4, (b, a, 2)), rng.uniform(-1, 1, (b, a, 2)), np.full((b, a, 1), 0.3),
                            rng.uniform(-4, 4, (b, a, 2)), np.ones((b, a, 1))], axis=-1)
    humans = np.concatenate([rng.uniform(-4, 4, (b, 1, n, 2)), rng.uniform(-1, 1, (b, 1, n, 2)),
                             rng.uniform(0.3, 0.5, (b, 1, n, 1))], axis=-1)
    mask = rng.random((b, 1, n)) < 0.7
    mask[:, :, 0] = True
    return JointState.from_numpy(robot, humans * mask[..., None], mask)


def test_action_set_is_crowdnavs():
    actions = holonomic_actions(1.0)
    speeds = np.hypot(actions[:, 0], actions[:, 1])
    assert actions.shape == (81, 2) and np.all(actions[0] == 0.0)
    assert speeds.max() == pytest.approx(1.0)
    assert np.allclose(np.unique(np.round(speeds[1:], 9)), (np.exp(np.arange(1, 6) / 5) - 1) / (math.e - 1))
    # Heading-major: actions 1..5 point along +x with increasing speed, 6..10 at 22.5 degrees.
    assert np.allclose(actions[1:6, 1], 0.0) and np.all(np.diff(actions[1:6, 0]) > 0)
    assert np.allclose(np.arctan2(actions[6:11, 1], actions[6:11, 0]), math.pi / 8)


@pytest.mark.parametrize("kind", KINDS)
def test_value_network_shapes_and_permutation_invariance(kind):
    torch.manual_seed(0)
    net = build_value_network(ValueNetworkConfig(kind=kind)).eval()
    state = random_state(np.random.default_rng(1))
    with torch.no_grad():
        value = net.value(state)
        perm = torch.tensor([3, 0, 4, 1, 2])
        permuted = net.value(JointState(state.robot, state.humans[..., perm, :], state.mask[..., perm]))
        # What an unknown slot holds does not matter.
        junk = state.humans.clone()
        junk[~state.mask] = 7.0
        masked = net.value(JointState(state.robot, junk, state.mask))
        nxt = net.next_humans(JointState(state.robot[:, 0], state.humans[:, 0], state.mask[:, 0]), 0.25)
    assert value.shape == (3, 4) and torch.all(torch.isfinite(value))
    assert torch.allclose(value, permuted, atol=1e-5)
    assert torch.allclose(value, masked, atol=1e-5)
    assert nxt.shape == (3, 5, 5)


def test_linear_of_concat_is_the_layer_on_the_broadcast_concatenation():
    torch.manual_seed(0)
    layer = torch.nn.Linear(5 + 7 + 3, 11)
    a, b, c = torch.randn(4, 6, 1, 5), torch.randn(4, 6, 9, 7), torch.randn(4, 1, 9, 3)
    joined = torch.cat([a.expand(4, 6, 9, 5), b, c.expand(4, 6, 9, 3)], dim=-1)
    assert torch.allclose(linear_of_concat(layer, [a, b, c]), layer(joined), atol=1e-6)
    # No input of the full shape: the result is still the broadcast one.
    assert torch.allclose(linear_of_concat(layer, [a, b[:, :1], c]), layer(torch.cat(
        [a.expand(4, 6, 9, 5), b[:, :1].expand(4, 6, 9, 7), c.expand(4, 6, 9, 3)], dim=-1)), atol=1e-6)
    with pytest.raises(ValueError, match="14 features for a layer of 15"):
        linear_of_concat(layer, [a, b[..., :6], c])


def test_rgl_state_predictor_is_permutation_equivariant_and_cadrl_is_constant_velocity():
    torch.manual_seed(0)
    rgl = build_value_network(ValueNetworkConfig(kind="rgl")).eval()
    s = random_state(np.random.default_rng(2), a=1)
    state = JointState(s.robot[:, 0], s.humans[:, 0], s.mask[:, 0])
    perm = torch.tensor([2, 4, 0, 1, 3])
    with torch.no_grad():
        vel = rgl.predict_velocity(state)
        vel_p = rgl.predict_velocity(JointState(state.robot, state.humans[:, perm], state.mask[:, perm]))
    assert vel.shape == (3, 5, 2)
    assert torch.allclose(vel[:, perm], vel_p, atol=1e-5)
    cadrl = build_value_network(ValueNetworkConfig(kind="cadrl"))
    assert torch.equal(cadrl.next_humans(state, 0.25), constant_velocity(state.humans, 0.25))


def test_occupancy_map_of_a_hand_built_crowd():
    # Human 0 walks along +y; human 1 stands 0.5 m ahead of it (its +x after the rotation is +y in
    # the world) and 0.5 m to its right, moving along +x; human 2 is unknown.
    humans = torch.tensor([[[0.0, 0.0, 0.0, 1.0, 0.3], [0.5, 0.5, 1.0, 0.0, 0.3], [0.2, 0.2, 0.0, 0.0, 0.3]]])
    maps = occupancy_maps(humans, torch.tensor([[True, True, False]]), cell_num=4, cell_size=1.0)
    assert maps.shape == (1, 3, 48)
    cells = maps[0, 0].reshape(16, 3)
    # In human 0's frame human 1 is at (0.5, -0.5): cell (ix 2, iy 1) = 6, velocity (0, -1).
    assert torch.nonzero(cells[:, 0]).flatten().tolist() == [6]
    assert torch.allclose(cells[6], torch.tensor([1.0, 0.0, -1.0]), atol=1e-6)
    assert maps[0, 2].abs().sum() == 0.0  # an unknown human has no map and is on no map


def test_velocity_estimate_is_the_simulators_velocity_with_perfect_sensing():
    cfg = load_sim_config("fov360")
    sim = BatchCrowdSim(cfg, 4)
    obs = sim.reset(seeds=range(4))
    policy = ValuePlannerPolicy(build_value_network(ValueNetworkConfig(kind="cadrl")), cfg)
    first = policy.observe(obs, np.ones(4, bool))
    assert torch.all(first.humans[..., 2:4] == 0.0)  # nothing to difference yet
    rng = np.random.default_rng(0)
    for _ in range(12):
        obs, _, terminated, truncated, _ = sim.step(rng.uniform(-0.5, 0.5, (4, 2)))
        assert not (terminated | truncated).any()
        state = policy.observe(obs, np.zeros(4, bool))
        # Every human in view at both steps: the finite difference is the velocity of the step.
        assert torch.allclose(state.humans[..., 2:4], torch.as_tensor(sim.state.human_vel, dtype=torch.float32),
                              atol=1e-4)
    estimator = VelocityEstimator(0.25)
    estimator.update(np.zeros((1, 1, 2)), np.ones((1, 1), bool), None)
    assert np.all(estimator.update(np.ones((1, 1, 2)), np.ones((1, 1), bool), np.array([True])) == 0.0)


class StubValue:
    """A hand-written value V(s) = weight . robot position, humans at constant velocity."""

    def __init__(self, weight=(0.0, 0.0)):
        self.weight = torch.tensor(weight, dtype=torch.float32)

    def value(self, state):
        return (state.robot[..., 0:2] * self.weight).sum(-1).expand(state.lead)

    def next_humans(self, state, time_step):
        return constant_velocity(state.humans, time_step)


def hand_state(humans, goal=(4.0, 0.0)) -> JointState:
    humans = np.asarray(humans, dtype=np.float64).reshape(1, -1, 5)
    robot = np.array([[0.0, 0.0, 0.0, 0.0, 0.3, goal[0], goal[1], 1.0]])
    return JointState.from_numpy(robot, humans, np.ones(humans.shape[:2], bool))


def test_lookahead_rewards_are_the_simulators():
    """Against a standing human the planner's one-step rewards are the simulator's, action by action."""
    cfg = one_human()
    planner = ValuePlanner(StubValue(), cfg)
    sim = BatchCrowdSim(cfg, planner.num_actions)
    sim.reset(seeds=[0] * planner.num_actions)
    s = sim.state
    s.robot_pos[:] = 0.0
    s.robot_goal[:] = (4.0, 0.0)
    s.prev_goal_dist[:] = 4.0
    s.human_pos[:, 0] = (0.7, 0.2)
    s.human_goal[:, 0] = (0.7, 0.2)
    s.human_vel[:] = 0.0
    s.human_radius[:, 0] = 0.3
    s.human_static[:, 0] = True
    _, sim_reward, terminated, _, outcome = sim.step(planner.actions)
    reward, terminal, nxt = planner.one_step(hand_state([0.7, 0.2, 0.0, 0.0, 0.3]))
    assert np.allclose(reward[0].numpy(), sim_reward, atol=1e-5)
    assert np.array_equal(terminal[0].numpy(), terminated)
    assert (outcome == K.COLLISION).any() and (outcome == K.RUNNING).any()
    assert np.allclose(nxt.robot[0, :, 0:2].numpy(), s.robot_pos, atol=1e-6)


def test_lookahead_picks_the_best_action_on_a_hand_built_case():
    cfg = one_human()
    far = [20.0, 20.0, 0.0, 0.0, 0.3]
    # No human near: Q(a) = 2 * progress + gamma_bar * 5 * y'. At full speed along heading t:
    # 0.5 cos t + 1.22 sin t, largest at t = 67.7 degrees: the 67.5-degree heading (h = 3), speed 5.
    planner = ValuePlanner(StubValue((0.0, 5.0)), cfg)
    best, q = planner.plan(hand_state(far))
    assert best[0] == 1 + 3 * 5 + 4
    assert q[0, best[0]] == pytest.approx(2 * (4.0 - math.hypot(4 - 0.25 * math.cos(3 * math.pi / 8),
                                                                 0.25 * math.sin(3 * math.pi / 8)))
                                          + planner.discount * 5 * 0.25 * math.sin(3 * math.pi / 8), rel=1e-5)
    # A human walking into that step: that action now collides (-20, terminal), another is taken.
    crossing = [0.3, 0.9, 0.0, -1.0, 0.3]
    best2, q2 = planner.plan(hand_state(crossing))
    assert q2[0, best[0]] == pytest.approx(-20.0)
    assert best2[0] != best[0] and q2[0, best2[0]] > 0.0
    # Reaching the goal beats any value of moving on: +10 and the episode ends.
    best3, q3 = planner.plan(hand_state(far, goal=(0.0, 0.45)))
    assert q3[0, best3[0]] == pytest.approx(10.0)


def test_depth_two_search_expands_the_best_width_actions():
    cfg = one_human()
    state = hand_state([0.3, 0.9, 0.0, -1.0, 0.3])
    one = ValuePlanner(StubValue((0.0, 5.0)), cfg, PlannerConfig(depth=1))
    two = ValuePlanner(StubValue((0.0, 5.0)), cfg, PlannerConfig(depth=2, width=3))
    q1, q2 = one.q_values(state), two.q_values(state)
    kept = torch.isfinite(q2[0])
    assert int(kept.sum()) == 3
    assert set(torch.nonzero(kept).flatten().tolist()) == set(q1[0].topk(3).indices.tolist())
    # V_2(s') = V(s') / 2 + max_a Q_1(s', a) / 2 for each kept child.
    reward, terminal, nxt = one.one_step(state)
    for a in torch.nonzero(kept).flatten().tolist():
        child = JointState(nxt.robot[:, a], nxt.humans[:, 0], nxt.mask[:, 0])
        child = JointState(child.robot, constant_velocity(state.humans, 0.25), child.mask)
        v = one.model.value(child)
        expected = reward[0, a] + one.discount * (0.0 if terminal[0, a] else 1.0) * (
            v / 2 + one.q_values(child).max() / 2)
        assert q2[0, a] == pytest.approx(float(expected), rel=1e-5)


@pytest.mark.parametrize("kind, depth", [("om_sarl", 1), ("rgl", 2)])
def test_chunked_planning_matches_one_call(kind, depth):
    """Planning in chunks of states (chunk_rows) gives one call's Q values up to float rounding."""
    cfg = load_sim_config("group10")
    sim = BatchCrowdSim(cfg, 7)
    obs = sim.reset(seeds=range(7))
    torch.manual_seed(0)
    net = build_value_network(ValueNetworkConfig(kind=kind)).eval()
    whole = ValuePlannerPolicy(net, cfg, PlannerConfig(depth=depth))
    # 81 actions x 10 humans = 810 rows per state: chunks of 2 states, the last one alone.
    chunked = ValuePlannerPolicy(net, cfg, PlannerConfig(depth=depth, chunk_rows=2 * 810 + 5))
    for policy in (whole, chunked):
        policy.reset(7)
    state = whole.observe(obs)
    best, q = whole.planner.plan(state)
    calls = []
    q_values = chunked.planner.q_values
    chunked.planner.q_values = lambda s: calls.append(s.robot.shape[0]) or q_values(s)
    best_c, q_c = chunked.planner.plan(chunked.observe(obs))
    assert calls == [2, 2, 2, 1]
    assert q_c.shape == q.shape == (7, 81)
    np.testing.assert_allclose(q_c.numpy(), q.numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(best_c, best)
    with pytest.raises(ValueError, match="chunk_rows"):
        PlannerConfig(chunk_rows=-1)


def test_monte_carlo_values():
    assert np.allclose(monte_carlo_values(np.array([1.0, 0.0, 10.0]), 0.5), [3.5, 5.0, 10.0])


def demonstrations(cfg, sim_config, seed, episodes, learner):
    vec = dvl.CrowdSimVectorEnv(sim_config, 16)
    vec.reset(seed=seed)
    buffer = dvl.ReplayBuffer(20_000, sim_config.humans.max_humans)
    discount = dvl.step_discount(cfg.planner, sim_config)
    dvl.collect_demonstrations(dataclasses.replace(cfg, il_episodes=episodes), vec, learner, buffer, discount, False)
    return buffer


def test_replay_memory_state_is_lossless_and_smaller_than_its_arrays():
    sim_config = load_sim_config("fov360")
    learner = ValuePlannerPolicy(build_value_network(ValueNetworkConfig(kind="cadrl")), sim_config)
    buffer = demonstrations(dvl.DVLConfig(), sim_config, 9000, 16, learner)
    rows = buffer.size
    buffer.push(**{k: v[:5] for k, v in buffer.data.items()})  # rows whose s' is no other row's s
    saved = buffer.state_dict()
    restored = dvl.ReplayBuffer(20_000, sim_config.humans.max_humans)
    restored.load_state_dict(pickle.loads(pickle.dumps(saved)))
    assert (restored.size, restored.pos) == (rows + 5, rows + 5)
    for key, value in buffer.data.items():
        assert np.array_equal(restored.data[key], value, equal_nan=True), key
    raw = sum(v[:buffer.size].nbytes for v in buffer.data.values())
    assert len(pickle.dumps(saved)) < 0.5 * raw
    old_format = {"pos": buffer.pos, "size": buffer.size,  # checkpoints written before the compact one
                  "data": {k: torch.from_numpy(v[:buffer.size].copy()) for k, v in buffer.data.items()}}
    older = dvl.ReplayBuffer(20_000, sim_config.humans.max_humans)
    older.load_state_dict(old_format)
    assert all(np.array_equal(older.data[k], v, equal_nan=True) for k, v in buffer.data.items())
    empty = dvl.ReplayBuffer(10, 5)  # a run without demonstrations checkpoints an empty memory
    empty.load_state_dict(dvl.ReplayBuffer(10, 5).state_dict())
    assert empty.size == 0


@pytest.mark.parametrize("kind", KINDS)
def test_imitation_learning_reduces_value_error_on_held_out_orca_episodes(kind):
    torch.manual_seed(0)
    cfg = dvl.DVLConfig(network=ValueNetworkConfig(kind=kind), optimizer="adam" if kind == "rgl" else "sgd")
    sim_config = load_sim_config("fov360")
    net = build_value_network(cfg.network)
    learner = ValuePlannerPolicy(net, sim_config)
    train = demonstrations(cfg, sim_config, 9000, 40, learner)
    held_out = demonstrations(cfg, sim_config, 9500, 16, learner)
    batch = held_out.batch(np.arange(held_out.size))

    def errors():
        with torch.no_grad():
            value_err = float(((net(batch["state"]) - batch["mc_value"]) ** 2).mean())
            motion_err = (float(net.motion_loss(batch["state"], batch["next_state"].humans[..., 2:4],
                                                batch["state"].mask & batch["next_state"].mask))
                          if net.predicts_motion else 0.0)
        return value_err, motion_err

    before = errors()
    optimizer = dvl.make_optimizer(cfg, net, cfg.il_lr)
    rng = np.random.default_rng(0)
    for _ in range(15):
        dvl.imitation_epoch(net, optimizer, train, cfg, rng)
    after = errors()
    # Held-out MSE after 15 epochs is 0.13-0.36 of the untrained one over torch seeds 0-3 for each
    # kind, and moves with float rounding (a bound at 0.3 was one BLAS away from failing).
    assert after[0] < 0.5 * before[0]
    if net.predicts_motion:
        assert after[1] < before[1]


def test_short_rl_run_improves_the_validation_return(tmp_path):
    """From a value that prefers being far from the goal (V = 3 d_goal: the robot walks away),
    a few hundred TD updates against the real reward bring the validation return up."""
    sim_config = one_human(time_limit=15.0)
    cfg = dvl.DVLConfig(sim={"humans.num_humans": 1, "time_limit": 15.0}, network=ValueNetworkConfig(kind="cadrl"),
                        num_envs=16, il_episodes=0, rl_episodes=150, train_batches=10, target_update_interval=5,
                        rl_lr=1e-3, epsilon_start=0.2, epsilon_decay=100, validate_every=0, val_episodes=30,
                        val_num_envs=30, run_dir=str(tmp_path / "run"), init_from=str(tmp_path / "bad.pt"))
    torch.manual_seed(0)
    net = build_value_network(cfg.network)
    states = demonstrations(cfg, sim_config, 7000, 20, ValuePlannerPolicy(net, sim_config))
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-3)
    rng = np.random.default_rng(0)
    for _ in range(300):
        batch = states.batch(rng.integers(0, states.size, 100))
        d_goal = (batch["state"].robot[:, 5:7] - batch["state"].robot[:, 0:2]).norm(dim=-1)
        dvl.value_step(net, optimizer, batch, 3.0 * d_goal, 1.0)
    save_checkpoint(tmp_path / "bad.pt", net, sim_config, kind="model")
    before = dvl.validate(net, sim_config, cfg)
    run = dvl.train(cfg, progress=False)
    rows = list(csv.DictReader(open(run / "progress.csv", encoding="utf-8")))
    after = float(rows[-1]["val_mean_return"])
    assert before["timeout_rate"] > 0.8
    assert after > before["mean_return"] + 10.0


def test_training_resumes_exactly_and_the_model_plays_through_load_method(tmp_path):
    base = dict(sim={"humans.num_humans": 2, "time_limit": 10.0}, network=ValueNetworkConfig(kind="rgl"),
                optimizer="adam", num_envs=8, il_episodes=8, il_epochs=2, train_batches=3, validate_every=0,
                val_episodes=4, val_num_envs=4, steps_per_iteration=5, planner=PlannerConfig(depth=2, width=2))
    straight = dvl.train(dvl.DVLConfig(**base, rl_episodes=16, run_dir=str(tmp_path / "a")), progress=False)
    dvl.train(dvl.DVLConfig(**base, rl_episodes=8, run_dir=str(tmp_path / "b")), progress=False)
    resumed = dvl.train(dvl.DVLConfig(**base, rl_episodes=16, run_dir=str(tmp_path / "b")), resume=tmp_path / "b",
                        progress=False)
    net_a, meta = load_policy(straight / "checkpoints" / "last.pt")
    net_b, _ = load_policy(resumed / "checkpoints" / "last.pt")
    assert meta["network_config"].kind == "rgl" and meta["global_step"] > 0
    for (name, a), b in zip(net_a.state_dict().items(), net_b.state_dict().values()):
        assert torch.equal(a, b), name
    method = load_method(straight / "checkpoints" / "last.pt")
    assert method.label == "rgl" and method.extra["planner"]["depth"] == 2
    obs = BatchCrowdSim(method.sim_config, 1).reset(seeds=[1000])
    action = method.policy.act({k: v[0] for k, v in obs.items()}, np.array([True]))
    assert action.shape == (2,) and np.isfinite(action).all()


def test_the_policy_node_controller_plays_the_planner_as_the_simulator_does():
    """Fed the simulator's states as the ROS inputs carry them (positions only), the policy node's
    controller commands what the planner does in the simulator, step by step."""
    from crowdnav_dsrnn.control.controller import Goal, PolicyController, PolicyNodeConfig, RobotState
    from crowdnav_dsrnn.control.tracks import HumanDetections
    from crowdnav_dsrnn.frames import base_to_world

    cfg = dataclasses.replace(load_sim_config("fov90"), time_limit=5.0)
    torch.manual_seed(0)
    net = build_value_network(ValueNetworkConfig(kind="om_sarl")).eval()
    sim = BatchCrowdSim(cfg, 1)
    obs = sim.reset(seeds=[1004])
    policy = ValuePlannerPolicy(net, cfg)
    policy.reset(1)
    reference, done = [], np.ones(1, bool)
    while True:
        reference.append(policy.act(obs, done)[0])
        done[:] = False
        obs, _, terminated, truncated, _ = sim.step(reference[-1][None])
        if terminated[0] or truncated[0]:
            break

    sim = BatchCrowdSim(cfg, 1)
    sim.reset(seeds=[1004])
    ctl = PolicyController(ValuePlannerPolicy(net, cfg), cfg, PolicyNodeConfig())
    stamp = cfg.time_step
    ctl.set_goal(Goal(stamp, sim.state.robot_goal[0]))
    for k, action in enumerate(reference):
        s = sim.state
        present = np.flatnonzero(s.human_present[0])
        ctl.update_humans(HumanDetections(stamp, present, s.human_pos[0, present], s.human_radius[0, present]))
        ctl.update_robot(RobotState(stamp, s.robot_pos[0], s.robot_vel[0], s.robot_theta[0]))
        command = ctl.step(stamp)
        assert command.stop_reason is None
        np.testing.assert_allclose(command.action, action, atol=1e-6, err_msg=f"step {k}")
        sim.step(base_to_world((command.linear_x, command.linear_y), s.robot_theta[0])[None])
        stamp += cfg.time_step


def test_a_value_network_run_ships_like_a_ppo_run(tmp_path, capsys, monkeypatch):
    """crowdnav export takes a Deep V-Learning run (its curve shows the imitation phase, the
    re-validation plays the planner), the models table says how it was trained, and
    ``crowdnav evaluate --method cadrl`` names what is shipped when a model is missing."""
    from crowdnav_dsrnn.cli import main
    from crowdnav_dsrnn.eval.curves import read_progress
    from crowdnav_dsrnn.eval.shipping import export_run, read_shipped_model

    cfg = dvl.DVLConfig(sim={"humans.num_humans": 2, "time_limit": 10.0}, network=ValueNetworkConfig(kind="cadrl"),
                        num_envs=4, il_episodes=4, il_epochs=1, rl_episodes=8, train_batches=2, validate_every=1,
                        val_episodes=2, val_num_envs=2, steps_per_iteration=5, run_dir=str(tmp_path / "run"))
    run = dvl.train(cfg, progress=False)
    phases = read_progress(run / "progress.csv")["phase"]
    assert phases[0] == "il" and phases[-1] == "rl"
    written = export_run(run, tmp_path / "models" / "cadrl_fov360.pt", revalidate_episodes=2, num_envs=2)
    assert written["curve"].is_file() and written["selection"].is_file()
    assert all(c["revalidation"]["success_rate"] + c["revalidation"]["collision_rate"]
               + c["revalidation"]["timeout_rate"] == pytest.approx(1.0) for c in written["candidates"])
    shipped = read_shipped_model(written["model"])
    assert shipped.kind == "cadrl" and shipped.experiments == ("fov360",)
    assert "Deep V-Learning: imitation of 4 ORCA episodes" in shipped.training
    capsys.readouterr()
    # An experiment without a shipped CADRL model (the registry says which exist, in experiment
    # order); the last one is taken out of the registry, so the case exists once all are shipped.
    from crowdnav_dsrnn.eval.registry import MODEL_FILES
    from crowdnav_dsrnn.paths import EXPERIMENTS

    missing = [e for e in EXPERIMENTS if ("cadrl", e) in MODEL_FILES][-1]
    monkeypatch.delitem(MODEL_FILES, ("cadrl", missing))
    served = [e for e in EXPERIMENTS if ("cadrl", e) in MODEL_FILES]
    assert main(["evaluate", "--method", "cadrl", "--experiment", missing, "--episodes", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and (f"--method cadrl: no shipped CADRL model for the experiment '{missing}' "
                              f"(shipped for: {', '.join(served)})") in err[0]
