"""The TurtleBot experiment's body: differential-drive kinematics, limits, and sim/node parity."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from crowdnav_dsrnn.control.controller import Goal, PolicyController, PolicyNodeConfig, RobotState
from crowdnav_dsrnn.control.tracks import HumanDetections
from crowdnav_dsrnn.policies import DiffDriveAdapter, make_baseline
from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import load_sim_config
from crowdnav_dsrnn.sim.env import CrowdSimEnv


@pytest.fixture(scope="module")
def turtlebot():
    return load_sim_config("turtlebot")


def test_turtlebot_experiment_has_the_kobuki_limits(turtlebot):
    r = turtlebot.robot
    assert r.kinematics == "diff_drive" and r.v_pref == 0.7 and r.min_speed == 0.0
    assert 0.0 < r.max_angular_speed < math.pi
    assert r.max_linear_accel > 0 and r.max_angular_accel > 0
    assert r.fov_deg == pytest.approx(69.4) and r.radius == pytest.approx(0.18)
    # The paper's experiments are untouched by the new fields.
    for name in ("fov90", "fov180", "fov360", "group10"):
        paper = load_sim_config(name).robot
        assert paper.kinematics == "holonomic" and paper.goal_radius == 0.0 and paper.camera_yaw == 0.0


def test_diff_drive_command_maps_and_limits():
    args = (0.0, 0.7, 2.0, 1.0, 4.0, 0.25)  # min, max speed, max omega, accel limits, dt
    # Normalised action: -1..1 spans the speed range; 0 is half speed; out-of-range actions clip.
    assert K.diff_drive_command(0.0, 0.0, 0.35, 0.0, *args) == pytest.approx((0.35, 0.0))
    assert K.diff_drive_command(5.0, -5.0, 0.7, -2.0, *args) == pytest.approx((0.7, -2.0))
    assert K.diff_drive_command(-1.0, 1.0, 0.0, 2.0, *args) == pytest.approx((0.0, 2.0))
    # Acceleration limits: from rest, at most 1.0 * 0.25 m/s and 4.0 * 0.25 rad/s per step.
    assert K.diff_drive_command(1.0, 1.0, 0.0, 0.0, *args) == pytest.approx((0.25, 1.0))
    assert K.diff_drive_command(-1.0, -1.0, 0.7, 2.0, *args) == pytest.approx((0.45, 1.0))
    # Without acceleration limits the target is reached at once; the inverse mapping agrees.
    free = (0.0, 0.7, 2.0, 0.0, 0.0, 0.25)
    for v, w in [(0.1, -1.5), (0.7, 2.0), (0.0, 0.0), (0.42, 0.3)]:
        a = K.diff_drive_action(v, w, 0.0, 0.7, 2.0)
        assert K.diff_drive_command(*a, 0.3, 0.0, *free) == pytest.approx((v, w))


def test_simulator_moves_on_the_arc_of_the_executed_command(turtlebot):
    sim = BatchCrowdSim(turtlebot, 1)
    sim.reset(seeds=[1])
    s = sim.state
    x0, y0, th0 = s.robot_pos[0, 0], s.robot_pos[0, 1], s.robot_theta[0]
    sim.step(np.array([[1.0, 1.0]]))  # from rest: v = 0.25, omega = 1.0
    v, w, dt = 0.25, 1.0, turtlebot.time_step
    assert (s.robot_speed[0], s.robot_omega[0]) == pytest.approx((v, w))
    th1 = th0 + w * dt
    assert s.robot_pos[0, 0] == pytest.approx(x0 + v / w * (math.sin(th1) - math.sin(th0)))
    assert s.robot_pos[0, 1] == pytest.approx(y0 - v / w * (math.cos(th1) - math.cos(th0)))
    assert s.robot_vel[0] == pytest.approx([v * math.cos(th1), v * math.sin(th1)])
    # The reference's unicycle reward terms: the spin penalty -factor * dtheta^2.
    assert sim.reward_terms[0, K.T_SPIN] == pytest.approx(-turtlebot.reward.spin_penalty_factor * (w * dt) ** 2)
    assert sim.reward_terms[0, K.T_BACK] == 0.0  # min_speed 0: it never drives backwards


class ScriptedPolicy:
    """Returns the next of a fixed list of actions."""

    def __init__(self, actions):
        self.actions = list(actions)

    def reset(self, num_envs):
        pass

    def act(self, obs, done_mask):
        return self.actions.pop(0)


def test_policy_node_executes_exactly_what_the_simulator_executes(turtlebot):
    """Same raw actions -> the node's cmd_vel equals the simulator's executed (v, omega), every
    step, including clipped and acceleration-limited ones (one function, shared)."""
    rng = np.random.default_rng(0)
    actions = rng.normal(0.0, 1.5, (40, 2))
    ctl = PolicyController(ScriptedPolicy(actions), turtlebot, PolicyNodeConfig(
        max_linear_speed=5.0, max_angular_speed=10.0, goal_tolerance=0.0))
    sim = BatchCrowdSim(turtlebot, 1)
    sim.reset(seeds=[3])
    ctl.set_goal(Goal(0.0, (100.0, 100.0)))
    dt = turtlebot.time_step
    for k, action in enumerate(actions):
        s = sim.state
        stamp = k * dt
        ctl.update_humans(HumanDetections(stamp, [0], np.array([[50.0, 50.0]]), np.array([0.3]),
                                          np.zeros(0, np.int64)))
        ctl.update_robot(RobotState(stamp, s.robot_pos[0].copy(), s.robot_vel[0].copy(), float(s.robot_theta[0])))
        command = ctl.step(stamp)
        assert command.stop_reason is None, command.stop_reason
        sim.step(action.reshape(1, 2))
        assert command.linear_y == 0.0
        assert (command.linear_x, command.angular_z) == pytest.approx((s.robot_speed[0], s.robot_omega[0]), abs=1e-12)
        if sim.outcome[0] != K.RUNNING:
            break


def test_node_limits_only_tighten_the_models(turtlebot):
    ctl = PolicyController(ScriptedPolicy([(1.0, 1.0)] * 20), turtlebot, PolicyNodeConfig(
        max_linear_speed=0.3, max_angular_speed=0.5, max_linear_accel=0.4, goal_tolerance=0.0))
    ctl.set_goal(Goal(0.0, (100.0, 100.0)))
    commands = []
    for k in range(20):
        ctl.update_humans(HumanDetections(0.25 * k, [0], np.array([[50.0, 50.0]]), np.array([0.3]),
                                          np.zeros(0, np.int64)))
        ctl.update_robot(RobotState(0.25 * k, (0.0, 0.0), (0.0, 0.0), 0.0))
        commands.append(ctl.step(0.25 * k))
    v = [c.linear_x for c in commands]
    w = [c.angular_z for c in commands]
    assert max(v) == pytest.approx(0.3) and max(w) == pytest.approx(0.5)
    assert v[0] == pytest.approx(0.4 * 0.25)  # the node's tighter acceleration limit
    assert w[0] == pytest.approx(0.5)          # the model's 4 rad/s^2 allows 1.0 per step; the speed limit is 0.5


def test_gymnasium_env_and_episode_runner_use_normalised_actions(turtlebot):
    import gymnasium as gym

    registered = gym.make("CrowdNav-TurtleBot-v0")
    assert registered.unwrapped.config.robot.kinematics == "diff_drive"
    env = CrowdSimEnv(turtlebot)
    assert env.action_space.low.tolist() == [-1.0, -1.0] and env.action_space.high.tolist() == [1.0, 1.0]
    env.reset(seed=5)
    env.step(np.array([1.0, 0.0], np.float32))
    assert env.sim.state.robot_speed[0] == pytest.approx(0.25)


def test_holonomic_baselines_drive_the_diff_drive_robot(turtlebot):
    policy = make_baseline("orca", turtlebot)
    assert isinstance(policy, DiffDriveAdapter)
    sim = BatchCrowdSim(turtlebot, 1)
    obs = sim.reset(seeds=[1000])
    start = float(np.hypot(*(sim.state.robot_goal[0] - sim.state.robot_pos[0])))
    for _ in range(20):
        obs, *_ = sim.step(np.asarray(policy.act(obs)).reshape(1, 2))
    # ORCA's velocity is tracked: the robot turns toward the goal and closes in on it.
    assert float(np.hypot(*(sim.state.robot_goal[0] - sim.state.robot_pos[0]))) < start - 1.5


def test_robot_frame_observation_is_the_world_observation_rotated(turtlebot):
    world_cfg = dataclasses.replace(turtlebot, observation_frame="world")
    ego, world = BatchCrowdSim(turtlebot, 4), BatchCrowdSim(world_cfg, 4)
    obs_e, obs_w = ego.reset(seeds=range(4)), world.reset(seeds=range(4))
    rng = np.random.default_rng(1)
    for _ in range(30):
        action = rng.uniform(-1, 1, (4, 2))
        obs_e, *_ = ego.step(action)
        obs_w, *_ = world.step(action)
    theta = world.state.robot_theta
    c, s = np.cos(theta), np.sin(theta)

    def rotate(v):
        return np.stack([c[:, None] * v[..., 0] + s[:, None] * v[..., 1],
                         -s[:, None] * v[..., 0] + c[:, None] * v[..., 1]], axis=-1)

    known = obs_w["spatial_mask"] > 0.5
    np.testing.assert_allclose(obs_e["spatial_edges"][known], rotate(obs_w["spatial_edges"].astype(float))[known],
                               atol=1e-5)
    np.testing.assert_allclose(obs_e["spatial_edges"][~known], obs_w["spatial_edges"][~known])
    goal = obs_w["robot_node"][:, 3:5] - obs_w["robot_node"][:, 0:2]
    np.testing.assert_allclose(obs_e["robot_node"][:, 3:5], rotate(goal[:, None].astype(float))[:, 0], atol=1e-4)
    np.testing.assert_allclose(obs_e["robot_node"][:, [0, 1, 6]], 0.0)
    # The robot's own velocity is along its heading (x) in its frame.
    np.testing.assert_allclose(obs_e["temporal_edges"][:, 1], 0.0, atol=1e-6)
    np.testing.assert_allclose(obs_e["temporal_edges"][:, 0], world.state.robot_speed, atol=1e-6)
    for key in ("visible", "spatial_mask", "num_humans"):
        np.testing.assert_array_equal(obs_e[key], obs_w[key])


@pytest.mark.slow
@pytest.mark.ros
def test_closed_loop_graph_in_real_time_mode(tmp_path, yolo_files):
    """Synthetic camera -> the real yolov3-tiny in perception_node -> policy_node on its timer,
    the simulator on wall time (no lockstep): an episode ends with an outcome, and perception
    published humans from the frames it managed to process."""
    from crowdnav_dsrnn.graph import run_graph

    summary = run_graph("orca", experiment="turtlebot", episodes=1, perception=True, realtime=True,
                        log_dir=tmp_path / "logs", timeout=600.0)
    assert summary["mode"] == "realtime" and summary["humans"] == "perception"
    (record,) = summary["records"]
    assert record["outcome"] in ("success", "collision", "timeout") and record["steps"] > 0
    node = summary["perception"]["node"]
    assert 0 < node["frames"] <= record["steps"] + 1


def test_graph_params_give_the_policy_node_the_simulated_robots_limits(tmp_path):
    import yaml

    from crowdnav_dsrnn.control.controller import PolicyNodeConfig, slower_than_trained
    from crowdnav_dsrnn.graph_processes import write_params
    from crowdnav_dsrnn.paths import config_dir
    from crowdnav_dsrnn.sim.config import load_sim_config

    def policy_params(experiment, **kwargs):
        path = write_params(tmp_path / "p.yaml", model="orca", experiment=experiment, first_case=0, episodes=1,
                            real_time_factor=0.0, gif_path=None, **kwargs)
        return yaml.safe_load(path.read_text())["policy_node"]["ros__parameters"]

    shipped = yaml.safe_load((config_dir() / "policy_node.yaml").read_text())["policy_node"]["ros__parameters"]
    assert (shipped["max_linear_speed"], shipped["max_angular_speed"]) == (1.0, 1.0)
    # A robot faster than the node's hardware caps: raised to the robot's own limits in the sim graph,
    # so the graph drives the robot the batched simulator drives.
    fast = policy_params(str(config_dir() / "experiments" / "fov360_robot_v1.5.yaml"))
    assert fast["max_linear_speed"] == 1.5
    turtlebot = policy_params("turtlebot")
    assert (turtlebot["max_linear_speed"], turtlebot["max_angular_speed"]) == (1.0, 2.0)
    # Never lowered: an override above the robot's limit stays.
    kept = policy_params("fov360", overrides={"policy_node": {"max_linear_speed": 3.0}})
    assert kept["max_linear_speed"] == 3.0
    # On a robot the node warns, a line per limit, when its caps are below the trained robot's.
    robot = load_sim_config(config_dir() / "experiments" / "fov360_robot_v1.5.yaml").robot
    notes = slower_than_trained(robot, PolicyNodeConfig())
    assert len(notes) == 1 and "1.5 m/s" in notes[0] and "max_linear_speed 1 m/s" in notes[0]
    assert slower_than_trained(robot, PolicyNodeConfig(max_linear_speed=1.5)) == []
    diff = load_sim_config("turtlebot").robot
    notes = slower_than_trained(diff, PolicyNodeConfig(max_linear_speed=0.7))
    assert len(notes) == 1 and "max_angular_speed" in notes[0]


def test_realtime_graph_params_turn_lockstep_off(tmp_path):
    import yaml

    from crowdnav_dsrnn.graph_processes import REALTIME_PERCEPTION_INPUT_TIMEOUT, write_params

    def params(**kwargs):
        path = write_params(tmp_path / "p.yaml", model="orca", experiment="turtlebot", first_case=0, episodes=1,
                            real_time_factor=0.0, gif_path=None, **kwargs)
        return {k: v["ros__parameters"] for k, v in yaml.safe_load(path.read_text()).items()}

    lockstep = params(perception=True)
    assert lockstep["crowdsim_node"]["lockstep"] and lockstep["policy_node"]["lockstep"]
    assert lockstep["crowdsim_node"]["real_time_factor"] == 0.0
    realtime = params(perception=True, realtime=True)
    assert not realtime["crowdsim_node"]["lockstep"] and not realtime["policy_node"]["lockstep"]
    assert realtime["crowdsim_node"]["real_time_factor"] == 1.0
    assert realtime["policy_node"]["input_timeout"] == REALTIME_PERCEPTION_INPUT_TIMEOUT
    assert params(realtime=True)["policy_node"]["input_timeout"] == lockstep["policy_node"]["input_timeout"]


def test_deployment_table_and_goal_checks_from_result_files(tmp_path):
    import json

    from crowdnav_dsrnn.eval.deploy import deploy_markdown

    def summary(outcomes):
        records = [{"case": k, "outcome": o} for k, o in enumerate(outcomes)]
        n = len(outcomes)
        return {"episodes": n, "success_rate": outcomes.count("success") / n,
                "collision_rate": outcomes.count("collision") / n, "timeout_rate": outcomes.count("timeout") / n,
                "nav_time_s": 12.0, "records": records}

    deploy = tmp_path / "deploy"
    deploy.mkdir()
    assert deploy_markdown(tmp_path) == ""
    files = {"dsrnn_turtlebot_sim": ["success"] * 10, "dsrnn_turtlebot_sim_noise": ["success"] * 8 + ["collision"] * 2,
             "dsrnn_turtlebot_closed_loop": ["success", "collision", "success", "success"], "orca_sim": ["timeout"] * 10}
    for name, outcomes in files.items():
        (deploy / f"{name}.json").write_text(json.dumps(summary(outcomes)))
    text = deploy_markdown(tmp_path)
    assert "| ORCA (adapted) | 0.00 / 0.00 / 1.00, 12.00 s (n=10) | not run | not run |" in text
    assert "missed: closed loop success 0.75 (goal >= 0.85), collision 0.25" in text
    # The gap is taken on the closed loop's own cases (the first four: all successes in sim_noise).
    assert "|sim_noise - closed_loop| success = |1.00 - 0.75| = 0.25 on the closed loop's 4 cases" in text
    assert "met: sim success 1.00 (goal >= 0.90)" in text


def test_perception_fit_tables_by_yaw_rate_from_result_files(tmp_path):
    import json

    from crowdnav_dsrnn.eval.deploy import COMPENSATION_FILES, compensation_markdown

    fit_dir = tmp_path / "perception_fit"
    fit_dir.mkdir()
    assert compensation_markdown(tmp_path) == ""

    def stats(rates):
        rows = [{"bin": k, "yaw_rate_lo": lo, "yaw_rate_hi": hi, "in_view": 10, "published_rate": r,
                 "continuation": None, "continuation_n": 0}
                for k, (lo, hi, r) in enumerate(zip((0.0, 0.5), (0.5, None), rates))]
        return {"frames": 7, "mean_abs_yaw_rate": 0.3, "published_rate": sum(rates) / 2, "by_turn": rows}

    for name, rates in zip(COMPENSATION_FILES, ((0.4, 0.1), (0.6, 0.3))):
        (fit_dir / name).write_text(json.dumps({"command": f"cmd {name}", "driver": "m.pt",
                                                "statistics": stats(rates)}))
    text = compensation_markdown(tmp_path)
    assert "| 0–0.5 | 10 | 0.40 | 0.60 |" in text
    assert "| >0.5 | 10 | 0.10 | 0.30 |" in text
    assert "| all | 20 | 0.25 | 0.45 |" in text
    assert "m.pt driving" in text
