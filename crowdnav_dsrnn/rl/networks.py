"""Recurrent actor-critic networks for crowd navigation: DS-RNN and the RNN+Attn ablation.

DS-RNN (Liu et al., ICRA 2021, section "Network Architecture") turns the spatio-temporal graph of
the robot and the humans into three RNNs: a spatial edgeRNN shared by all robot-human edges, a
temporal edgeRNN on the robot's own velocity, and a nodeRNN that combines the attention-weighted
spatial hidden states with the temporal hidden state and the robot state. Sizes default to the
reference code's (see ``NetworkConfig``).

Recurrent state is data (cleanrl style). ``hidden`` is a ``dict[str, Tensor]``:

===========  =================  =====================================================
key          shape              meaning
===========  =================  =====================================================
"spatial"    (B, N, 256)        spatial edgeRNN state per human slot (DS-RNN only)
"temporal"   (B, 256)           temporal edgeRNN state (DS-RNN only)
"node"       (B, 128)           nodeRNN state (both kinds)
===========  =================  =====================================================

``done[b] = 1`` means "obs[b] starts a new episode": every hidden tensor of row ``b`` is multiplied
by ``1 - done`` *before* the step. The network never knows a rollout length; ``forward_sequence``
computes what ``T`` single steps compute (the rollout's math), batched over time wherever no
recurrence is involved, with the GRU loops of :func:`crowdnav_dsrnn.rl.gru.gru_sequence`.

Observation keys read (world frame, B = batch, N = human slots):

==================  =========  ==========================================================
key                 shape      meaning
==================  =========  ==========================================================
"robot_node"        (B, 7)     [px, py, radius, gx, gy, v_pref, theta]
"temporal_edges"    (B, 2)     robot velocity [vx, vy]
"spatial_edges"     (B, N, 2)  human position - robot position (padding: far dummy value)
"spatial_mask"      (B, N)     1.0 = real human seen at least once; read only if human_mask
"human_velocities"  (B, N, 2)  last observed human velocity; read only if human_velocity
==================  =========  ==========================================================

Actions are the raw Gaussian samples; clipping the holonomic action to ``|a| <= v_pref`` is the
environment's job.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn as nn
from torch.distributions import Normal

from crowdnav_dsrnn.rl.gru import gru_sequence, gru_sequence_packed, valid_entries

Hidden = dict[str, torch.Tensor]
"""Recurrent state: a dict of tensors whose first dimension is the batch (see module docstring)."""


@dataclass
class NetworkConfig:
    """Network settings. Defaults are the reference code's DS-RNN sizes (about 957k parameters)."""

    kind: Literal["dsrnn", "rnn_attn"] = "dsrnn"
    """"dsrnn" = the paper's network; "rnn_attn" = the ablation: SARL-style attention + one RNN."""
    human_mask: bool = True
    """Ignore human slots with spatial_mask == 0 (exactly zero attention, spatial hidden held at
    zero, attention scale n = number of valid humans). False = the paper's behaviour: a fixed N
    slots, no mask, never-seen humans sit at a far dummy position and are attended like any other,
    n = N. Deliberate difference from the paper when True (the default)."""
    human_velocity: bool = False
    """Also give each human's last observed velocity (``human_velocities``, world frame) to the
    per-human input: DS-RNN's spatial edge becomes [p_i - p_r, v_i] (4) and RNN+Attn's joint state
    gains v_i. Our option (CrowdNav++ feeds velocities too); False = the paper's spatial edge, the
    relative position alone, whose velocity the spatial edgeRNN must infer from the positions.
    A warm start from a model without it copies every weight and gives the velocity columns of
    the first per-human layer zero weight, so training starts from that model's exact outputs."""
    robot_node_dim: int = 7
    """Robot node feature size: [px, py, radius, gx, gy, v_pref, theta]."""
    temporal_edge_dim: int = 2
    """Temporal edge feature size: robot [vx, vy]."""
    spatial_edge_dim: int = 2
    """Spatial edge feature size: human position - robot position."""
    action_dim: int = 2
    """Action size: holonomic [vx, vy]."""
    robot_bottleneck_size: int = 3
    """First (linear, no activation) robot node layer, Linear(7 -> 3), as in the reference code."""
    robot_embedding_size: int = 64
    """Robot node embedding n^t, Linear(3 -> 64) + ReLU."""
    edge_input_embedding_size: int = 64
    """f_spatial / f_temporal output size, Linear(2 -> 64) + ReLU, the edgeRNN input."""
    edge_rnn_size: int = 256
    """Hidden size of the spatial and the temporal edgeRNN (GRU)."""
    attention_size: int = 64
    """d_k, the size of the attention query and key."""
    edge_embedding_size: int = 64
    """f_edge output size: Linear(2 * edge_rnn_size -> 64) + ReLU on [v_att, h_temporal]."""
    node_rnn_size: int = 128
    """Hidden size of the nodeRNN (GRU); its input is [e^t, n^t] (64 + 64)."""
    output_size: int = 256
    """Linear(node_rnn_size -> 256) after the nodeRNN; the input of the actor and critic heads."""
    head_hidden_size: int = 256
    """Width of the actor and critic MLPs (each 2 x [Linear + Tanh])."""
    log_std_init: float = 0.0
    """Initial value of the state-independent log standard deviation of the Gaussian policy."""
    sarl_mlp1_sizes: tuple[int, ...] = (150, 100)
    """rnn_attn: per-human MLP (ReLU after every layer) on [spatial_edge, robot_node,
    temporal_edge] (11) giving e_i; SARL's mlp1."""
    sarl_mlp2_sizes: tuple[int, ...] = (100, 64)
    """rnn_attn: per-human feature MLP on e_i that is attention-weighted (no ReLU on the last
    layer). SARL uses (100, 50); 64 makes the RNN input 64 + 64 = 128 like DS-RNN's nodeRNN."""
    sarl_attention_sizes: tuple[int, ...] = (100, 100)
    """rnn_attn: hidden layers (ReLU) of the score MLP on [e_i, mean_j e_j], followed by -> 1."""

    def __post_init__(self) -> None:
        if self.kind not in ("dsrnn", "rnn_attn"):
            raise ValueError(f"unknown network kind {self.kind!r}; expected 'dsrnn' or 'rnn_attn'")
        check_layer_sizes(self)


MAX_LAYER_SIZE = 16384
"""The largest layer or input size a network config may ask for: a checkpoint that asks for more
(a corrupt or hostile file) is refused before any weight is allocated (a 957k-parameter DS-RNN
uses at most 256)."""


def check_layer_sizes(config) -> None:
    """Every ``*_size``, ``*_dim`` and ``*_sizes`` field of the dataclass ``config`` lies in
    [1, :data:`MAX_LAYER_SIZE`].

    Raises
    ------
    ValueError
        Naming the field and the value.
    """
    import dataclasses

    for f in dataclasses.fields(config):
        if not f.name.endswith(("_size", "_dim", "_sizes")) or "int" not in str(f.type):
            continue
        value = getattr(config, f.name)
        values = value if isinstance(value, (tuple, list)) else (value,)
        for v in values:
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_LAYER_SIZE:
                raise ValueError(f"network.{f.name} must be whole numbers in [1, {MAX_LAYER_SIZE}], got {value!r}")


def layer_init(layer: nn.Linear, std: float = math.sqrt(2), bias_const: float = 0.0) -> nn.Linear:
    """Orthogonal weights with gain ``std`` and constant bias (cleanrl's initialisation).

    Gains: sqrt(2) before ReLU / Tanh, 1 for linear projections (attention Q / K, the
    bottleneck, the layer after the nodeRNN), 1 for the critic output, 0.01 for the actor mean.
    """
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias_const)
    return layer


def gru_init(cell: nn.GRUCell) -> nn.GRUCell:
    """Orthogonal GRU weights, zero biases, as in the reference code."""
    nn.init.orthogonal_(cell.weight_ih)
    nn.init.orthogonal_(cell.weight_hh)
    nn.init.zeros_(cell.bias_ih)
    nn.init.zeros_(cell.bias_hh)
    return cell


def mlp(in_size: int, sizes: tuple[int, ...], last_relu: bool) -> nn.Sequential:
    """Linear layers of the given sizes with ReLU between them (and after the last if asked)."""
    layers: list[nn.Module] = []
    for i, size in enumerate(sizes):
        layers.append(layer_init(nn.Linear(in_size, size)))
        if i < len(sizes) - 1 or last_relu:
            layers.append(nn.ReLU())
        in_size = size
    return nn.Sequential(*layers)


def masked_softmax(scores: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Softmax over the last dimension giving exactly zero weight where ``mask`` is False.

    Rows without any valid entry get all-zero weights (not NaN).

    Parameters
    ----------
    scores : (B, N) attention logits.
    mask : (B, N) bool, or None for no masking.
    """
    if mask is None:
        return torch.softmax(scores, dim=-1)
    any_valid = mask.any(dim=-1, keepdim=True)
    scores = scores.masked_fill(~mask, float("-inf"))
    # An all -inf row would give NaN; softmax of zeros is finite and is zeroed below.
    scores = torch.where(any_valid, scores, torch.zeros_like(scores))
    alpha = torch.softmax(scores, dim=-1)
    return torch.where(mask, alpha, torch.zeros_like(alpha))


def segment_softmax(scores: torch.Tensor, group: torch.Tensor, num_groups: int) -> torch.Tensor:
    """Softmax of ``scores`` (M,) within each group: entries with the same ``group`` id (M,) in
    ``0..num_groups - 1`` share one normaliser. :func:`masked_softmax` on packed entries (the
    valid ones only); a group without entries simply has none."""
    with torch.no_grad():  # any per-group constant gives the same softmax; the max keeps exp finite
        top = scores.new_full((num_groups,), float("-inf")).scatter_reduce(0, group, scores, "amax")
    e = (scores - top.index_select(0, group)).exp()
    return e / e.new_zeros(num_groups).index_add(0, group, e).index_select(0, group)


def _human_mask(obs: dict[str, torch.Tensor], use_mask: bool) -> torch.Tensor | None:
    return obs["spatial_mask"] > 0.5 if use_mask else None


def _obs_keys(cfg: NetworkConfig) -> tuple[str, ...]:
    """The observation keys an encoder of ``cfg`` reads."""
    return (("robot_node", "temporal_edges", "spatial_edges") + (("spatial_mask",) if cfg.human_mask else ())
            + (("human_velocities",) if cfg.human_velocity else ()))


def _per_human_input(obs: dict[str, torch.Tensor], cfg: NetworkConfig) -> torch.Tensor:
    """(..., N, 2) relative positions, or (..., N, 4) [relative position, velocity] with
    ``cfg.human_velocity``."""
    if not cfg.human_velocity:
        return obs["spatial_edges"]
    return torch.cat([obs["spatial_edges"], obs["human_velocities"].to(obs["spatial_edges"].dtype)], dim=-1)


def velocity_input_size(cfg: NetworkConfig) -> int:
    """Input columns the velocity option adds to the first per-human layer (0 or 2)."""
    return 2 if cfg.human_velocity else 0


FIRST_PER_HUMAN_WEIGHTS = ("encoder.spatial_embed.0.weight", "encoder.mlp1.0.weight")
"""The weight of the first per-human layer (DS-RNN, RNN+Attn), whose input the velocity option widens."""


def with_velocity_columns(name: str, weight: torch.Tensor, cfg: NetworkConfig) -> torch.Tensor | None:
    """``weight`` of a network without ``human_velocity`` as the same layer of one with it (``cfg``):
    zero columns for v_i inserted after the relative position's, so the widened layer computes
    what the old one did. None if ``name`` is not the first per-human layer or ``cfg`` has no
    velocity input."""
    if name not in FIRST_PER_HUMAN_WEIGHTS or not cfg.human_velocity or weight.dim() != 2:
        return None
    d, extra = cfg.spatial_edge_dim, velocity_input_size(cfg)
    zeros = weight.new_zeros(weight.shape[0], extra)
    return torch.cat([weight[:, :d], zeros, weight[:, d:]], dim=1)


def _robot_embedding(cfg: NetworkConfig) -> nn.Sequential:
    """f_node: Linear(7 -> 3) then Linear(3 -> 64) + ReLU."""
    return nn.Sequential(
        layer_init(nn.Linear(cfg.robot_node_dim, cfg.robot_bottleneck_size), std=1.0),
        layer_init(nn.Linear(cfg.robot_bottleneck_size, cfg.robot_embedding_size)),
        nn.ReLU(),
    )


class DSRNNEncoder(nn.Module):
    """DS-RNN body: spatial edgeRNN, temporal edgeRNN, attention, nodeRNN; output (B, 256).

    Sizes (defaults): f_spatial, f_temporal Linear(2 -> 64) + ReLU -> GRUCell(64 -> 256) each;
    Q = Linear(256 -> 64)(h_spatial), K = Linear(256 -> 64)(h_temporal),
    alpha = softmax((n / sqrt(64)) Q K^T) over humans, v_att = sum_i alpha_i h_spatial_i;
    e = Linear(512 -> 64) + ReLU on [v_att, h_temporal]; n = robot embedding (64);
    GRUCell(128 -> 128) on [e, n]; Linear(128 -> 256).

    The observation's ``slot_reset`` (B, N), where present, zeroes the spatial edgeRNN's state of
    the slots whose track is new this step, before the step (as ``done`` zeroes a whole env's): a
    new track in a slot (an identity switch of the sensing model) starts with no memory, as the
    policy node's ``forget_slots`` does on the robot. Without the key, or with it all 0, the math
    is the paper's.
    """

    def __init__(self, cfg: NetworkConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.obs_keys: tuple[str, ...] = _obs_keys(cfg) + ("slot_reset",)
        self.robot_embed = _robot_embedding(cfg)
        self.spatial_embed = nn.Sequential(
            layer_init(nn.Linear(cfg.spatial_edge_dim + velocity_input_size(cfg), cfg.edge_input_embedding_size)),
            nn.ReLU()
        )
        self.spatial_rnn = gru_init(nn.GRUCell(cfg.edge_input_embedding_size, cfg.edge_rnn_size))
        self.temporal_embed = nn.Sequential(
            layer_init(nn.Linear(cfg.temporal_edge_dim, cfg.edge_input_embedding_size)), nn.ReLU()
        )
        self.temporal_rnn = gru_init(nn.GRUCell(cfg.edge_input_embedding_size, cfg.edge_rnn_size))
        self.query = layer_init(nn.Linear(cfg.edge_rnn_size, cfg.attention_size), std=1.0)
        self.key = layer_init(nn.Linear(cfg.edge_rnn_size, cfg.attention_size), std=1.0)
        self.edge_embed = nn.Sequential(
            layer_init(nn.Linear(2 * cfg.edge_rnn_size, cfg.edge_embedding_size)), nn.ReLU()
        )
        self.node_rnn = gru_init(
            nn.GRUCell(cfg.edge_embedding_size + cfg.robot_embedding_size, cfg.node_rnn_size)
        )
        self.output = layer_init(nn.Linear(cfg.node_rnn_size, cfg.output_size), std=1.0)

    def initial_hidden(
        self, batch_size: int, num_humans: int, device: torch.device | str | None = None
    ) -> Hidden:
        """Zero state: spatial (B, N, 256), temporal (B, 256), node (B, 128)."""
        cfg = self.cfg
        return {
            "spatial": torch.zeros(batch_size, num_humans, cfg.edge_rnn_size, device=device),
            "temporal": torch.zeros(batch_size, cfg.edge_rnn_size, device=device),
            "node": torch.zeros(batch_size, cfg.node_rnn_size, device=device),
        }

    def forward(
        self, obs: dict[str, torch.Tensor], hidden: Hidden, packed: bool = True
    ) -> tuple[torch.Tensor, Hidden, torch.Tensor]:
        """One step (hidden already reset). Returns features (B, 256), new hidden, alpha (B, N).

        With padded slots and ``packed`` (the default) only the valid slots go through the
        spatial edgeRNN; ``packed=False`` runs every slot and zeroes the padded ones (the same
        result, for ``bench/update_speed.py``)."""
        robot_node = obs["robot_node"]
        spatial_edges = obs["spatial_edges"]
        batch, num_humans = spatial_edges.shape[:2]
        mask = _human_mask(obs, self.cfg.human_mask)

        # All B * N spatial edges share one GRU: a single GRUCell call over the flattened rows.
        rows = _per_human_input(obs, self.cfg).reshape(batch * num_humans, -1)
        h_prev = hidden["spatial"]
        if obs.get("slot_reset") is not None:
            h_prev = h_prev * (1.0 - obs["slot_reset"].to(h_prev.dtype)).unsqueeze(-1)
        h_prev = h_prev.reshape(batch * num_humans, -1)
        if mask is None or bool(mask.all()) or not packed:
            h_spatial = self.spatial_rnn(self.spatial_embed(rows), h_prev).view(batch, num_humans, -1)
            if mask is not None:
                h_spatial = torch.where(mask.unsqueeze(-1), h_spatial, torch.zeros_like(h_spatial))
        else:
            # A padded slot's state is held at zero, so it carries nothing into later steps or
            # outputs; only the valid rows go through the GRU (recorded crowds: a quarter).
            idx = mask.reshape(-1).nonzero().squeeze(1)
            h_valid = self.spatial_rnn(self.spatial_embed(rows.index_select(0, idx)), h_prev.index_select(0, idx))
            h_spatial = h_valid.new_zeros(batch * num_humans, h_valid.shape[1]).index_copy(
                0, idx, h_valid).view(batch, num_humans, -1)
        if mask is None:
            n = torch.full((batch, 1), float(num_humans), device=robot_node.device)
        else:
            n = mask.sum(dim=-1, keepdim=True).clamp(min=1).to(robot_node.dtype)
        h_temporal = self.temporal_rnn(
            self.temporal_embed(obs["temporal_edges"]), hidden["temporal"]
        )

        q = self.query(h_spatial)  # (B, N, d_k)
        k = self.key(h_temporal)  # (B, d_k)
        scores = torch.einsum("bnd,bd->bn", q, k) * (n / math.sqrt(self.cfg.attention_size))
        alpha = masked_softmax(scores, mask)
        v_att = torch.einsum("bn,bnh->bh", alpha, h_spatial)

        e = self.edge_embed(torch.cat([v_att, h_temporal], dim=-1))
        h_node = self.node_rnn(torch.cat([e, self.robot_embed(robot_node)], dim=-1), hidden["node"])
        new_hidden = {"spatial": h_spatial, "temporal": h_temporal, "node": h_node}
        return self.output(h_node), new_hidden, alpha

    def _scores_of_sequence(self, hs: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """Unscaled attention logits Q(hs) . k (T, B, N) of hs (T, B, N, 256), k (T, B, d_k).

        Computed as hs . (W_q^T k) + b_q . k, which is Q(hs) . k regrouped: projecting the one
        key per step back to 256 instead of every human's hidden state down to d_k is N times
        fewer multiply-adds, forward and backward (the same sum up to float rounding).
        """
        key_in_hidden = torch.matmul(k, self.query.weight)  # (T, B, 256)
        return (hs * key_in_hidden.unsqueeze(-2)).sum(-1) + torch.matmul(k, self.query.bias).unsqueeze(-1)

    def forward_sequence(
        self, obs_seq: dict[str, torch.Tensor], hidden0: Hidden, dones: torch.Tensor, packed: bool = True
    ) -> tuple[torch.Tensor, Hidden]:
        """The same math as ``T`` calls of :meth:`forward` (with the ``done`` resets), faster.

        Only the three GRU recurrences loop over time (``gru_sequence``: hand-written backward,
        padded human slots skipped); every layer that does not feed a recurrence (embeddings,
        attention, f_edge, the output layer) runs once over all T x B rows, which cuts the number
        of small ops of PPO's update several-fold. With padded slots (mask not all True) and
        ``packed`` (the default), the per-human layers run on the valid slots only
        (:meth:`_forward_sequence_packed`); ``packed=False`` keeps the dense (T, B, N) tensors,
        the same math, for ``bench/update_speed.py``. Returns features (T, B, 256) and the hidden
        state after the last step.
        """
        spatial_edges = obs_seq["spatial_edges"]
        steps, batch, num_humans = spatial_edges.shape[:3]
        mask = _human_mask(obs_seq, self.cfg.human_mask)  # (T, B, N) or None
        keep = 1.0 - dones.to(spatial_edges.dtype)  # (T, B)
        keep_slots = keep.unsqueeze(-1).expand(steps, batch, num_humans)  # (T, B, N)
        if obs_seq.get("slot_reset") is not None:
            keep_slots = keep_slots * (1.0 - obs_seq["slot_reset"].to(keep.dtype))
        if packed and mask is not None and not bool(mask.all()):
            return self._forward_sequence_packed(obs_seq, hidden0, keep, mask, keep_slots)
        # All B * N spatial edges share one GRU: rows b * N + i, as in ``forward``.
        rows = batch * num_humans
        hs = gru_sequence(
            self.spatial_rnn,
            self.spatial_embed(_per_human_input(obs_seq, self.cfg)).reshape(steps, rows, -1),
            hidden0["spatial"].reshape(rows, -1),
            keep_slots.reshape(steps, rows),
            None if mask is None else mask.reshape(steps, rows),
        ).view(steps, batch, num_humans, -1)  # (T, B, N, 256)
        ht = gru_sequence(self.temporal_rnn, self.temporal_embed(obs_seq["temporal_edges"]),
                          hidden0["temporal"], keep)  # (T, B, 256)
        if mask is None:
            n = torch.full((steps, batch, 1), float(num_humans), device=hs.device, dtype=hs.dtype)
        else:
            n = mask.sum(dim=-1, keepdim=True).clamp(min=1).to(hs.dtype)
        scores = self._scores_of_sequence(hs, self.key(ht)) * (n / math.sqrt(self.cfg.attention_size))
        alpha = masked_softmax(scores, mask)
        v_att = torch.einsum("tbn,tbnh->tbh", alpha, hs)
        node_in = torch.cat([self.edge_embed(torch.cat([v_att, ht], dim=-1)),
                             self.robot_embed(obs_seq["robot_node"])], dim=-1)  # (T, B, 128)
        h_node = gru_sequence(self.node_rnn, node_in, hidden0["node"], keep)  # (T, B, 128)
        features = self.output(h_node)
        return features, {"spatial": hs[-1], "temporal": ht[-1], "node": h_node[-1]}

    def _forward_sequence_packed(
        self, obs_seq: dict[str, torch.Tensor], hidden0: Hidden, keep: torch.Tensor, mask: torch.Tensor,
        keep_slots: torch.Tensor
    ) -> tuple[torch.Tensor, Hidden]:
        """``forward_sequence`` with padded human slots: the same math on the valid (t, b, i) only.

        A padded slot has a zero spatial state and zero attention weight (``forward``), so it adds
        nothing to any output; here it is not computed at all. The per-human layers (f_spatial,
        the spatial edgeRNN, the attention scores and the weighted sum) run over the M valid
        entries (``valid_entries`` order) instead of T x B x N rows, and the attention's softmax
        and sum run per (t, b) group (:func:`segment_softmax`, ``index_add``). With recorded
        crowds a batch holds envs of 5 and of 50 people in N = 52 slots, a quarter of them
        valid; the dense path spends most of PPO's update on the padding (``bench/update_speed.py``).
        """
        steps, batch, num_humans = mask.shape
        rows = batch * num_humans
        mask_rows = mask.reshape(steps, rows)
        flat = valid_entries(mask_rows)  # t * B * N + b * N + i
        edges = _per_human_input(obs_seq, self.cfg).reshape(steps * rows, -1).index_select(0, flat)
        hs = gru_sequence_packed(self.spatial_rnn, self.spatial_embed(edges), hidden0["spatial"].reshape(rows, -1),
                                 keep_slots.reshape(steps, rows), mask_rows, flat)  # (M, 256)
        ht = gru_sequence(self.temporal_rnn, self.temporal_embed(obs_seq["temporal_edges"]),
                          hidden0["temporal"], keep)  # (T, B, 256)
        group = flat.div(num_humans, rounding_mode="floor")  # t * B + b
        k = self.key(ht).reshape(steps * batch, -1)
        n = mask.sum(dim=-1).reshape(-1).clamp(min=1).to(hs.dtype)
        scale = (n / math.sqrt(self.cfg.attention_size)).index_select(0, group)
        # Q(hs) . k regrouped as in _scores_of_sequence: hs . (W_q^T k) + b_q . k.
        scores = ((hs * torch.matmul(k, self.query.weight).index_select(0, group)).sum(-1)
                  + torch.matmul(k, self.query.bias).index_select(0, group)) * scale
        alpha = segment_softmax(scores, group, steps * batch)
        v_att = hs.new_zeros(steps * batch, hs.shape[1]).index_add(0, group, alpha.unsqueeze(-1) * hs)
        node_in = torch.cat([self.edge_embed(torch.cat([v_att.view(steps, batch, -1), ht], dim=-1)),
                             self.robot_embed(obs_seq["robot_node"])], dim=-1)  # (T, B, 128)
        h_node = gru_sequence(self.node_rnn, node_in, hidden0["node"], keep)  # (T, B, 128)
        last = flat >= (steps - 1) * rows
        hs_last = hs.new_zeros(rows, hs.shape[1]).index_copy(0, flat[last] - (steps - 1) * rows, hs[last])
        return self.output(h_node), {"spatial": hs_last.view(batch, num_humans, -1), "temporal": ht[-1],
                                     "node": h_node[-1]}


class RNNAttnEncoder(nn.Module):
    """RNN+Attn ablation body: OM-SARL-style attention over humans followed by one RNN.

    The paper: "adding an RNN to the end of OM-SARL network ... The weighted human features are
    then concatenated with robot state features to form the joint state features which are passed
    to an RNN network with the same size and sequence length as the robot nodeRNN".

    Sizes (defaults): per-human joint state x_i = [spatial_edge_i, robot_node, temporal_edge] (11)
    -> e_i = MLP 150-100 (ReLU); scores = MLP 100-100-1 on [e_i, mean_j e_j] (200);
    alpha = softmax over (valid) humans; feature = sum_i alpha_i MLP 100-64 (e_i);
    robot embedding as DS-RNN (Linear(7 -> 3), Linear(3 -> 64) + ReLU);
    GRUCell(128 -> 128) on [feature, robot embedding]; Linear(128 -> 256).
    Differences from OM-SARL: no local occupancy map, world frame instead of the robot-centric
    rotated frame, actor-critic heads instead of a value network. No per-human RNN: the hidden
    state is only "node" (B, 128).
    """

    def __init__(self, cfg: NetworkConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.obs_keys: tuple[str, ...] = _obs_keys(cfg)
        joint_size = cfg.spatial_edge_dim + velocity_input_size(cfg) + cfg.robot_node_dim + cfg.temporal_edge_dim
        self.mlp1 = mlp(joint_size, cfg.sarl_mlp1_sizes, last_relu=True)
        self.mlp2 = mlp(cfg.sarl_mlp1_sizes[-1], cfg.sarl_mlp2_sizes, last_relu=False)
        self.attention = nn.Sequential(
            mlp(2 * cfg.sarl_mlp1_sizes[-1], cfg.sarl_attention_sizes, last_relu=True),
            layer_init(nn.Linear(cfg.sarl_attention_sizes[-1], 1), std=1.0),
        )
        self.robot_embed = _robot_embedding(cfg)
        self.node_rnn = gru_init(
            nn.GRUCell(cfg.sarl_mlp2_sizes[-1] + cfg.robot_embedding_size, cfg.node_rnn_size)
        )
        self.output = layer_init(nn.Linear(cfg.node_rnn_size, cfg.output_size), std=1.0)

    def initial_hidden(
        self, batch_size: int, num_humans: int, device: torch.device | str | None = None
    ) -> Hidden:
        """Zero state: node (B, 128). ``num_humans`` is unused (no per-human state)."""
        return {"node": torch.zeros(batch_size, self.cfg.node_rnn_size, device=device)}

    def _gru_input(self, obs: dict[str, torch.Tensor], return_alpha: bool = False):
        """[attention-weighted human feature, robot embedding] (B, 128) of one step (stateless)."""
        robot_node = obs["robot_node"]
        temporal_edges = obs["temporal_edges"]
        spatial_edges = obs["spatial_edges"]
        num_humans = spatial_edges.shape[1]
        mask = _human_mask(obs, self.cfg.human_mask)

        joint = torch.cat(
            [
                _per_human_input(obs, self.cfg),
                robot_node.unsqueeze(1).expand(-1, num_humans, -1),
                temporal_edges.unsqueeze(1).expand(-1, num_humans, -1),
            ],
            dim=-1,
        )
        e = self.mlp1(joint)  # (B, N, 100)
        if mask is None:
            global_state = e.mean(dim=1, keepdim=True)
        else:
            e = torch.where(mask.unsqueeze(-1), e, torch.zeros_like(e))
            n = mask.sum(dim=1, keepdim=True).clamp(min=1).to(e.dtype)
            global_state = (e.sum(dim=1) / n).unsqueeze(1)
        scores = self.attention(torch.cat([e, global_state.expand_as(e)], dim=-1)).squeeze(-1)
        alpha = masked_softmax(scores, mask)
        human_feature = torch.einsum("bn,bnh->bh", alpha, self.mlp2(e))
        gru_input = torch.cat([human_feature, self.robot_embed(robot_node)], dim=-1)
        return (gru_input, alpha) if return_alpha else gru_input

    def forward(
        self, obs: dict[str, torch.Tensor], hidden: Hidden
    ) -> tuple[torch.Tensor, Hidden, torch.Tensor]:
        """One step (hidden already reset). Returns features (B, 256), new hidden, alpha (B, N)."""
        gru_input, alpha = self._gru_input(obs, return_alpha=True)
        h_node = self.node_rnn(gru_input, hidden["node"])
        return self.output(h_node), {"node": h_node}, alpha

    def forward_sequence(
        self, obs_seq: dict[str, torch.Tensor], hidden0: Hidden, dones: torch.Tensor
    ) -> tuple[torch.Tensor, Hidden]:
        """The same math as ``T`` calls of :meth:`forward`; only the GRU loops over time."""
        steps, batch = dones.shape
        flat = {k: v.reshape(steps * batch, *v.shape[2:]) for k, v in obs_seq.items() if k in self.obs_keys}
        # Everything before the GRU is per step and stateless: run it once over T x B rows.
        node_in = self._gru_input(flat).view(steps, batch, -1)
        h_node = gru_sequence(self.node_rnn, node_in, hidden0["node"], 1.0 - dones.to(node_in.dtype))
        return self.output(h_node), {"node": h_node[-1]}


def reset_hidden(hidden: Hidden, done: torch.Tensor) -> Hidden:
    """Multiply every hidden tensor by ``1 - done`` (done: (B,), 1 = new episode)."""
    out = {}
    for key, value in hidden.items():
        keep = (1.0 - done.to(value.dtype)).view(-1, *([1] * (value.dim() - 1)))
        out[key] = value * keep
    return out


class Policy(nn.Module):
    """Recurrent Gaussian actor-critic: an encoder (DS-RNN or RNN+Attn) and cleanrl-style heads.

    Heads: critic 2 x [Linear(256 -> 256) + Tanh] -> Linear(256 -> 1); actor the same ->
    Linear(256 -> 2) mean; ``log_std`` (2,) is a state-independent parameter.
    """

    def __init__(self, cfg: NetworkConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder: DSRNNEncoder | RNNAttnEncoder = (
            DSRNNEncoder(cfg) if cfg.kind == "dsrnn" else RNNAttnEncoder(cfg)
        )
        h = cfg.head_hidden_size
        self.critic = nn.Sequential(
            layer_init(nn.Linear(cfg.output_size, h)),
            nn.Tanh(),
            layer_init(nn.Linear(h, h)),
            nn.Tanh(),
            layer_init(nn.Linear(h, 1), std=1.0),
        )
        self.actor_mean = nn.Sequential(
            layer_init(nn.Linear(cfg.output_size, h)),
            nn.Tanh(),
            layer_init(nn.Linear(h, h)),
            nn.Tanh(),
            layer_init(nn.Linear(h, cfg.action_dim), std=0.01),
        )
        self.log_std = nn.Parameter(torch.full((cfg.action_dim,), float(cfg.log_std_init)))

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """The observation keys the network reads (all others are ignored)."""
        return self.encoder.obs_keys

    def initial_hidden(
        self, batch_size: int, num_humans: int, device: torch.device | str | None = None
    ) -> Hidden:
        """Zero recurrent state for ``batch_size`` envs with ``num_humans`` human slots."""
        return self.encoder.initial_hidden(batch_size, num_humans, device)

    def forward(
        self, obs: dict[str, torch.Tensor], hidden: Hidden, done: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, Hidden]:
        """One step.

        Parameters
        ----------
        obs : dict of (B, ...) tensors, see the module docstring.
        hidden : recurrent state from ``initial_hidden`` or the previous step.
        done : (B,) float, 1 = ``obs`` starts a new episode (hidden is zeroed before the step).

        Returns
        -------
        value (B,), action_mean (B, action_dim), log_std (action_dim,), new_hidden.
        """
        features, new_hidden, _ = self.encoder(obs, reset_hidden(hidden, done))
        value = self.critic(features).squeeze(-1)
        return value, self.actor_mean(features), self.log_std, new_hidden

    def forward_sequence(
        self, obs_seq: dict[str, torch.Tensor], hidden0: Hidden, dones: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, Hidden]:
        """Run ``forward`` over a (T, B, ...) sequence from ``hidden0`` (same math, batched over T
        wherever no recurrence is involved; equal to a step loop up to float rounding).

        Returns values (T, B), means (T, B, action_dim), log_std (action_dim,), last hidden.
        """
        features, hidden = self.encoder.forward_sequence(obs_seq, hidden0, dones)
        return self.critic(features).squeeze(-1), self.actor_mean(features), self.log_std, hidden

    def act(
        self,
        obs: dict[str, torch.Tensor],
        hidden: Hidden,
        done: torch.Tensor,
        deterministic: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, Hidden]:
        """Sample (or, if ``deterministic``, take the mean) action for one step.

        Call under ``torch.no_grad()`` during rollouts.

        Returns action (B, action_dim), log_prob (B,) summed over action dims, value (B,),
        new_hidden. Inference that needs only the mean action: :meth:`act_mean`.
        """
        value, mean, log_std, new_hidden = self(obs, hidden, done)
        dist = Normal(mean, log_std.exp().expand_as(mean))
        action = mean if deterministic else dist.sample()
        return action, dist.log_prob(action).sum(-1), value, new_hidden

    def act_mean(
        self, obs: dict[str, torch.Tensor], hidden: Hidden, done: torch.Tensor
    ) -> tuple[torch.Tensor, Hidden]:
        """The mean action (B, action_dim) and new_hidden of one step: ``act(deterministic=True)``'s
        action and hidden state, without the critic and the distribution.

        Deterministic inference (evaluation, the policy node) uses neither the value nor the
        log-probability; at batch size one the critic and the Normal are about a quarter of
        ``act``'s time (paper-size DS-RNN, one thread). Call under ``torch.no_grad()``.
        """
        features, new_hidden, _ = self.encoder(obs, reset_hidden(hidden, done))
        return self.actor_mean(features), new_hidden

    def evaluate_actions(
        self,
        obs_seq: dict[str, torch.Tensor],
        hidden0: Hidden,
        dones: torch.Tensor,
        actions: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Log-probabilities, entropies and values of stored actions for PPO's update.

        Parameters
        ----------
        obs_seq : dict of (T, B, ...) tensors.
        hidden0 : recurrent state before ``obs_seq[0]`` (the rollout's saved initial hidden).
        dones : (T, B) float, ``dones[t]`` = ``obs_seq[t]`` starts a new episode.
        actions : (T, B, action_dim).

        Returns
        -------
        log_probs (T, B), entropy (T, B), values (T, B).
        """
        values, means, log_std, _ = self.forward_sequence(obs_seq, hidden0, dones)
        dist = Normal(means, log_std.exp().expand_as(means))
        return dist.log_prob(actions).sum(-1), dist.entropy().sum(-1), values


def build_network(cfg: NetworkConfig) -> Policy:
    """The actor-critic policy for ``cfg.kind``."""
    return Policy(cfg)


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
