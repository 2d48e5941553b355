"""The paper's evaluation protocol: a method on an experiment's test cases.

Test case k is the episode of seed ``TEST_SEED_OFFSET + k`` (:mod:`crowdnav_dsrnn.seeds`), so every
method starts from the same state in case k and trajectories can be compared. The summary JSON
holds the paper's metrics (success / collision / timeout rates, navigation time as the mean over
successes) and the reference code's extra ones (path length, time in discomfort, minimum
separation in discomfort, discounted return); ``episodes`` holds one record per test case.

``--real-crowd FILE`` plays the same robot among recorded pedestrians instead of ORCA humans
(:mod:`crowdnav_dsrnn.sim.replay`; FILE is a 4-column file or a scene name: eth, hotel, univ,
zara1, zara2); test case k is then the replay case of seed 1000 + k, and the summary's
``experiment`` is ``real-<scene>``.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_dsrnn.methods import load_method
from crowdnav_dsrnn.outputs import check_output
from crowdnav_dsrnn.seeds import case_seeds
from crowdnav_dsrnn.sim.config import FIDELITY_FLAGS, HUMAN_AWARENESS, SimConfig, to_dict
from crowdnav_dsrnn.strict_json import json_safe, write_json

def _nanmean(values) -> float:
    values = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.mean(values)) if values else math.nan


def summarize(records: list[dict[str, Any]]) -> dict[str, float]:
    """Summary metrics of per-episode records (see :func:`crowdnav_dsrnn.rl.rollout.run_episodes`).

    A record with ``"scored": false`` (an episode of the ROS graph the policy did not drive
    throughout, :mod:`sim_bridge.episodes`) is left out of every rate and mean and counted in
    ``unscored``; with no scored record the rates are NaN.
    """
    unscored = sum(1 for r in records if not r.get("scored", True))
    records = [r for r in records if r.get("scored", True)]
    n = len(records) or math.nan
    outcomes = [r["outcome"] for r in records]
    success = [r for r in records if r["outcome"] == "success"]
    return {
        "success_rate": outcomes.count("success") / n,
        "collision_rate": outcomes.count("collision") / n,
        "timeout_rate": outcomes.count("timeout") / n,
        "unscored": unscored,
        "nav_time_s": _nanmean(r["time"] for r in success),
        "path_length_m": _nanmean(r["path_length"] for r in success),
        "discomfort_time_fraction": _nanmean(r["time_in_discomfort"] for r in records),
        "min_dist_in_discomfort_m": _nanmean(r["mean_dist_in_discomfort"] for r in records),
        "discounted_return": _nanmean(r["discounted_return"] for r in records),
        "heading_change_rad": _nanmean(r["heading_change"] for r in success),
        **social_cost(records),
    }


def social_cost(records: list[dict[str, Any]]) -> dict[str, float]:
    """The social cost of being seen (:mod:`crowdnav_dsrnn.sim.metrics`), over the records that
    measure it (humans who see the robot; none: an empty dict): the mean number of humans
    disturbed per episode, and their mean extra time (s) and path (m) per disturbed human."""
    measured = [r for r in records if "humans_disturbed" in r]
    if not measured:
        return {}
    disturbed = sum(r["humans_disturbed"] for r in measured)
    per_person = (lambda key: sum(r[key] for r in measured) / disturbed) if disturbed else (lambda key: math.nan)
    return {"humans_disturbed_per_episode": disturbed / len(measured),
            "extra_time_per_disturbed_s": per_person("disturbed_extra_time"),
            "extra_path_per_disturbed_m": per_person("disturbed_extra_path"),
            "min_dist_m": float(np.min([r["min_dist"] for r in measured]))}


def evaluate(policy, sim_config: SimConfig, *, method: str, experiment: str, episodes: int = 500,
             first_case: int = 0, num_envs: int = 50, progress: bool = True,
             extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run test cases ``first_case..first_case+episodes-1`` and return the summary dict."""
    from crowdnav_dsrnn.rl.rollout import run_episodes

    seeds = case_seeds(first_case, episodes)
    t0 = time.perf_counter()
    records = run_episodes(policy, sim_config, seeds, num_envs=num_envs, progress=progress)
    wall = time.perf_counter() - t0
    for k, r in enumerate(records):
        r["case"] = first_case + k
    summary = {
        "method": method,
        "experiment": experiment,
        "episodes": episodes,
        "first_case": first_case,
        **summarize(records),
        "wall_time_s": round(wall, 2),
        "human_awareness": sim_config.humans.awareness,
        "sim_config": to_dict(sim_config),
        **(extra or {}),
        "records": records,
    }
    return json_safe(summary)


MERGE_KEYS = ("method", "experiment", "runner", "humans", "human_awareness", "mode", "model", "model_global_step")
"""Keys that must agree between the parts of a merged evaluation."""


def merge_summaries(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """One summary of evaluations run in pieces on consecutive test cases (``--first-case``):
    records concatenated, rates and means recomputed (:func:`summarize`), wall times added. A ROS
    graph run's ``perception`` block is merged by adding its counts and weighting its per-frame
    figures by frames (``perception["merged"]`` says so).

    Raises
    ------
    ValueError
        Parts of different methods, experiments, modes or models, or cases that are not
        consecutive (a gap or an overlap), naming the first mismatch.
    """
    if not parts:
        raise ValueError("nothing to merge")
    parts = sorted(parts, key=lambda p: p["first_case"])
    for key in MERGE_KEYS:
        values = {json.dumps(p.get(key)) for p in parts}
        if len(values) > 1:
            raise ValueError(f"the parts differ in {key!r}: {sorted(values)}")
    for a, b in zip(parts, parts[1:]):
        if a["first_case"] + a["episodes"] != b["first_case"]:
            raise ValueError(f"cases {a['first_case']}..{a['first_case'] + a['episodes'] - 1} are not followed "
                             f"by {b['first_case']}..: give consecutive pieces")
    records = [r for p in parts for r in p["records"]]
    merged = {**{k: v for k, v in parts[0].items() if k != "records"}, "episodes": len(records),
              **summarize(records), "wall_time_s": round(sum(p.get("wall_time_s") or 0.0 for p in parts), 2),
              "merged_from": [{"first_case": p["first_case"], "episodes": p["episodes"],
                               "wall_time_s": p.get("wall_time_s")} for p in parts]}
    if all("perception" in p for p in parts):
        merged["perception"] = _merge_perception([p["perception"] for p in parts])
    merged["records"] = records
    return json_safe(merged)


def _merge_perception(blocks: list[dict[str, Any]]) -> dict[str, Any]:
    def add(dicts):
        out: dict[str, Any] = {}
        for d in dicts:
            for k, v in d.items():
                out[k] = add([out.get(k, {}), v]) if isinstance(v, dict) else out.get(k, 0) + v
        return out

    def weighted(values_frames):
        total = sum(f for _, f in values_frames)
        return round(sum(v * f for v, f in values_frames) / total, 4) if total else None

    node = [b["node"] for b in blocks]
    acc = [b["accuracy"] for b in blocks]
    merged_node = {"frames": sum(n["frames"] for n in node), "totals": add([n["totals"] for n in node]),
                   "skipped": add([n["skipped"] for n in node]),
                   "unpaired_images": sum(n["unpaired_images"] for n in node)}
    for key in ("seconds_per_frame_mean", "seconds_per_frame_p90"):
        merged_node[key] = weighted([(n[key], n["frames"]) for n in node])
    merged_acc = {"frames": sum(a["frames"] for a in acc)}
    for key in acc[0]:
        if key != "frames":
            merged_acc[key] = weighted([(a[key], a["frames"]) for a in acc])
    return {"node": merged_node, "accuracy": merged_acc,
            "merged": f"{len(blocks)} parts: counts added, per-frame figures (p90 and medians included) "
                      "weighted by frames"}


SUMMARY_KEYS = ("method", "experiment", "episodes", "first_case", "records")
RECORD_KEYS = ("seed", "outcome", "time", "steps")


def read_summary(path: str | Path) -> dict[str, Any]:
    """An evaluation summary with its records, checked: a JSON object with :data:`SUMMARY_KEYS`,
    ``episodes`` equal to the number of records, each record an object with :data:`RECORD_KEYS`.

    Raises
    ------
    SystemExit
        One line naming the file and what is wrong with it.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SystemExit(f"error: {path}: not an evaluation summary ({exc})") from None
    if not isinstance(data, dict):
        raise SystemExit(f"error: {path}: not an evaluation summary (a JSON {type(data).__name__}, not an object)")
    missing = [k for k in SUMMARY_KEYS if k not in data]
    if missing == ["records"] or ("records" in missing and "method" in data):
        raise SystemExit(f"error: {path}: no per-episode records (write it with crowdnav evaluate --out; "
                         f"missing: {', '.join(missing)})")
    if missing:
        raise SystemExit(f"error: {path}: not an evaluation summary with records (no {', '.join(missing)})")
    records = data["records"]
    if not isinstance(records, list) or not all(isinstance(r, dict) for r in records):
        raise SystemExit(f"error: {path}: 'records' must be a list of objects")
    if data["episodes"] != len(records):
        raise SystemExit(f"error: {path}: says {data['episodes']} episodes but holds {len(records)} records")
    for k, record in enumerate(records):
        lacking = [key for key in RECORD_KEYS if key not in record]
        if lacking:
            raise SystemExit(f"error: {path}: record {k} has no {', '.join(lacking)}")
    return data


def main_merge(args) -> int:
    """``crowdnav merge A.json B.json ... --out F``."""
    check_output(args.out, kind="summary", inputs=args.parts)
    parts = [read_summary(path) for path in args.parts]
    try:
        merged = merge_summaries(parts)
    except (KeyError, ValueError) as exc:
        raise SystemExit(f"error: {exc}") from None
    print(format_summary(merged))
    print(f"wrote {write_summary(merged, args.out)}")
    return 0


def add_merge_arguments(parser) -> None:
    parser.add_argument("parts", nargs="+", help="evaluation summaries of consecutive test cases (with records)")
    parser.add_argument("--out", required=True, help="the merged summary (JSON)")


def write_summary(summary: dict[str, Any], path: str | Path) -> Path:
    return write_json(path, summary)


def format_summary(summary: dict[str, Any]) -> str:
    """One line: method, experiment, rates, navigation time."""
    nav = summary["nav_time_s"]
    unscored = summary.get("unscored", 0)
    return (f"{summary['method']:>10s} {summary['experiment']:>8s} n={summary['episodes']:<4d} "
            f"success {summary['success_rate']:.3f}  collision {summary['collision_rate']:.3f}  "
            f"timeout {summary['timeout_rate']:.3f}  nav time {'n/a' if nav is None else f'{nav:.2f} s'}"
            + (f"  ({unscored} episodes not scored)" if unscored else "")
            + (f"  [{summary['human_awareness']} humans: {summary['humans_disturbed_per_episode']:.2f} disturbed per "
               f"episode, {summary['extra_time_per_disturbed_s']:.2f} s / "
               f"{summary['extra_path_per_disturbed_m']:.2f} m "
               "extra each]" if "humans_disturbed_per_episode" in summary else ""))


TRAINED_METHODS = ("cadrl", "om_sarl", "rgl", "rnn_attn", "dsrnn")
"""``--method`` names that play a shipped model (:data:`~crowdnav_dsrnn.eval.registry.MODEL_FILES`)."""


def shipped_model_of(method: str, experiment: str | None) -> str:
    """The shipped model file (under ``models/``) that plays ``method`` on ``experiment`` (default
    fov360), as the report's results use it.

    Raises
    ------
    SystemExit
        A one-line error when no such model is shipped (yet), naming what is.
    """
    from crowdnav_dsrnn.eval.registry import METHOD_LABELS, MODEL_FILES

    experiment = experiment or "fov360"
    if (method, experiment) not in MODEL_FILES:
        from crowdnav_dsrnn.paths import EXPERIMENTS

        served = sorted((e for m, e in MODEL_FILES if m == method), key=EXPERIMENTS.index)
        raise SystemExit(f"error: --method {method}: no shipped {METHOD_LABELS[method]} model for the experiment "
                         f"{experiment!r} (shipped for: {', '.join(served) or 'none yet'}); pass --model PATH")
    return MODEL_FILES[(method, experiment)]


def main_evaluate(args) -> int:
    """``crowdnav evaluate``: a baseline or a shipped model (``--method``), or a trained model (``--model``)."""
    if (args.method is None) == (args.model is None):
        raise SystemExit("error: give exactly one of --method (orca, sf, cadrl, ...) or --model PATH")
    if args.method in TRAINED_METHODS:
        args.model = Path(shipped_model_of(args.method, args.experiment))
        args.label = args.label or args.method
    check_output(args.out, kind="summary", inputs=[args.model, args.real_crowd, args.experiment, args.sensing])
    resolved = load_method(args.model or args.method, args.experiment, args.sensing, args.fidelity, args.humans)
    experiment = resolved.experiment
    if args.model is not None:
        method = args.label or resolved.label
        extra: dict[str, Any] = {**resolved.extra, "model": str(args.model),
                                 "model_global_step": int(resolved.meta["global_step"])}
    else:
        method, extra = args.method, {}
    if args.real_crowd is not None:
        resolved, experiment, extra = _among_real_crowd(args, resolved, experiment, extra)
    elif (args.frame_step, args.frame_id_step, args.scale, args.extend_tracks) != (None,) * 4:
        raise SystemExit("error: --frame-step, --frame-id-step, --scale and --extend-tracks describe a --real-crowd file")
    summary = evaluate(resolved.policy, resolved.sim_config, method=method, experiment=experiment, episodes=args.episodes,
                       first_case=args.first_case, num_envs=args.num_envs, progress=not args.quiet, extra=extra)
    print(format_summary(summary))
    if args.out:
        print(f"wrote {write_summary(summary, args.out)}")
    return 0


def _among_real_crowd(args, resolved, experiment: str, extra: dict[str, Any]):
    """The method ``resolved`` re-resolved on its experiment's robot among the recorded crowd
    ``args.real_crowd``, the summary's experiment name, and its notes."""
    from crowdnav_dsrnn.methods import among_real_crowd
    from crowdnav_dsrnn.rl.checkpoint import training_scenes
    from crowdnav_dsrnn.sim.recordings import ReplayConfig, resolve_source

    given = {"frame_step": args.frame_step, "frame_id_step": args.frame_id_step, "scale": args.scale,
             "extend_tracks": args.extend_tracks}
    replay = ReplayConfig(source=str(args.real_crowd), **{k: v for k, v in given.items() if v is not None})
    replayed = among_real_crowd(args.model or args.method, resolved, replay)
    notes = {**extra, "robot_experiment": experiment, "real_crowd": str(resolve_source(replay))}
    if trained_among := training_scenes(resolved.meta):
        notes["trained_among"] = list(trained_among)
    return replayed, f"real-{replay.name}", notes


FIDELITY_HELP = ("the reference code's behaviours where ours differ: reference (all), ours (none) or a "
                 f"comma-separated list of {', '.join(FIDELITY_FLAGS)} (default: the experiment's; a model keeps "
                 "the heading rule it was trained with)")
"""``--fidelity``'s help, shared by every command that takes it."""


HUMANS_HELP = ("what the humans know of the robot: invisible (the paper's protocol: they never react to it), "
               "visible (the reference code's robot.visible: every human avoids it with ORCA) or attentive (only "
               "humans who noticed it: view cone, range, reaction time, 10 %% never notice; humans.attention of the "
               "experiment). Default: the experiment's, invisible in every shipped one")
"""``--humans``' help, shared by every command that takes it."""


def add_evaluate_arguments(parser) -> None:
    from crowdnav_dsrnn.argtypes import finite_float, nonnegative_int, positive_int

    parser.add_argument("--method", choices=["orca", "sf", *TRAINED_METHODS],
                        help="a baseline that needs no model (orca, sf), or the shipped model of a trained method on "
                        "--experiment (models/, as in the report)")
    parser.add_argument("--model", type=Path, help="a trained checkpoint (models/*.pt or a run's checkpoint)")
    parser.add_argument("--experiment", help="fov90, fov180, fov360, group10, group15, group20 or a YAML path "
                        "(default: the model's training experiment, else fov360)")
    parser.add_argument("--sensing", help="sensing model: perfect, noisy (fitted to perception_node by "
                        "`crowdnav perception-fit`) or a YAML path (default: the experiment's)")
    parser.add_argument("--fidelity", help=FIDELITY_HELP)
    parser.add_argument("--humans", choices=HUMAN_AWARENESS, help=HUMANS_HELP)
    parser.add_argument("--episodes", type=positive_int, default=500, help="number of test cases (default 500)")
    parser.add_argument("--first-case", type=nonnegative_int, default=0, help="first test case K (seed 1000 + K)")
    parser.add_argument("--num-envs", type=positive_int, default=50, help="episodes run in parallel")
    parser.add_argument("--label", help="method name in the summary (default: the network kind)")
    parser.add_argument("--out", type=Path, help="write the summary JSON (with per-episode records) here")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--real-crowd", metavar="FILE",
                        help="replay recorded pedestrians instead of ORCA humans: a 4-column file (frame, id, x, y) "
                        "or a scene name (eth, hotel, univ, zara1, zara2; data in $CROWDNAV_ETHUCY_DIR, else "
                        "data/ethucy)")
    parser.add_argument("--frame-step", type=finite_float,
                        help="--real-crowd: seconds per annotation step (default 0.4; eth.txt needs 0.667)")
    parser.add_argument("--frame-id-step", type=finite_float,
                        help="--real-crowd: frame-id difference of one step (default: the most common one)")
    parser.add_argument("--scale", type=finite_float, help="--real-crowd: metres per file unit (default 1)")
    parser.add_argument("--extend-tracks", type=finite_float, metavar="S",
                        help="--real-crowd: people also walk S seconds before and after their annotated track, "
                        "straight on (default 0: they appear and vanish where the annotation does)")
