"""PPO update network pass: forward + backward of one minibatch, sequence path vs step loop.

One PPO minibatch of 32 whole envs x 30 steps (our training setting: 64 envs, 2 minibatches),
collected from the real simulator with an untrained paper-size network (``--kind dsrnn``, or
``rnn_attn``), after a few warm-up rollouts so that the stored initial hidden state is not zero
and episodes end inside the 30 steps (done resets). Per experiment, two ways of computing the
same scalar loss (PPO's surrogate + value loss + entropy, from GAE advantages of the rollout) and
its parameter gradients (``loss.backward()``):

- baseline: a Python loop of T single-step :meth:`Policy.forward` calls, the rollout's math,
  autograd through ``nn.GRUCell``;
- dense (DS-RNN only): ``forward_sequence(packed=False)``, the sequence path before packing:
  the GRUs loop over time in ``gru_sequence`` with a hand-written backward that skips padded
  human slots, every other per-human layer runs on dense (T, B, N, ...) tensors;
- new: :meth:`Policy.evaluate_actions`, which is what ``ppo_update`` runs (DS-RNN: the
  per-human layers on the valid slots only, ``_forward_sequence_packed``).

In fov360 all 5 slots hold a human (dense and new are one computation); in group10_20 an
episode has 10..20 humans in 20 slots, so about a quarter of the slots are padding. An entry that
is a training YAML with ``replay_scenes`` (``config/train/real_mix_fast.yaml``) measures its mixed
batch of simulated and recorded crowds, scaled to 32 envs in the config's proportions: every env's
slots are padded to the largest scene's (52 for univ), about a quarter of them valid.

First both paths are checked to give the same loss and gradients in float32, relative error
<= 1e-5 (gradients: max over parameters of ||g_new - g_base|| / ||g_base||; a parameter whose
gradient is zero up to rounding, such as the attention query's bias, is measured against the
norm of all gradients); the script exits 1 otherwise, so the timings are of one computation.
Then ``--rounds`` rounds, each timing every path once per experiment, alternating which
goes first, so that load changes hit both alike; reported are medians of wall time
(``time.perf_counter``) and CPU time of the process (``time.process_time``; with one torch
thread on a shared machine, CPU time is the less noisy figure; the load average is recorded). ``ratio`` = baseline / new
(> 1: the new path is faster), ``dense_ratio`` = dense / new. Writes
``bench/results/update_speed.json``::

    {"fov360": {"baseline_ms": ..., "dense_ms": ..., "new_ms": ..., "ratio": ...,
                "dense_ratio": ..., "baseline_cpu_ms": ..., "dense_cpu_ms": ..., "new_cpu_ms": ...,
                "cpu_ratio": ..., "dense_cpu_ratio": ..., "check": {...}, "minibatch": {...}}, ...,
     "settings": {...}}

Usage: ``python bench/update_speed.py [--experiments fov360,group10_20,config/train/real_mix_fast.yaml]
[--rounds 7] [--threads 1] [--kind dsrnn] [--out FILE]``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import torch  # noqa: E402
from torch.distributions import Normal  # noqa: E402

from crowdnav_dsrnn.rl.networks import (  # noqa: E402
    NetworkConfig, Policy, build_network, count_parameters, reset_hidden,
)
from crowdnav_dsrnn.rl.ppo import (  # noqa: E402
    RolloutBuffer, Timer, TrainConfig, collect_rollout, compute_gae, load_train_config, make_env, obs_to_torch,
    sim_config_of,
)
from crowdnav_dsrnn.strict_json import write_json  # noqa: E402

NUM_ENVS, NUM_STEPS = 32, 30
WARMUP_ROLLOUTS = 2
"""Rollouts before the measured one: episodes get out of step, the initial hidden is not zero."""
MAX_ROLLOUTS = 20
"""Give up looking for a rollout with episode ends after this many."""
TOLERANCE = 1e-5
GRAD_FLOOR = 1e-6
"""A parameter whose gradient norm is below GRAD_FLOOR x that of all gradients (zero up to
rounding) has its difference measured against the norm of all gradients instead of its own."""


def collect_minibatch(experiment: str, kind: str, seed: int = 0) -> tuple[Policy, dict]:
    """An untrained paper-size policy and one rollout of NUM_ENVS x NUM_STEPS from the simulator
    (the first after the warm-up with at least one episode end), with its PPO targets."""
    torch.manual_seed(seed)
    if experiment.endswith((".yaml", ".yml")):  # a training config, e.g. a mix with recorded crowds
        cfg = load_train_config(experiment)
        share = cfg.replay_num_envs / cfg.num_envs
        per_scene = max(1, round(share * NUM_ENVS / max(1, len(cfg.replay_scenes))))
        cfg = dataclasses.replace(cfg, network=NetworkConfig(kind=kind), num_envs=NUM_ENVS, num_steps=NUM_STEPS,
                                  replay_num_envs=per_scene * len(cfg.replay_scenes) if cfg.replay_scenes else 0)
    else:
        cfg = TrainConfig(experiment=experiment, network=NetworkConfig(kind=kind), num_envs=NUM_ENVS,
                          num_steps=NUM_STEPS)
    policy = build_network(cfg.network)
    vec = make_env(cfg, sim_config_of(cfg))
    obs = vec.observation if hasattr(vec, "parts") else vec.sim.observation
    buf = RolloutBuffer.allocate(policy, obs, NUM_STEPS, torch.device("cpu"))
    done, hidden = torch.ones(NUM_ENVS), policy.initial_hidden(NUM_ENVS, obs["spatial_edges"].shape[1])
    for k in range(MAX_ROLLOUTS):
        obs, done, hidden, _ = collect_rollout(policy, vec, buf, obs, done, hidden, cfg.gamma, Timer())
        if k >= WARMUP_ROLLOUTS and bool(buf.dones[1:].any()):
            break
    with torch.no_grad():
        next_value = policy(obs_to_torch(obs, policy.obs_keys, torch.device("cpu")), hidden, done)[0]
    advantages, returns = compute_gae(buf.rewards, buf.values, buf.dones, next_value, done, cfg.gamma,
                                      cfg.gae_lambda)
    mask = buf.obs.get("spatial_mask")
    batch = {
        "obs": buf.obs, "hidden0": buf.hidden0, "dones": buf.dones, "actions": buf.actions,
        "logprobs": buf.logprobs, "values_old": buf.values, "returns": returns,
        "advantages": (advantages - advantages.mean()) / (advantages.std() + 1e-8),
        "info": {
            "envs": NUM_ENVS, "steps": NUM_STEPS, "human_slots": int(buf.obs["spatial_edges"].shape[2]),
            "episode_starts_inside": int(buf.dones[1:].sum()),
            "valid_slot_fraction": None if mask is None else round(float((mask > 0.5).float().mean()), 3),
            "rollouts_collected": k + 1,
        },
    }
    return policy, batch


def loss_of(log_probs: torch.Tensor, entropy: torch.Tensor, values: torch.Tensor, batch: dict) -> torch.Tensor:
    """PPO's loss on the minibatch as ``ppo_update`` builds it (clip 0.2, value coefficient 0.5),
    with an entropy coefficient of 0.01 so that the entropy term has a gradient too."""
    ratio = (log_probs - batch["logprobs"]).exp()
    adv = batch["advantages"]
    pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(0.8, 1.2)).mean()
    old, ret = batch["values_old"], batch["returns"]
    v_clipped = old + (values - old).clamp(-0.2, 0.2)
    v_loss = 0.5 * torch.max((values - ret) ** 2, (v_clipped - ret) ** 2).mean()
    return pg_loss - 0.01 * entropy.mean() + 0.5 * v_loss


def new_path(policy: Policy, batch: dict) -> torch.Tensor:
    """The update's way: evaluate_actions over the whole (T, B) sequence."""
    log_probs, entropy, values = policy.evaluate_actions(batch["obs"], batch["hidden0"], batch["dones"],
                                                         batch["actions"])
    return loss_of(log_probs, entropy, values, batch)


def baseline_path(policy: Policy, batch: dict) -> torch.Tensor:
    """The rollout's way: T single-step forward calls (autograd through nn.GRUCell)."""
    hidden, log_probs, entropies, values = batch["hidden0"], [], [], []
    for t in range(batch["dones"].shape[0]):
        obs_t = {k: v[t] for k, v in batch["obs"].items()}
        value, mean, log_std, hidden = policy(obs_t, hidden, batch["dones"][t])
        dist = Normal(mean, log_std.exp().expand_as(mean))
        log_probs.append(dist.log_prob(batch["actions"][t]).sum(-1))
        entropies.append(dist.entropy().sum(-1))
        values.append(value)
    return loss_of(torch.stack(log_probs), torch.stack(entropies), torch.stack(values), batch)


def dense_path(policy: Policy, batch: dict) -> torch.Tensor:
    """The sequence path with dense (T, B, N) per-human tensors (DS-RNN's ``packed=False``)."""
    features, _ = policy.encoder.forward_sequence(batch["obs"], batch["hidden0"], batch["dones"], packed=False)
    values, means = policy.critic(features).squeeze(-1), policy.actor_mean(features)
    dist = Normal(means, policy.log_std.exp().expand_as(means))
    return loss_of(dist.log_prob(batch["actions"]).sum(-1), dist.entropy().sum(-1), values, batch)


@torch.no_grad()
def rollout_steps(policy: Policy, batch: dict, packed: bool) -> torch.Tensor:
    """The rollout's network work on the minibatch: T single steps of the encoder (DS-RNN's
    ``forward(packed=)``) and the heads, no gradients. Returns the last step's values."""
    hidden = batch["hidden0"]
    for t in range(batch["dones"].shape[0]):
        obs_t = {k: v[t] for k, v in batch["obs"].items()}
        features, hidden, _ = policy.encoder(obs_t, reset_hidden(hidden, batch["dones"][t]), packed=packed)
        values, _ = policy.critic(features).squeeze(-1), policy.actor_mean(features)
    return values


def forward_backward(policy: Policy, batch: dict, path) -> tuple[float, list[torch.Tensor]]:
    """Loss and parameter gradients of ``path``, as ``ppo_update`` gets them (zero_grad, backward)."""
    policy.zero_grad(set_to_none=True)
    loss = path(policy, batch)
    loss.backward()
    return float(loss.detach()), [p.grad for p in policy.parameters()]


def check(policy: Policy, batch: dict, path=new_path) -> dict:
    """Relative differences of loss and gradients between ``path`` and the baseline."""
    loss_b, grads_b = forward_backward(policy, batch, baseline_path)
    grads_b = [g.clone() for g in grads_b]
    loss_n, grads_n = forward_backward(policy, batch, path)
    flat_b, flat_n = torch.cat([g.flatten() for g in grads_b]), torch.cat([g.flatten() for g in grads_n])
    # A gradient that is zero in exact arithmetic (the attention query's bias: softmax ignores a
    # shift common to all humans) is rounding noise on both paths; measure it against the whole.
    total = flat_b.norm()
    worst_name, worst = "", 0.0
    for (name, _), gb, gn in zip(policy.named_parameters(), grads_b, grads_n):
        if gb is None or gn is None:
            if (gb is None) != (gn is None):
                raise SystemExit(f"gradient of {name} exists on one path only")
            continue
        scale = gb.norm() if gb.norm() > GRAD_FLOOR * total else total
        rel = float((gn - gb).norm() / scale)
        if rel >= worst:
            worst_name, worst = name, rel
    return {
        "loss_baseline": loss_b, "loss_new": loss_n,
        "loss_rel_diff": abs(loss_n - loss_b) / max(abs(loss_b), 1e-30),
        "grad_rel_diff_max": worst, "grad_rel_diff_max_param": worst_name,
        "grad_rel_diff_all": float((flat_n - flat_b).norm() / flat_b.norm()),
    }


def timed(policy: Policy, batch: dict, path) -> tuple[float, float]:
    """Wall and CPU seconds of one forward + backward."""
    w0, c0 = time.perf_counter(), time.process_time()
    forward_backward(policy, batch, path)
    return time.perf_counter() - w0, time.process_time() - c0


def _load_average() -> float | None:
    return round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", default="fov360,group10_20", help="comma-separated simulator experiments")
    parser.add_argument("--rounds", type=int, default=7,
                        help="timed rounds (each: baseline and new once per experiment)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--kind", default="dsrnn", choices=("dsrnn", "rnn_attn"))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "update_speed.json")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.threads < 1:
        parser.error("--rounds and --threads must be >= 1")
    torch.set_num_threads(args.threads)
    experiments = args.experiments.split(",")

    cases = {}
    for name in experiments:
        cases[name] = collect_minibatch(name, args.kind)
    policy0 = next(iter(cases.values()))[0]
    print(f"{args.kind}, {count_parameters(policy0):,} parameters, torch {torch.__version__}, "
          f"{args.threads} thread(s); minibatch {NUM_ENVS} envs x {NUM_STEPS} steps")

    paths = {"baseline": baseline_path, "new": new_path}
    if args.kind == "dsrnn":
        paths = {"baseline": baseline_path, "dense": dense_path, "new": new_path}
    results: dict = {}
    print("check (float32; relative differences, baseline = step loop):")
    for name, (policy, batch) in cases.items():
        info = batch["info"]
        results[name] = {"minibatch": info}
        for p in paths:
            if p == "baseline":
                continue
            c = check(policy, batch, paths[p])
            ok = c["loss_rel_diff"] <= TOLERANCE and c["grad_rel_diff_max"] <= TOLERANCE
            print(f"  {name} ({p}): {info['human_slots']} slots, valid fraction {info['valid_slot_fraction']}, "
                  f"{info['episode_starts_inside']} episode starts at t > 0; "
                  f"loss {c['loss_baseline']:.6f} vs {c['loss_new']:.6f} (rel {c['loss_rel_diff']:.1e}), "
                  f"gradients rel {c['grad_rel_diff_all']:.1e} overall, max {c['grad_rel_diff_max']:.1e} "
                  f"({c['grad_rel_diff_max_param']}): {'ok' if ok else 'MISMATCH'}", flush=True)
            if not ok:
                print(f"error: the paths differ by more than {TOLERANCE:g}; the timings would compare "
                      "different computations", file=sys.stderr)
                return 1
            results[name]["check" if p == "new" else f"check_{p}"] = c

    times = {name: {p: ([], []) for p in paths} for name in cases}
    for name, (policy, batch) in cases.items():  # warm-up: allocator, first-call costs
        for path in paths.values():
            forward_backward(policy, batch, path)
    load_before = _load_average()
    names = list(paths)
    for r in range(args.rounds):
        order = names[r % len(names):] + names[:r % len(names)]  # rotate which path goes first
        for name, (policy, batch) in cases.items():
            for p in order:
                wall, cpu = timed(policy, batch, paths[p])
                times[name][p][0].append(wall)
                times[name][p][1].append(cpu)

    print(f"median of {args.rounds} interleaved rounds, forward + backward of one minibatch "
          "(ratio = other path / new):")
    print(f"{'experiment':40s} " + " ".join(f"{p + ' ms':>12s}" for p in names) + "   "
          + " ".join(f"{'CPU ' + p + ' ms':>16s}" for p in names) + "   ratios (CPU)")
    for name in cases:
        row = {}
        for p in names:
            row[f"{p}_ms"] = 1e3 * statistics.median(times[name][p][0])
            row[f"{p}_cpu_ms"] = 1e3 * statistics.median(times[name][p][1])
        for p in names[:-1]:
            prefix = "" if p == "baseline" else f"{p}_"
            row[f"{prefix}ratio"] = row[f"{p}_ms"] / row["new_ms"]
            row[f"{prefix}cpu_ratio"] = row[f"{p}_cpu_ms"] / row["new_cpu_ms"]
        row = {k: round(v, 3) for k, v in row.items()}
        ratios = ", ".join(f"{p} {row[('' if p == 'baseline' else p + '_') + 'cpu_ratio']:.2f}x" for p in names[:-1])
        print(f"{name:40s} " + " ".join(f"{row[p + '_ms']:12.1f}" for p in names) + "   "
              + " ".join(f"{row[p + '_cpu_ms']:16.1f}" for p in names) + f"   {ratios}")
        results[name] = {**row, "wall_s": {p: [round(v, 4) for v in times[name][p][0]] for p in paths},
                         "cpu_s": {p: [round(v, 4) for v in times[name][p][1]] for p in paths}, **results[name]}
    if args.kind == "dsrnn":
        print(f"rollout: {NUM_STEPS} single steps of the minibatch without gradients, every slot through the "
              "spatial edgeRNN (dense) or the valid ones only (new), CPU ms, median of the rounds:")
        for name, (policy, batch) in cases.items():
            diff = float((rollout_steps(policy, batch, False) - rollout_steps(policy, batch, True)).abs().max())
            if diff > TOLERANCE:
                print(f"error: the rollout paths differ by {diff:g}", file=sys.stderr)
                return 1
            cpu = {False: [], True: []}
            for r in range(args.rounds):
                for packed in ((False, True) if r % 2 == 0 else (True, False)):
                    c0 = time.process_time()
                    rollout_steps(policy, batch, packed)
                    cpu[packed].append(time.process_time() - c0)
            dense_ms, new_ms = 1e3 * statistics.median(cpu[False]), 1e3 * statistics.median(cpu[True])
            results[name]["rollout"] = {"dense_cpu_ms": round(dense_ms, 3), "new_cpu_ms": round(new_ms, 3),
                                        "cpu_ratio": round(dense_ms / new_ms, 3), "max_abs_diff": diff}
            print(f"  {name:40s} dense {dense_ms:8.1f}  new {new_ms:8.1f}  {dense_ms / new_ms:5.2f}x")
    results["settings"] = {
        "kind": args.kind, "envs": NUM_ENVS, "steps": NUM_STEPS, "rounds": args.rounds,
        "torch_threads": args.threads, "torch": torch.__version__, "dtype": "float32",
        "weights": "untrained (seed 0)", "warmup_rollouts": WARMUP_ROLLOUTS, "tolerance": TOLERANCE,
        "load_average_1min": {"before": load_before, "after": _load_average()}, "cpus": os.cpu_count(),
    }
    print(f"wrote {write_json(args.out, results, indent=2)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
