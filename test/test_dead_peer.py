"""A policy that stops answering the sim bridge (issue 14): detected, logged once, the run ends.

The stepper's rule is tested on its own, with the wall times it is given (no clock is read);
crowdsim_node alone in lockstep with a fake policy that falls silent (in-process, then as the
process ``ros2 run`` starts, for its exit code); and ``crowdnav graph`` with a policy that
ignores everything. The ROS tests wait for outcomes (the node's finished future, the process's
exit, the graph's error), never for a time: the only timeouts are the node's own peer_timeout.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import pytest

from crowdnav_dsrnn.sim.config import load_sim_config
from sim_bridge.episodes import CrowdSimNodeConfig, EpisodeRunner, Stepper


def _runner(episodes=2, time_limit=30.0):
    cfg = dataclasses.replace(load_sim_config("fov360"), time_limit=time_limit)
    return EpisodeRunner(cfg, list(range(1000, 1000 + episodes)))


def _lockstep(time_limit=30.0, **config):
    defaults = dict(num_episodes=2, real_time_factor=0.0, lockstep=True, answer_timeout=1.0, peer_timeout=3.0)
    config = CrowdSimNodeConfig(**{**defaults, **config})
    return Stepper(config, _runner(config.num_episodes, time_limit))


def _start(stepper, now=0.0):
    assert stepper.on_timer(now, graph_ready=True).publish_goal
    assert stepper.on_goal_status(stepper.goal_stamp_ns, now).publish_state


# -- the stepper ----------------------------------------------------------------------------------
def test_a_silent_policy_is_lost_after_peer_timeout_across_answer_timeouts():
    stepper = _lockstep()
    _start(stepper)
    stepper.on_cmd(0.1, 0.0, 0.0, 0.5)  # answered: the next state at once
    lost, timeouts = [], 0
    for k in range(1, 40):  # ticks of 1/8 s, nothing heard after 0.5 s
        events = stepper.on_timer(0.5 + 0.125 * k)
        assert not events.outcomes
        timeouts += len(events.warnings)
        if events.peer_lost:
            lost.append((0.5 + 0.125 * k, events))
    when, events = lost[0]
    assert len(lost) == 1 and when == 3.625 and timeouts == 2  # silence > 3 s, answer timeouts in between
    assert "no cmd_vel or goal status from the policy for 3.1 s (peer_timeout 3 s)" in events.peer_lost
    assert "episode 0 (case 0) is not scored" in events.peer_lost
    assert stepper.phase == Stepper.PEER_LOST
    # Nothing moves any more, whatever comes.
    assert not stepper.on_cmd(0.1, 0.0, 0.0, 5.0).publish_state
    assert not stepper.on_goal_status(stepper.goal_stamp_ns, 5.0).publish_state
    assert not stepper.on_timer(100.0).publish_state


def test_answers_own_pacing_and_the_goal_acknowledgement_keep_the_policy_alive():
    slow = _lockstep()
    _start(slow)
    t = 0.0
    for _ in range(10):  # every answer 0.9 s after its state: just inside answer_timeout 1 s
        t += 0.9
        assert not slow.on_timer(t - 0.45).peer_lost
        slow.on_cmd(0.0, 0.0, 0.0, t)
    assert slow.phase == Stepper.WAIT_ANSWER

    paced = _lockstep(real_time_factor=0.05)  # 5 wall s per step, longer than peer_timeout
    _start(paced)
    paced.on_cmd(0.0, 0.0, 0.0, 0.125)  # answered at once: the stepper waits on its own clock
    assert not any(paced.on_timer(0.125 * k).peer_lost for k in range(2, 40))
    assert paced.on_timer(5.0).publish_state
    # The next state goes unanswered: silence from the state at 5 s, not from the answer at 0.125 s.
    assert not paced.on_timer(6.5).peer_lost and not paced.on_timer(7.875).peer_lost
    assert paced.on_timer(8.125).peer_lost

    ack = _lockstep(goal_ack_timeout=100.0)
    ack.on_timer(0.0, graph_ready=True)
    for k in range(1, 10):  # the goal re-published each second, answered with an older status
        ack.on_goal_status(-5, 2.0 * k)
        assert not ack.on_timer(2.0 * k + 1.0).peer_lost
    assert ack.on_timer(21.5).peer_lost  # then silence


def test_the_wait_for_the_graph_and_a_finished_run_are_not_silences():
    stepper = _lockstep(num_episodes=1, time_limit=2.5)
    assert not any(stepper.on_timer(t, graph_ready=False).peer_lost for t in (0.0, 10.0, 100.0))
    _start(stepper, 100.0)
    done, k = False, 0
    while not done:  # a zero action every 2 s, answer timeouts in between: the episode ends
        k += 1
        t = 100.0 + 0.125 * k
        events = [stepper.on_timer(t)] + ([stepper.on_cmd(0.0, 0.0, 0.0, t)] if k % 16 == 0 else [])
        assert not any(e.peer_lost for e in events)
        done = any(e.done for e in events)
    assert stepper.phase == Stepper.DONE
    assert not stepper.on_timer(t + 1000.0).peer_lost


def test_real_time_counts_only_waits_on_a_policy_once_heard():
    config = dict(real_time_factor=1.0, lockstep=False, answer_timeout=0.5, goal_ack_timeout=1.0, peer_timeout=3.0)
    absent = Stepper(CrowdSimNodeConfig(**config), _runner())
    absent.on_timer(0.0, graph_ready=False)  # no policy connected: real time starts anyway
    assert not any(absent.on_timer(0.125 * k, graph_ready=False).peer_lost for k in range(1, 200))

    stopped = Stepper(CrowdSimNodeConfig(**config), _runner())
    stopped.on_timer(0.0)
    assert stopped.on_goal_status(stopped.goal_stamp_ns, 0.1).publish_state
    stopped.on_cmd(0.0, 0.0, 0.0, 0.2)  # one zero command, then silence: a stopped policy, not a dead one
    probes = 0
    for k in range(2, 100):
        t = 0.125 * k
        events = stopped.on_timer(t)
        assert not events.peer_lost
        # A new episode (the frozen robot was hit) or a probe: the policy node answers each goal message.
        if events.publish_goal or events.probe_goal:
            probes += events.probe_goal
            stopped.on_goal_status(stopped.goal_stamp_ns, t)
    assert probes >= 10  # one per second of silence

    dead = Stepper(CrowdSimNodeConfig(**config), _runner())
    dead.on_timer(0.0, graph_ready=True)  # connected, then never a word: no ack, running without it
    events = [dead.on_timer(0.125 * k) for k in range(1, 40)]
    assert any(kind == "ack timeout" for e in events for kind, _ in e.warnings)
    assert [0.125 * (k + 1) for k, e in enumerate(events) if e.peer_lost] == [3.125]


def test_real_time_a_policy_that_dies_mid_episode_is_lost_during_the_episode():
    """The policy drives (a command each tick), then dies at 2 s: the goal is re-published as a
    probe after each second of silence, nobody answers, and peer_timeout after its last command
    the run stops in the middle of the episode, which gets no outcome."""
    config = CrowdSimNodeConfig(real_time_factor=1.0, lockstep=False, answer_timeout=0.5, goal_ack_timeout=1.0,
                                peer_timeout=3.0)
    stepper = Stepper(config, _runner())
    stepper.on_timer(0.0, graph_ready=True)
    assert stepper.on_goal_status(stepper.goal_stamp_ns, 0.0).publish_state
    probes, lost, outcomes = [], [], []
    for k in range(1, 80):
        t = 0.125 * k
        events = stepper.on_timer(t)
        outcomes += events.outcomes
        if events.probe_goal:
            probes.append(t)
        if events.peer_lost:
            lost.append((t, events.peer_lost))
        if t <= 2.0 and stepper.phase == Stepper.RUNNING:
            stepper.on_cmd(0.3, 0.0, 0.0, t)
    assert not outcomes and probes == [3.0, 4.0, 5.0]
    assert [t for t, _ in lost] == [5.125] and "episode 0 (case 0) is not scored" in lost[0][1]
    assert stepper.phase == Stepper.PEER_LOST and stepper.runner.index == 0


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_peer_timeout_must_be_positive(bad):
    with pytest.raises(ValueError, match="peer_timeout"):
        CrowdSimNodeConfig(peer_timeout=bad)


# -- crowdsim_node -----------------------------------------------------------------------------------
rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from crowdnav_dsrnn import ros_interface as ri  # noqa: E402
from crowdnav_dsrnn.health import ERROR  # noqa: E402
from crowdnav_dsrnn.nodes import qos  # noqa: E402
from ros_helpers import HANG_BOUND_S, Probe, StandInPolicy, spin_until  # noqa: E402

LOST = "no cmd_vel or goal status from the policy for "
IN_PROCESS_PEER_TIMEOUT = 3.0
"""The fake policy answers in the same executor: far below this even on a loaded machine."""
PROCESS_PEER_TIMEOUT = 10.0
"""Across processes the simulator may see the fake policy's subscriptions a few seconds before the
policy receives its goal (discovery is not symmetric): the timeout must not catch that."""


class FakePolicy(StandInPolicy):
    """What the simulator sees of a policy: it acknowledges each goal and answers the first
    ``answers`` states, then falls silent (killed or hung)."""

    def __init__(self, make, answers: int):
        self.limit = answers
        super().__init__(make, "fake_policy")

    def acknowledges(self) -> bool:
        return self.states < self.limit

    def answers(self) -> bool:
        return self.states <= self.limit


@pytest.mark.ros
def test_crowdsim_node_reports_a_policy_that_falls_silent_once_and_finishes_with_code_1(ros):
    from test_node_io import Watcher, level

    from sim_bridge.crowdsim_node import CrowdSimNode

    make, executor = ros
    node = make(CrowdSimNode, parameter_overrides=[
        Parameter("num_episodes", value=1), Parameter("real_time_factor", value=0.0),
        Parameter("answer_timeout", value=HANG_BOUND_S), Parameter("peer_timeout", value=IN_PROCESS_PEER_TIMEOUT)])
    watcher = Watcher(make)
    policy = FakePolicy(make, answers=3)
    spin_until(executor, node.finished.done, "the dead-peer verdict")
    assert node.finished.result() == 1
    assert policy.states == 4 and not policy.received[ri.SIM_EPISODE]  # the 4th state unanswered, no outcome
    name = "crowdsim_node: simulation"
    spin_until(executor, lambda: name in watcher.statuses and level(watcher.statuses[name]) == ERROR)
    assert watcher.values(name)["phase"] == "peer_lost" and LOST in watcher.statuses[name].message
    lines = [log for log in watcher.logs if log.name == "crowdsim_node" and LOST in log.msg]
    assert len(lines) == 1 and lines[0].level == 40  # ERROR, once
    assert policy.states == 4  # and nothing was stepped since


@pytest.mark.ros
def test_crowdsim_node_in_real_time_notices_a_policy_that_dies_mid_episode(ros):
    """Real time: the fake policy acknowledges, answers 8 states with a stop, then dies. The node
    probes it with the goal, and peer_timeout later ends the run within that episode (case 0: a
    frozen robot times out after 50 s, it is not hit first), with code 1 and no outcome."""
    from sim_bridge.crowdsim_node import CrowdSimNode

    make, executor = ros
    node = make(CrowdSimNode, parameter_overrides=[
        Parameter("num_episodes", value=1), Parameter("lockstep", value=False),
        Parameter("real_time_factor", value=1.0), Parameter("goal_ack_timeout", value=HANG_BOUND_S),
        Parameter("peer_timeout", value=IN_PROCESS_PEER_TIMEOUT)])
    policy = FakePolicy(make, answers=8)
    spin_until(executor, node.finished.done, "the dead-peer verdict")
    assert node.finished.result() == 1 and not policy.received[ri.SIM_EPISODE]
    assert policy.states > 8 and policy.goals >= 2  # stepped on after its death, and probed
    assert node._stepper.phase == "peer_lost" and node._runner.index == 0


@pytest.mark.ros
def test_a_policy_node_stopped_at_its_goal_answers_the_probes_in_real_time(ros, tmp_path):
    """Real time with the real nodes; the policy counts the goal as reached at once (tolerance
    100 m), sends one zero command and falls silent for the rest of the 6 s episode (case 0: the
    frozen robot is not hit). It answers each re-published goal with its status, without taking
    the goal again: no dead-peer verdict, and the episode is scored (the stop held is its own)."""
    import yaml

    from crowdnav_dsrnn.nodes.localization_node import LocalizationNode
    from crowdnav_dsrnn.nodes.policy_node import PolicyNode
    from crowdnav_dsrnn.sim.config import to_dict
    from sim_bridge.crowdsim_node import CrowdSimNode

    make, executor = ros
    experiment = tmp_path / "fov360_6s.yaml"
    experiment.write_text(yaml.safe_dump(to_dict(dataclasses.replace(load_sim_config("fov360"), time_limit=6.0))))
    sim_time, reliable = Parameter("use_sim_time", value=True), Parameter("reliable_inputs", value=True)
    node = make(CrowdSimNode, parameter_overrides=[
        Parameter("experiment", value=str(experiment)), Parameter("num_episodes", value=1),
        Parameter("lockstep", value=False), Parameter("real_time_factor", value=1.0),
        Parameter("goal_ack_timeout", value=HANG_BOUND_S), Parameter("peer_timeout", value=IN_PROCESS_PEER_TIMEOUT)])
    make(LocalizationNode, parameter_overrides=[Parameter("zero_on_start", value=False), sim_time, reliable])
    make(PolicyNode, parameter_overrides=[Parameter("model", value="orca"), Parameter("goal_tolerance", value=100.0),
                                          sim_time, reliable],
         cli_args=["--ros-args", "-r", f"{ri.HUMANS}:={ri.SIM_HUMANS}"])
    probe = Probe(make)
    probe.record(String, ri.SIM_EPISODE, qos.EPISODE_QOS)
    probe.record(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
    probe.record(PoseStamped, ri.GOAL, qos.LATCHED_QOS)
    spin_until(executor, lambda: probe.received[ri.SIM_EPISODE] or node.finished.done(), "the episode's outcome")
    assert not node.finished.done(), node._peer_lost
    record = json.loads(probe.received[ri.SIM_EPISODE][0].data)
    assert (record["outcome"], record["answer_timeouts"], record["goal_acknowledged"], record["scored"]) == \
        ("timeout", 0, True, True)
    statuses = [json.loads(m.data)["status"] for m in probe.received[ri.GOAL_STATUS]]
    assert len(probe.received[ri.GOAL]) >= 3  # the goal and at least two probes in 6 s
    assert statuses[-1] == "reached" and "active" not in statuses[statuses.index("reached"):]


@pytest.mark.ros
def test_crowdsim_node_process_exits_1_on_a_dead_policy(ros, tmp_path):
    """As ``ros2 run sim_bridge crowdsim_node`` runs it, alone with a policy that dies after two
    answers: the process ends by itself, with code 1 and the reason on its log."""
    make, executor = ros
    policy = FakePolicy(make, answers=2)
    command = [sys.executable, "-m", "sim_bridge.crowdsim_node", "--ros-args", "-p", "num_episodes:=1",
               "-p", "real_time_factor:=0.0", "-p", f"answer_timeout:={HANG_BOUND_S}",
               "-p", f"peer_timeout:={PROCESS_PEER_TIMEOUT}"]
    log = tmp_path / "crowdsim_node.log"
    with open(log, "wb") as out:
        process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT)
    try:
        spin_until(executor, lambda: process.poll() is not None, "crowdsim_node's exit")
    finally:
        if process.poll() is None:
            process.kill()
        process.wait()
    text = log.read_text()
    assert process.returncode == 1, text
    assert text.count(LOST) == 1 and "[ERROR]" in text
    assert policy.states == 3 and not policy.received[ri.SIM_EPISODE], text


@pytest.mark.ros
def test_graph_run_fails_naming_a_policy_that_never_answers():
    """``crowdnav graph`` with a policy that ignores every input (another navigation frame): the
    simulator gives up after peer_timeout and the run fails with its reason, instead of playing
    frozen-robot episodes."""
    from crowdnav_dsrnn.graph import GraphError, run_graph

    with pytest.raises(GraphError) as failure:
        run_graph("orca", episodes=1, timeout=HANG_BOUND_S,
                  overrides={"policy_node": {"nav_frame": "map"},
                             "crowdsim_node": {"goal_ack_timeout": 1.0, "peer_timeout": 2.0}})
    message = str(failure.value)
    assert "crowdsim_node exited with code 1" in message and LOST in message
