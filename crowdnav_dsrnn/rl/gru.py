"""A GRU cell over a whole sequence, with per-step resets and masked rows, as one autograd
Function with a hand-written backward (:func:`gru_sequence`): what ``forward_sequence`` of the
networks in :mod:`crowdnav_dsrnn.rl.networks` runs in PPO's update. Same math as a loop of
``nn.GRUCell`` calls; faster here than autograd through that loop (``bench/update_speed.py``).
"""

from __future__ import annotations

import torch
import torch.nn as nn
from torch.autograd.function import once_differentiable


def _gru_step(
    x: torch.Tensor, hx: torch.Tensor, w_ih_t: torch.Tensor, w_hrz_t: torch.Tensor, w_hn_t: torch.Tensor,
    bias_i: torch.Tensor, bias_hn: torch.Tensor, out: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One GRU step on ``x`` (c, I) and ``hx`` (c, H), the new state written into ``out``.

    r and z need ``W_i x + b_i + W_h hx + b_h`` only as a sum, so both biases sit in ``bias_i``
    and ``W_hrz hx`` accumulates onto the input gates inside the matmul, which saves a pass over
    the gates; n needs ``hn = W_hn hx + b_hn`` on its own. Returns h (= ``out``), the gates
    [r, z, n] (c, 3H) and hn (c, H), which are what the backward needs.
    """
    size = hx.shape[1]
    gates = torch.addmm(bias_i, x, w_ih_t)  # becomes [r, z, n] in place
    rz = gates[:, : 2 * size].addmm_(hx, w_hrz_t).sigmoid_()
    hn = torch.addmm(bias_hn, hx, w_hn_t)
    n = gates[:, 2 * size:].addcmul_(hn, rz[:, :size]).tanh_()
    h = torch.sub(hx, n, out=out).mul_(rz[:, size:]).add_(n)
    return h, gates, hn


def _gru_step_grads(
    dh: torch.Tensor, hx: torch.Tensor, gates: torch.Tensor, hn: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Gradients of one GRU step (``_gru_step``) at its pre-activations, from ``dh`` = d loss / d h.

    Returns d gi (c, 3H) = [d r_pre, d z_pre, d n_pre] (also d gh for r and z), d hn (c, H) and
    ``dh * z``, the direct part of d loss / d hx.
    """
    size = hx.shape[1]
    r, z, n = gates[:, :size], gates[:, size: 2 * size], gates[:, 2 * size:]
    dgi = torch.empty_like(gates)
    dhz = dh * z
    d1 = dh - dhz  # dh * (1 - z)
    torch.sub(hx, n, out=dgi[:, size: 2 * size]).mul_(z).mul_(d1)  # d z_pre = dh (hx - n) z (1 - z)
    dn = torch.addcmul(d1, d1 * n, n, value=-1.0, out=dgi[:, 2 * size:])  # d n_pre = d1 (1 - n^2)
    dhn = dn * r
    dr = torch.mul(dhn, hn, out=dgi[:, :size])
    dr.addcmul_(dr, r, value=-1.0)  # d r_pre = d n_pre hn r (1 - r)
    return dgi, dhn, dhz


class _GRUSequence(torch.autograd.Function):
    """``T`` steps of a GRU cell with a hand-written backward.

    Why: PPO's update re-runs the GRUs over whole rollouts, and autograd through ``nn.GRUCell``
    called ``T`` times records a dozen nodes per step, chunks and re-concatenates the gate
    gradients, adds each step's weight gradients into the accumulators in separate passes and
    computes padded human slots only to zero them. Here a step computes only its ``rows``, the
    weight and bias gradients accumulate inside the matmuls (``addmm_``), and the gate arithmetic
    of one step runs in place on that step's tensors. Everything is per step on purpose:
    one-step tensors stay in cache, while (T * rows, 3H) buffers (tens of MB) cost more in page
    faults and memory traffic on a CPU than they save in matmul calls.

    The math is ``GRUCell``'s (PyTorch's gate order r, z, n); per step, on the step's rows::

        hx = keep * h_prev[rows]
        r, z = sigmoid(W_irz x + b_irz + W_hrz hx + b_hrz)
        n = tanh(W_in x + b_in + r * (W_hn hx + b_hn));  h = (hx - n) * z + n

    and rows not computed at a step hold zero there. Inputs: x (M, I), the computed rows of all
    steps, step after step; h0 (R, H); the cell's weights and biases; keep (M, 1), 0 = the done
    reset; rows, one entry per step: the row ids (into R) computed at that step, or None for all
    R rows in order. Output: h (M, H), laid out as x.
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx, x: torch.Tensor, h0: torch.Tensor, weight_ih: torch.Tensor, weight_hh: torch.Tensor,
        bias_ih: torch.Tensor, bias_hh: torch.Tensor, keep: torch.Tensor, rows: tuple[torch.Tensor | None, ...],
    ) -> torch.Tensor:
        num_rows, size = h0.shape
        out = x.new_empty(x.shape[0], size)
        transposed = (weight_ih.t(), weight_hh[: 2 * size].t(), weight_hh[2 * size:].t())
        biases = (torch.cat([bias_ih[: 2 * size] + bias_hh[: 2 * size], bias_ih[2 * size:]]), bias_hh[2 * size:])
        saved: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
        h_full, start = h0, 0
        for idx in rows:
            s = slice(start, start + (num_rows if idx is None else idx.numel()))
            start = s.stop
            hx = (h_full if idx is None else h_full.index_select(0, idx)) * keep[s]
            h, gates, hn = _gru_step(x[s], hx, *transposed, *biases, out=out[s])
            h_full = h if idx is None else h0.new_zeros(num_rows, size).index_copy_(0, idx, h)
            saved.append((hx, gates, hn))
        ctx.rows, ctx.num_rows, ctx.steps = rows, num_rows, saved
        ctx.save_for_backward(x, weight_ih, weight_hh, keep)
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out: torch.Tensor) -> tuple[torch.Tensor | None, ...]:  # type: ignore[override]
        x, weight_ih, weight_hh, keep = ctx.saved_tensors
        rows, num_rows, saved = ctx.rows, ctx.num_rows, ctx.steps
        size = weight_hh.shape[1]
        need_x, need_h0 = ctx.needs_input_grad[:2]
        grad_x = torch.empty_like(x) if need_x else None
        grad_w_ih, grad_w_hh = torch.zeros_like(weight_ih), torch.zeros_like(weight_hh)
        grad_b_ih, grad_b_hn = weight_ih.new_zeros(3 * size), weight_hh.new_zeros(size)
        w_hrz, w_hn = weight_hh[: 2 * size], weight_hh[2 * size:]
        carry, end = None, x.shape[0]  # carry: d loss / d h_prev (R, H) from the later steps
        for step in reversed(range(len(rows))):
            idx = rows[step]
            s = slice(end - (num_rows if idx is None else idx.numel()), end)
            end = s.start
            hx, gates, hn = saved[step]
            dh = grad_out[s]
            if carry is not None:
                dh = dh + (carry if idx is None else carry.index_select(0, idx))
            dgi, dhn, dhz = _gru_step_grads(dh, hx, gates, hn)
            drz = dgi[:, : 2 * size]
            grad_w_hh[: 2 * size].addmm_(drz.t(), hx)
            grad_w_hh[2 * size:].addmm_(dhn.t(), hx)
            grad_b_hn.add_(dhn.sum(dim=0))
            grad_w_ih.addmm_(dgi.t(), x[s])
            grad_b_ih.add_(dgi.sum(dim=0))
            if grad_x is not None:
                torch.mm(dgi, weight_ih, out=grad_x[s])
            if step == 0 and not need_h0:
                break
            carry_rows = torch.addmm(dhz, drz, w_hrz).addmm_(dhn, w_hn).mul_(keep[s])
            carry = carry_rows if idx is None else (
                carry_rows.new_zeros(num_rows, size).index_copy_(0, idx, carry_rows))
        # b_ih and b_hh enter r and z only through their sum: the same gradient.
        grad_b_hh = torch.cat([grad_b_ih[: 2 * size], grad_b_hn])
        return grad_x, carry if need_h0 else None, grad_w_ih, grad_w_hh, grad_b_ih, grad_b_hh, None, None


def gru_sequence(
    cell: nn.GRUCell,
    x: torch.Tensor,
    h0: torch.Tensor,
    keep: torch.Tensor,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Hidden states (T, R, H) of ``cell`` run over ``x`` (T, R, I) from ``h0`` (R, H).

    Step t is ``h_t = where(mask_t, cell(x_t, keep_t * h_{t-1}), 0)`` (keep: (T, R) float, 0 =
    done reset; mask: (T, R) bool or None), the same math as a loop of ``cell`` calls, faster
    for PPO's update: a hand-written backward (``_GRUSequence``) and masked rows never computed
    (padded human slots are a quarter of the spatial edgeRNN's rows with 10..20 humans in 20
    slots).
    """
    steps, num_rows = keep.shape
    if mask is None or bool(mask.all()):
        rows: tuple[torch.Tensor | None, ...] = (None,) * steps
        params = (cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh)
        return _GRUSequence.apply(x.reshape(steps * num_rows, -1), h0, *params, keep.reshape(-1, 1),
                                  rows).view(steps, num_rows, -1)
    flat = valid_entries(mask)
    h = gru_sequence_packed(cell, x.reshape(steps * num_rows, -1).index_select(0, flat), h0, keep, mask, flat)
    return h.new_zeros(steps * num_rows, h.shape[1]).index_copy(0, flat, h).view(steps, num_rows, -1)


def valid_entries(mask: torch.Tensor) -> torch.Tensor:
    """The flat indices t * R + r of the True entries of ``mask`` (T, R), step-major: the row
    order of :func:`gru_sequence_packed`'s inputs and outputs."""
    return mask.reshape(-1).nonzero().squeeze(1)


def gru_sequence_packed(
    cell: nn.GRUCell, x: torch.Tensor, h0: torch.Tensor, keep: torch.Tensor, mask: torch.Tensor,
    flat: torch.Tensor | None = None,
) -> torch.Tensor:
    """:func:`gru_sequence` with ``mask`` on packed rows: inputs and outputs only of the valid
    (t, r), in :func:`valid_entries` order, with no (T, R, H) tensor of zeros for the padding.

    x : (M, I) inputs of the M valid entries; h0 : (R, H); keep : (T, R) float; mask : (T, R)
    bool; flat : ``valid_entries(mask)`` if the caller has it already. Returns h (M, H), h[j] the
    state of valid entry j.
    """
    steps, num_rows = mask.shape
    if flat is None:
        flat = valid_entries(mask)
    rows = tuple(flat.remainder(num_rows).split(mask.sum(dim=1).tolist()))
    params = (cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh)
    return _GRUSequence.apply(x, h0, *params, keep.reshape(-1, 1).index_select(0, flat), rows)
