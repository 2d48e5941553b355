"""Which sim-bridge episodes are scored (issue 14): only those the policy drove throughout.

The rule (:mod:`sim_bridge.episodes`): a step whose action the simulator made up is a missed
command (lockstep: a state unanswered within answer_timeout; real time: no command for
answer_timeout while the policy's last word was not a stop, or none since the episode's first
state); an episode with a missed command, or started without the goal's acknowledgement, is
recorded with ``"scored": false`` and left out of the summary's rates. The stepper is tested with
the wall times it is given (no clock is read); crowdsim_node in-process with a fake policy, which
waits for outcomes only.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import yaml

from crowdnav_dsrnn.eval.evaluate import format_summary, summarize
from crowdnav_dsrnn.sim.config import load_sim_config
from sim_bridge.episodes import CrowdSimNodeConfig, EpisodeRunner, Stepper

TICK = 0.125
"""Wall s between the real-time stepper's calls at real-time factor 1 (half a step of 0.25 s)."""


def _stepper(episodes=2, time_limit=2.0, **config) -> Stepper:
    cfg = dataclasses.replace(load_sim_config("fov360"), time_limit=time_limit)
    config = CrowdSimNodeConfig(**{"num_episodes": episodes, **config})
    return Stepper(config, EpisodeRunner(cfg, list(range(1000, 1000 + episodes))))


def _real_time(**config) -> Stepper:
    defaults = dict(real_time_factor=1.0, lockstep=False, answer_timeout=0.5, goal_ack_timeout=1.0, peer_timeout=30.0)
    return _stepper(**{**defaults, **config})


def _play(stepper: Stepper, command, ack: bool = True, until: float = 60.0) -> list[dict]:
    """Tick a real-time stepper until its run is done and return the records. Before each tick
    ``command(since, episode)`` gives the policy's cmd_vel or None (``since``: wall s since the
    episode's first state, None before it). With ``ack`` the policy acknowledges each goal and
    answers each probe, as the policy node does."""
    records, t, start = [], 0.0, None
    stepper.on_timer(t, graph_ready=True)
    if ack and stepper.on_goal_status(stepper.goal_stamp_ns, t).publish_state:
        start = t
    while t < until:
        t += TICK
        cmd = command(None if start is None else t - start, stepper.runner.index)
        if cmd is not None:
            stepper.on_cmd(*cmd, t)
        events = stepper.on_timer(t)
        assert not events.peer_lost
        records += events.outcomes
        if events.done:
            return records
        if events.outcomes:
            start = None  # the next episode's goal is out
        if events.publish_state and start is None:  # started after an acknowledgement timeout
            start = t
        if ack and (events.publish_goal or events.probe_goal):
            if stepper.on_goal_status(stepper.goal_stamp_ns, t).publish_state:
                start = t
    raise AssertionError("the run did not end")


# -- lockstep -----------------------------------------------------------------------------------------
def test_lockstep_an_unanswered_state_makes_its_episode_unscored():
    """Two episodes of 4 steps; the 6th state (episode 1's second) goes unanswered."""
    stepper = _stepper(real_time_factor=0.0, lockstep=True, answer_timeout=1.0, time_limit=1.0)
    t, records, states = 0.0, [], 0
    stepper.on_timer(t, graph_ready=True)
    assert stepper.on_goal_status(stepper.goal_stamp_ns, t).publish_state
    while stepper.phase != Stepper.DONE:
        t += 0.25
        if stepper.phase == Stepper.WAIT_ACK:
            assert stepper.on_goal_status(stepper.goal_stamp_ns, t).publish_state
            continue
        states += 1
        if states == 6:
            t += 1.5
            events = stepper.on_timer(t)
            assert events.warnings[0][0] == "answer timeout"
        else:
            events = stepper.on_cmd(0.1, 0.0, 0.0, t)
        records += events.outcomes
    assert [(r["episode"], r["steps"], r["answer_timeouts"], r["goal_acknowledged"], r["scored"])
            for r in records] == [(0, 4, 0, True, True), (1, 4, 1, True, False)]


def test_lockstep_an_episode_started_without_an_acknowledgement_is_unscored():
    stepper = _stepper(episodes=1, real_time_factor=0.0, lockstep=True, goal_ack_timeout=1.0, time_limit=1.0)
    stepper.on_timer(0.0, graph_ready=True)
    assert stepper.on_timer(1.5).warnings[0][0] == "ack timeout"
    t, records = 1.5, []
    while not records:
        t += 0.25
        records += stepper.on_cmd(0.0, 0.0, 0.0, t).outcomes
    assert (records[0]["answer_timeouts"], records[0]["goal_acknowledged"], records[0]["scored"]) == (0, False, False)


# -- real time ----------------------------------------------------------------------------------------
def test_real_time_a_policy_that_commands_throughout_is_scored():
    records = _play(_real_time(), lambda since, episode: None if since is None else (0.2, 0.0, 0.0))
    assert [(r["steps"], r["answer_timeouts"], r["scored"]) for r in records] == [(8, 0, True), (8, 0, True)]


def test_real_time_a_stop_held_is_the_policy_s_decision():
    """The policy node, stopped, sends one zero command and then nothing (it answers the probes):
    the zero action held is what it said, not a missed command."""
    said = set()

    def stop_once(since, episode):
        if since is None or since < 0.3 or episode in said:
            return None
        said.add(episode)
        return (0.0, 0.0, 0.0)

    records = _play(_real_time(), stop_once)
    assert [(r["steps"], r["answer_timeouts"], r["scored"]) for r in records] == [(8, 0, True), (8, 0, True)]


def test_real_time_a_drive_command_gone_silent_is_a_missed_command():
    """Alive (it answers the probes) but its control loop stuck after 0.5 s with a drive command
    standing: each step after answer_timeout is missed, and the episode is not scored."""
    stepper = _real_time(episodes=1, time_limit=3.0)
    records = _play(stepper, lambda since, episode: (0.3, 0.0, 0.0) if since is not None and since <= 0.5 else None)
    # The command of 0.5 s stands until 1.0 s: the steps at 1.25 .. 3.0 s are made up (8 of 12).
    assert [(r["steps"], r["answer_timeouts"], r["scored"]) for r in records] == [(12, 8, False)]


def test_real_time_the_first_command_is_awaited_and_nothing_carries_over():
    """Each episode's first step, before the policy's first command (0.375 s: within
    answer_timeout), is a zero action and no miss; episode 1's does not replay episode 0's last
    command (a drive, 0.25 s before)."""
    stepper = _real_time()
    positions: dict[int, list] = {}

    def late(since, episode):
        if since is None:
            return None
        if since < 0.5:
            positions.setdefault(episode, []).append(stepper.runner.sim.state.robot_pos[0].copy())
        return (0.5, 0.0, 0.0) if since >= 0.3 else None

    records = _play(stepper, late)
    assert [(r["answer_timeouts"], r["scored"]) for r in records] == [(0, True), (0, True)]
    assert sorted(positions) == [0, 1]
    for episode, seen in positions.items():  # at 0.125, 0.25 (before the first step), 0.375 s (after it)
        assert len(seen) == 3 and all(np.array_equal(p, seen[0]) for p in seen), episode


def test_real_time_an_absent_policy_s_episodes_are_unscored():
    """No policy at all (never heard, no goal acknowledged): the frozen robot's episodes are
    played but not scored."""
    stepper = _real_time()
    stepper.on_timer(0.0, graph_ready=False)
    t, records = 0.0, []
    while stepper.phase != Stepper.DONE:
        t += TICK
        events = stepper.on_timer(t, graph_ready=False)
        assert not events.peer_lost
        records += events.outcomes
    assert [r["goal_acknowledged"] for r in records] == [False, False]
    assert all(r["answer_timeouts"] > 0 and not r["scored"] for r in records)


# -- the summary ----------------------------------------------------------------------------------------
def _record(outcome: str, scored: bool | None = None, time: float = 10.0) -> dict:
    record = {"outcome": outcome, "time": time, "path_length": 8.0, "time_in_discomfort": 0.0,
              "mean_dist_in_discomfort": math.nan, "discounted_return": 1.0, "heading_change": 1.0}
    if scored is not None:
        record["scored"] = scored
    return record


def test_summary_leaves_unscored_episodes_out_and_counts_them():
    records = [_record("success", True), _record("timeout", True), _record("collision", False),
               _record("success", None, time=12.0)]
    s = summarize(records)
    assert (s["success_rate"], s["collision_rate"], s["timeout_rate"]) == pytest.approx((2 / 3, 0.0, 1 / 3))
    assert s["unscored"] == 1 and s["nav_time_s"] == pytest.approx(11.0)
    line = format_summary({"method": "orca", "experiment": "fov360", "episodes": 4, **s})
    assert line.endswith("(1 episodes not scored)")
    nothing = summarize([_record("collision", False)])
    assert nothing["unscored"] == 1 and math.isnan(nothing["success_rate"])
    assert summarize([_record("success")])["unscored"] == 0  # the simulator's records carry no flag


# -- crowdsim_node ------------------------------------------------------------------------------------------
rclpy = pytest.importorskip("rclpy")

from rclpy.parameter import Parameter  # noqa: E402

from crowdnav_dsrnn import ros_interface as ri  # noqa: E402
from crowdnav_dsrnn.sim.config import to_dict  # noqa: E402
from ros_helpers import HANG_BOUND_S, StandInPolicy, spin_until  # noqa: E402


class SkippingPolicy(StandInPolicy):
    """Acknowledges every goal and answers every state but the ``skip``-th (1-based, counted over
    the run)."""

    def __init__(self, make, skip: int):
        self.skip = skip
        super().__init__(make, "skipping_policy")

    def answers(self) -> bool:
        return self.states != self.skip


@pytest.mark.ros
def test_crowdsim_node_publishes_flags_logs_and_counts_an_unscored_episode(ros, tmp_path):
    """Two lockstep episodes of 4 steps; the policy leaves the 6th state (episode 1's 2nd)
    unanswered: episode 1's record says not scored, the node logs why at WARN and its
    /diagnostics count it apart from the outcomes."""
    from sim_bridge.crowdsim_node import CrowdSimNode
    from test_node_io import Watcher

    make, executor = ros
    experiment = tmp_path / "fov360_1s.yaml"
    experiment.write_text(yaml.safe_dump(to_dict(dataclasses.replace(load_sim_config("fov360"), time_limit=1.0))))
    make(CrowdSimNode, parameter_overrides=[
        Parameter("experiment", value=str(experiment)), Parameter("num_episodes", value=2),
        Parameter("real_time_factor", value=0.0), Parameter("answer_timeout", value=3.0),
        Parameter("goal_ack_timeout", value=HANG_BOUND_S), Parameter("peer_timeout", value=HANG_BOUND_S)])
    watcher = Watcher(make)
    policy = SkippingPolicy(make, skip=6)
    episodes = policy.received[ri.SIM_EPISODE]
    spin_until(executor, lambda: len(episodes) == 2, "both outcomes")
    records = [json.loads(m.data) for m in episodes]
    assert [(r["steps"], r["answer_timeouts"], r["scored"]) for r in records] == [(4, 0, True), (4, 1, False)]
    name = "crowdsim_node: simulation"
    spin_until(executor, lambda: name in watcher.statuses and watcher.values(name).get("episodes not scored") == "1")
    assert sum(int(v) for k, v in watcher.values(name).items() if k.startswith("outcomes: ")) == 1
    assert "2 of 2 episodes played (1 not scored)" in watcher.statuses[name].message
    spin_until(executor, lambda: watcher.logged("crowdsim_node", "case 1", "not scored",
                                                "1 steps without the policy's command"))
    line = next(log for log in watcher.logs if log.name == "crowdsim_node" and "not scored" in log.msg)
    assert line.level == 30  # WARN
