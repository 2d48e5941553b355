"""The robot-side logic of the ROS nodes, without ROS (crowdnav_dsrnn.control)."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from crowdnav_dsrnn.control.controller import (
    Goal, PolicyController, PolicyNodeConfig, RobotState, load_policy_for_node,
)
from crowdnav_dsrnn.control.localization import CameraOdometry, LocalizationConfig, Localizer
from crowdnav_dsrnn.control.tracks import HumanDetections, TrackSlots
from crowdnav_dsrnn.frames import (
    base_to_world, quaternion_to_yaw, rpy_to_matrix, world_to_base, yaw_to_quaternion,
)
from crowdnav_dsrnn.paths import DEFAULT_MODEL, ModelNotFoundError, resolve_model
from crowdnav_dsrnn.policies.orca import OrcaPolicy
from crowdnav_dsrnn.rl.rollout import TorchPolicyAdapter, run_episodes
from crowdnav_dsrnn.sim.batch import BatchCrowdSim
from crowdnav_dsrnn.sim.config import load_sim_config
from sim_bridge.episodes import CrowdSimNodeConfig, EpisodeRunner, Stepper

def detections(stamp, ids, positions, radius=0.3, ended=()):
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    return HumanDetections(stamp, ids, positions, np.full(len(ids), radius), np.asarray(ended, dtype=np.int64))


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread(one_torch_thread):
    """Every test here runs with one torch thread (see conftest.one_torch_thread)."""


# -- tracks ---------------------------------------------------------------------------------
def test_stable_ids_keep_their_slots_and_get_velocities_from_positions():
    slots = TrackSlots(3, timeout=1.0)
    slots.update(detections(0.0, [7, 3], [[1, 0], [0, 2]]), (0, 0))
    assert slots.track_id.tolist() == [7, 3, -1]
    assert np.all(slots.velocity == 0.0)  # first sighting: no velocity yet
    slots.update(detections(0.5, [3, 7], [[0, 3], [2, 0]]), (0, 0))  # order changed
    assert slots.track_id.tolist() == [7, 3, -1]
    np.testing.assert_allclose(slots.velocity[:2], [[2.0, 0.0], [0.0, 2.0]])
    assert slots.detected.tolist() == [True, True, False]
    assert slots.pop_freed() == []


def test_lost_track_keeps_its_slot_until_the_timeout():
    slots = TrackSlots(2, timeout=1.0)
    slots.update(detections(0.0, [1, 2], [[1, 0], [2, 0]]), (0, 0))
    slots.update(detections(0.8, [2], [[2, 0]]), (0, 0))
    assert slots.track_id.tolist() == [1, 2] and slots.detected.tolist() == [False, True]
    slots.update(detections(1.2, [2], [[2, 0]]), (0, 0))
    assert slots.track_id.tolist() == [-1, 2]
    assert slots.pop_freed() == [0]
    slots.update(detections(1.4, [2, 5], [[2, 0], [3, 0]]), (0, 0))
    assert slots.track_id.tolist() == [5, 2]


def test_more_ids_than_slots_keeps_the_nearest():
    slots = TrackSlots(2, timeout=5.0)
    slots.update(detections(0.0, [1, 2, 3], [[5, 0], [1, 0], [2, 0]]), (0, 0))
    assert sorted(slots.track_id.tolist()) == [2, 3]
    # A nearer newcomer evicts the farthest track; the survivor keeps its slot.
    slot_of_2 = slots.slot_of(2)
    slots.update(detections(0.1, [2, 3, 4], [[1, 0], [2, 0], [0.5, 0]]), (0, 0))
    assert slots.slot_of(2) == slot_of_2 and slots.slot_of(4) is not None and slots.slot_of(3) is None
    assert slots.pop_freed() == [1 - slot_of_2]


def test_ended_track_frees_its_slot_at_once():
    slots = TrackSlots(2, timeout=5.0)
    slots.update(detections(0.0, [1, 2], [[1, 0], [2, 0]]), (0, 0))
    slots.update(detections(0.1, [2, 9], [[2, 0], [4, 0]], ended=[1]), (0, 0))
    assert slots.track_id.tolist() == [9, 2]
    assert slots.pop_freed() == [0]
    assert slots.velocity[0].tolist() == [0.0, 0.0]


@pytest.mark.parametrize("bad", [
    dict(ids=[1, 1], positions=[[0, 0], [1, 1]]),
    dict(ids=[1], positions=[[math.nan, 0]]),
    dict(ids=[1], positions=[[0, 0]], radius=-1.0),
])
def test_bad_humans_messages_are_rejected(bad):
    with pytest.raises(ValueError):
        detections(0.0, **bad)


# -- controller -------------------------------------------------------------------------------
class RecordingPolicy:
    """Returns a fixed action and records what the controller gives it."""

    def __init__(self, action=(0.5, 0.0)):
        self.action = np.asarray(action, dtype=float)
        self.observations, self.forgotten, self.resets = [], [], 0

    def reset(self, num_envs):
        self.resets += 1

    def forget_slots(self, slots):
        self.forgotten.append(list(slots))

    def act(self, obs, done_mask):
        self.observations.append({k: v.copy() for k, v in obs.items()})
        return self.action


def controller(policy=None, experiment="fov360", **config):
    return PolicyController(policy or RecordingPolicy(), load_sim_config(experiment), PolicyNodeConfig(**config))


def feed(ctl, stamp, robot=(0.0, 0.0), theta=0.0, velocity=(0.0, 0.0), humans=((5.0, 5.0),), ids=None):
    ids = list(range(len(humans))) if ids is None else ids
    ctl.update_humans(detections(stamp, ids, humans))
    ctl.update_robot(RobotState(stamp, robot, velocity, theta))


def _sim_action(sim, command, kinematics, dt):
    s = sim.state
    if kinematics == "holonomic":
        return base_to_world((command.linear_x, command.linear_y), s.robot_theta[0])
    return np.array([command.linear_x - s.robot_speed[0], command.angular_z * dt])


def _executed(sim_config, action, speed):
    """What the simulator does with a raw network action: the velocity command it amounts to."""
    r = sim_config.robot
    if r.kinematics == "holonomic":
        norm = float(np.hypot(*action))
        return action / norm * r.v_pref if norm > r.v_pref else action
    dv = np.clip(action[0], -r.max_delta_v, r.max_delta_v)
    dtheta = np.clip(action[1], -r.max_delta_theta, r.max_delta_theta)
    return np.array([np.clip(speed + dv, -r.v_pref, r.v_pref), dtheta / sim_config.time_step])


@pytest.mark.parametrize("experiment", ["fov360", "fov90", "fov360_unicycle"])
def test_controller_reproduces_the_simulator_rollout(experiment, tiny_network):
    """Fed the simulator's states the way the ROS inputs carry them (positions only, velocities
    estimated), the controller commands what the in-simulator rollout does, step by step."""
    cfg = dataclasses.replace(load_sim_config(experiment), time_limit=12.0)
    network = tiny_network()
    seed = 1003

    sim = BatchCrowdSim(cfg, 1)
    obs = sim.reset(seeds=[seed])
    adapter = TorchPolicyAdapter(network)
    adapter.reset(1)
    reference, speeds, done = [], [], np.ones(1, bool)
    while True:
        speeds.append(float(sim.state.robot_speed[0]))
        reference.append(adapter.act(obs, done)[0])
        done[:] = False
        obs, _, terminated, truncated, _ = sim.step(reference[-1][None])
        if terminated[0] or truncated[0]:
            break

    sim = BatchCrowdSim(cfg, 1)
    sim.reset(seeds=[seed])
    ctl = PolicyController(TorchPolicyAdapter(network), cfg, PolicyNodeConfig(max_angular_speed=10.0))
    stamp = cfg.time_step
    ctl.set_goal(Goal(stamp, sim.state.robot_goal[0]))
    for k, action in enumerate(reference):
        s = sim.state
        present = np.flatnonzero(s.human_present[0])
        ctl.update_humans(HumanDetections(stamp, present, s.human_pos[0, present], s.human_radius[0, present]))
        ctl.update_robot(RobotState(stamp, s.robot_pos[0], s.robot_vel[0], s.robot_theta[0]))
        assert ctl.lockstep_ready()
        command = ctl.step(stamp)
        assert command.stop_reason is None
        np.testing.assert_allclose(command.action, action, atol=1e-6, err_msg=f"step {k}")
        if cfg.robot.kinematics == "holonomic":
            got = base_to_world((command.linear_x, command.linear_y), s.robot_theta[0])
        else:
            got = np.array([command.linear_x, command.angular_z])
        np.testing.assert_allclose(got, _executed(cfg, action, speeds[k]), atol=1e-6, err_msg=f"step {k}")
        sim.step(_sim_action(sim, command, cfg.robot.kinematics, cfg.time_step)[None])
        stamp += cfg.time_step
    assert not ctl.lockstep_ready()


def test_a_new_goal_resets_hidden_state_memory_and_slots(tiny_network):
    network = tiny_network()
    ctl = PolicyController(TorchPolicyAdapter(network), load_sim_config("fov360"), PolicyNodeConfig())
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    for k in range(5):
        feed(ctl, 0.25 * k, robot=(0.1 * k, 0.0), humans=((2.0, 1.0 + 0.1 * k),))
        ctl.step(0.25 * k)
    assert ctl.set_goal(Goal(2.0, (-4.0, 4.0)))
    assert not ctl.set_goal(Goal(2.0, (-4.0, 4.0)))  # a repeat is not a new goal
    assert not ctl.slots.occupied.any()
    assert "humans" in ctl.step(1.0).stop_reason  # empty slots are not "nobody around"
    feed(ctl, 2.0, robot=(0.5, 0.0), humans=((2.0, 1.5),))
    after_reset = ctl.step(2.0).action

    fresh = PolicyController(TorchPolicyAdapter(network), load_sim_config("fov360"), PolicyNodeConfig())
    fresh.set_goal(Goal(2.0, (-4.0, 4.0)))
    feed(fresh, 2.0, robot=(0.5, 0.0), humans=((2.0, 1.5),))
    np.testing.assert_array_equal(after_reset, fresh.step(2.0).action)


def test_a_reassigned_slot_starts_from_a_zero_hidden_state(tiny_network):
    network = tiny_network()
    ctl = PolicyController(TorchPolicyAdapter(network), load_sim_config("fov360"), PolicyNodeConfig())
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    for k in range(3):
        feed(ctl, 0.25 * k, humans=((2.0, 1.0),), ids=[11])
        ctl.step(0.25 * k)
    hidden = ctl.policy.hidden["spatial"]
    assert hidden[0, 0].abs().sum() > 0
    ctl.update_humans(detections(0.75, [12], [[2.0, 1.0]], ended=[11]))
    ctl.update_robot(RobotState(0.75, (0, 0), (0, 0), 0.0))
    assert ctl.slots.slot_of(12) == 0
    recording = RecordingPolicy()
    ctl.policy, policy = recording, ctl.policy
    ctl.step(0.75)
    assert recording.forgotten == [[0]]
    policy.forget_slots([0])
    assert policy.hidden["spatial"][0, 0].abs().sum() == 0


def test_lost_humans_are_extrapolated_then_forgotten():
    ctl = controller(track_timeout=1.0)
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    feed(ctl, 0.0, humans=((2.0, 0.0),))
    ctl.step(0.0)
    feed(ctl, 0.25, humans=((2.0, 0.25),))
    ctl.step(0.25)
    feed(ctl, 0.5, humans=(), ids=[])  # the human is not detected any more
    ctl.step(0.5)
    obs = ctl.policy.observations[-1]
    np.testing.assert_allclose(obs["spatial_edges"][0, 0], [2.0, 0.5], atol=1e-6)  # moving at 1 m/s in y
    assert obs["spatial_mask"][0, 0] == 1.0 and obs["visible"][0, 0] == 0.0
    feed(ctl, 1.5, humans=(), ids=[])
    ctl.step(1.5)
    obs = ctl.policy.observations[-1]
    assert obs["spatial_mask"][0, 0] == 0.0
    assert ctl.policy.forgotten[-1] == [0]


def test_safety_stops():
    ctl = controller(input_timeout=0.5)
    assert ctl.step(0.0).stop_reason == "no goal"
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    assert "robot state" in ctl.step(0.0).stop_reason
    ctl.update_robot(RobotState(0.0, (0, 0), (0, 0), 0.0))
    assert "humans" in ctl.step(0.0).stop_reason
    ctl.update_humans(detections(0.0, [], []))
    command = ctl.step(0.1)
    assert command.stop_reason is None and command.linear_x > 0
    stopped = ctl.step(0.6)
    assert "older than input_timeout" in stopped.stop_reason
    assert (stopped.linear_x, stopped.linear_y, stopped.angular_z) == (0.0, 0.0, 0.0)
    # Stamps newer than the clock (sim time arriving after the data) are not stale.
    ctl.update_robot(RobotState(5.0, (0, 0), (0, 0), 0.0))
    ctl.update_humans(detections(5.0, [], []))
    assert ctl.step(0.0).stop_reason is None
    with pytest.raises(ValueError):
        RobotState(0.0, (math.nan, 0), (0, 0), 0.0)
    with pytest.raises(ValueError):
        Goal(0.0, (math.inf, 0.0))
    ctl.policy.action = np.array([math.nan, 0.0])
    assert "finite" in ctl.step(5.0).stop_reason


def test_a_reordered_input_is_dropped():
    ctl = controller()
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    feed(ctl, 1.0, robot=(1.0, 0.0))
    assert ctl.update_robot(RobotState(0.7, (0.0, 0.0), (0, 0), 0.0)) == "stale"
    assert ctl.update_humans(detections(0.7, [0], [[9.0, 9.0]])) == "stale"
    assert ctl.robot.position.tolist() == [1.0, 0.0] and ctl.slots.position[0].tolist() == [5.0, 5.0]
    assert ctl.step(1.0).stop_reason is None


@pytest.mark.parametrize("stream", ["robot", "humans"])
def test_one_future_stamped_input_does_not_stop_the_robot_for_good(stream):
    ctl = controller()
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    for k in range(4):
        feed(ctl, 0.25 * k)
        assert ctl.step(0.25 * k).stop_reason is None
    if stream == "robot":
        assert ctl.update_robot(RobotState(1e6, (0, 0), (0, 0), 0.0)) == "new"
    else:
        assert ctl.update_humans(detections(1e6, [0], [[5.0, 5.0]])) == "new"
    assert ctl.step(1.0).stop_reason is not None        # the other input looks 1e6 s old
    resets = ctl.policy.resets
    # The valid stream goes on: a clock jump back, every input restarted, the goal kept.
    if stream == "robot":
        verdict = ctl.update_robot(RobotState(1.0, (0, 0), (0, 0), 0.0))
    else:
        verdict = ctl.update_humans(detections(1.0, [0], [[5.0, 5.0]]))
    assert verdict == "jump"
    assert ctl.policy.resets == resets + 1 and ctl.goal is not None
    feed(ctl, 1.25)
    assert ctl.step(1.25).stop_reason is None
    # The restarted stream's own order holds again.
    assert ctl.update_robot(RobotState(1.0, (0, 0), (0, 0), 0.0)) == "stale"


def test_a_clock_jump_back_restarts_lockstep():
    ctl = controller(lockstep=True)
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    for k in range(1, 9):
        feed(ctl, 0.25 * k)
        assert ctl.lockstep_ready()
        ctl.step(0.25 * k)
    feed(ctl, 0.25)                                      # the bag restarted
    assert ctl.lockstep_ready() and ctl.step(0.25).stop_reason is None


def test_inputs_beyond_float32_are_rejected_and_a_poisoned_policy_recovers(tiny_network):
    for bad in (lambda: RobotState(0.0, (1e39, 0.0), (0, 0), 0.0), lambda: Goal(0.0, (0.0, -1e39)),
                lambda: detections(0.0, [0], [[1e39, 0.0]])):
        with pytest.raises(ValueError, match="float32"):
            bad()
    # Each input fits float32, their difference does not: stopped before the policy sees it.
    ctl = controller()
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    feed(ctl, 0.0, robot=(-3e38, 0.0), humans=((3e38, 1.0),))
    assert "observation is not finite" in ctl.step(0.0).stop_reason and ctl.policy.observations == []
    # A non-finite output (the hidden state went non-finite with it): the state starts afresh,
    # so the policy drives again at the next valid step.
    ctl = PolicyController(TorchPolicyAdapter(tiny_network()), load_sim_config("fov360"), PolicyNodeConfig())
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    feed(ctl, 0.0, humans=((2.0, 1.0),))
    assert ctl.step(0.0).stop_reason is None
    for h in ctl.policy.hidden.values():
        h.fill_(math.nan)
    feed(ctl, 0.25, humans=((2.0, 1.0),))
    assert "policy state reset" in ctl.step(0.25).stop_reason
    feed(ctl, 0.5, humans=((2.0, 1.0),))
    command = ctl.step(0.5)
    assert command.stop_reason is None and np.all(np.isfinite(command.action))


def test_the_watchdog_stops_within_input_timeout_of_the_inputs():
    ctl = controller(input_timeout=0.5)
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    feed(ctl, 10.0)
    assert ctl.input_deadline() is None                  # nothing driven yet
    assert ctl.step(10.0).stop_reason is None
    deadline = ctl.input_deadline()
    assert 10.45 <= deadline < 10.5
    assert ctl.watchdog(deadline - 0.01) is None
    assert "watchdog" in ctl.watchdog(deadline).stop_reason
    assert ctl.input_deadline() is None                  # stopped: nothing to watch
    assert ctl.step(deadline).stop_reason is not None    # the control step agrees
    feed(ctl, 10.3)                                      # fresh inputs move the deadline
    ctl.step(10.3)
    assert ctl.watchdog(deadline) is None and ctl.input_deadline() > deadline


def test_the_watchdog_waits_for_a_robot_state_of_the_new_goal():
    """The sim bridge's episode boundary: the new goal and its first humans are in, the robot state
    is still the old goal's (two steps old: the terminal state is never published). No stop: in
    lockstep it would be taken for the answer to the new episode's first state."""
    ctl = controller(input_timeout=0.5)
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    feed(ctl, 10.0)
    assert ctl.step(10.0).stop_reason is None            # driving
    ctl.set_goal(Goal(10.5, (-4.0, 4.0)))
    ctl.update_humans(detections(10.5, [0], [(2.0, 1.0)]))
    assert ctl.input_deadline() is None and ctl.watchdog(10.5) is None
    ctl.update_robot(RobotState(10.5, (0.0, 0.0), (0.0, 0.0), 0.0))
    assert 10.95 <= ctl.input_deadline() < 11.0          # watched again from the new goal's inputs


def test_a_flood_of_humans_is_cut_to_the_nearest():
    ctl = controller()
    n = ctl.slots.num_slots
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    ctl.update_robot(RobotState(0.0, (100.0, 0.0), (0, 0), 0.0))
    far = [(1000.0 + k, 0.0) for k in range(10_000)]
    near = [(100.0, 1.0 + k) for k in range(n)]
    ids = list(range(10_000 + n))
    ctl.update_humans(detections(0.0, ids, far[:5000] + near + far[5000:]))
    assert ctl.humans_dropped == 10_000 + n - 4 * n
    assert sorted(ctl.slots.track_id.tolist()) == list(range(5000, 5000 + n))
    assert ctl.step(0.0).stop_reason is None
    ctl.update_humans(detections(0.25, [1], [(101.0, 0.0)]))
    assert ctl.humans_dropped == 0


def test_goal_reached_stops_and_clears_the_goal():
    ctl = controller(goal_tolerance=0.3)
    ctl.set_goal(Goal(0.0, (1.0, 0.0)))
    assert ctl.status == "active"
    feed(ctl, 0.0, robot=(0.8, 0.0))
    command = ctl.step(0.0)
    assert command.stop_reason == "goal reached" and ctl.status == "reached" and ctl.goal is None
    assert ctl.step(0.1).stop_reason == "no goal"
    # The same goal message again (the sim bridge's liveness probe) is no new goal; a new one is.
    assert not ctl.set_goal(Goal(0.0, (1.0, 0.0))) and ctl.status == "reached" and ctl.goal is None
    assert ctl.set_goal(Goal(0.5, (1.0, 0.0))) and ctl.status == "active"


def test_holonomic_commands_are_in_the_base_frame_and_limited():
    ctl = controller(RecordingPolicy((2.0, 0.0)), max_linear_speed=0.8, max_linear_accel=1.0)
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    feed(ctl, 0.0, theta=math.pi / 2)
    command = ctl.step(0.0)
    # Heading +y: a world +x velocity is the robot's right (-y in the base frame); 1 m/s^2 * 0.25 s.
    np.testing.assert_allclose([command.linear_x, command.linear_y, command.angular_z], [0.0, -0.25, 0.0],
                               atol=1e-12)
    for k in range(1, 6):
        feed(ctl, 0.25 * k, theta=math.pi / 2)
        command = ctl.step(0.25 * k)
    np.testing.assert_allclose([command.linear_x, command.linear_y], [0.0, -0.8], atol=1e-12)


def test_unicycle_commands_follow_the_simulator_kinematics():
    ctl = controller(RecordingPolicy((0.5, -0.5)), experiment="fov360_unicycle", max_angular_speed=0.3)
    ctl.set_goal(Goal(0.0, (4.0, 4.0)))
    theta = 0.3
    feed(ctl, 0.0, theta=theta, velocity=(0.4 * math.cos(theta), 0.4 * math.sin(theta)))
    command = ctl.step(0.0)
    # dv clipped to 0.1 on top of the measured 0.4 m/s; dtheta clipped to -0.1 rad -> -0.4 rad/s -> -0.3.
    assert command.linear_x == pytest.approx(0.5) and command.linear_y == 0.0
    assert command.angular_z == pytest.approx(-0.3)


def test_frames_round_trip():
    v = np.array([0.3, -0.7])
    np.testing.assert_allclose(base_to_world(world_to_base(v, 1.1), 1.1), v, atol=1e-15)
    assert quaternion_to_yaw(yaw_to_quaternion(-2.5)) == pytest.approx(-2.5, abs=1e-15)


def test_model_resolution_fails_clearly(tmp_path):
    missing = tmp_path / "none.pt"
    with pytest.raises(ModelNotFoundError, match=r"none\.pt.*crowdnav train.*`model` parameter"):
        resolve_model(str(missing))
    with pytest.raises(ModelNotFoundError, match=re.escape(DEFAULT_MODEL)):
        load_policy_for_node(PolicyNodeConfig(model=DEFAULT_MODEL if not _shipped() else str(missing)))
    policy, sim_config, description = load_policy_for_node(PolicyNodeConfig(model="orca", experiment="fov90"))
    assert isinstance(policy, OrcaPolicy) and sim_config.robot.fov_deg == 90.0 and "orca" in description


def test_the_node_drives_the_experiment_it_is_given_and_refuses_a_model_that_does_not_fit(tmp_path):
    """A checkpoint on another experiment plays that experiment's robot and view (the graph passes
    the simulator's experiment, crowdnav_dsrnn.graph_processes.write_params); one of another robot
    is a one-line error, as crowdnav evaluate gives."""
    import yaml

    from crowdnav_dsrnn.graph_processes import write_params

    _, own, _ = load_policy_for_node(PolicyNodeConfig(model="dsrnn_fov360_anneal.pt"))
    _, narrow, _ = load_policy_for_node(PolicyNodeConfig(model="dsrnn_fov360_anneal.pt", experiment="fov90"))
    assert own.robot.fov_deg == 360.0 and narrow.robot.fov_deg == 90.0
    with pytest.raises(ValueError, match=r"dsrnn_turtlebot\.pt was trained with diff_drive kinematics") as exc:
        load_policy_for_node(PolicyNodeConfig(model="dsrnn_turtlebot.pt", experiment="fov360"))
    assert "\n" not in str(exc.value)
    params = yaml.safe_load(write_params(tmp_path / "p.yaml", model="dsrnn_fov360_anneal.pt", experiment="fov90",
                                         first_case=0, episodes=1, real_time_factor=0.0, gif_path=None).read_text())
    assert params["policy_node"]["ros__parameters"]["experiment"] == "fov90"
    assert params["crowdsim_node"]["ros__parameters"]["experiment"] == "fov90"


def _shipped() -> bool:
    try:
        resolve_model(DEFAULT_MODEL)
    except ModelNotFoundError:
        return False
    return True


@pytest.mark.parametrize("bad", [dict(input_timeout=0.0), dict(max_linear_accel=-1.0), dict(model=""),
                                 dict(max_linear_speed=math.nan)])
def test_invalid_policy_parameters_are_rejected(bad):
    with pytest.raises(ValueError):
        PolicyNodeConfig(**bad)


# -- localization -----------------------------------------------------------------------------------
def _camera_message(stamp, base_xy, base_yaw, base_velocity, yaw_rate, cfg: LocalizationConfig, variance=0.01):
    """The T265 message of a base moving in the plane, for a camera mounted per ``cfg``."""
    r_base = rpy_to_matrix(0.0, 0.0, base_yaw)
    r_cam = r_base @ rpy_to_matrix(*cfg.camera_rpy)
    p_base = np.array([base_xy[0], base_xy[1], 0.0])
    p_cam = p_base + r_base @ np.asarray(cfg.camera_xyz)
    omega = np.array([0.0, 0.0, yaw_rate])
    v_cam = np.array([base_velocity[0], base_velocity[1], 0.0]) + np.cross(omega, p_cam - p_base)
    # Quaternion of r_cam (x, y, z, w) from the matrix.
    w = math.sqrt(max(0.0, 1.0 + np.trace(r_cam))) / 2.0
    q = np.array([(r_cam[2, 1] - r_cam[1, 2]) / (4 * w), (r_cam[0, 2] - r_cam[2, 0]) / (4 * w),
                  (r_cam[1, 0] - r_cam[0, 1]) / (4 * w), w])
    return CameraOdometry(stamp, p_cam, q, r_cam.T @ v_cam, r_cam.T @ omega, variance)


def test_localizer_applies_the_extrinsic_and_the_lever_arm():
    cfg = LocalizationConfig(camera_xyz=(0.2, -0.1, 0.35), camera_rpy=(0.05, -0.1, 0.6), zero_on_start=False)
    localizer = Localizer(cfg)
    for k in range(5):
        t = 0.1 * k
        yaw = 0.4 + 0.5 * t
        velocity = (0.3 * math.cos(yaw), 0.3 * math.sin(yaw))
        result = localizer.update(_camera_message(t, (1.0 + t, 2.0), yaw, velocity, 0.5, cfg))
        assert result.warnings == []
        state = result.state
        np.testing.assert_allclose(state.position, [1.0 + t, 2.0], atol=1e-12)
        assert state.theta == pytest.approx(yaw, abs=1e-12)
        np.testing.assert_allclose(state.velocity, velocity, atol=1e-12)
        assert state.yaw_rate == pytest.approx(0.5, abs=1e-12)


def test_localizer_rezeroes_to_the_initial_pose():
    cfg = LocalizationConfig(initial_pose=(1.0, -1.0, math.pi / 2))
    localizer = Localizer(cfg)
    first = localizer.update(_camera_message(0.0, (3.0, 4.0), 0.0, (1.0, 0.0), 0.0, cfg)).state
    np.testing.assert_allclose(first.position, [1.0, -1.0], atol=1e-12)
    assert first.theta == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(first.velocity, [0.0, 1.0], atol=1e-12)  # forward is now +y
    second = localizer.update(_camera_message(0.5, (3.5, 4.0), 0.0, (1.0, 0.0), 0.0, cfg)).state
    np.testing.assert_allclose(second.position, [1.0, -0.5], atol=1e-12)
    localizer.request_rezero()
    third = localizer.update(_camera_message(1.0, (4.0, 4.0), 0.0, (1.0, 0.0), 0.0, cfg)).state
    np.testing.assert_allclose(third.position, [1.0, -1.0], atol=1e-12)


def test_localizer_reports_bad_input():
    cfg = LocalizationConfig(zero_on_start=False, max_speed=2.0)
    localizer = Localizer(cfg)
    good = _camera_message(0.0, (0.0, 0.0), 0.0, (0.0, 0.0), 0.0, cfg)
    assert localizer.update(good).state is not None
    bad = dataclasses.replace(good, stamp=0.1, position=np.array([math.nan, 0.0, 0.0]))
    result = localizer.update(bad)
    assert result.state is None and result.warnings[0][0] == "invalid"
    zero_q = dataclasses.replace(good, stamp=0.1, orientation=np.zeros(4))
    assert localizer.update(zero_q).warnings[0][0] == "invalid"
    assert localizer.update(good).warnings[0][0] == "stamp"  # not newer
    jump = localizer.update(_camera_message(0.1, (1.0, 0.0), 0.0, (0.0, 0.0), 0.0, cfg))
    assert jump.state is not None and [kind for kind, _ in jump.warnings] == ["jump"]
    unsure = localizer.update(_camera_message(0.2, (1.0, 0.0), 0.0, (0.0, 0.0), 0.0, cfg, variance=1.0))
    assert unsure.state is None and [kind for kind, _ in unsure.warnings] == ["confidence"]  # not forwarded


def test_localizer_drops_reorders_and_restarts_after_a_clock_jump():
    cfg = LocalizationConfig(zero_on_start=False)
    localizer = Localizer(cfg)
    for t in (0.0, 0.1, 0.2):
        assert localizer.update(_camera_message(t, (t, 0.0), 0.0, (1.0, 0.0), 0.0, cfg)).state is not None
    reordered = localizer.update(_camera_message(0.15, (0.15, 0.0), 0.0, (1.0, 0.0), 0.0, cfg))
    assert reordered.state is None and reordered.warnings[0][0] == "stamp"
    # Issue 36: one message far in the future, or stamped 0, amid the stream is an outlier: dropped
    # with a warning, and the valid stream goes on as if it had not come.
    for outlier in (1e6, 0.0):
        dropped = localizer.update(_camera_message(outlier, (0.3, 0.0), 0.0, (1.0, 0.0), 0.0, cfg))
        assert dropped.state is None and dropped.warnings[0][0] == "stamp" and "dropped" in dropped.warnings[0][1]
    for t in (0.4, 0.5):
        result = localizer.update(_camera_message(t, (t, 0.0), 0.0, (1.0, 0.0), 0.0, cfg))
        assert result.state is not None and result.state.stamp == t and result.warnings == []
    # A real jump (the source's clock stepped 10 s on) is taken once three messages agree on it.
    verdicts = [localizer.update(_camera_message(t, (0.6, 0.0), 0.0, (0.0, 0.0), 0.0, cfg)) for t in (10.5, 10.6, 10.7)]
    assert [r.state is None for r in verdicts] == [True, True, False]
    assert [kind for kind, _ in verdicts[-1].warnings] == ["clock jump"] and verdicts[-1].state.stamp == 10.7


# -- sim bridge ----------------------------------------------------------------------------------
def test_episode_runner_measures_like_run_episodes():
    cfg = load_sim_config("fov360")
    seeds = [1000, 1001]
    from crowdnav_dsrnn.policies import make_baseline

    expected = run_episodes(make_baseline("orca", cfg), cfg, seeds, num_envs=1)
    runner = EpisodeRunner(cfg, seeds, cases=[0, 1])
    policy = make_baseline("orca", cfg)
    records = []
    while runner.start_next():
        record = None
        while record is None:
            action = policy.act({k: v for k, v in runner.sim.observation.items()})[0]
            twist = world_to_base(action, runner.sim.state.robot_theta[0])
            record = runner.step(runner.action_from_twist(twist[0], twist[1], 0.0))
        records.append(record)
    for got, want in zip(records, expected):
        assert got["outcome"] == want["outcome"] and got["steps"] == want["steps"]
        for key, value in want.items():
            if isinstance(value, float) and math.isnan(value):
                assert math.isnan(got[key])
            else:
                assert got[key] == pytest.approx(value, abs=1e-9), key
    assert runner.stamp_ns == runner.dt_ns * (sum(r["steps"] for r in records) + 2)


def _short_runner(episodes=2, time_limit=0.75):
    cfg = dataclasses.replace(load_sim_config("fov360"), time_limit=time_limit)
    return EpisodeRunner(cfg, list(range(1000, 1000 + episodes)))


def test_lockstep_stepper_waits_for_the_graph_the_ack_and_each_answer():
    config = CrowdSimNodeConfig(num_episodes=2, real_time_factor=0.0, lockstep=True, answer_timeout=1.0)
    stepper = Stepper(config, _short_runner())
    assert not stepper.on_timer(0.0, graph_ready=False).publish_goal
    events = stepper.on_timer(0.1, graph_ready=True)
    assert events.publish_goal and not events.publish_state
    assert not stepper.on_goal_status(12345, 0.2).publish_state  # someone else's goal
    assert stepper.on_timer(1.2).publish_goal  # re-published while waiting
    assert stepper.on_goal_status(stepper.goal_stamp_ns, 1.3).publish_state
    assert stepper.on_cmd(0.1, 0.0, 0.0, 1.4).publish_state  # answered: the next state at once
    assert not stepper.on_timer(1.5).publish_state  # no answer yet, no timeout yet
    events = stepper.on_timer(2.5)  # answer timeout: zero action
    assert events.publish_state and events.warnings[0][0] == "answer timeout"
    events = stepper.on_cmd(0.0, 0.0, 0.0, 2.6)  # third step: the time limit ends the episode
    assert [r["outcome"] for r in events.outcomes] == ["timeout"] and events.publish_goal
    assert stepper.on_timer(20.0).warnings[0][0] == "ack timeout"
    for t in (21.0, 21.1):
        stepper.on_cmd(0.0, 0.0, 0.0, t)
    events = stepper.on_cmd(0.0, 0.0, 0.0, 21.2)
    assert events.done and events.outcomes[0]["episode"] == 1
    assert stepper.phase == Stepper.DONE


def test_paced_lockstep_and_real_time_stepping():
    paced = Stepper(CrowdSimNodeConfig(real_time_factor=2.0, lockstep=True), _short_runner())
    paced.on_timer(0.0)
    assert paced.on_goal_status(paced.goal_stamp_ns, 0.0).publish_state
    assert not paced.on_cmd(0.0, 0.0, 0.0, 0.01).publish_state  # answered, but dt / 2 has not passed
    assert paced.on_timer(0.125).publish_state

    config = CrowdSimNodeConfig(real_time_factor=1.0, lockstep=False, answer_timeout=0.5)
    runner = _short_runner()
    runner.clock_offset_ns = runner.dt_ns // 2  # as the node sets it in real time
    real_time = Stepper(config, runner)
    assert real_time.timer_period == 0.125
    real_time.on_timer(0.0)
    assert real_time.on_goal_status(real_time.goal_stamp_ns, 0.0).publish_state
    assert runner.stamp_ns == 375_000_000  # off the dt grid by half a step
    real_time.on_cmd(1.0, 0.0, 0.0, 0.0)
    x0 = runner.sim.state.robot_pos[0].copy()
    mid = real_time.on_timer(0.125)  # the mid-step tick: only the clock, on the dt grid
    assert mid.clock_ns == 500_000_000 and not mid.publish_state
    assert real_time.on_timer(0.25).publish_state  # steps with the latest command
    np.testing.assert_allclose(np.hypot(*(runner.sim.state.robot_pos[0] - x0)), 0.25)
    x1 = runner.sim.state.robot_pos[0].copy()
    real_time.on_timer(0.875)
    real_time.on_timer(1.0)  # the command is 1 s old: zero action
    np.testing.assert_allclose(runner.sim.state.robot_pos[0], x1)


def test_real_time_policy_phase_moves_the_policys_tick_later_in_the_step():
    """policy_phase 0.75: four timer calls per step, the clock tick on the dt grid after three of
    them (perception has 3/4 of a step for the frame), the step after the fourth."""
    config = CrowdSimNodeConfig(real_time_factor=1.0, lockstep=False, policy_phase=0.75)
    runner = _short_runner()
    runner.clock_offset_ns = runner.dt_ns // 4  # as the node sets it: dt - 0.75 dt
    stepper = Stepper(config, runner)
    assert stepper.timer_period == pytest.approx(0.0625)
    stepper.on_timer(0.0)
    assert stepper.on_goal_status(stepper.goal_stamp_ns, 0.0).publish_state
    assert runner.stamp_ns == 250_000_000 + 62_500_000  # a quarter step past the grid
    stepper.on_cmd(1.0, 0.0, 0.0, 0.0)
    events = [stepper.on_timer(0.0625 * k) for k in (1, 2, 3, 4)]
    assert [e.clock_ns for e in events[:3]] == [None, None, 500_000_000]
    assert not any(e.publish_state for e in events[:3]) and events[3].publish_state
    assert runner.stamp_ns == 500_000_000 + 62_500_000


@pytest.mark.parametrize("phase", [0.0, 1.0, 0.3, -0.5])
def test_a_policy_phase_off_the_eighths_grid_is_rejected(phase):
    with pytest.raises(ValueError, match="policy_phase"):
        CrowdSimNodeConfig(policy_phase=phase)


@pytest.mark.parametrize("bad", [dict(real_time_factor=0.0, lockstep=False), dict(num_episodes=0),
                                 dict(first_case=999, num_episodes=2), dict(gif_episode=10, num_episodes=10)])
def test_invalid_crowdsim_parameters_are_rejected(bad):
    with pytest.raises(ValueError):
        CrowdSimNodeConfig(**bad)


def test_warm_up_leaves_no_trace_in_the_first_steps():
    """The policy node warms its controller before it reports up (the first lockstep answer is
    then not the slow one); the steps after it are those of a controller never warmed."""
    from crowdnav_dsrnn.control.controller import Goal, load_policy_for_node

    commands = []
    for warm in (False, True):
        policy, sim_config, _ = load_policy_for_node(PolicyNodeConfig(model="dsrnn_fov360_anneal.pt"))
        ctl = PolicyController(policy, sim_config, PolicyNodeConfig())
        if warm:
            ctl.warm_up()
        ctl.set_goal(Goal(0.0, (4.0, 3.0)))
        steps = []
        for k in range(4):
            feed(ctl, 0.25 * k, robot=(0.1 * k, 0.0), humans=((2.0, 1.0 - 0.1 * k), (-1.0, 3.0)))
            steps.append(ctl.step(0.25 * k).action)
        commands.append(np.array(steps))
    np.testing.assert_array_equal(commands[0], commands[1])
