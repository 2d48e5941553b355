"""``ros2 run crowdnav_dsrnn policy_lifecycle_node``: the policy node as a managed (lifecycle) node.

The same node as ``policy_node`` (:mod:`crowdnav_dsrnn.nodes.policy_node`: name, parameters,
topics, behaviour while active), driven through the ROS 2 lifecycle states, for a lifecycle
manager (Nav2's, or ``ros2 lifecycle set /policy_node <transition>``):

==============  ===============================================================================
unconfigured    parameters declared, /diagnostics published (``model loaded: false``); nothing else
configure       loads the model, makes the publishers, subscriptions and timers; a model that
                cannot be loaded fails the transition (one logged line) and leaves it unconfigured
inactive        inputs are counted in /diagnostics but not acted on; a goal is ignored with a
                warning; no command is published
activate        commanding starts: it drives to the next goal as policy_node does
deactivate      one zero command if the robot was being driven (then silence), the goal dropped
                and the policy state reset; activated again it waits for a new goal
cleanup         the topics and timers destroyed, the model released: back to unconfigured
shutdown        (from any state) as deactivate, then cleanup
==============  ===============================================================================

cmd_vel is a lifecycle publisher: it publishes nothing outside the active state. The plain
``policy_node`` stays the default (the simulated graph and the launch files use it).
"""

from __future__ import annotations

import sys

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from crowdnav_dsrnn import ros_interface as ri
from crowdnav_dsrnn.nodes import qos
from crowdnav_dsrnn.nodes.common import run_node
from crowdnav_dsrnn.nodes.policy_node import PolicyBehaviour


class ManagedPolicyNode(PolicyBehaviour, LifecycleNode):
    """The managed policy node (see the module docstring). Raises at construction when a
    parameter is invalid; the model is loaded at configure."""

    def __init__(self, **kwargs):
        LifecycleNode.__init__(self, "policy_node", **kwargs)
        self._state = "unconfigured"
        self._declare()
        self.get_logger().info(f"managed node, unconfigured: configure loads {self._description}, activate "
                               "starts commanding")

    def destroy_node(self) -> None:
        super().destroy_node()
        # rclpy's LifecycleNode leaves its state machine, which holds the node handle: the node would
        # stay in the graph (and keep its name's /rosout logger) until garbage collection.
        self._state_machine.destroy_when_not_in_use()

    def _create_command_publisher(self, msg_type):
        return self.create_lifecycle_publisher(msg_type, ri.CMD_VEL, qos.COMMAND_QOS)

    def _destroy_command_publisher(self, publisher) -> None:
        self.destroy_lifecycle_publisher(publisher)

    def _lifecycle_state(self) -> str:
        return self._state

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._configure()
        except (OSError, ValueError) as exc:
            self.get_logger().error(f"configure failed: {exc}")
            self._release()
            return TransitionCallbackReturn.FAILURE
        self._state = "inactive"
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)  # enables cmd_vel
        if result == TransitionCallbackReturn.SUCCESS:
            self._activate()
            self._state = "active"
            self.get_logger().info("activated: commanding")
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._halt()  # the zero command goes out before cmd_vel is disabled
        self._state = "inactive"
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self._state = "unconfigured"
        self.get_logger().info("cleaned up: model released")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self._state == "active":
            self._halt()
        self._release()
        self._state = "finalized"
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised: release everything and go back to unconfigured."""
        self.get_logger().error(f"transition from {state.label} failed: model released")
        self._active = False
        self._release()
        self._state = "unconfigured"
        return TransitionCallbackReturn.SUCCESS


def main(args=None) -> int:
    return run_node(ManagedPolicyNode, "policy_node", (ValueError,), args)


if __name__ == "__main__":
    sys.exit(main())
