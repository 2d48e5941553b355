"""Which humans have noticed the robot: the ``attentive`` humans of
:class:`~crowdnav_dsrnn.sim.config.AttentionConfig`.

Before every step, :func:`update_attention` decides per environment and human slot whether the
human avoids the robot in that step (``aware``), from

1. **blindness**: a share ``inattentive_fraction`` of the humans never notices the robot; each
   slot's draw is made when its human appears (at the reset, or when a recorded person takes
   the slot), from a per-environment xoshiro256** stream of its own seeded from the episode seed
   (:func:`attention_seed_state`), so the simulator's own stream, and every ``invisible`` result,
   is untouched and a test case stays a pure function of its seed;
2. **geometry**: the robot's centre within ``range`` of the human's and inside the human's view
   cone of ``fov_deg``, centred on its heading: the direction it walked in its last step, or,
   standing, the one it last walked in (at the start: towards its goal, or a drawn direction
   when it has none);
3. **timing**: the human notices the robot ``reaction_time`` after it came into view (rounded up
   to whole steps; 0 = in the same step), and keeps avoiding it until it has been out of view
   for ``forget_time``.

``visible`` humans are simply all aware, all the time; ``invisible`` ones never.

**Recorded people who step aside** (the replay scenario). A recorded person who has noticed the
robot leaves the recording: ORCA steers them, with the robot and the other present people as
neighbours, towards where the recording goes: they prefer their recorded velocity of the step
plus the way back to their recorded position over :data:`REJOIN_TIME`, within
:data:`REPLAY_MAX_SPEED` (or 1.2 times their recorded speed, if that is faster). Time is not
shifted: someone who fell behind catches up with their own recording, and once they are within
:data:`REJOIN_DISTANCE` of it and no longer avoiding the robot they follow it exactly again
(``AttentionState.off_path``). The lag is bounded by the detour: a person chases a point that moves
at their recorded speed with up to 1.8 m/s. Where the recording ends they leave, wherever they are.
People who have not noticed the robot follow the recording exactly; with ``invisible`` humans
none of this runs, and the replay is the recording, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from crowdnav_dsrnn.sim.config import SimConfig
from crowdnav_dsrnn.sim.kernels import AWARE_ATTENTIVE, AWARENESS_CODES, rng_uniform

(A_MODE, A_HALF_FOV, A_RANGE, A_REACT_STEPS, A_FORGET_STEPS, A_BLIND, NUM_ATTENTION_PARAMS) = range(7)

_NEVER = -1

REJOIN_TIME = 1.0
"""s over which a recorded person off their recording aims to close the gap to it."""
REJOIN_DISTANCE = 0.05
"""m: a recorded person this close to their recording, and not avoiding the robot, is back on it."""
REPLAY_BODY_RADIUS = 0.15
"""m: the radius a recorded person off their recording keeps from the other recorded people
(shoulder to shoulder; the robot is kept at an aware simulated human's distance)."""
REPLAY_MAX_SPEED = 1.8
"""m/s a recorded person may walk off their recording (a brisk walk; 1.2 x their recorded speed
if that is faster)."""


def pack_attention(config: SimConfig) -> np.ndarray:
    """The attention kernel's parameter vector for ``config``."""
    a = config.humans.attention
    dt = config.time_step
    ap = np.zeros(NUM_ATTENTION_PARAMS)
    ap[A_MODE] = AWARENESS_CODES[config.humans.awareness]
    ap[A_HALF_FOV] = math.radians(a.fov_deg) / 2.0
    ap[A_RANGE] = a.range
    ap[A_REACT_STEPS] = math.ceil(a.reaction_time / dt - 1e-9)
    ap[A_FORGET_STEPS] = max(1, math.ceil(a.forget_time / dt - 1e-9))
    ap[A_BLIND] = a.inattentive_fraction
    return ap


def attention_seed_state(seed: int) -> np.ndarray:
    """xoshiro256** state of the attention stream of an episode seed (independent of the
    simulator's and the sensing's)."""
    state = np.random.SeedSequence([int(seed), 0xA77E]).generate_state(4, dtype=np.uint64)
    if not state.any():
        state[0] = np.uint64(0x9E3779B97F4A7C15)
    return state


@dataclass
class AttentionState:
    """Per environment and human slot: what each human knows of the robot."""

    rng: np.ndarray         #: (B, 4) uint64, the attention stream of each environment
    blind: np.ndarray       #: (B, N) bool, never notices the robot
    heading: np.ndarray     #: (B, N) direction (rad) the human faces
    first_seen: np.ndarray  #: (B, N) int, step the robot came into view (-1: not in view)
    last_seen: np.ndarray   #: (B, N) int, last step the robot was in view
    aware: np.ndarray       #: (B, N) bool, avoids the robot in the coming step
    occupied: np.ndarray    #: (B, N) bool, the slot held a human at the last update
    off_path: np.ndarray    #: (B, N) bool, a recorded person away from their recording

    @classmethod
    def zeros(cls, num_envs: int, num_slots: int) -> "AttentionState":
        b, n = num_envs, num_slots
        return cls(np.zeros((b, 4), np.uint64), np.zeros((b, n), bool), np.zeros((b, n)),
                   np.full((b, n), _NEVER, np.int64), np.full((b, n), _NEVER, np.int64), np.zeros((b, n), bool),
                   np.zeros((b, n), bool), np.zeros((b, n), bool))

    def arrays(self):
        """The arrays in the order :func:`update_attention` takes them."""
        return self.rng, self.blind, self.heading, self.first_seen, self.last_seen, self.aware, self.occupied

    def clear(self, idx) -> None:
        """Forget environments ``idx`` (a new episode): every slot is new at the next update."""
        for f in fields(self):
            if f.name == "rng":
                continue
            arr = getattr(self, f.name)
            arr[idx] = _NEVER if arr.dtype == np.int64 else 0


@njit(cache=True)
def update_attention(ap, mask, steps, r_pos, h_pos, h_vel, h_goal, h_present, h_static, rng, blind, heading,
                     first_seen, last_seen, aware, occupied):
    """Set ``aware`` of every environment with ``mask[i]`` for the step that starts at ``steps[i]``
    (see the module docstring); the other arrays are its state, updated in place."""
    num_envs, n = h_present.shape
    mode = int(ap[A_MODE])
    for i in range(num_envs):
        if not mask[i]:
            continue
        k = steps[i]
        for j in range(n):
            if not h_present[i, j]:
                occupied[i, j] = False
                aware[i, j] = False
                continue
            vx = h_vel[i, j, 0]
            vy = h_vel[i, j, 1]
            moving = vx * vx + vy * vy > 1e-6
            if not occupied[i, j]:
                # A new human in this slot: its own draw, facing its goal (or a drawn direction).
                occupied[i, j] = True
                blind[i, j] = rng_uniform(rng, i) < ap[A_BLIND]
                gx = h_goal[i, j, 0] - h_pos[i, j, 0]
                gy = h_goal[i, j, 1] - h_pos[i, j, 1]
                draw = rng_uniform(rng, i) * 2.0 * math.pi - math.pi
                if moving:
                    heading[i, j] = math.atan2(vy, vx)
                elif gx * gx + gy * gy > 1e-12:
                    heading[i, j] = math.atan2(gy, gx)
                else:
                    heading[i, j] = draw
                first_seen[i, j] = _NEVER
                last_seen[i, j] = _NEVER
            elif moving:
                heading[i, j] = math.atan2(vy, vx)
            if mode != AWARE_ATTENTIVE:
                aware[i, j] = mode != 0 and not h_static[i, j]
                continue
            if blind[i, j] or h_static[i, j]:
                aware[i, j] = False
                continue
            dx = r_pos[i, 0] - h_pos[i, j, 0]
            dy = r_pos[i, 1] - h_pos[i, j, 1]
            in_view = False
            if dx * dx + dy * dy <= ap[A_RANGE] * ap[A_RANGE]:
                off = math.atan2(dy, dx) - heading[i, j]
                off = (off + math.pi) % (2.0 * math.pi) - math.pi
                in_view = abs(off) <= ap[A_HALF_FOV] + 1e-12
            if in_view:
                if first_seen[i, j] == _NEVER:
                    first_seen[i, j] = k
                last_seen[i, j] = k
            elif first_seen[i, j] != _NEVER and k - last_seen[i, j] >= ap[A_FORGET_STEPS]:
                first_seen[i, j] = _NEVER
            aware[i, j] = first_seen[i, j] != _NEVER and k - first_seen[i, j] >= ap[A_REACT_STEPS]
