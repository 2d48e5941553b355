"""Episode metrics: the one definition of what an episode's record holds.

:class:`EpisodeMeter` watches a :class:`~crowdnav_dsrnn.sim.batch.BatchCrowdSim` step by step and
turns each finished environment's episode into a record. The evaluation protocol
(:func:`crowdnav_dsrnn.rl.rollout.run_episodes`) and the sim bridge (one environment, one step per
ROS command) both measure with it, so the ROS graph's results compare one to one with the
simulator's.

======================  ================================================================
key                     meaning
======================  ================================================================
seed                    the episode's seed
outcome                 "success", "collision" or "timeout"
time                    episode duration (s)
nav_time                ``time`` for a success, NaN otherwise (the paper's navigation time)
steps                   number of steps
return                  sum of rewards
discounted_return       sum of gamma ** (t dt v_pref) r_t
path_length             distance the robot travelled (m)
min_dist                smallest robot-human surface distance over the episode (m; inf if
                        no human)
time_in_discomfort      fraction of steps with min distance < the reward's discomfort_dist
mean_dist_in_discomfort mean min distance over those steps (NaN if none)
heading_change          sum of |change of heading| (rad)
======================  ================================================================

With humans who see the robot (``humans.awareness`` visible or attentive) a record also holds the
**social cost** of being seen, against each human's counterfactual of every step: the velocity it
would have taken in that step had it ignored the robot (its ORCA velocity without the robot as a
neighbour, from the same snapshot; :func:`~crowdnav_dsrnn.sim.kernels.step_batch`). A whole
episode without the robot is no counterfactual in the ORCA crowds: the humans' goal changes draw
from the episode's stream as they arrive, so the two runs' crowds part after the first detour.

======================  ================================================================
humans_disturbed        humans whose velocity differed from their counterfactual by more
                        than :data:`DISTURBED_DV` in at least one step
disturbed_extra_time    summed over them: the time they lost (s), per step dt times
                        1 - (progress along the counterfactual's direction) / (its speed)
disturbed_extra_path    summed over them: the distance they walked (m) that did not take them
                        along their counterfactual's direction (|v| - v . u, times dt)
======================  ================================================================
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from crowdnav_dsrnn.frames import wrap_angle
from crowdnav_dsrnn.sim import kernels as K
from crowdnav_dsrnn.sim.batch import BatchCrowdSim


DISTURBED_DV = 0.1
"""m/s: a human whose velocity differs this much from its counterfactual in a step was disturbed."""


class EpisodeMeter:
    """Per-environment accumulators of the episode metrics of ``sim``.

    Call :meth:`before_step` and :meth:`after_step` around every ``sim.step``, and
    :meth:`record` for each environment whose episode ended (it also starts that environment's
    accumulators over).

    Parameters
    ----------
    sim : the simulator being stepped.
    gamma : discount of ``discounted_return``, applied per second of travel at v_pref
        (CrowdNav's ``gamma ** (t * dt * v_pref)``), so it does not depend on dt.
    """

    def __init__(self, sim: BatchCrowdSim, gamma: float = 0.99):
        config = sim.config
        self.sim = sim
        self.discomfort = config.reward.discomfort_dist
        self.discount = gamma ** (config.time_step * config.robot.v_pref)
        b = sim.num_envs
        self.ret, self.disc_ret, self.path, self.heading = np.zeros(b), np.zeros(b), np.zeros(b), np.zeros(b)
        self.min_dist, self.disc_steps, self.disc_dist = np.full(b, np.inf), np.zeros(b), np.zeros(b)
        self.turn = np.zeros(b)
        """(B,) heading change of the last step (rad, wrapped)."""
        self.social = sim.humans_see_robot
        n = sim.num_slots
        self.human_dv, self.human_lost, self.human_side = np.zeros((b, n)), np.zeros((b, n)), np.zeros((b, n))

    def before_step(self) -> None:
        s = self.sim.state
        self._prev_pos = s.robot_pos.copy()
        self._prev_theta = s.robot_theta.copy()
        self._steps_before = s.steps.copy()

    def after_step(self, reward: np.ndarray, active: np.ndarray | None = None) -> None:
        """Accumulate the step just taken for the ``active`` (B,) environments (all when None)."""
        s = self.sim.state
        a = np.ones(self.sim.num_envs, bool) if active is None else active
        self.ret[a] += reward[a]
        self.disc_ret[a] += self.discount ** self._steps_before[a] * reward[a]
        self.path[a] += np.linalg.norm(s.robot_pos[a] - self._prev_pos[a], axis=-1)
        self.turn[a] = wrap_angle(s.robot_theta[a] - self._prev_theta[a])
        self.heading[a] += np.abs(self.turn[a])
        d = self.sim.min_dist
        self.min_dist[a] = np.minimum(self.min_dist[a], d[a])
        close = a & (d < self.discomfort)
        self.disc_steps[close] += 1
        self.disc_dist[close] += d[close]
        if self.social:
            self._social_step(a)

    def _social_step(self, a: np.ndarray) -> None:
        """Accumulate each human's departure from its counterfactual velocity in the step."""
        s, dt = self.sim.state, self.sim.config.time_step
        moved = a[:, None] & s.human_present & ~s.human_static
        v, free = s.human_vel, self.sim.free_velocity
        speed_free = np.linalg.norm(free, axis=-1)
        unit = np.divide(free, speed_free[..., None], out=np.zeros_like(free), where=speed_free[..., None] > 1e-9)
        along = np.sum(v * unit, axis=-1)
        dv = np.where(moved, np.linalg.norm(v - free, axis=-1), 0.0)
        lost = np.where(moved & (speed_free > 1e-9), dt * (1.0 - along / np.maximum(speed_free, 1e-9)), 0.0)
        side = np.where(moved, dt * (np.linalg.norm(v, axis=-1) - np.where(speed_free > 1e-9, along, 0.0)), 0.0)
        self.human_dv = np.maximum(self.human_dv, dv)
        self.human_lost += lost
        self.human_side += side

    def record(self, i: int, seed: int, outcome: int) -> dict[str, Any]:
        """The record of environment ``i``'s finished episode (see the module docstring), with
        outcome code ``outcome``; environment ``i`` then starts from zero."""
        s = self.sim.state
        steps = int(s.steps[i])
        time = float(s.time[i])
        record = {
            "seed": int(seed),
            "outcome": K.OUTCOME_NAMES[int(outcome)],
            "time": time,
            "nav_time": time if int(outcome) == K.SUCCESS else math.nan,
            "steps": steps,
            "return": float(self.ret[i]),
            "discounted_return": float(self.disc_ret[i]),
            "path_length": float(self.path[i]),
            "min_dist": float(self.min_dist[i]),
            "time_in_discomfort": float(self.disc_steps[i] / max(steps, 1)),
            "mean_dist_in_discomfort": (float(self.disc_dist[i] / self.disc_steps[i]) if self.disc_steps[i]
                                        else math.nan),
            "heading_change": float(self.heading[i]),
        }
        if self.social:
            disturbed = self.human_dv[i] > DISTURBED_DV
            record["humans_disturbed"] = int(disturbed.sum())
            record["disturbed_extra_time"] = float(self.human_lost[i][disturbed].sum())
            record["disturbed_extra_path"] = float(self.human_side[i][disturbed].sum())
        self.clear(i)
        return record

    def clear(self, i: int) -> None:
        """Start environment ``i``'s accumulators over."""
        for acc in (self.ret, self.disc_ret, self.path, self.heading, self.disc_steps, self.disc_dist, self.turn):
            acc[i] = 0.0
        self.min_dist[i] = np.inf
        if self.social:
            self.human_dv[i] = 0.0
            self.human_lost[i] = 0.0
            self.human_side[i] = 0.0
