"""Value networks of the Deep V-Learning baselines: CADRL, SARL / OM-SARL and RGL.

Each maps a :class:`~crowdnav_dsrnn.policies.value_planner.JointState` to V(s), the value the
planner of :mod:`crowdnav_dsrnn.policies.value_planner` looks ahead with. Sizes are the
reference implementations' (vita-epfl/CrowdNav ``policy.config``, ChanganVR/RelationalGraphLearning
``configs/icra_benchmark``), the code is ours.

Input (:func:`joint_features`, CrowdNav's ``rotate``): the robot-centric frame with its origin at
the robot and its x-axis pointing at the goal, so a value does not depend on where the world's
origin is.

==========  =========  ===================================================================
name        shape      features
==========  =========  ===================================================================
self        (..., 5)   [d_goal, v_pref, vx, vy, radius] of the robot
human       (..., N, 7) [px, py, vx, vy, radius, distance to the robot, radius sum] per human
mask        (..., N)   True = a known human in the slot
==========  =========  ===================================================================

CrowdNav's self state also carries the heading, which a holonomic robot does not use (0): it is
left out. Every network is invariant to the order of the humans and ignores masked slots.

- CADRL (Chen et al., ICRA 2017): an MLP on one robot-human pair; against a crowd the value is
  the minimum over the humans, the most critical one (CrowdNav's ``cadrl.py``).
- SARL (Chen et al., ICRA 2019): per-pair embeddings e_i, attention scores from [e_i, mean e],
  the attention-weighted features joined with the self state. OM-SARL adds to each pair a local
  occupancy map of the other humans around human i (4 x 4 cells of 1 m, channels occupancy and
  the mean velocity of the occupants, in human i's heading frame).
- RGL (Chen et al., IROS 2020): robot and human nodes embedded, a learned relation matrix
  A = softmax(X W_a X^T), two graph convolutions H' = relu(A H W) + H; V from the robot node.
  A second graph of its own (RGL's ``share_graph_model = False``) predicts the humans' next
  velocities: RGL's state predictor, used by the planner's multi-step lookahead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn as nn

from crowdnav_dsrnn.policies.value_planner import JointState, constant_velocity
from crowdnav_dsrnn.rl.networks import MAX_LAYER_SIZE, check_layer_sizes, masked_softmax, mlp

VALUE_KINDS = ("cadrl", "sarl", "om_sarl", "rgl")
"""Network kinds of this module (the checkpoint loader tells them from DS-RNN's by this)."""
SELF_DIM = 5
HUMAN_DIM = 7
FAR_HUMAN = (-10.0, 0.0, 0.0, 0.0, 0.3)
"""CADRL's stand-in (robot frame px, py, vx, vy, radius) when no human is known: one standing 10 m
behind the robot, so the pairwise network still has a pair to score."""


@dataclass
class ValueNetworkConfig:
    """Value network settings; defaults are the reference implementations' sizes."""

    kind: Literal["cadrl", "sarl", "om_sarl", "rgl"] = "om_sarl"
    """"cadrl", "sarl", "om_sarl" (SARL with the occupancy map, the paper's baseline) or "rgl"."""
    cadrl_sizes: tuple[int, ...] = (150, 100, 100)
    """CADRL's MLP hidden layers (then -> 1)."""
    sarl_mlp1_sizes: tuple[int, ...] = (150, 100)
    """SARL's pair embedding e_i (ReLU after every layer)."""
    sarl_mlp2_sizes: tuple[int, ...] = (100, 50)
    """SARL's pair features that are attention-weighted."""
    sarl_attention_sizes: tuple[int, ...] = (100, 100)
    """Hidden layers of SARL's score MLP on [e_i, mean_j e_j] (then -> 1)."""
    sarl_mlp3_sizes: tuple[int, ...] = (150, 100, 100)
    """Hidden layers of SARL's value MLP on [self, weighted features] (then -> 1)."""
    om_cell_num: int = 4
    """OM-SARL: cells per side of the occupancy map."""
    om_cell_size: float = 1.0
    """OM-SARL: cell size (m)."""
    rgl_dim: int = 32
    """RGL: node feature size X_dim."""
    rgl_embed_sizes: tuple[int, ...] = (64,)
    """RGL: hidden layers of the node embeddings w_r and w_h (then -> rgl_dim, ReLU)."""
    rgl_layers: int = 2
    """RGL: graph convolution layers."""
    rgl_value_sizes: tuple[int, ...] = (100, 100)
    """RGL: hidden layers of the value MLP on the robot node (then -> 1)."""
    rgl_motion_sizes: tuple[int, ...] = (64,)
    """RGL: hidden layers of the state predictor's MLP on each human node (then -> 2, the velocity)."""

    def __post_init__(self) -> None:
        if self.kind not in VALUE_KINDS:
            raise ValueError(f"unknown value network kind {self.kind!r}; expected one of {VALUE_KINDS}")
        if self.om_cell_num < 1 or self.om_cell_size <= 0 or self.rgl_dim < 1 or self.rgl_layers < 1:
            raise ValueError("om_cell_num, om_cell_size, rgl_dim and rgl_layers must be positive")
        if self.om_cell_num > 64 or self.rgl_layers > 64 or self.rgl_dim > MAX_LAYER_SIZE:
            raise ValueError(f"om_cell_num and rgl_layers must be at most 64 and rgl_dim at most {MAX_LAYER_SIZE}")
        check_layer_sizes(self)

    @property
    def occupancy_map(self) -> bool:
        return self.kind == "om_sarl"


def _rotate(v: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Vectors (..., 2) into the frame rotated by the angle of (cos, sin) (each (...))."""
    return torch.stack([v[..., 0] * cos + v[..., 1] * sin, v[..., 1] * cos - v[..., 0] * sin], dim=-1)


def goal_frame(robot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """cos and sin (...) of the angle from the robot to its goal, for robot rows (..., 8)."""
    angle = torch.atan2(robot[..., 6] - robot[..., 1], robot[..., 5] - robot[..., 0])
    return torch.cos(angle), torch.sin(angle)


def joint_features(state: JointState) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """self (*lead, 5), human (*lead, N, 7) and mask (*lead, N) in the robot's goal frame."""
    lead = state.lead
    robot = state.robot.expand(*lead, state.robot.shape[-1])
    humans = state.humans.expand(*lead, *state.humans.shape[-2:])
    mask = state.mask.expand(*lead, state.mask.shape[-1])
    cos, sin = goal_frame(robot)
    to_goal = robot[..., 5:7] - robot[..., 0:2]
    self_feat = torch.cat([to_goal.norm(dim=-1, keepdim=True), robot[..., 7:8],
                           _rotate(robot[..., 2:4], cos, sin), robot[..., 4:5]], dim=-1)
    rel = humans[..., 0:2] - robot[..., None, 0:2]
    c, s = cos[..., None], sin[..., None]
    radius = humans[..., 4:5]
    human_feat = torch.cat([_rotate(rel, c, s), _rotate(humans[..., 2:4], c, s), radius,
                            rel.norm(dim=-1, keepdim=True), radius + robot[..., None, 4:5]], dim=-1)
    return self_feat, human_feat * mask[..., None], mask


def occupancy_maps(humans: torch.Tensor, mask: torch.Tensor, cell_num: int, cell_size: float) -> torch.Tensor:
    """OM-SARL's local map around each human (CrowdNav's ``build_occupancy_maps``, 3 channels).

    The other known humans j != i are placed in a ``cell_num`` x ``cell_num`` grid of ``cell_size``
    cells centred on human i, x-axis along i's velocity; each cell holds [occupied, mean vx, mean vy]
    of its occupants (velocities in the same frame).

    Parameters
    ----------
    humans : (..., N, 5) world frame; mask : (..., N).

    Returns
    -------
    (..., N, 3 * cell_num ** 2), cell-major ([occ, vx, vy] of cell 0, then cell 1, ...).
    """
    n = humans.shape[-2]
    heading = torch.atan2(humans[..., 3], humans[..., 2])                         # (..., N)
    cos, sin = torch.cos(heading)[..., :, None], torch.sin(heading)[..., :, None]  # (..., N, 1)
    rel = humans[..., None, :, 0:2] - humans[..., :, None, 0:2]                    # (..., i, j, 2)
    rel = _rotate(rel, cos, sin)
    vel = _rotate(humans[..., None, :, 2:4].expand_as(rel), cos, sin)
    ix = torch.floor(rel[..., 0] / cell_size + cell_num / 2)
    iy = torch.floor(rel[..., 1] / cell_size + cell_num / 2)
    inside = (ix >= 0) & (ix < cell_num) & (iy >= 0) & (iy < cell_num)
    other = ~torch.eye(n, dtype=torch.bool, device=humans.device)
    valid = inside & other & mask[..., :, None] & mask[..., None, :]
    cell = (iy * cell_num + ix).clamp(0, cell_num * cell_num - 1).long()
    onehot = torch.nn.functional.one_hot(cell, cell_num * cell_num).to(humans.dtype) * valid[..., None]
    count = onehot.sum(dim=-2)                                                     # (..., N, C)
    vel_sum = torch.einsum("...ijc,...ijk->...ick", onehot, vel)                   # (..., N, C, 2)
    mean_vel = vel_sum / count.clamp_min(1.0)[..., None]
    maps = torch.cat([(count > 0).to(humans.dtype)[..., None], mean_vel], dim=-1)  # (..., N, C, 3)
    return maps.flatten(-2)


def linear_of_concat(layer: nn.Linear, inputs: list[torch.Tensor]) -> torch.Tensor:
    """``layer(torch.cat(inputs, -1))`` with the inputs broadcast against each other, without
    building the concatenation: each input meets its block of the weight at its own (smaller)
    shape, and the results are broadcast-added."""
    bounds = [0]
    for x in inputs:
        bounds.append(bounds[-1] + x.shape[-1])
    if bounds[-1] != layer.in_features:
        raise ValueError(f"inputs of {bounds[-1]} features for a layer of {layer.in_features}")
    blocks = [torch.nn.functional.linear(x, layer.weight[:, a:b]) for x, a, b in zip(inputs, bounds, bounds[1:])]
    shape = torch.broadcast_shapes(*(y.shape for y in blocks))
    largest = max(range(len(blocks)), key=lambda k: blocks[k].numel())
    out = blocks[largest] + layer.bias  # a fresh tensor, so the other blocks are added in place
    if out.shape != shape:
        out = out.expand(shape).contiguous()
    for k, y in enumerate(blocks):
        if k != largest:
            out.add_(y)
    return out


def _value_head(in_size: int, sizes: tuple[int, ...]) -> nn.Sequential:
    """MLP with ReLU between layers ending in one linear output of gain 1."""
    net = mlp(in_size, tuple(sizes) + (1,), last_relu=False)
    nn.init.orthogonal_(net[-1].weight, 1.0)
    return net


class ValueNetwork(nn.Module):
    """Base of the value networks: ``value`` = ``forward``; the crowd propagates at constant velocity."""

    predicts_motion = False
    """Whether :meth:`next_humans` is learned (RGL) and trained on the humans' next velocities."""

    def __init__(self, cfg: ValueNetworkConfig) -> None:
        super().__init__()
        self.cfg = cfg

    def value(self, state: JointState) -> torch.Tensor:
        """V(s), shape ``state.lead``."""
        return self(state)

    def next_humans(self, state: JointState, time_step: float) -> torch.Tensor:
        """The crowd one step later (constant velocity)."""
        return constant_velocity(state.humans, time_step)


class CADRLValue(ValueNetwork):
    """CADRL: V(s) = min over humans of the pairwise value V(self, human_i)."""

    def __init__(self, cfg: ValueNetworkConfig) -> None:
        super().__init__(cfg)
        self.net = _value_head(SELF_DIM + HUMAN_DIM, cfg.cadrl_sizes)

    def forward(self, state: JointState) -> torch.Tensor:
        self_feat, human_feat, mask = joint_features(state)
        far = torch.tensor(FAR_HUMAN, dtype=human_feat.dtype)
        far_feat = torch.cat([far, far[0:2].norm().reshape(1), far[4:5]]).expand(*self_feat.shape[:-1], HUMAN_DIM).clone()
        far_feat[..., 6] += self_feat[..., 4]
        human_feat = torch.cat([human_feat, far_feat[..., None, :]], dim=-2)
        mask = torch.cat([mask, ~mask.any(dim=-1, keepdim=True)], dim=-1)
        pairs = torch.cat([self_feat[..., None, :].expand(*human_feat.shape[:-1], SELF_DIM), human_feat], dim=-1)
        values = self.net(pairs).squeeze(-1).masked_fill(~mask, math.inf)
        return values.min(dim=-1).values


class SARLValue(ValueNetwork):
    """SARL (kind "sarl") and OM-SARL (kind "om_sarl"): attention pooling over pairwise embeddings."""

    def __init__(self, cfg: ValueNetworkConfig) -> None:
        super().__init__(cfg)
        om_dim = 3 * cfg.om_cell_num ** 2 if cfg.occupancy_map else 0
        self.mlp1 = mlp(SELF_DIM + HUMAN_DIM + om_dim, cfg.sarl_mlp1_sizes, last_relu=True)
        self.mlp2 = mlp(cfg.sarl_mlp1_sizes[-1], cfg.sarl_mlp2_sizes, last_relu=False)
        self.attention = _value_head(2 * cfg.sarl_mlp1_sizes[-1], cfg.sarl_attention_sizes)
        self.mlp3 = _value_head(SELF_DIM + cfg.sarl_mlp2_sizes[-1], cfg.sarl_mlp3_sizes)

    def forward(self, state: JointState, return_attention: bool = False):
        self_feat, human_feat, mask = joint_features(state)
        # mlp1 on [self, human, map] and the attention on [e, mean(e)], each first layer applied to its
        # inputs' blocks: the robot's features once per candidate, the map (which depends on the crowd
        # only) once per crowd and shared by its candidates, the mean once per candidate.
        parts = [self_feat[..., None, :], human_feat]
        if self.cfg.occupancy_map:
            parts.append(occupancy_maps(state.humans, state.mask, self.cfg.om_cell_num, self.cfg.om_cell_size))
        e = self.mlp1[1:](linear_of_concat(self.mlp1[0], parts))                 # (..., N, 100)
        weight = mask[..., None].to(e.dtype)
        mean = (e * weight).sum(dim=-2, keepdim=True) / weight.sum(dim=-2, keepdim=True).clamp_min(1.0)
        scores = self.attention[1:](linear_of_concat(self.attention[0], [e, mean])).squeeze(-1)
        alpha = masked_softmax(scores, mask)
        pooled = (alpha[..., None] * self.mlp2(e)).sum(dim=-2)
        value = self.mlp3(torch.cat([self_feat, pooled], dim=-1)).squeeze(-1)
        return (value, alpha) if return_attention else value


class RelationalGraph(nn.Module):
    """RGL's graph: node embeddings, relation matrix A = softmax(X W_a X^T), graph convolutions
    H' = relu(A H W) + H. Returns node features (..., 1 + N, dim), the robot node first.

    RGL draws W_a and the W from a standard normal; we use orthogonal matrices of gain 1 / sqrt(dim)
    for W_a and 1 for the W, so the relation logits and the features keep their scale."""

    def __init__(self, cfg: ValueNetworkConfig) -> None:
        super().__init__()
        d = cfg.rgl_dim
        self.w_r = mlp(SELF_DIM, tuple(cfg.rgl_embed_sizes) + (d,), last_relu=True)
        self.w_h = mlp(HUMAN_DIM, tuple(cfg.rgl_embed_sizes) + (d,), last_relu=True)
        self.w_a = nn.Parameter(nn.init.orthogonal_(torch.empty(d, d), 1.0 / math.sqrt(d)))
        self.weights = nn.ParameterList([nn.Parameter(nn.init.orthogonal_(torch.empty(d, d)))
                                         for _ in range(cfg.rgl_layers)])

    def forward(self, self_feat: torch.Tensor, human_feat: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x = torch.cat([self.w_r(self_feat)[..., None, :], self.w_h(human_feat)], dim=-2)
        node_mask = torch.cat([torch.ones_like(mask[..., :1]), mask], dim=-1)
        logits = x @ self.w_a @ x.transpose(-1, -2)
        # The robot node is always there, so no row is all masked: a plain softmax over logits
        # filled with -inf where a node is absent is masked_softmax's result (exp(-inf) = 0),
        # without its guards (planner at 20 humans, depth 2: best 190 against 164 steps/s).
        relation = torch.softmax(logits.masked_fill(~node_mask[..., None, :], float("-inf")), dim=-1)
        h = x
        for w in self.weights:
            h = torch.relu(relation @ h @ w) + h
        return h


class RGLValue(ValueNetwork):
    """RGL: V from the robot node of a relational graph, and a state predictor of its own graph."""

    predicts_motion = True

    def __init__(self, cfg: ValueNetworkConfig) -> None:
        super().__init__(cfg)
        self.value_graph = RelationalGraph(cfg)
        self.value_net = _value_head(cfg.rgl_dim, cfg.rgl_value_sizes)
        self.motion_graph = RelationalGraph(cfg)
        self.motion_net = mlp(cfg.rgl_dim, tuple(cfg.rgl_motion_sizes) + (2,), last_relu=False)

    def forward(self, state: JointState) -> torch.Tensor:
        h = self.value_graph(*joint_features(state))
        return self.value_net(h[..., 0, :]).squeeze(-1)

    def predict_velocity(self, state: JointState) -> torch.Tensor:
        """The humans' next velocities (*lead, N, 2), world frame."""
        self_feat, human_feat, mask = joint_features(state)
        h = self.motion_graph(self_feat, human_feat, mask)
        vel = self.motion_net(h[..., 1:, :])
        cos, sin = goal_frame(state.robot.expand(*state.lead, state.robot.shape[-1]))
        # Back from the goal frame to the world: rotate by minus the frame's angle.
        return _rotate(vel, cos[..., None], -sin[..., None])

    def next_humans(self, state: JointState, time_step: float) -> torch.Tensor:
        """The crowd one step later with the predicted velocities (unknown slots unchanged)."""
        vel = self.predict_velocity(state) * state.mask[..., None]
        humans = state.humans.expand(*state.lead, *state.humans.shape[-2:])
        out = humans.clone()
        out[..., 0:2] = humans[..., 0:2] + vel * time_step
        out[..., 2:4] = vel
        return out

    def motion_loss(self, state: JointState, next_vel: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Mean squared error of the predicted velocities against ``next_vel`` (*lead, N, 2) over
        the ``valid`` (*lead, N) slots (known now and next)."""
        err = ((self.predict_velocity(state) - next_vel) ** 2).sum(dim=-1)
        w = valid.to(err.dtype)
        return (err * w).sum() / w.sum().clamp_min(1.0)


def build_value_network(cfg: ValueNetworkConfig) -> ValueNetwork:
    """The value network of ``cfg.kind``."""
    if cfg.kind == "cadrl":
        return CADRLValue(cfg)
    if cfg.kind in ("sarl", "om_sarl"):
        return SARLValue(cfg)
    return RGLValue(cfg)


__all__ = ["VALUE_KINDS", "ValueNetworkConfig", "joint_features", "occupancy_maps", "linear_of_concat", "ValueNetwork",
           "CADRLValue", "SARLValue", "RelationalGraph", "RGLValue", "build_value_network"]
