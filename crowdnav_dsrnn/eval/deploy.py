"""The deployment evaluation (issue 11): one robot, three ways of sensing, the same test cases.

Files ``results/deploy/<method>_<mode>.json`` hold the keys every evaluation writes
(:func:`crowdnav_dsrnn.eval.evaluate.evaluate` and :func:`crowdnav_dsrnn.graph.run_graph`):

- ``sim``: the batched simulator, perfect sensing (``crowdnav evaluate --sensing perfect``);
- ``sim_noise``: the batched simulator with the sensing model fitted to perception_node
  (``crowdnav evaluate --sensing noisy``);
- ``closed_loop``: the ROS graph with the synthetic camera and the real yolov3-tiny, in real
  time (``crowdnav graph --perception --realtime``).

:func:`deploy_markdown` renders the table and the goal checks for ``results/README.md``, and
:func:`perception_fit_markdown` / :func:`plot_perception_fit` the sensing model against the
measurements of ``crowdnav perception-fit`` (``results/perception_fit/fit.json``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

MODES = ("sim", "sim_noise", "closed_loop")
FIT_FIGURE = "perception_fit/model_vs_measurement.png"
"""Where :func:`plot_perception_fit` draws, relative to the results directory."""
MODE_LABELS = {"sim": "simulator, perfect sensing", "sim_noise": "simulator, fitted sensing model",
               "closed_loop": "ROS graph, camera + yolov3-tiny, real time"}
LIDAR_MODE_LABELS = {**MODE_LABELS, "closed_loop": "ROS graph, RPLIDAR A2 + leg detector, real time"}
SENSORS = {"camera": ("turtlebot", "noisy"), "lidar": ("turtlebot_lidar", "lidar")}
"""``crowdnav deploy --sensor``: the TurtleBot experiment it plays and its fitted sensing model
(the camera: config/sensing/d435_fitted.yaml; the 2D lidar: config/sensing/rplidar_a2_fitted.yaml)."""
METHOD_LABELS = {"dsrnn_turtlebot": "DS-RNN TurtleBot (diff-drive, 69.4°)",
                 "dsrnn_turtlebot_attentive": "DS-RNN TurtleBot trained among attentive humans",
                 "dsrnn_turtlebot_perfect": "DS-RNN TurtleBot trained with perfect sensing (stage 1)",
                 "dsrnn_turtlebot_360": "DS-RNN TurtleBot with a 360° view, trained on perfect sensing (diff-drive)",
                 "dsrnn_turtlebot_lidar": "DS-RNN TurtleBot with the 2D lidar (diff-drive, 360°, lidar sensing model)",
                 "dsrnn_fov90": "DS-RNN FoV 90° (holonomic, adapted)",
                 "dsrnn_fov360": "DS-RNN FoV 360° (holonomic, adapted)", "orca": "ORCA (adapted)"}
GOALS = {"closed_loop_success": 0.85, "closed_loop_collision": 0.10, "gap": 0.05, "sim_success": 0.90}


def load_deploy(results_dir: Path, humans: str | None = None,
                sensor: str = "camera") -> dict[tuple[str, str], dict[str, Any]]:
    """(method, mode) -> summary of ``results_dir/deploy/*.json`` (with ``humans`` visible or
    attentive: of ``results_dir/deploy/<humans>/*.json``; with ``sensor`` lidar, of
    ``results_dir/deploy/lidar/``: :func:`deploy_dir`)."""
    out = {}
    where = results_dir / Path(deploy_dir(humans, sensor)).relative_to("results")
    for path in sorted(where.glob("*.json")):
        for mode in sorted(MODES, key=len, reverse=True):
            if path.stem.endswith("_" + mode):
                out[(path.stem[: -len(mode) - 1], mode)] = json.loads(path.read_text())
                break
    return out


def _cell(summary: dict[str, Any] | None) -> str:
    if summary is None:
        return "not run"
    nav = summary.get("nav_time_s")
    nav_s = "n/a" if nav is None else f"{nav:.2f} s"
    return (f"{summary['success_rate']:.2f} / {summary['collision_rate']:.2f} / {summary['timeout_rate']:.2f}, "
            f"{nav_s} (n={summary['episodes']})")


def success_on(summary: dict[str, Any], cases) -> float:
    """Success rate of ``summary``'s scored records on test cases ``cases`` (a graph run leaves
    episodes with missed commands unscored, :mod:`sim_bridge.episodes`)."""
    wanted = set(cases)
    outcomes = [r["outcome"] for r in summary["records"] if r["case"] in wanted and r.get("scored", True)]
    if len(outcomes) != len(wanted):
        raise ValueError(f"{summary.get('method')}: {len(wanted) - len(outcomes)} of the cases have no record")
    return sum(o == "success" for o in outcomes) / len(outcomes)


def _mode_table(results: dict[tuple[str, str], dict[str, Any]], cell,
                labels: dict[str, str] = MODE_LABELS) -> list[str]:
    """The method x mode table of ``results`` (known methods first), each cell ``cell(summary)``."""
    methods = [m for m in METHOD_LABELS if any((m, mode) in results for mode in MODES)]
    methods += sorted({m for m, _ in results} - set(methods))
    lines = ["| method | " + " | ".join(labels[m] for m in MODES) + " |", "|---|" + "---|" * len(MODES)]
    lines += [f"| {METHOD_LABELS.get(method, method)} | " + " | ".join(cell(results.get((method, mode))) for mode in MODES)
              + " |" for method in methods]
    return lines


def deploy_markdown(results_dir: Path) -> str:
    """The deployment table and goal checks ('' if there are no deployment results)."""
    results = load_deploy(results_dir)
    if not results:
        return ""
    lines = ["## Deployment: the TurtleBot experiment, three ways of sensing", "",
             "Same test cases for every cell (`results/deploy/<method>_<mode>.json`); success / collision / "
             "timeout, navigation time. Holonomic methods drive the differential-drive robot through "
             "`DiffDriveAdapter` (turn toward their velocity, drive at its forward part).", "",
             *_mode_table(results, _cell)]
    ours = {mode: results.get(("dsrnn_turtlebot", mode)) for mode in MODES}
    lines += ["", "Goals (DS-RNN TurtleBot):", ""]

    def check(ok, text):
        lines.append(f"- {'met' if ok else 'missed'}: {text}")
    if ours["closed_loop"] is not None:
        s, c = ours["closed_loop"]["success_rate"], ours["closed_loop"]["collision_rate"]
        check(s >= GOALS["closed_loop_success"] and c <= GOALS["closed_loop_collision"],
              f"closed loop success {s:.2f} (goal >= 0.85), collision {c:.2f} (goal <= 0.10)")
        if ours["sim_noise"] is not None:
            cases = [r["case"] for r in ours["closed_loop"]["records"] if r.get("scored", True)]
            noise = success_on(ours["sim_noise"], cases)
            gap = abs(noise - s)
            check(gap <= GOALS["gap"], f"|sim_noise - closed_loop| success = |{noise:.2f} - {s:.2f}| = {gap:.2f} on "
                                       f"the closed loop's {len(cases)} cases (goal <= 0.05)")
    else:
        lines.append("- closed loop: not run yet")
    if ours["sim"] is not None:
        s = ours["sim"]["success_rate"]
        check(s >= GOALS["sim_success"], f"sim success {s:.2f} (goal >= 0.90)")
    extra = [text for text in (ablation_markdown(results_dir), deploy_failures_markdown(results_dir),
                               deploy_seen_markdown(results_dir), deploy_lidar_markdown(results_dir)) if text]
    return "\n".join(lines + [part for text in extra for part in ("", text)])


SEEN_GOALS = {"closed_loop_success": 0.90, "closed_loop_collision": 0.05, "gap": 0.05}
"""Issue 34's goals for the TurtleBot among attentive humans."""


def _seen_cell(summary: dict[str, Any] | None) -> str:
    if summary is None:
        return "not run"
    text = _cell(summary)
    if "humans_disturbed_per_episode" in summary:
        extra = summary["extra_time_per_disturbed_s"]
        text += (f"; {summary['humans_disturbed_per_episode']:.2f} disturbed, "
                 f"{'–' if extra is None else f'{extra:.2f} s'} extra each")
    return text


def deploy_seen_markdown(results_dir: Path) -> str:
    """The deployment table among humans who see the robot (``crowdnav deploy --humans attentive``,
    results/deploy/attentive/), with the social cost and issue 34's goals ('' without files)."""
    results = load_deploy(results_dir, "attentive")
    if not results:
        return ""
    lines = ["### Among attentive humans", "",
             "The same test cases among humans who notice the robot and step aside (`crowdnav deploy --humans "
             "attentive`, `results/deploy/attentive/<method>_<mode>.json`; the attention model: "
             "[docs/differences.md](../docs/differences.md)). Success / collision / timeout, navigation time; "
             "then humans disturbed per episode and the "
             "time each lost (`sim.metrics`).", "",
             *_mode_table(results, _seen_cell)]
    best = next((m for m in ("dsrnn_turtlebot_attentive", "dsrnn_turtlebot")
                 if results.get((m, "closed_loop")) is not None), None)
    lines += ["", f"Goals (issue 34, {METHOD_LABELS.get(best, best) if best else 'DS-RNN TurtleBot'}):", ""]
    if best is None:
        lines.append("- closed loop: not run yet")
        return "\n".join(lines)
    loop = results[(best, "closed_loop")]
    s, c = loop["success_rate"], loop["collision_rate"]
    ok = s >= SEEN_GOALS["closed_loop_success"] and c <= SEEN_GOALS["closed_loop_collision"]
    lines.append(f"- {'met' if ok else 'missed'}: closed loop success {s:.3f} (goal >= 0.90), collision {c:.3f} "
                 "(goal <= 0.05)")
    noise = results.get((best, "sim_noise"))
    if noise is not None:
        cases = [r["case"] for r in loop["records"] if r.get("scored", True)]
        gap = abs(success_on(noise, cases) - s)
        lines.append(f"- {'met' if gap <= SEEN_GOALS['gap'] else 'missed'}: |sim_noise - closed_loop| success = "
                     f"{gap:.3f} on the closed loop's {len(cases)} cases (goal <= 0.05)")
    orca = results.get(("orca", "closed_loop")) or results.get(("orca", "sim_noise"))
    if orca is not None:
        above = s > orca["success_rate"] and c <= orca["collision_rate"]
        lines.append(f"- {'met' if above else 'missed'}: above ORCA ({orca['mode']}): success {s:.3f} against "
                     f"{orca['success_rate']:.3f}, collision {c:.3f} against {orca['collision_rate']:.3f}")
        mine, theirs = loop.get("extra_time_per_disturbed_s"), orca.get("extra_time_per_disturbed_s")
        if mine is not None and theirs is not None:
            lines.append(f"- {'met' if mine <= theirs else 'missed'}: extra time per disturbed person {mine:.2f} s "
                         f"against ORCA's {theirs:.2f} s")
    return "\n".join(lines)


def deploy_failures_markdown(results_dir: Path) -> str:
    """The classified failures of each ``results/deploy/failures/<method>_<mode>.json``
    (``crowdnav failures``) ('' without any)."""
    from crowdnav_dsrnn.eval.failures import failure_files_markdown

    files = sorted((results_dir / "deploy" / "failures").glob("*.json"))
    if not files:
        return ""
    lines = ["### What the robot knew when it failed", "",
             "`crowdnav failures results/deploy/<method>_<mode>.json --out results/deploy/failures/<method>_<mode>.json`"
             " re-plays each failed test case and classifies it by the human it hit: never in view before the "
             "impact, out of view for the last second, in view only for the last second, or in view for at least "
             "a second (crowdnav_dsrnn/eval/failures.py). Bearings are from the camera axis (the view's half-width "
             "is half the FoV)."]
    lines += failure_files_markdown(files, results_dir)
    return "\n".join(lines)


LIDAR_FIT = "perception_fit/rplidar_a2.json.gz"
"""``crowdnav perception-fit --sensor rplidar_a2``'s measurements, relative to the results directory."""
LIDAR_FIT_FIGURE = "perception_fit/rplidar_a2_model_vs_measurement.png"
"""Where :func:`plot_perception_fit` draws the lidar fit."""


def load_fit(results_dir: Path, name: str = "perception_fit/fit.json") -> dict[str, Any] | None:
    """A ``crowdnav perception-fit`` data file (``name`` relative to ``results_dir``), None if absent."""
    from crowdnav_dsrnn.strict_json import read_json

    path = results_dir / name
    return read_json(path) if path.is_file() else None


def _fmt(value, digits=2):
    return "–" if value is None else f"{value:.{digits}f}"


def perception_fit_markdown(results_dir: Path, figure: Path | None = None,
                            name: str = "perception_fit/fit.json") -> str:
    """The fitted sensing model against its measurements, per range bin ('' without a fit):
    the camera's (``fit.json``) or a lidar's (``name``: :data:`LIDAR_FIT`)."""
    fit = load_fit(results_dir, name)
    if fit is None:
        return ""
    measured = fit["diagnostics"]["statistics"]["bins"]
    model = fit["diagnostics"].get("model_statistics", {}).get("bins", [{}] * len(measured))
    p = fit["fitted"]
    d = fit["diagnostics"]
    frames = fit["diagnostics"]["statistics"]["frames"]
    if "--sensor " in fit["command"]:
        sensor = fit["command"].split("--sensor ")[1].split()[0]
        lines = [f"## The sensing model, fitted to the lidar people pipeline ({sensor})", "",
                 f"`{fit['command']}` ran the lidar people pipeline (perception/lidar_people.py: the leg "
                 f"detector `models/lidar_people_{sensor}.json` and the ground-plane tracker) on the simulated "
                 f"{sensor} (10 Hz scans at the lidar's own times, legs at 0.25 m, a room with clutter along "
                 f"its walls) over {frames} policy steps and fitted `config/sensing/{sensor}_fitted.yaml` "
                 "(`--sensing lidar`); the model was then run on the same episodes. Per range bin: the share "
                 "of unoccluded people published (360 deg: everyone is in view), and the per-step continuation "
                 "of a published track (the model's detection probability), measured / model.", ""]
    else:
        lines = ["## The sensing model, fitted to perception_node", "",
                 f"`{fit['command']}` ran perception_node's pipeline (yolov3-tiny, HSV appearance tracker, depth "
                 f"fusion) on the synthetic D435 over {frames} frames and fitted "
                 "`config/sensing/d435_fitted.yaml`; the model was then run on the same episodes. Per range bin: "
                 "the detector's own recall (boxes, before tracking), the share of in-view, unoccluded people "
                 "published, and the per-step continuation of a published track (the model's detection "
                 "probability), measured / model.", ""]
    if figure is not None:
        lines += [f"![sensing model vs measurement]({figure.relative_to(results_dir).as_posix()})", ""]
    lines += ["| range (m) | in view (records) | raw recall | published: measured / model | continuation: "
              "measured / model | RMS error (m): measured / model |", "|---|---|---|---|---|---|"]
    for row, mrow in zip(measured, model):
        hi = row["range_hi"]
        rng = f"{row['range_lo']:g}–{hi:g}" if hi is not None else f">{row['range_lo']:g}"
        lines.append(f"| {rng} | {row['in_view']} | {_fmt(row['raw_recall'])} | {_fmt(row['published_rate'])} / "
                     f"{_fmt(mrow.get('published_rate'))} | {_fmt(row['continuation'])} / "
                     f"{_fmt(mrow.get('continuation'))} | {_fmt(row['rms_error'])} / {_fmt(mrow.get('rms_error'))} |")
    lines += ["", f"Fitted: confirmation delay {p['confirm_delay']} s (steps histogram "
              f"{d['confirm_delay_steps_histogram'][:8]}), latency {p['latency']} s (regression; pipeline "
              f"processing {_fmt(d['processing_s_mean'], 3)} s per frame), identity switches "
              f"{p['id_switch_rate']} per published second ({d['id_switches']} in {d['published_seconds']} s), "
              f"false positives {p['false_positive_rate']} per s lasting {p['false_positive_duration']} s, "
              f"occluded people continued at {_fmt(d['occluded_continuation_mean'])} (the model hides them).", ""]
    turning = fit["diagnostics"]["statistics"].get("by_turn") or []
    if turning:
        model_turning = fit["diagnostics"].get("model_statistics", {}).get("by_turn") or [{}] * len(turning)
        turner = "the lidar" if "--sensor " in fit["command"] else "the camera"
        lines += [f"By the robot's yaw rate over the step before the frame ({turner} turns with the robot): "
                  "share of in-view, unoccluded people published, measured / model.", "",
                  "| yaw rate (rad/s) | in view (records) | published: measured / model | continuation: "
                  "measured / model |", "|---|---|---|---|"]
        lines += [f"| {_turn_range(row)} | {row['in_view']} | {_fmt(row['published_rate'])} / "
                  f"{_fmt(mrow.get('published_rate'))} | {_fmt(row['continuation'])} / "
                  f"{_fmt(mrow.get('continuation'))} |" for row, mrow in zip(turning, model_turning)]
        lines.append("")
    compensation = compensation_markdown(results_dir) if name == "perception_fit/fit.json" else ""
    return "\n".join(lines + ([compensation] if compensation else []))


def _turn_range(row: dict[str, Any]) -> str:
    hi = row["yaw_rate_hi"]
    return f"{row['yaw_rate_lo']:g}–{hi:g}" if hi is not None else f">{row['yaw_rate_lo']:g}"


COMPENSATION_FILES = ("turning_dsrnn_uncompensated.json", "turning_dsrnn_compensated.json")
"""``crowdnav perception-fit --stats-only`` measurements of the tracker without and with camera
motion compensation, the same episodes and driver (results/perception_fit/)."""


def compensation_markdown(results_dir: Path) -> str:
    """Published rate by yaw rate, tracker without / with camera motion compensation ('' without
    both measurements)."""
    paths = [results_dir / "perception_fit" / name for name in COMPENSATION_FILES]
    if not all(path.is_file() for path in paths):
        return ""
    off, on = (json.loads(path.read_text()) for path in paths)
    so, sn = off["statistics"], on["statistics"]
    lines = ["### Camera motion compensation", "",
             f"The same {so['frames']} frames with {off['driver']} driving (mean |yaw rate| "
             f"{_fmt(so['mean_abs_yaw_rate'])} rad/s), tracked without (`{off['command']}`) and with "
             f"(`{on['command']}`) the robot's yaw change applied to the tracks' boxes "
             "(perception_node `compensate_rotation`). Share of in-view, unoccluded people published:", "",
             "| yaw rate (rad/s) | in view (records) | without | with |", "|---|---|---|---|"]
    lines += [f"| {_turn_range(a)} | {a['in_view']} | {_fmt(a['published_rate'])} | {_fmt(b['published_rate'])} |"
              for a, b in zip(so["by_turn"], sn["by_turn"])]
    lines += [f"| all | {sum(r['in_view'] for r in so['by_turn'])} | {_fmt(so['published_rate'])} | "
              f"{_fmt(sn['published_rate'])} |", ""]
    return "\n".join(lines)


def plot_perception_fit(results_dir: Path, name: str = "perception_fit/fit.json",
                        figure: str = FIT_FIGURE) -> Path | None:
    """The fit of ``name`` against its measurements, drawn to ``figure`` (relative to
    ``results_dir``; default the camera's, ``results/perception_fit/model_vs_measurement.png``);
    None without that fit."""
    fit = load_fit(results_dir, name)
    if fit is None:
        return None
    pipeline = "lidar pipeline" if "--sensor " in fit["command"] else "perception_node"
    import numpy as np

    from crowdnav_dsrnn.sim.render import pyplot

    plt = pyplot()

    measured = fit["diagnostics"]["statistics"]["bins"]
    model = fit["diagnostics"].get("model_statistics", {}).get("bins", [])
    centres = [0.5 * (r["range_lo"] + (r["range_hi"] if r["range_hi"] is not None else r["range_lo"] + 2.0))
               for r in measured]

    def series(rows, key):
        return np.array([np.nan if r.get(key) is None else r[key] for r in rows], dtype=float)

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, key, title in zip(axes, ("published_rate", "continuation", "rms_error"),
                              ("published (in view, unoccluded)", "track continuation per step",
                               "position error RMS (m)")):
        ax.plot(centres, series(measured, key), "o-", label=f"{pipeline} (measured)")
        if model:
            ax.plot(centres, series(model, key), "s--", label="sensing model (fitted)")
        if key == "published_rate" and any(r.get("raw_recall") is not None for r in measured):
            ax.plot(centres, series(measured, "raw_recall"), "^:", color="gray", label="detector recall (raw)")
        ax.set_xlabel("range (m)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    out = results_dir / figure
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


DEFAULT_METHODS = ("dsrnn_turtlebot", "dsrnn_fov90", "dsrnn_fov360", "orca")
HOLONOMIC_MODELS = ("dsrnn_fov90", "dsrnn_fov360")
"""Holonomic models run in the simulator modes only: the policy node drives a model's own robot."""


def run_deploy(method: str, mode: str, episodes: int, first_case: int, out: Path, progress: bool = True,
               experiment: str | None = None, closed_loop: Callable[..., dict[str, Any]] | None = None,
               humans: str | None = None, sensor: str = "camera") -> dict[str, Any]:
    """One cell of the deployment table: evaluate ``method`` in ``mode`` and write ``out``;
    ``humans`` (invisible, visible, attentive) replaces the experiment's humans' awareness;
    ``sensor`` (:data:`SENSORS`) picks the experiment (unless ``experiment`` is given), the fitted
    sensing model of ``sim_noise`` and the closed loop's perception (the camera's or the lidar's).

    ``closed_loop`` runs the ROS graph for mode ``closed_loop`` (keywords model, experiment,
    episodes, first_case, progress; the command line passes
    :func:`crowdnav_dsrnn.graph.closed_loop_summary`): evaluation sits below the graph's layer.
    """
    from crowdnav_dsrnn.eval.evaluate import evaluate, write_summary
    from crowdnav_dsrnn.paths import resolve_model

    default_experiment, noisy = SENSORS[sensor]
    experiment = experiment or default_experiment
    model = None if method == "orca" else f"{method}.pt"
    if mode == "closed_loop":
        if method in HOLONOMIC_MODELS:
            raise ValueError(f"{method} is holonomic: the policy node drives only its own robot "
                             "(closed loop: dsrnn_turtlebot and orca)")
        if closed_loop is None:
            raise ValueError("mode closed_loop needs the ROS graph runner (closed_loop=...)")
        summary = closed_loop(model=model or "orca", experiment=experiment, episodes=episodes,
                              first_case=first_case, progress=progress, humans=humans,
                              **({"lidar": True} if sensor == "lidar" else {}))
        summary["mode"] = "closed_loop"
    else:
        from crowdnav_dsrnn.methods import load_method

        resolved = load_method(model or "orca", experiment, "perfect" if mode == "sim" else noisy, humans=humans)
        policy, sim_config, extra = resolved.policy, resolved.sim_config, dict(resolved.extra)
        if resolved.meta is not None:
            extra.update(model=str(resolve_model(model)), model_global_step=int(resolved.meta["global_step"]))
        summary = evaluate(policy, sim_config, method=method, experiment=experiment, episodes=episodes,
                           first_case=first_case, progress=progress, extra={**extra, "mode": mode})
    write_summary(summary, out)
    return summary


def main_deploy(args, closed_loop: Callable[..., dict[str, Any]] | None = None) -> int:
    """``crowdnav deploy``: the deployment table's evaluations (results/deploy/); ``closed_loop`` as
    in :func:`run_deploy`."""
    from crowdnav_dsrnn.eval.evaluate import format_summary
    from crowdnav_dsrnn.outputs import check_output

    out_dir = check_output(args.out_dir if args.out_dir is not None else deploy_dir(args.humans, args.sensor),
                           kind="directory", flag="--out-dir")
    if args.ablate:
        run_ablation(args.ablate, args.episodes, args.first_case, out_dir / "ablation.json", progress=not args.quiet)
        return 0
    modes = args.modes.split(",")
    unknown = sorted(set(modes) - set(MODES))
    if unknown:
        raise SystemExit(f"error: unknown --modes {unknown}; choose from {', '.join(MODES)}")
    for method in args.methods.split(","):
        for mode in modes:
            if mode == "closed_loop" and method in HOLONOMIC_MODELS:
                print(f"skip {method} {mode}: a holonomic model cannot drive the TurtleBot through the policy node")
                continue
            summary = run_deploy(method, mode, args.episodes, args.first_case, out_dir / f"{method}_{mode}.json",
                                 progress=not args.quiet, closed_loop=closed_loop, humans=args.humans,
                                 sensor=args.sensor)
            print(f"{mode:>12s}  {format_summary(summary)}", flush=True)
    return 0


def deploy_dir(humans: str | None, sensor: str = "camera") -> str:
    """Where ``crowdnav deploy`` writes by default: results/deploy for the paper's invisible humans,
    results/deploy/<humans> for humans who see the robot; with the lidar, results/deploy/lidar and
    results/deploy/lidar/<humans>."""
    base = "results/deploy" if sensor == "camera" else f"results/deploy/{sensor}"
    return base if humans in (None, "invisible") else f"{base}/{humans}"


LIDAR_GOALS = {"closed_loop_success": 0.88, "closed_loop_collision": 0.08, "gap": 0.05, "sim_success": 0.93}
"""Issue 35's goals for the TurtleBot with the 2D lidar, among the paper's invisible humans."""


def deploy_lidar_markdown(results_dir: Path) -> str:
    """The deployment table with the 2D lidar (``crowdnav deploy --sensor lidar``,
    results/deploy/lidar/), among invisible and, where measured, attentive humans, with issue
    35's goals ('' without files)."""
    results = load_deploy(results_dir, sensor="lidar")
    seen = load_deploy(results_dir, "attentive", sensor="lidar")
    if not results and not seen:
        return ""
    lines = ["### With the 2D lidar", "",
             "The TurtleBot seeing all around (`config/experiments/turtlebot_lidar.yaml`): the simulator with "
             "perfect sensing, the simulator with the sensing model fitted to the lidar people pipeline "
             "(`config/sensing/rplidar_a2_fitted.yaml`), and the real-time ROS graph with the simulated RPLIDAR A2, "
             "lidar_people_node's leg detector and ground-plane tracker (`crowdnav deploy --sensor lidar`, "
             "`results/deploy/lidar/<method>_<mode>.json`). Success / collision / timeout, navigation time.", ""]
    if results:
        lines += ["Among the paper's invisible humans:", "", *_mode_table(results, _cell, LIDAR_MODE_LABELS)]
        ours = {mode: results.get(("dsrnn_turtlebot_lidar", mode)) for mode in MODES}
        lines += ["", "Goals (issue 35, DS-RNN TurtleBot with the lidar):", ""]
        loop, noise, sim = ours["closed_loop"], ours["sim_noise"], ours["sim"]
        if loop is None:
            lines.append("- closed loop: not run yet")
        else:
            s, c = loop["success_rate"], loop["collision_rate"]
            ok = s >= LIDAR_GOALS["closed_loop_success"] and c <= LIDAR_GOALS["closed_loop_collision"]
            lines.append(f"- {'met' if ok else 'missed'}: closed loop success {s:.3f} (goal >= 0.88), collision "
                         f"{c:.3f} (goal <= 0.08)")
            if noise is not None:
                cases = [r["case"] for r in loop["records"] if r.get("scored", True)]
                gap = abs(success_on(noise, cases) - s)
                lines.append(f"- {'met' if gap <= LIDAR_GOALS['gap'] else 'missed'}: |sim_noise - closed_loop| "
                             f"success = {gap:.3f} on the closed loop's {len(cases)} cases (goal <= 0.05)")
        if sim is not None:
            ok = sim["success_rate"] >= LIDAR_GOALS["sim_success"]
            lines.append(f"- {'met' if ok else 'missed'}: sim success {sim['success_rate']:.3f} (goal >= 0.93)")
    if seen:
        lines += ["", "Among attentive humans (`--humans attentive`, `results/deploy/lidar/attentive/`):", "",
                  *_mode_table(seen, _seen_cell, LIDAR_MODE_LABELS)]
    return "\n".join(lines)


def add_deploy_arguments(parser) -> None:
    from crowdnav_dsrnn.argtypes import nonnegative_int, positive_int
    from crowdnav_dsrnn.eval.evaluate import HUMANS_HELP
    from crowdnav_dsrnn.sim.config import HUMAN_AWARENESS

    parser.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                        help=f"comma-separated (default {','.join(DEFAULT_METHODS)})")
    parser.add_argument("--modes", default=",".join(MODES), help=f"comma-separated from {', '.join(MODES)}")
    parser.add_argument("--episodes", type=positive_int, default=200, help="test cases (default 200)")
    parser.add_argument("--first-case", type=nonnegative_int, default=0, help="first test case K (seed 1000 + K)")
    parser.add_argument("--out-dir", help="where the JSON files go (default results/deploy, results/deploy/<humans> "
                        "with --humans visible or attentive)")
    parser.add_argument("--humans", choices=HUMAN_AWARENESS, help=HUMANS_HELP)
    parser.add_argument("--sensor", choices=tuple(SENSORS), default="camera",
                        help="the TurtleBot's people sensor: camera (turtlebot, the D435's fitted model, perception_node "
                        "in the closed loop; default) or lidar (turtlebot_lidar, the RPLIDAR A2's fitted model, "
                        "lidar_people_node in the closed loop)")
    parser.add_argument("--ablate", metavar="MODEL",
                        help="instead: MODEL under each part of the sensing model switched off (ablation.json)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


ABLATIONS = {
    "perfect": "perfect sensing",
    "noisy": "the fitted sensing model",
    "no_misses": "fitted, but every visible person detected (detection and start probability 1)",
    "no_noise": "fitted, but no position noise",
    "no_delay": "fitted, but no confirmation delay",
    "no_latency": "fitted, but no latency",
    "no_occlusion": "fitted, but nobody hidden by nearer people",
    "no_switches": "fitted, but no identity switches or false positives",
    "perfect_fov360": "perfect sensing with a 360° view (the camera's limit, not the tracker's)",
}
"""Where the loss comes from: the model on the same cases with one part of the sensing model off."""


def ablation_config(sim_config, name: str):
    """``sim_config`` with the sensing of ablation ``name`` (:data:`ABLATIONS`)."""
    import dataclasses

    from crowdnav_dsrnn.sim.config import SensingConfig, load_sensing_config

    if name in ("perfect", "perfect_fov360"):
        cfg = dataclasses.replace(sim_config, sensing=SensingConfig())
        if name == "perfect_fov360":
            cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, fov_deg=360.0))
        return cfg
    fitted = load_sensing_config("noisy")
    changes = {"noisy": {}, "no_misses": {"detection_prob": (), "start_prob": ()},
               "no_noise": {"position_noise": ()}, "no_delay": {"confirm_delay": 0.0},
               "no_latency": {"latency": 0.0}, "no_occlusion": {"occlusion": False},
               "no_switches": {"id_switch_rate": 0.0, "false_positive_rate": 0.0}}[name]
    return dataclasses.replace(sim_config, sensing=dataclasses.replace(fitted, **changes))


def run_ablation(model: str, episodes: int, first_case: int, out: Path, experiment: str = "turtlebot",
                 progress: bool = True) -> dict[str, Any]:
    """``model`` on the same cases under every :data:`ABLATIONS` variant; writes ``out``.

    Raises
    ------
    SystemExit
        ``model`` names a baseline (the ablation is of a trained model's sensing), or a model that
        does not fit ``experiment``'s robot.
    """
    from crowdnav_dsrnn.eval.evaluate import evaluate, write_summary
    from crowdnav_dsrnn.methods import BASELINE_NAMES, load_method
    from crowdnav_dsrnn.sim.config import load_sim_config

    if model in BASELINE_NAMES:
        raise SystemExit(f"error: --ablate takes a model file, not the baseline {model!r}")
    base = load_sim_config(experiment)
    rows = {}
    for name in ABLATIONS:
        # Resolved once per variant: an adapted policy (a holonomic model on this diff-drive robot,
        # or a value planner) is built for the experiment it plays.
        method = load_method(model, ablation_config(base, name))
        summary = evaluate(method.policy, method.sim_config, method=method.meta["path"].stem, experiment=experiment,
                           episodes=episodes, first_case=first_case, progress=progress)
        rows[name] = {k: summary[k] for k in ("success_rate", "collision_rate", "timeout_rate", "nav_time_s")}
        print(f"{name:>15s}  success {rows[name]['success_rate']:.3f}  collision {rows[name]['collision_rate']:.3f}"
              f"  timeout {rows[name]['timeout_rate']:.3f}", flush=True)
    path = method.meta["path"]
    result = {"model": str(path), "model_global_step": int(method.meta["global_step"]), "experiment": experiment,
              "episodes": episodes, "first_case": first_case, "ablations": rows,
              "command": f"crowdnav deploy --ablate {path.name} --episodes {episodes} --first-case {first_case}"}
    write_summary(result, out)
    return result


def ablation_markdown(results_dir: Path) -> str:
    """The loss decomposition table ('' without ``results/deploy/ablation.json``)."""
    path = results_dir / "deploy" / "ablation.json"
    if not path.is_file():
        return ""
    data = json.loads(path.read_text())
    rows = data["ablations"]
    base = rows["noisy"]["success_rate"]
    lines = ["### Where the loss comes from", "",
             f"`{data['command']}`: {Path(data['model']).name} ({data['model_global_step'] / 1e6:.2f}M steps) on "
             f"test cases {data['first_case']}..{data['first_case'] + data['episodes'] - 1} in the simulator, "
             "with one part of the fitted sensing model switched off at a time.", "",
             "| sensing | success | collision | timeout | success vs fitted |", "|---|---|---|---|---|"]
    for name, label in ABLATIONS.items():
        if name in rows:
            r = rows[name]
            lines.append(f"| {label} | {r['success_rate']:.3f} | {r['collision_rate']:.3f} | {r['timeout_rate']:.3f} | "
                         f"{r['success_rate'] - base:+.3f} |")
    return "\n".join(lines)
