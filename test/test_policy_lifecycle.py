"""policy_lifecycle_node in-process (issue 12, item 7): the lifecycle transitions, driven through
the lifecycle services (as ``ros2 lifecycle set`` and Nav2's lifecycle manager call them) and the
node API; commands only while active, one zero command on deactivate, the model loaded at
configure and released at cleanup, /diagnostics saying so.

Lockstep on sim time without a /clock: one command per (robot state, humans) pair, on stamps the
test sets, and no timer that could fire on its own. Every wait is for an outcome: a service
response, a message, an input counted by the node.
"""

from __future__ import annotations

import json
import math

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped, Twist  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from crowdnav_dsrnn import ros_interface as ri  # noqa: E402
from crowdnav_dsrnn.health import ERROR, OK  # noqa: E402
from crowdnav_dsrnn.nodes import qos  # noqa: E402
from crowdnav_dsrnn.nodes.policy_lifecycle_node import ManagedPolicyNode  # noqa: E402
from crowdnav_dsrnn.rl.checkpoint import save_checkpoint  # noqa: E402
from ros_helpers import Probe, spin_until  # noqa: E402
from test_node_io import Watcher, level  # noqa: E402
from test_nodes import SHORT_FOV360, goal, humans, robot_state  # noqa: E402

pytestmark = pytest.mark.ros

CONTROL = "policy_node: control"
STEP_NS = 250_000_000


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread(one_torch_thread):
    """Every test here runs with one torch thread (see conftest.one_torch_thread)."""


@pytest.fixture(scope="module")
def model_path(tmp_path_factory, tiny_network):
    return save_checkpoint(tmp_path_factory.mktemp("model") / "tiny.pt", tiny_network(), SHORT_FOV360, kind="model")


class Driver(Probe):
    """The lifecycle services' client and the policy's inputs and outputs."""

    def __init__(self, make, executor):
        super().__init__(make, "driver")
        self.executor = executor
        self.change = self.node.create_client(ChangeState, "/policy_node/change_state")
        self.get = self.node.create_client(GetState, "/policy_node/get_state")
        self.state_pub = self.publisher(Odometry, ri.ROBOT_STATE)
        self.humans_pub = self.publisher(MarkerArray, ri.HUMANS)
        self.goal_pub = self.publisher(PoseStamped, ri.GOAL, qos.COMMAND_QOS)
        self.record(Twist, ri.CMD_VEL, qos.COMMAND_QOS)
        self.record(String, ri.GOAL_STATUS, qos.LATCHED_QOS)
        self.cmds, self.statuses = self.received[ri.CMD_VEL], self.received[ri.GOAL_STATUS]
        self.stamp_ns = 1_000_000_000

    def call(self, client, request):
        spin_until(self.executor, client.service_is_ready, f"{client.srv_name}")
        future = client.call_async(request)
        spin_until(self.executor, future.done, f"the answer of {client.srv_name}")
        return future.result()

    def transition(self, transition_id: int) -> bool:
        return self.call(self.change, ChangeState.Request(transition=Transition(id=transition_id))).success

    def state(self) -> str:
        return self.call(self.get, GetState.Request()).current_state.label

    def status(self) -> str | None:
        return json.loads(self.statuses[-1].data)["status"] if self.statuses else None

    def send_pair(self, node, position=(0.0, 0.0)) -> None:
        """A robot state and humans with the next stamp, until the node has counted both."""
        self.stamp_ns += STEP_NS
        counts = _arrivals(node)
        self.state_pub.publish(robot_state(self.stamp_ns, position))
        self.humans_pub.publish(humans(self.stamp_ns, [(3.0, 1.0)]))
        spin_until(self.executor, lambda: all(a > b for a, b in zip(_arrivals(node), counts)), "the pair")


def _arrivals(node) -> list[int]:
    """Messages the node has received on the robot state and the humans."""
    by_topic = {m.topic: m.count for m in node._health.inputs}
    return [by_topic.get("/" + ri.ROBOT_STATE, 0), by_topic.get("/" + ri.HUMANS, 0)]


def _subscribed(node) -> set[str]:
    """The node's subscriptions (on sim time its clock's /clock is one)."""
    return {s.topic_name for s in node.subscriptions}


def _zero(cmd: Twist) -> bool:
    return (cmd.linear.x, cmd.linear.y, cmd.angular.z) == (0.0, 0.0, 0.0)


def _managed(make, model) -> ManagedPolicyNode:
    return make(ManagedPolicyNode, parameter_overrides=[
        Parameter("model", value=str(model)), Parameter("lockstep", value=True),
        Parameter("use_sim_time", value=True), Parameter("reliable_inputs", value=True)])


def test_lifecycle_commands_only_while_active(ros, model_path):
    make, executor = ros
    node = _managed(make, model_path)
    watcher = Watcher(make)
    driver = Driver(make, executor)

    # Unconfigured: no model, no topics but /diagnostics, which says so.
    assert driver.state() == "unconfigured"
    spin_until(executor, lambda: CONTROL in watcher.statuses)
    values = watcher.values(CONTROL)
    assert values["model loaded"] == "false" and values["lifecycle state"] == "unconfigured"
    assert level(watcher.statuses[CONTROL]) == ERROR
    assert _subscribed(node) == {ri.CLOCK}
    assert {p.topic_name for p in node.publishers} >= {ri.DIAGNOSTICS}
    assert "/" + ri.CMD_VEL not in {p.topic_name for p in node.publishers}

    # Configure: the model is loaded, the topics exist; inactive, nothing is commanded.
    assert driver.transition(Transition.TRANSITION_CONFIGURE)
    assert driver.state() == "inactive"
    assert node._controller is not None
    spin_until(executor, lambda: watcher.values(CONTROL)["model loaded"] == "true")
    assert watcher.values(CONTROL)["lifecycle state"] == "inactive" and level(watcher.statuses[CONTROL]) == OK
    spin_until(executor, lambda: all(p.get_subscription_count() for p in
                                     (driver.state_pub, driver.humans_pub, driver.goal_pub)))
    driver.goal_pub.publish(goal(1_000_000_000, 4.0, 0.0))
    spin_until(executor, lambda: watcher.logged("policy_node", "goal ignored: policy_node is not active"))
    for _ in range(3):
        driver.send_pair(node)
    assert node._commands == 0 and node._controller.goal is None

    # Activate: it drives to a goal, one command per pair.
    assert driver.transition(Transition.TRANSITION_ACTIVATE)
    assert driver.state() == "active"
    driver.goal_pub.publish(goal(driver.stamp_ns, 4.0, 0.0))
    spin_until(executor, lambda: driver.status() == "active")
    for k in range(1, 4):
        driver.send_pair(node)
        spin_until(executor, lambda: len(driver.cmds) == k)
    assert all(math.hypot(c.linear.x, c.linear.y) > 0.05 for c in driver.cmds)
    spin_until(executor, lambda: watcher.values(CONTROL)["lifecycle state"] == "active")
    assert watcher.statuses[CONTROL].message == "driving"

    # Deactivate: one zero command, the goal dropped; then silence, whatever comes.
    assert driver.transition(Transition.TRANSITION_DEACTIVATE)
    assert driver.state() == "inactive"
    spin_until(executor, lambda: len(driver.cmds) == 4)
    assert _zero(driver.cmds[-1])
    spin_until(executor, lambda: driver.status() == "idle")
    sent = node._commands
    for _ in range(3):
        driver.send_pair(node)
    driver.goal_pub.publish(goal(driver.stamp_ns, 4.0, 0.0))
    spin_until(executor, lambda: [m.count for m in node._health.inputs if m.topic == "/" + ri.GOAL] == [3])
    assert node._commands == sent == 4 and len(driver.cmds) == 4

    # Active again: a fresh start, waiting for a new goal.
    assert driver.transition(Transition.TRANSITION_ACTIVATE)
    driver.send_pair(node)
    spin_until(executor, lambda: len(driver.cmds) == 5)
    assert _zero(driver.cmds[-1]) and node._last_stop == "no goal"
    assert driver.transition(Transition.TRANSITION_DEACTIVATE)
    assert len(driver.cmds) == 5 and node._commands == 5  # already stopped: no second zero

    # Cleanup: topics gone, model released, /diagnostics says so.
    assert driver.transition(Transition.TRANSITION_CLEANUP)
    assert driver.state() == "unconfigured"
    assert node._controller is None and _subscribed(node) == {ri.CLOCK}
    assert "/" + ri.CMD_VEL not in {p.topic_name for p in node.publishers}
    spin_until(executor, lambda: watcher.values(CONTROL)["model loaded"] == "false")
    assert [m.topic for m in node._health.inputs] == []

    # Configure again, then shut down from inactive.
    assert driver.transition(Transition.TRANSITION_CONFIGURE)
    assert node._controller is not None
    assert driver.transition(Transition.TRANSITION_INACTIVE_SHUTDOWN)
    assert driver.state() == "finalized" and node._controller is None


def test_shutdown_while_active_stops_the_robot_and_the_api_drives_it_too(ros, model_path):
    make, executor = ros
    node = _managed(make, model_path)
    driver = Driver(make, executor)
    assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    spin_until(executor, lambda: all(p.get_subscription_count() for p in
                                     (driver.state_pub, driver.humans_pub, driver.goal_pub)))
    driver.goal_pub.publish(goal(driver.stamp_ns, 4.0, 0.0))
    spin_until(executor, lambda: driver.status() == "active")
    driver.send_pair(node)
    spin_until(executor, lambda: driver.cmds)
    assert not _zero(driver.cmds[-1])
    assert node.trigger_shutdown() == TransitionCallbackReturn.SUCCESS
    assert node._controller is None and node._commands == 2
    # The zero went out before the publisher was destroyed; it may still be on its way.
    spin_until(executor, lambda: len(driver.cmds) == 2)
    assert _zero(driver.cmds[-1])


def test_configure_fails_cleanly_on_a_missing_model(ros, tmp_path):
    make, executor = ros
    node = _managed(make, tmp_path / "missing.pt")
    watcher = Watcher(make)
    driver = Driver(make, executor)
    assert not driver.transition(Transition.TRANSITION_CONFIGURE)
    assert driver.state() == "unconfigured"
    spin_until(executor, lambda: watcher.logged("policy_node", "configure failed: model file not found"))
    assert node._controller is None and _subscribed(node) == {ri.CLOCK}
    spin_until(executor, lambda: CONTROL in watcher.statuses)
    assert watcher.values(CONTROL)["model loaded"] == "false"
    # The node lives on: a later configure is possible (here it fails the same way).
    assert node.trigger_configure() == TransitionCallbackReturn.FAILURE


def test_a_destroyed_managed_node_leaves_the_graph(ros, model_path):
    """rclpy's LifecycleNode alone would linger until garbage collection, keeping its name's
    /rosout logger from the next node of that name."""
    make, executor = ros
    observer = Probe(make, "observer").node
    node = ManagedPolicyNode(context=observer.context, parameter_overrides=[Parameter("model", value=str(model_path))])

    def present() -> bool:
        return ("policy_node", "/") in observer.get_node_names_and_namespaces()

    spin_until(executor, present, "the node in the graph")
    node.destroy_node()
    spin_until(executor, lambda: not present(), "the node gone from the graph")
