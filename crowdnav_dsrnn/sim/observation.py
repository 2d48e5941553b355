"""The one observation builder shared by the simulator and the ROS policy node.

:func:`build_observation` turns plain arrays (robot state, human positions, goal, FoV, and the
memory of humans seen before) into the network input of the paper:

========================  ===========  ======================================================
key                       shape        meaning (world frame, metres, seconds)
========================  ===========  ======================================================
``robot_node``            (..., 7)     [px, py, radius, gx, gy, v_pref, theta]
``temporal_edges``        (..., 2)     robot velocity [vx, vy]
``spatial_edges``         (..., N, 2)  human position - robot position; humans never seen (and
                                       empty slots) sit at ``dummy_position``
``spatial_mask``          (..., N)     1 = a real human with a known position (seen at least once)
``visible``               (..., N)     1 = inside the FoV now
``num_humans``            (..., 1)     number of real humans (occupied slots)
``human_velocities``      (..., N, 2)  last observed velocity (0 if unknown); baselines only
``human_radii``           (..., N)     last observed radius; baselines only
``slot_reset``            (..., N)     1 = the slot holds a new track this step (an identity
                                       switch or a new phantom of the sensing model, a track
                                       the policy node's slots re-assigned): a network's memory
                                       of the slot starts over (DS-RNN's spatial edgeRNN)
========================  ===========  ======================================================

Humans seen before but now out of view are extrapolated at their last observed velocity
(the paper: "the robot assumes that the humans out of its view proceed in a straight line").
Under the reference code's holonomic heading rule (``fixed_heading``) theta is a constant and the
FoV follows the velocity (:func:`view_heading`).
All leading dimensions broadcast, so the same code serves a batch of environments and the
single robot of the policy node.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OBS_KEYS = ("robot_node", "temporal_edges", "spatial_edges", "spatial_mask", "visible", "num_humans",
            "human_velocities", "human_radii", "slot_reset")
DEFAULT_HUMAN_RADIUS = 0.3


@dataclass
class HumanMemory:
    """What the robot remembers of each human slot (arrays share the leading shape ``(..., N)``)."""

    position: np.ndarray
    """(..., N, 2) last observed (or extrapolated) position."""
    velocity: np.ndarray
    """(..., N, 2) last observed velocity."""
    radius: np.ndarray
    """(..., N) last observed radius."""
    seen: np.ndarray
    """(..., N) bool, seen at least once."""

    @classmethod
    def empty(cls, shape: tuple[int, ...]) -> "HumanMemory":
        """Memory of nothing for slot shape ``(..., N)``."""
        return cls(np.zeros(shape + (2,)), np.zeros(shape + (2,)),
                   np.full(shape, DEFAULT_HUMAN_RADIUS), np.zeros(shape, dtype=bool))

    def copy(self) -> "HumanMemory":
        return HumanMemory(self.position.copy(), self.velocity.copy(), self.radius.copy(), self.seen.copy())

    def clear(self, index=Ellipsis) -> None:
        """Forget the slots (or environments) selected by ``index``."""
        self.position[index] = 0.0
        self.velocity[index] = 0.0
        self.radius[index] = DEFAULT_HUMAN_RADIUS
        self.seen[index] = False


def in_fov(robot_pos: np.ndarray, robot_theta: np.ndarray, human_pos: np.ndarray, fov: float) -> np.ndarray:
    """Visibility by angle: |angle between heading and (human - robot)| <= fov / 2.

    Parameters
    ----------
    robot_pos : (..., 2); robot_theta : (...) rad; human_pos : (..., N, 2); fov : rad.

    Returns
    -------
    (..., N) bool. A human exactly on the FoV border is visible; a FoV >= 2 pi sees everything.
    """
    if fov >= 2.0 * np.pi - 1e-12:
        return np.ones(human_pos.shape[:-1], dtype=bool)
    rel = human_pos - robot_pos[..., None, :]
    c = np.cos(robot_theta)[..., None]
    s = np.sin(robot_theta)[..., None]
    dot = rel[..., 0] * c + rel[..., 1] * s
    cross = c * rel[..., 1] - s * rel[..., 0]
    angle = np.abs(np.arctan2(cross, dot))
    return angle <= fov / 2.0 + 1e-9


def view_heading(robot_vel: np.ndarray) -> np.ndarray:
    """The reference code's FoV direction of a holonomic robot: atan2(vy, vx) of its last velocity
    (rad), which is 0 (facing +x) at rest.

    Parameters
    ----------
    robot_vel : (..., 2) world-frame velocity (m/s).

    Returns
    -------
    (...) heading (rad).
    """
    robot_vel = np.asarray(robot_vel, dtype=np.float64)
    return np.arctan2(robot_vel[..., 1], robot_vel[..., 0])


def build_observation(robot_pos, robot_vel, robot_theta, robot_radius, robot_v_pref, goal,
                      human_pos, human_vel, human_radius, human_present, fov, memory: HumanMemory,
                      elapsed, dummy_position=(15.0, 15.0), camera_yaw=0.0, detected=None, frame="world",
                      fixed_heading=None, slot_reset=None):
    """Observation dict and updated memory (see the module docstring for the keys).

    Parameters
    ----------
    robot_pos, robot_vel, goal : (..., 2) world frame (m, m/s).
    robot_theta : (...) heading (rad); robot_radius, robot_v_pref : scalars or (...).
    human_pos, human_vel : (..., N, 2) true (simulator) or tracked (robot) states; entries of
        absent slots are ignored.
    human_radius : (..., N) or scalar (m). human_present : (..., N) bool, slot holds a real human.
    fov : field of view (rad). memory : :class:`HumanMemory` from the previous call (not modified).
    elapsed : (...) or scalar, time (s) since the memory was last updated, used to extrapolate
        humans out of view (0 at the first call of an episode).
    camera_yaw : the FoV is centred on robot_theta + camera_yaw (rad).
    detected : (..., N) bool or None. None: a present human is visible when inside the FoV
        (perfect sensing). Otherwise the sensing model's verdict (FoV already applied).
    frame : 'world' (the paper's observation) or 'robot': every position and velocity of the
        observation expressed in the robot's frame (origin at the robot, x along its heading;
        then px = py = theta = 0). The memory stays in the world frame either way.
    fixed_heading : None (ours): ``robot_theta`` is the heading of the robot node, the FoV and the
        robot frame. A number (the reference code's holonomic rule, ``fidelity.heading``): the robot
        node's theta and the robot frame use this constant, and the FoV is centred on
        :func:`view_heading` of ``robot_vel`` (0 at rest) instead of ``robot_theta``.
    slot_reset : (..., N) bool or None (none): slots whose track is new this step (the ``slot_reset``
        key).

    Returns
    -------
    (obs, memory) where obs maps the keys of :data:`OBS_KEYS` to float32 arrays.
    """
    robot_pos = np.asarray(robot_pos, dtype=np.float64)
    robot_vel = np.asarray(robot_vel, dtype=np.float64)
    robot_theta = np.asarray(robot_theta, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    human_pos = np.asarray(human_pos, dtype=np.float64)
    human_vel = np.asarray(human_vel, dtype=np.float64)
    present = np.asarray(human_present, dtype=bool)
    lead = robot_pos.shape[:-1]
    slots = present.shape
    human_radius = np.broadcast_to(np.asarray(human_radius, dtype=np.float64), slots)
    elapsed = np.asarray(elapsed, dtype=np.float64)
    view_theta = robot_theta
    if fixed_heading is not None:
        view_theta = view_heading(robot_vel)
        robot_theta = np.full(lead, float(fixed_heading))

    if detected is None:
        visible = present & in_fov(robot_pos, view_theta + camera_yaw, human_pos, fov)
    else:
        visible = present & np.asarray(detected, dtype=bool)
    seen_before = memory.seen & present
    extrapolated = memory.position + memory.velocity * elapsed[..., None, None]
    vis2 = visible[..., None]
    new_memory = HumanMemory(
        position=np.where(vis2, human_pos, np.where(seen_before[..., None], extrapolated, 0.0)),
        velocity=np.where(vis2, human_vel, np.where(seen_before[..., None], memory.velocity, 0.0)),
        radius=np.where(visible, human_radius, np.where(seen_before, memory.radius, DEFAULT_HUMAN_RADIUS)),
        seen=visible | seen_before,
    )
    known = new_memory.seen
    dummy = np.asarray(dummy_position, dtype=np.float64)
    abs_pos = np.where(known[..., None], new_memory.position, dummy)

    rel = abs_pos - robot_pos[..., None, :]
    human_v = np.where(known[..., None], new_memory.velocity, 0.0)
    node_pos, node_goal, node_theta, node_vel = robot_pos, goal, robot_theta, robot_vel
    if frame == "robot":
        c, s = np.cos(robot_theta), np.sin(robot_theta)

        def to_robot(v, c=c, s=s):
            return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)

        c2, s2 = c[..., None], s[..., None]
        rel = np.where(known[..., None], to_robot(rel, c2, s2), rel)  # never-seen humans stay at the dummy offset
        human_v = to_robot(human_v, c2, s2)
        node_goal = to_robot(goal - robot_pos)
        node_vel = to_robot(robot_vel)
        node_pos, node_theta = np.zeros_like(robot_pos), np.zeros_like(robot_theta)
    elif frame != "world":
        raise ValueError(f"observation frame must be 'world' or 'robot', got {frame!r}")

    robot_node = np.empty(lead + (7,), dtype=np.float32)
    robot_node[..., 0:2] = node_pos
    robot_node[..., 2] = robot_radius
    robot_node[..., 3:5] = node_goal
    robot_node[..., 5] = robot_v_pref
    robot_node[..., 6] = node_theta
    obs = {
        "robot_node": robot_node,
        "temporal_edges": node_vel.astype(np.float32),
        "spatial_edges": rel.astype(np.float32),
        "spatial_mask": known.astype(np.float32),
        "visible": visible.astype(np.float32),
        "num_humans": present.sum(axis=-1, keepdims=True).astype(np.int64),
        "human_velocities": human_v.astype(np.float32),
        "human_radii": new_memory.radius.astype(np.float32),
        "slot_reset": (np.zeros(slots, np.float32) if slot_reset is None
                       else np.broadcast_to(np.asarray(slot_reset, dtype=bool), slots).astype(np.float32)),
    }
    return obs, new_memory
