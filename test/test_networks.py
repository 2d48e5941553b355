"""Tests of the DS-RNN and RNN+Attn actor-critic networks (small, CPU, a few seconds)."""

import io

import pytest
import torch

from torch.distributions import Normal

from crowdnav_dsrnn.rl.gru import gru_sequence
from crowdnav_dsrnn.rl.networks import (
    NetworkConfig,
    Policy,
    build_network,
    count_parameters,
    masked_softmax,
    segment_softmax,
)

torch.set_num_threads(1)

KINDS = ["dsrnn", "rnn_attn"]
FAR = 15.0  # padded / never-seen humans sit at a far dummy offset, as in the simulator


def make_obs(batch, num_humans, num_valid=None, generator=None):
    """Random observation; slots >= num_valid[b] are padding (mask 0, far dummy position)."""
    g = generator
    if num_valid is None:
        num_valid = torch.full((batch,), num_humans)
    slot = torch.arange(num_humans).unsqueeze(0)
    mask = (slot < num_valid.unsqueeze(1)).float()
    spatial = torch.randn(batch, num_humans, 2, generator=g) * 3.0
    spatial = torch.where(mask.unsqueeze(-1) > 0, spatial, torch.full_like(spatial, FAR))
    return {
        "robot_node": torch.randn(batch, 7, generator=g),
        "temporal_edges": torch.randn(batch, 2, generator=g),
        "spatial_edges": spatial,
        "spatial_mask": mask,
        "visible": mask.clone(),
        "num_humans": num_valid.view(batch, 1).long(),
        "human_velocities": torch.randn(batch, num_humans, 2, generator=g),
        "human_radii": torch.full((batch, num_humans), 0.3),
    }


def make_seq(steps, batch, num_humans, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = [make_obs(batch, num_humans, generator=g) for _ in range(steps)]
    return {k: torch.stack([o[k] for o in obs]) for k in obs[0]}


def net(kind, seed=0, **kwargs):
    torch.manual_seed(seed)
    return build_network(NetworkConfig(kind=kind, **kwargs))


def zeros(batch):
    return torch.zeros(batch)


@pytest.mark.parametrize("kind", KINDS)
def test_output_shapes(kind):
    batch, num_humans = 4, 5
    policy = net(kind)
    obs = make_obs(batch, num_humans)
    hidden = policy.initial_hidden(batch, num_humans, "cpu")
    value, mean, log_std, new_hidden = policy(obs, hidden, zeros(batch))
    assert value.shape == (batch,)
    assert mean.shape == (batch, 2)
    assert log_std.shape == (2,)
    assert new_hidden.keys() == hidden.keys()
    for key in hidden:
        assert new_hidden[key].shape == hidden[key].shape
    if kind == "dsrnn":
        assert hidden["spatial"].shape == (batch, num_humans, 256)
        assert hidden["temporal"].shape == (batch, 256)
    assert hidden["node"].shape == (batch, 128)
    action, log_prob, value2, _ = policy.act(obs, hidden, zeros(batch))
    assert action.shape == (batch, 2) and log_prob.shape == (batch,)
    torch.testing.assert_close(value2, value)


def test_dsrnn_parameter_count():
    policy = net("dsrnn")
    n = count_parameters(policy)
    print(f"\nDS-RNN parameters (paper sizes): {n:,} (reference ~974k)")
    print(f"RNN+Attn parameters: {count_parameters(net('rnn_attn')):,}")
    assert abs(n - 974_000) / 974_000 < 0.05
    # Layer-by-layer count of the architecture in REFERENCE.md.
    lin = lambda i, o: i * o + o  # noqa: E731
    gru = lambda i, h: 3 * (i * h + h * h + 2 * h)  # noqa: E731
    expected = (
        lin(7, 3) + lin(3, 64)  # robot node
        + 2 * (lin(2, 64) + gru(64, 256))  # spatial and temporal edgeRNN
        + 2 * lin(256, 64)  # Q, K
        + lin(512, 64) + gru(128, 128) + lin(128, 256)  # nodeRNN
        + 2 * (2 * lin(256, 256)) + lin(256, 1) + lin(256, 2) + 2  # heads, log_std
    )
    assert n == expected


@pytest.mark.parametrize("kind", KINDS)
def test_reads_only_needed_keys(kind):
    batch, num_humans = 2, 3
    policy = net(kind)
    obs = make_obs(batch, num_humans)
    needed = {"robot_node", "temporal_edges", "spatial_edges", "spatial_mask"}
    # DS-RNN also reads slot_reset (optional: without it nothing is forgotten).
    assert set(policy.obs_keys) == needed | ({"slot_reset"} if kind == "dsrnn" else set())
    small = {k: obs[k] for k in needed}
    hidden = policy.initial_hidden(batch, num_humans)
    out_full = policy(obs, hidden, zeros(batch))
    out_small = policy(small, hidden, zeros(batch))
    torch.testing.assert_close(out_full[0], out_small[0], rtol=0, atol=0)
    paper = net(kind, human_mask=False)
    assert "spatial_mask" not in paper.obs_keys


def test_slot_reset_forgets_one_slot_in_a_step_and_in_a_sequence():
    """slot_reset zeroes that slot's spatial state before the step, nothing else: one step equals
    the step with the slot's state zeroed by hand, all-zero slot_reset changes nothing (bit for
    bit), and forward_sequence (PPO's update, packed and dense) equals the steps one by one."""
    batch, num_humans, steps = 2, 4, 5
    policy = net("dsrnn")
    g = torch.Generator().manual_seed(3)
    seq = [make_obs(batch, num_humans, torch.tensor([4, 3]), g) for _ in range(steps)]
    resets = torch.zeros(steps, batch, num_humans)
    resets[2, 0, 1] = 1.0  # env 0's slot 1 holds a new track at step 2
    resets[3, 1, 0] = 1.0
    hidden = policy.initial_hidden(batch, num_humans)
    dones = torch.zeros(steps, batch)
    stepped = []
    for t in range(steps):
        manual = {k: v.clone() for k, v in hidden.items()}
        manual["spatial"] = manual["spatial"] * (1.0 - resets[t]).unsqueeze(-1)
        a = policy({**seq[t], "slot_reset": resets[t]}, hidden, dones[t])
        b = policy(seq[t], manual, dones[t])
        torch.testing.assert_close(a[1], b[1], rtol=0, atol=0)
        none = policy({**seq[t], "slot_reset": torch.zeros(batch, num_humans)}, manual, dones[t])
        torch.testing.assert_close(none[1], b[1], rtol=0, atol=0)
        stepped.append(a[1])
        hidden = a[3]
    obs_seq = {k: torch.stack([o[k] for o in seq]) for k in seq[0]}
    obs_seq["slot_reset"] = resets
    for packed in (True, False):
        features, _ = policy.encoder.forward_sequence(obs_seq, policy.initial_hidden(batch, num_humans), dones,
                                                      packed=packed)
        means = policy.actor_mean(features)
        torch.testing.assert_close(means, torch.stack(stepped), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("kind", KINDS)
def test_padded_humans_do_not_change_outputs(kind):
    """Extra slots with garbage positions and mask 0, interleaved with real ones, change nothing."""
    batch, num_humans, extra, steps = 3, 4, 3, 4
    policy = net(kind)
    g = torch.Generator().manual_seed(1)
    total = num_humans + extra
    # Real humans land at random slot positions of the padded observation.
    slots = torch.stack([torch.randperm(total, generator=g)[:num_humans].sort().values
                         for _ in range(batch)])
    h_small = policy.initial_hidden(batch, num_humans)
    h_big = policy.initial_hidden(batch, total)
    for _ in range(steps):
        small = make_obs(batch, num_humans, generator=g)
        big = dict(small)
        spatial = torch.randn(batch, total, 2, generator=g) * 100.0
        mask = torch.zeros(batch, total)
        rows = torch.arange(batch).unsqueeze(1)
        spatial[rows, slots] = small["spatial_edges"]
        mask[rows, slots] = 1.0
        big["spatial_edges"], big["spatial_mask"] = spatial, mask
        v_s, m_s, _, h_small = policy(small, h_small, zeros(batch))
        v_b, m_b, _, h_big = policy(big, h_big, zeros(batch))
        torch.testing.assert_close(v_b, v_s, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(m_b, m_s, rtol=1e-5, atol=1e-6)
        if kind == "dsrnn":
            torch.testing.assert_close(h_big["spatial"][rows, slots], h_small["spatial"],
                                       rtol=1e-5, atol=1e-6)
            assert (h_big["spatial"][mask == 0] == 0).all()
        torch.testing.assert_close(h_big["node"], h_small["node"], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("human_mask", [True, False])
def test_permutation_equivariance(kind, human_mask):
    batch, num_humans = 3, 5
    policy = net(kind, human_mask=human_mask)
    num_valid = torch.tensor([5, 3, 1])
    g = torch.Generator().manual_seed(2)
    obs = make_obs(batch, num_humans, num_valid, generator=g)
    hidden = policy.initial_hidden(batch, num_humans)
    _, _, _, hidden = policy(obs, hidden, zeros(batch))  # non-trivial hidden state
    obs = make_obs(batch, num_humans, num_valid, generator=g)
    perm = torch.randperm(num_humans, generator=g)
    obs_p = dict(obs)
    obs_p["spatial_edges"] = obs["spatial_edges"][:, perm]
    obs_p["spatial_mask"] = obs["spatial_mask"][:, perm]
    hidden_p = dict(hidden)
    if kind == "dsrnn":
        hidden_p["spatial"] = hidden["spatial"][:, perm]
    v, m, _, h = policy(obs, hidden, zeros(batch))
    v_p, m_p, _, h_p = policy(obs_p, hidden_p, zeros(batch))
    torch.testing.assert_close(v_p, v, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(m_p, m, rtol=1e-5, atol=1e-6)
    if kind == "dsrnn":
        torch.testing.assert_close(h_p["spatial"], h["spatial"][:, perm], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_done_resets_hidden(kind):
    batch, num_humans = 4, 3
    policy = net(kind)
    seq = make_seq(3, batch, num_humans)
    step = lambda t: {k: v[t] for k, v in seq.items()}  # noqa: E731
    fresh = policy.initial_hidden(batch, num_humans)
    _, _, _, hidden = policy(step(0), fresh, zeros(batch))
    _, _, _, hidden = policy(step(1), hidden, zeros(batch))
    done = torch.tensor([1.0, 0.0, 1.0, 0.0])
    v, m, _, h = policy(step(2), hidden, done)
    v0, m0, _, h0 = policy(step(2), fresh, zeros(batch))
    reset = done.bool()
    torch.testing.assert_close(v[reset], v0[reset], rtol=0, atol=0)
    torch.testing.assert_close(m[reset], m0[reset], rtol=0, atol=0)
    for key in h:
        torch.testing.assert_close(h[key][reset], h0[key][reset], rtol=0, atol=0)
    assert not torch.allclose(v[~reset], v0[~reset])


@pytest.mark.parametrize("kind", KINDS)
def test_act_mean_is_the_deterministic_act(kind):
    """The evaluation / policy node fast path gives act(deterministic=True)'s action and hidden
    state, step after step and across episode resets, with padded humans."""
    batch, num_humans = 3, 4
    policy = net(kind)
    g = torch.Generator().manual_seed(0)
    dones = [torch.ones(batch), zeros(batch), torch.tensor([0.0, 1.0, 0.0]), zeros(batch)]
    full = fast = policy.initial_hidden(batch, num_humans)
    with torch.no_grad():
        for done in dones:
            obs = make_obs(batch, num_humans, num_valid=torch.tensor([4, 2, 0]), generator=g)
            action, _, _, full = policy.act(obs, full, done, deterministic=True)
            mean, fast = policy.act_mean(obs, fast, done)
            torch.testing.assert_close(mean, action, rtol=0, atol=1e-6)
            assert fast.keys() == full.keys()
            for key in full:
                torch.testing.assert_close(fast[key], full[key], rtol=0, atol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_all_masked_is_finite(kind):
    batch, num_humans = 3, 4
    policy = net(kind)
    obs = make_obs(batch, num_humans, num_valid=torch.tensor([0, 2, 0]))
    hidden = policy.initial_hidden(batch, num_humans)
    for _ in range(2):
        v, m, log_std, hidden = policy(obs, hidden, zeros(batch))
        assert torch.isfinite(v).all() and torch.isfinite(m).all()
        assert all(torch.isfinite(x).all() for x in hidden.values())
    seq = {k: x.unsqueeze(0).repeat(2, *([1] * x.dim())) for k, x in obs.items()}
    log_probs, _, values = policy.evaluate_actions(
        seq, policy.initial_hidden(batch, num_humans), torch.zeros(2, batch),
        torch.randn(2, batch, 2))
    (log_probs.sum() + values.sum()).backward()
    assert all(torch.isfinite(p.grad).all() for p in policy.parameters() if p.grad is not None)


def test_masked_softmax():
    scores = torch.tensor([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]], requires_grad=True)
    mask = torch.tensor([[True, False, True], [False, False, False]])
    alpha = masked_softmax(scores, mask)
    assert alpha[0, 1] == 0 and torch.isclose(alpha[0].sum(), torch.tensor(1.0))
    assert (alpha[1] == 0).all()
    (alpha * torch.arange(3.0)).sum().backward()
    assert torch.isfinite(scores.grad).all()


@pytest.mark.parametrize("kind", KINDS)
def test_state_dict_roundtrip(kind):
    batch, num_humans = 2, 3
    policy = net(kind, seed=0)
    buffer = io.BytesIO()
    torch.save(policy.state_dict(), buffer)
    buffer.seek(0)
    other = net(kind, seed=1)
    other.load_state_dict(torch.load(buffer))
    seq = make_seq(3, batch, num_humans)
    h = policy.initial_hidden(batch, num_humans)
    a = policy.forward_sequence(seq, h, torch.zeros(3, batch))
    b = other.forward_sequence(seq, h, torch.zeros(3, batch))
    for x, y in zip(a[:3], b[:3]):
        torch.testing.assert_close(x, y, rtol=0, atol=0)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("human_velocity", [False, True])
def test_forward_sequence_matches_single_steps(kind, human_velocity):
    steps, batch, num_humans = 5, 3, 4
    policy = net(kind, human_velocity=human_velocity)
    seq = make_seq(steps, batch, num_humans)
    dones = torch.zeros(steps, batch)
    dones[2, 1] = 1.0
    dones[3, 0] = 1.0
    hidden0 = policy.initial_hidden(batch, num_humans)
    _, _, _, hidden0 = policy({k: v[0] for k, v in seq.items()}, hidden0, zeros(batch))
    values, means, log_std, last = policy.forward_sequence(seq, hidden0, dones)
    assert values.shape == (steps, batch) and means.shape == (steps, batch, 2)
    hidden = hidden0
    for t in range(steps):
        v, m, _, hidden = policy({k: x[t] for k, x in seq.items()}, hidden, dones[t])
        # Batched layers may round differently from per-step ones (BLAS blocking): float32 noise only.
        torch.testing.assert_close(values[t], v, rtol=0, atol=1e-5)
        torch.testing.assert_close(means[t], m, rtol=0, atol=1e-5)
    for key in last:
        torch.testing.assert_close(last[key], hidden[key], rtol=0, atol=1e-5)


def reference_gru_sequence(cell, x, h0, keep, mask):
    """The plain loop ``gru_sequence`` must equal: one ``GRUCell`` call per step, then masking."""
    h, out = h0, []
    for t in range(x.shape[0]):
        h = cell(x[t], h * keep[t].unsqueeze(-1))
        if mask is not None:
            h = torch.where(mask[t].unsqueeze(-1), h, torch.zeros_like(h))
        out.append(h)
    return torch.stack(out)


def gru_case(steps=6, rows=5, in_size=3, size=4, seed=0):
    """A double-precision GRU, inputs, done resets and a mask with an all-masked and an all-valid
    step, so every path of ``gru_sequence`` runs."""
    torch.manual_seed(seed)
    cell = torch.nn.GRUCell(in_size, size).double()
    x = torch.randn(steps, rows, in_size, dtype=torch.double, requires_grad=True)
    h0 = torch.randn(rows, size, dtype=torch.double, requires_grad=True)
    keep = (torch.rand(steps, rows) > 0.25).double()
    mask = torch.rand(steps, rows) > 0.3
    mask[1], mask[2] = False, True
    return cell, x, h0, keep, mask


@pytest.mark.parametrize("masked", [True, False])
def test_gru_sequence_matches_grucell_loop(masked):
    """Outputs and every gradient (input, initial state, weights) of the hand-written backward
    equal autograd through a step-by-step GRUCell loop."""
    cell, x, h0, keep, mask = gru_case()
    mask = mask if masked else None
    weights = torch.randn(x.shape[0], x.shape[1], cell.hidden_size, dtype=torch.double)
    results = []
    for fn in (gru_sequence, reference_gru_sequence):
        h = fn(cell, x, h0, keep, mask)
        grads = torch.autograd.grad((h * weights).sum(), (x, h0, *cell.parameters()))
        results.append((h, grads))
    (h, grads), (h_ref, grads_ref) = results
    torch.testing.assert_close(h, h_ref, rtol=1e-12, atol=1e-12)
    if masked:
        assert (h[~mask] == 0).all()
    for g, g_ref in zip(grads, grads_ref):
        torch.testing.assert_close(g, g_ref, rtol=1e-10, atol=1e-12)


def test_gru_sequence_gradcheck():
    cell, x, h0, keep, mask = gru_case(steps=4, rows=3, in_size=2, size=3)
    for m in (mask, None):
        assert torch.autograd.gradcheck(
            lambda x, h0, *params: gru_sequence(cell, x, h0, keep, m), (x, h0, *cell.parameters()))


def make_masked_seq(steps, batch, num_humans, seed=0):
    """A (T, B, ...) observation sequence whose humans appear over time (mask 0 -> 1 at a random
    step per slot, some slots never), as the FoV env's "seen at least once" mask, in double."""
    g = torch.Generator().manual_seed(seed)
    appear = torch.randint(0, steps + 2, (batch, num_humans), generator=g)
    mask = (torch.arange(steps).view(steps, 1, 1) >= appear).double()
    spatial = torch.randn(steps, batch, num_humans, 2, generator=g, dtype=torch.double) * 3.0
    spatial = torch.where(mask.unsqueeze(-1) > 0, spatial, torch.full_like(spatial, FAR))
    return {
        "robot_node": torch.randn(steps, batch, 7, generator=g, dtype=torch.double),
        "temporal_edges": torch.randn(steps, batch, 2, generator=g, dtype=torch.double),
        "spatial_edges": spatial,
        "spatial_mask": mask,
        "human_velocities": torch.randn(steps, batch, num_humans, 2, generator=g, dtype=torch.double),
    }


def assert_update_path_equals_steps(policy, seq, hidden0, dones, actions, w_lp, w_v):
    """``evaluate_actions`` / ``forward_sequence`` (PPO's update path) give the rollout's
    log-probabilities, values, last hidden state and the gradients of sum(w_lp * lp + w_v * v):
    ``forward`` step by step (double precision, so only rounding may differ)."""
    def loss_and_grads(log_probs, values):
        loss = (log_probs * w_lp).sum() + (values * w_v).sum()
        return torch.autograd.grad(loss, list(policy.parameters()), allow_unused=True)

    _, _, _, last = policy.forward_sequence(seq, hidden0, dones)
    log_probs, _, values = policy.evaluate_actions(seq, hidden0, dones, actions)
    grads = loss_and_grads(log_probs, values)
    hidden, ref_lp, ref_v = hidden0, [], []
    for t in range(dones.shape[0]):
        value, mean, log_std, hidden = policy({k: v[t] for k, v in seq.items()}, hidden, dones[t])
        ref_lp.append(Normal(mean, log_std.exp().expand_as(mean)).log_prob(actions[t]).sum(-1))
        ref_v.append(value)
    ref_lp, ref_v = torch.stack(ref_lp), torch.stack(ref_v)
    torch.testing.assert_close(log_probs, ref_lp, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(values, ref_v, rtol=1e-10, atol=1e-10)
    for key in last:
        torch.testing.assert_close(last[key], hidden[key], rtol=1e-10, atol=1e-10)
    for (name, _), g_new, g_ref in zip(policy.named_parameters(), grads, loss_and_grads(ref_lp, ref_v)):
        assert (g_new is None) == (g_ref is None), name
        if g_ref is not None:
            torch.testing.assert_close(g_new, g_ref, rtol=1e-8, atol=1e-10, msg=lambda m: f"{name}: {m}")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("human_mask", [True, False])
def test_evaluate_actions_equals_single_steps_with_gradients(kind, human_mask):
    """PPO's batched update path (``evaluate_actions``) gives the log-probabilities, values and
    parameter gradients of the rollout's path: ``forward`` step by step, with done resets and
    humans appearing mid-sequence (double precision, so only rounding may differ)."""
    steps, batch, num_humans = 7, 3, 4
    policy = net(kind, human_mask=human_mask).double()
    seq = make_masked_seq(steps, batch, num_humans)
    dones = torch.zeros(steps, batch, dtype=torch.double)
    dones[3, 0] = dones[5, 2] = 1.0
    actions = torch.randn(steps, batch, 2, dtype=torch.double)
    g = torch.Generator().manual_seed(3)
    hidden0 = {k: torch.randn(v.shape, generator=g, dtype=torch.double)
               for k, v in policy.initial_hidden(batch, num_humans).items()}
    if kind == "dsrnn" and human_mask:
        hidden0["spatial"] = hidden0["spatial"] * seq["spatial_mask"][0].unsqueeze(-1)
    w_lp, w_v = torch.randn(steps, batch, generator=g), torch.randn(steps, batch, generator=g)
    assert_update_path_equals_steps(policy, seq, hidden0, dones, actions, w_lp, w_v)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("human_velocity", [False, True])
def test_people_leaving_and_slots_reused_equal_single_steps(kind, human_velocity):
    """Recorded crowds: a slot empties and is refilled by someone else, one env is empty for a
    step, another has one person. PPO's update path (packed valid slots for DS-RNN) gives the
    rollout's values, log-probabilities, last hidden state and gradients (double precision)."""
    steps, batch, num_humans = 6, 4, 5
    policy = net(kind, human_velocity=human_velocity).double()
    seq = make_masked_seq(steps, batch, num_humans, seed=4)
    g = torch.Generator().manual_seed(5)
    mask = (torch.rand(steps, batch, num_humans, generator=g) > 0.4).double()
    mask[2, 1] = 0.0  # nobody in env 1 at step 2
    mask[:, 3] = 0.0
    mask[:, 3, 2] = 1.0  # env 3: one person throughout
    seq["spatial_mask"] = mask
    seq["spatial_edges"] = torch.where(mask.unsqueeze(-1) > 0, seq["spatial_edges"].clamp(-9, 9),
                                       torch.full_like(seq["spatial_edges"], FAR))
    dones = torch.zeros(steps, batch, dtype=torch.double)
    dones[4, 0] = 1.0
    actions = torch.randn(steps, batch, 2, generator=g, dtype=torch.double)
    hidden0 = {k: torch.randn(v.shape, generator=g, dtype=torch.double)
               for k, v in policy.initial_hidden(batch, num_humans).items()}
    w = torch.randn(steps, batch, generator=g, dtype=torch.double)
    assert_update_path_equals_steps(policy, seq, hidden0, dones, actions, w, w)


@pytest.mark.parametrize("kind", KINDS)
def test_velocity_option_reads_the_velocities(kind):
    """human_velocity: the network reads ``human_velocities`` (the outputs change with them); the
    paper's network ignores them."""
    batch, num_humans = 2, 3
    obs = make_obs(batch, num_humans, generator=torch.Generator().manual_seed(2))
    moved = dict(obs, human_velocities=obs["human_velocities"] + 1.0)
    for velocity in (False, True):
        policy = net(kind, human_velocity=velocity)
        h = policy.initial_hidden(batch, num_humans)
        a, b = policy(obs, h, zeros(batch))[1], policy(moved, h, zeros(batch))[1]
        assert torch.equal(a, b) != velocity


def test_segment_softmax_is_masked_softmax_on_valid_entries():
    scores = torch.tensor([[1.0, -2.0, 3.0], [0.5, 0.5, 0.5], [4.0, 1.0, 2.0]])
    mask = torch.tensor([[True, False, True], [False, False, False], [True, True, True]])
    dense = masked_softmax(scores, mask)
    flat = mask.reshape(-1).nonzero().squeeze(1)
    packed = segment_softmax(scores.reshape(-1)[flat], flat // 3, 3)
    torch.testing.assert_close(packed, dense.reshape(-1)[flat])
    # Large logits stay finite (the per-group maximum is subtracted).
    assert torch.isfinite(segment_softmax(torch.tensor([1e4, 1e4 - 1.0]), torch.tensor([0, 0]), 1)).all()


@pytest.mark.parametrize("kind", KINDS)
def test_evaluate_actions_gradients(kind):
    steps, batch, num_humans = 4, 3, 4
    policy = net(kind)
    seq = make_seq(steps, batch, num_humans)
    hidden0 = policy.initial_hidden(batch, num_humans)
    actions = torch.randn(steps, batch, 2)
    log_probs, entropy, values = policy.evaluate_actions(seq, hidden0, torch.zeros(steps, batch),
                                                         actions)
    assert log_probs.shape == entropy.shape == values.shape == (steps, batch)
    # With log_std = 0 the per-sample entropy of a 2-D unit Gaussian is log(2 pi e).
    torch.testing.assert_close(entropy, torch.full_like(entropy, float(torch.log(
        torch.tensor(2 * torch.pi * torch.e)))))
    (log_probs.mean() + values.mean()).backward()
    missing = [name for name, p in policy.named_parameters() if p.grad is None]
    assert not missing, missing
    # log_prob agrees with act() for the same action and state.
    first = {k: v[0] for k, v in seq.items()}
    action, log_prob0, _, _ = policy.act(first, hidden0, zeros(batch))
    lp, _, _ = policy.evaluate_actions({k: v[:1] for k, v in seq.items()}, hidden0,
                                       torch.zeros(1, batch), action.unsqueeze(0))
    torch.testing.assert_close(lp[0], log_prob0)


@pytest.mark.parametrize("kind", KINDS)
def test_paper_mode_scales_by_all_slots(kind):
    """human_mask=False: padded slots are attended like humans; DS-RNN scales scores by N."""
    batch, num_humans = 2, 4
    policy = net(kind, human_mask=False)
    obs = make_obs(batch, num_humans, num_valid=torch.tensor([2, 0]))
    obs_no_mask = {k: v for k, v in obs.items() if k != "spatial_mask"}
    hidden = policy.initial_hidden(batch, num_humans)
    v, m, _, h = policy(obs_no_mask, hidden, zeros(batch))
    assert torch.isfinite(v).all() and torch.isfinite(m).all()
    _, _, alpha = policy.encoder(obs_no_mask, hidden)
    assert (alpha > 0).all()  # every slot, padding included, gets attention
    torch.testing.assert_close(alpha.sum(-1), torch.ones(batch))
    if kind == "dsrnn":
        enc = policy.encoder
        h_s, h_t = h["spatial"], h["temporal"]
        scores = torch.einsum("bnd,bd->bn", enc.query(h_s), enc.key(h_t))
        expected = torch.softmax(scores * num_humans / 8.0, dim=-1)
        torch.testing.assert_close(alpha, expected)
        # The masked mode instead scales by the number of valid humans (clamped to >= 1).
        masked = net(kind, human_mask=True)
        masked.load_state_dict(policy.state_dict())
        _, _, alpha_m = masked.encoder(obs, hidden)
        expected_m = masked_softmax(scores * 2 / 8.0, obs["spatial_mask"] > 0.5)
        torch.testing.assert_close(alpha_m[0], expected_m[0])
        assert (alpha_m[1] == 0).all()


def test_unknown_kind():
    with pytest.raises(ValueError):
        NetworkConfig(kind="lstm")


def test_policy_type():
    assert isinstance(build_network(NetworkConfig()), Policy)
