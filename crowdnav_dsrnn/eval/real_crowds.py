"""Every shipped method among the recorded ETH/UCY pedestrians (issue 17): ``crowdnav real-crowds``.

Each method plays each scene of :data:`~crowdnav_dsrnn.sim.recordings.SCENES` on its own robot
(the experiment a model was trained on, the FoV 360 robot for ORCA and SF), among the scene's
recorded people (:func:`~crowdnav_dsrnn.sim.replay.replay_sim_config`), on the scene's test cases
0..N-1 (:mod:`crowdnav_dsrnn.sim.replay`), with the metrics of every evaluation. One file per
(scene, method): ``results/real/<scene>/<method>.json``, the keys ``crowdnav evaluate`` writes
(a model's method name is its file's stem, e.g. ``dsrnn_fov360``). The same evaluation, one cell
at a time: ``crowdnav evaluate --model M|--method X --real-crowd SCENE --out F``.

The report's "Real crowds" section (:func:`real_crowds_markdown`) and its trajectory figure
(:func:`plot_real_trajectories`) are made from those files and the shipped models.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_dsrnn.eval.registry import (BASE_MODEL_FILES, METHOD_LABELS, MODEL_FILES, REAL_CROWD_MODEL_FILES,
                                          SEEN_REAL_CROWD_MODEL_FILES, STEP_MODEL_FILES)

REAL_DIR = "real"
"""Under the results directory: ``real/<scene>/<method>.json``."""
BASELINE_ROBOT = "fov360"
"""The robot ORCA and SF drive among the recorded crowds."""
FIGURE = "real_crowds.png"
"""The trajectory figure, in the results directory."""
FIGURE_METHODS = ("orca", "dsrnn_group10_20", "dsrnn_fov360")
"""The methods drawn in the trajectory figure (those present)."""
WALKING_SPEEDS = "walking_speeds.json"
"""Under ``<results>/real/``: the walking speeds of the simulated and the recorded crowds."""
SPEED_CROWDS = ("fov360", "fov360_fast_humans")
"""The ORCA crowds whose walking speeds are measured beside the scenes'."""
STANDING_SPEED = 0.2
"""m/s: slower samples count as standing and are left out of the walking speeds."""
SPEED_PERCENTILES = (50, 75, 90, 95)


def simulated_walking_speeds(experiment: str, episodes: int = 50, steps: int = 200) -> np.ndarray:
    """Speeds (m/s) of the moving humans of ``experiment``'s test cases 0..episodes-1, every step
    of the first ``steps`` (or until the episode ends; the robot stands still, humans ignore it)."""
    from crowdnav_dsrnn.sim.batch import BatchCrowdSim
    from crowdnav_dsrnn.sim.config import load_sim_config

    sim = BatchCrowdSim(load_sim_config(experiment), episodes)
    sim.reset(seeds=range(episodes))
    s, active, out = sim.state, np.ones(episodes, bool), []
    for _ in range(steps):
        _, _, terminated, truncated, _ = sim.step(np.zeros((episodes, 2)), active)
        moving = s.human_present & ~s.human_static & active[:, None]
        out.append(np.linalg.norm(s.human_vel, axis=-1)[moving])
        active &= ~(terminated | truncated)
        if not active.any():
            break
    return np.concatenate(out)


def speed_summary(speeds: np.ndarray) -> dict[str, Any]:
    """Percentiles of the walking samples (above :data:`STANDING_SPEED`), and the shares above
    the robot's top speed (1 m/s) and above 1.5 m/s."""
    walking = np.asarray(speeds, dtype=float)
    walking = walking[walking > STANDING_SPEED]
    return {"samples": int(len(walking)),
            "percentiles": {str(q): round(float(np.percentile(walking, q)), 3) for q in SPEED_PERCENTILES},
            "above_1.0": round(float((walking > 1.0).mean()), 3), "above_1.5": round(float((walking > 1.5).mean()), 3)}


def write_walking_speeds(results_dir: Path) -> Path:
    """``<results>/real/walking_speeds.json``: :func:`speed_summary` of each ORCA crowd of
    :data:`SPEED_CROWDS` and of each recorded scene (samples one annotation step apart)."""
    from crowdnav_dsrnn.sim.recordings import SCENES, ReplayConfig, load_recording
    from crowdnav_dsrnn.strict_json import write_json

    crowds = {f"ORCA, {name}": speed_summary(simulated_walking_speeds(name)) for name in SPEED_CROWDS}
    for scene in SCENES:
        crowds[scene] = speed_summary(load_recording(ReplayConfig(source=scene), 0.25).sample_speeds())
    return write_json(results_dir / REAL_DIR / WALKING_SPEEDS,
                      {"standing_below_m_s": STANDING_SPEED, "crowds": crowds}, indent=2)


def _walking_speed_lines(results_dir: Path) -> list[str]:
    path = results_dir / REAL_DIR / WALKING_SPEEDS
    if not path.is_file():
        return []
    data = json.loads(path.read_text())
    lines = ["", "### How fast the people walk", "",
             "Walking speeds (m/s; samples below "
             f"{data['standing_below_m_s']} m/s count as standing): the simulator's ORCA humans every step of "
             "test cases 0..49, the recorded people between consecutive annotations. The reference's ORCA "
             "humans prefer a unit vector to their goal, so they walk at about 1 m/s whatever their drawn "
             "v_pref; `fov360_fast_humans` walks each at its own v_pref in 0.5-2.0 m/s (`humans.preferred_speed`). "
             "`crowdnav real-crowds --walking-speeds` writes `results/real/walking_speeds.json`.", "",
             "| crowd | " + " | ".join(f"{q}th pct" if q != 50 else "median" for q in SPEED_PERCENTILES)
             + " | above 1.0 m/s (the robot's top speed) | above 1.5 m/s |",
             "|---|" + "---|" * (len(SPEED_PERCENTILES) + 2)]
    for name, r in data["crowds"].items():
        lines.append(f"| {name} | " + " | ".join(f"{r['percentiles'][str(q)]:.2f}" for q in SPEED_PERCENTILES)
                     + f" | {r['above_1.0']:.2f} | {r['above_1.5']:.2f} |")
    return lines


def real_methods(models_dir: Path | None) -> list[tuple[str, str]]:
    """(method name, spec) of every method to evaluate: ORCA, SF, then each shipped model file of the
    paper's grid, each base or step model it was fine-tuned from, and each real-crowd model found in
    ``models_dir`` (its stem names it), each once."""
    methods = [("orca", "orca"), ("sf", "sf")]
    if models_dir is not None:
        for name in (*dict.fromkeys(MODEL_FILES.values()), *BASE_MODEL_FILES, *STEP_MODEL_FILES, *REAL_CROWD_MODEL_FILES,
                     *SEEN_REAL_CROWD_MODEL_FILES):
            if (models_dir / name).is_file():
                methods.append((Path(name).stem, str(models_dir / name)))
    return methods


def split_name(name: str) -> tuple[str | None, str]:
    """``dsrnn_fov360`` -> (``dsrnn``, ``fov360``); a baseline -> (its name, ''); unknown -> (None, name)."""
    for kind in sorted(METHOD_LABELS, key=len, reverse=True):
        if name == kind or name.startswith(kind + "_"):
            return kind, name[len(kind) + 1:]
    return None, name


def method_label(name: str) -> str:
    """``dsrnn_fov360`` -> ``DS-RNN (fov360)``; a baseline's label as in Table I."""
    kind, rest = split_name(name)
    if kind is None:
        return name
    return f"{METHOD_LABELS[kind]} ({rest})" if rest else METHOD_LABELS[kind]


def on_own_robot(name: str, spec: str, humans: str | None = None):
    """The method ``spec`` on the robot it drives among the recorded crowds: a model's training
    experiment, :data:`BASELINE_ROBOT` for a baseline; ``humans`` the recorded people's awareness
    of the robot (None: the experiment's)."""
    from crowdnav_dsrnn.methods import BASELINE_NAMES, load_method

    return load_method(spec, BASELINE_ROBOT if spec in BASELINE_NAMES else None, humans=humans)



def _table_order(name: str) -> tuple[int, int, str]:
    """Table I's method order, then the experiment order (the Group model last)."""
    from crowdnav_dsrnn.eval.registry import METHODS
    from crowdnav_dsrnn.paths import EXPERIMENTS

    kind, rest = split_name(name)
    if kind is None:
        return (len(METHODS), 0, name)
    return (METHODS.index(kind), EXPERIMENTS.index(rest) if rest in EXPERIMENTS else len(EXPERIMENTS), name)


def result_file(results_dir: Path, scene: str, method: str) -> Path:
    return results_dir / REAL_DIR / scene / f"{method}.json"


def evaluate_real_crowds(scenes: list[str], methods: list[tuple[str, str]], results_dir: Path, episodes: int,
                         force: bool = False, progress: bool = True, extend_tracks: float = 0.0,
                         humans: str | None = None) -> list[Path]:
    """Evaluate each (scene, method) whose result file is missing or stale (another checkpoint step,
    number of episodes, ``extend_tracks`` (:class:`~crowdnav_dsrnn.sim.recordings.ReplayConfig`) or
    humans' awareness); returns the files written."""
    from crowdnav_dsrnn.eval.evaluate import evaluate, format_summary, write_summary
    from crowdnav_dsrnn.methods import among_real_crowd
    from crowdnav_dsrnn.rl.checkpoint import training_scenes
    from crowdnav_dsrnn.sim.recordings import ReplayConfig, resolve_source

    written = []
    for scene in scenes:
        replay = ReplayConfig(source=scene, extend_tracks=extend_tracks)
        for name, spec in methods:
            out = result_file(results_dir, scene, name)
            robot = on_own_robot(name, spec, humans)
            method = among_real_crowd(spec, robot, replay)
            awareness = method.sim_config.humans.awareness
            step = int(method.meta["global_step"]) if method.meta is not None else None
            if out.is_file() and not force:
                old = json.loads(out.read_text(encoding="utf-8"))
                old_extend = old.get("sim_config", {}).get("replay", {}).get("extend_tracks", 0.0)
                if (old.get("episodes"), old.get("model_global_step"), old_extend,
                        old.get("human_awareness", "invisible")) == (episodes, step, extend_tracks, awareness):
                    continue
            extra: dict[str, Any] = {**method.extra, "robot_experiment": robot.experiment, "real_crowd": str(resolve_source(replay))}
            if trained_among := training_scenes(method.meta):
                extra["trained_among"] = list(trained_among)
            if step is not None:
                extra.update(model=f"models/{Path(spec).name}", model_global_step=step)
            summary = evaluate(method.policy, method.sim_config, method=name, experiment=f"real-{scene}",
                               episodes=episodes, progress=progress, extra=extra)
            print(format_summary(summary), flush=True)
            written.append(write_summary(summary, out))
    return written


def load_real_results(results_dir: Path) -> dict[tuple[str, str], dict[str, Any]]:
    """(scene, method) -> summary (records dropped) of every file under ``results/real/``."""
    from crowdnav_dsrnn.sim.recordings import SCENES

    out = {}
    for scene in SCENES:
        folder = results_dir / REAL_DIR / scene
        for path in sorted(folder.glob("*.json")) if folder.is_dir() else ():
            data = json.loads(path.read_text(encoding="utf-8"))
            data.pop("records", None)
            out[(scene, path.stem)] = data
    return out


def real_crowds_markdown(results_dir: Path, figure: Path | None = None) -> str:
    """The "Real crowds" section: success / collision / timeout and navigation time of each method
    in each scene ('' without results)."""
    from crowdnav_dsrnn.sim.recordings import SCENES

    results = load_real_results(results_dir)
    if not results:
        return ""
    scenes = [s for s in SCENES if any(k[0] == s for k in results)]
    methods = sorted({m for _, m in results}, key=_table_order)
    some = next(iter(results.values()))
    lines = ["## Real crowds (ETH/UCY)", "",
             "Every shipped method among the recorded pedestrians of the ETH and UCY scenes (Pellegrini et al., "
             "ICCV 2009; Lerner et al., Eurographics 2007), who ignore the robot: test cases "
             f"0..{some['episodes'] - 1} of each scene, the robot's straight path crossing the scene's main flow "
             "(`crowdnav_dsrnn/sim/replay.py`). Each model drives its own training robot (FoV), ORCA and SF the "
             f"FoV 360° robot. `crowdnav real-crowds --episodes {some['episodes']}` writes "
             "`results/real/<scene>/<method>.json`.", "",
             "Success / collision / timeout, navigation time (s) of the successful episodes"
             + ("; *seen*: a scene the model was trained among (other windows of it), the others are held out"
                if any(r.get("trained_among") for r in results.values()) else "") + ":", "",
             "| method | " + " | ".join(scenes) + " |", "|---|" + "---|" * len(scenes)]
    for m in methods:
        cells = []
        for s in scenes:
            r = results.get((s, m))
            if r is None:
                cells.append("not yet")
                continue
            nav = r["nav_time_s"]
            cells.append(f"{r['success_rate']:.2f} / {r['collision_rate']:.2f} / {r['timeout_rate']:.2f}, "
                         + ("n/a" if nav is None else f"{nav:.1f}")
                         + (" *seen*" if s in (r.get("trained_among") or ()) else ""))
        lines.append(f"| {method_label(m)} | " + " | ".join(cells) + " |")
    lines += _held_out_lines(results)
    lines += _extended_lines(results_dir, results)
    lines += _headroom_lines(results_dir, results)
    lines += _walking_speed_lines(results_dir)
    lines += _failures_lines(results_dir)
    if figure is not None:
        lines += ["", f"![Trajectories among the recorded crowds]({figure.name})", "",
                  f"Test case 0 of each scene: {', '.join(method_label(m) for m in FIGURE_METHODS)} "
                  "(the robot's path coloured by method; people in grey)."]
    return "\n".join(lines)


REAL_GOAL_SUCCESS = 0.90
"""Issue 17's goal for a model trained among recorded crowds, on the scenes it never saw."""
REAL_GOAL_COLLISION = 0.05


def _is_model_of(name: str, kind: str, experiment: str | None) -> bool:
    """Whether result name ``name`` is a ``kind`` model of ``experiment`` (``dsrnn_fov360``) or one of
    its fine-tunes (``dsrnn_fov360_anneal``)."""
    got, rest = split_name(name)
    return got == kind and (rest == experiment or rest.startswith(f"{experiment}_"))


def _orca_only_models(results: dict[tuple[str, str], dict[str, Any]], experiment: str) -> list[str]:
    """The DS-RNN models trained on ORCA crowds only of ``experiment`` and its fine-tunes; for a
    variant of an experiment's crowd without models of its own (``fov360_fast_humans``), those of
    the experiment it varies (``fov360``: the same robot)."""
    parts = experiment.split("_")
    for n in range(len(parts), 0, -1):
        base = "_".join(parts[:n])
        found = sorted({name for (_, name), r in results.items() if not r.get("trained_among")
                        and _is_model_of(name, "dsrnn", base)})
        if found:
            return found
    return []


def _meets_real_goal(result: dict[str, Any]) -> bool:
    """Whether an evaluation meets issue 17's goal (:data:`REAL_GOAL_SUCCESS`, :data:`REAL_GOAL_COLLISION`)."""
    return result["success_rate"] >= REAL_GOAL_SUCCESS and result["collision_rate"] <= REAL_GOAL_COLLISION


def _held_out_lines(results: dict[tuple[str, str], dict[str, Any]]) -> list[str]:
    """Each real-crowd model on the scenes it was not trained among, against the goal and beside the
    DS-RNN models of the same robot trained on ORCA crowds only (its experiment's model and that
    model's fine-tunes, e.g. ``dsrnn_fov360`` and ``dsrnn_fov360_anneal``, :func:`_orca_only_models`),
    on the same cases."""
    lines = []
    for m in sorted({m for (_, m), r in results.items() if r.get("trained_among")}):
        mine = {scene: r for (scene, name), r in results.items() if name == m}
        first = next(iter(mine.values()))
        experiment = first.get("robot_experiment") or ""
        bases = _orca_only_models(results, experiment) or [f"dsrnn_{experiment}"]
        rows = []
        for scene, r in mine.items():
            if scene in r["trained_among"]:
                continue
            cells, met_by = [], []
            for base_name in bases:
                base = results.get((scene, base_name))
                same_cases = base is not None and base.get("episodes") == r["episodes"]
                cells.append(f"{base['success_rate']:.3f} / {base['collision_rate']:.3f}" if same_cases else "not yet")
                if same_cases and _meets_real_goal(base):
                    met_by.append(method_label(base_name))
            verdict = "yes" if _meets_real_goal(r) else "no"
            if met_by:
                verdict += f"; {', '.join(met_by)}: yes"
            rows.append(f"| {scene} | {r['success_rate']:.3f} / {r['collision_rate']:.3f} | "
                        + " | ".join(cells) + f" | {verdict} |")
        if rows:
            labels = ", ".join(method_label(b) for b in bases)
            lines += ["", f"### {method_label(m)} on the scenes it never saw", "",
                      f"Trained among ORCA crowds and the recordings of {', '.join(first['trained_among'])}. Goal on "
                      f"each held-out scene: success >= {REAL_GOAL_SUCCESS:.2f} and collision <= "
                      f"{REAL_GOAL_COLLISION:.2f}; beside it, {labels}, trained on ORCA crowds only, "
                      "on the same cases.", "",
                      f"| held-out scene | {method_label(m)}: success / collision | "
                      + " | ".join(method_label(b) for b in bases) + " | goal met |",
                      "|---" * (len(bases) + 3) + "|", *rows]
    return lines


EXTENDED_DIR = "levers/extend_tracks_*"
"""Evaluations among extended tracks (``crowdnav real-crowds --extend-tracks S --results
results/levers/extend_tracks_<S>s``), beside the committed ones in the report."""


def _extended_lines(results_dir: Path, results: dict[tuple[str, str], dict[str, Any]]) -> list[str]:
    """Each method of ``results/levers/extend_tracks_*/real/`` in each scene, the annotated tracks
    against the extended ones (success / collision)."""
    from crowdnav_dsrnn.sim.recordings import SCENES

    lines = []
    for folder in sorted(results_dir.glob(EXTENDED_DIR)):
        extended = load_real_results(folder)
        if not extended:
            continue
        seconds = {r["sim_config"]["replay"]["extend_tracks"] for r in extended.values()}
        scenes = [s for s in SCENES if any(k[0] == s for k in extended)]
        rows = []
        for m in sorted({m for _, m in extended}, key=_table_order):
            cells = []
            for scene in scenes:
                new, old = extended.get((scene, m)), results.get((scene, m))
                cells.append("not yet" if new is None else
                             ("? -> " if old is None else f"{old['success_rate']:.2f} / {old['collision_rate']:.2f} -> ")
                             + f"{new['success_rate']:.2f} / {new['collision_rate']:.2f}")
            rows.append(f"| {method_label(m)} | " + " | ".join(cells) + " |")
        some = next(iter(extended.values()))
        rel = folder.relative_to(results_dir)
        lines += ["", f"### People walking in: tracks extended by {', '.join(f'{x:g}' for x in sorted(seconds))} s", "",
                  "Recorded people appear where their annotation starts (at the edge of the recorded area, or "
                  "inside it where tracking began late) and vanish where it ends, sometimes right beside the robot. "
                  f"`crowdnav real-crowds --extend-tracks {min(seconds):g} --results results/{rel} --episodes "
                  f"{some['episodes']}` lets each person also walk that long, straight on, before their first and "
                  "after their last annotated sample (`replay.extend_tracks`, our option; the table above uses the "
                  "annotated tracks only). The cases are drawn by the same rule, so they differ where the "
                  f"extended people change the acceptance of a start or goal (results/{rel}/real/).", "",
                  "Success / collision, annotated tracks -> extended tracks:", "",
                  "| method, tracks annotated -> extended | " + " | ".join(scenes) + " |", "|---|" + "---|" * len(scenes), *rows]
    return lines


HEADROOM_DIR = "levers/robot_v*"
"""Evaluations on robots faster than the paper's (``crowdnav evaluate ... --experiment
config/experiments/fov360_robot_v<V>.yaml --real-crowd <scene> --out
results/levers/robot_v<V>/real/<scene>/<method>.json``), beside the 1.0 m/s ones in the report."""


def _split_held_out(results: dict[tuple[str, str], dict[str, Any]]) -> list[str]:
    """The scenes that no real-crowd model of ``results`` was trained among (the fixed split's
    held-out scenes, config/train/real_mix.yaml); every scene without such a model."""
    from crowdnav_dsrnn.sim.recordings import SCENES

    seen = {s for r in results.values() for s in r.get("trained_among") or ()}
    return [s for s in SCENES if s not in seen]


def _headroom_lines(results_dir: Path, results: dict[tuple[str, str], dict[str, Any]]) -> list[str]:
    """Each method of ``results/levers/robot_v*/real/`` at each top speed, beside itself on the
    paper's 1.0 m/s robot (``results/real/``), against the goal on the split's held-out scenes."""
    from crowdnav_dsrnn.sim.recordings import SCENES

    by_speed: dict[float, dict[tuple[str, str], dict[str, Any]]] = {}
    for folder in sorted(results_dir.glob(HEADROOM_DIR)):
        for key, r in load_real_results(folder).items():
            by_speed.setdefault(float(r["sim_config"]["robot"]["v_pref"]), {})[key] = r
    if not by_speed:
        return []
    faster = {k for got in by_speed.values() for k in got}
    scenes = [s for s in SCENES if any(k[0] == s for k in faster)]
    held_out = [s for s in _split_held_out(results) if s in scenes]
    paper = {k: r for k, r in results.items() if k[1] in {m for _, m in faster}
             and float(r["sim_config"]["robot"]["v_pref"]) not in by_speed}
    for key, r in paper.items():
        by_speed.setdefault(float(r["sim_config"]["robot"]["v_pref"]), {})[key] = r
    rows = []
    for m in sorted({m for _, m in faster}, key=_table_order):
        for speed in sorted(by_speed):
            got = {scene: r for (scene, name), r in by_speed[speed].items() if name == m}
            if not got:
                continue
            cells = []
            for scene in scenes:
                r = got.get(scene)
                cells.append("not measured" if r is None else
                             f"{r['success_rate']:.3f} / {r['collision_rate']:.3f} / {r['timeout_rate']:.3f}"
                             + (" *seen*" if scene in (r.get("trained_among") or ()) else ""))
            if any(s not in got for s in held_out):
                verdict = "not measured"
            else:
                missed = [s for s in held_out if not _meets_real_goal(got[s])]
                verdict = "yes" if not missed else f"no ({', '.join(missed)})"
            rows.append(f"| {method_label(m)} | {speed:.1f} | " + " | ".join(cells) + f" | {verdict} |")
    return ["", "### Speed headroom: the same cases on a faster robot", "",
            "The paper's robot drives at up to 1.0 m/s, and the recorded people who walk into it from behind are "
            "faster (results/NOTES.md). `crowdnav evaluate --method orca|--model M --experiment "
            "config/experiments/fov360_robot_v<V>.yaml --real-crowd <scene> --episodes 500 --out "
            "results/levers/robot_v<V>/real/<scene>/<method>.json` plays the same test cases on a robot capped at "
            "V m/s (`robot.v_pref`, not the paper's robot). A model named robot_v<V> was trained on that robot "
            "(config/train/*robot_v*.yaml); the others are played on it as they were trained. Each row at 1.0 m/s "
            f"is the method's entry above. Goal: success >= {REAL_GOAL_SUCCESS:.2f} and collision <= {REAL_GOAL_COLLISION:.2f} on the "
            f"split's held-out scenes ({', '.join(held_out)}).", "",
            "Success / collision / timeout:", "",
            "| method | top speed (m/s) | " + " | ".join(scenes) + " | goal met on the held-out scenes |",
            "|---|---|" + "---|" * len(scenes) + "---|", *rows]


def _failures_lines(results_dir: Path) -> list[str]:
    """The classified failures of ``results/real/failures/<scene>_<method>.json`` (``crowdnav
    failures --out``), each with links to its GIFs."""
    from crowdnav_dsrnn.eval.failures import failure_files_markdown

    files = sorted((results_dir / REAL_DIR / "failures").glob("*.json"))
    if not files:
        return []
    lines = ["", "### What the failures were", "",
             "`crowdnav failures results/real/<scene>/<method>.json --limit 60 --out "
             "results/real/failures/<scene>_<method>.json [--gifs results/real/failures/gifs]` re-plays the first "
             "60 failed cases and classifies each by what the robot knew of the person it hit ('appeared late': the "
             "person had been in the recording for less than a second, whatever the robot saw of them)."]
    lines += failure_files_markdown(files, results_dir)
    return lines


def plot_real_trajectories(results_dir: Path, models_dir: Path | None, case: int = 0) -> Path | None:
    """Trajectories of :data:`FIGURE_METHODS` on test case ``case`` of each scene with results;
    None without results or data."""
    from crowdnav_dsrnn.eval.figures import save_figure
    from crowdnav_dsrnn.eval.record import record_episode
    from crowdnav_dsrnn.methods import among_real_crowd
    from crowdnav_dsrnn.seeds import case_seed
    from crowdnav_dsrnn.sim.env import CrowdSimEnv
    from crowdnav_dsrnn.sim.recordings import SCENES, ReplayConfig
    from crowdnav_dsrnn.sim.render import plot_trajectories, pyplot

    results = load_real_results(results_dir)
    scenes = [s for s in SCENES if any(k[0] == s for k in results)]
    available = dict(real_methods(models_dir))
    methods = [m for m in FIGURE_METHODS if m in available]
    if not scenes or not methods:
        return None
    plt = pyplot()
    try:
        fig, axes = plt.subplots(1, len(scenes), figsize=(4.6 * len(scenes), 4.8))
        axes = [axes] if len(scenes) == 1 else list(axes)
        for ax, scene in zip(axes, scenes):
            episodes = {}
            for name in methods:
                spec = available[name]
                method = among_real_crowd(spec, on_own_robot(name, spec), ReplayConfig(source=scene))
                ep = record_episode(CrowdSimEnv(method.sim_config), method.policy, case_seed(case))
                episodes[f"{method_label(name)}: {ep.outcome}"] = ep.frames
            plot_trajectories(ax, episodes, f"{scene}, test case {case}")
    except FileNotFoundError as exc:  # the recordings are not on this machine
        print(f"real-crowd figure not drawn: {exc}")
        plt.close("all")
        return None
    fig.tight_layout()
    return save_figure(fig, results_dir / FIGURE, 90)


def main_real_crowds(args) -> int:
    """``crowdnav real-crowds``."""
    from crowdnav_dsrnn.outputs import check_output
    from crowdnav_dsrnn.paths import models_dir

    check_output(args.results, kind="directory", flag="--results")
    from crowdnav_dsrnn.sim.recordings import SCENES

    if args.walking_speeds:
        try:
            print(f"wrote {write_walking_speeds(Path(args.results))}")
        except FileNotFoundError as exc:
            raise SystemExit(f"error: {exc}") from None
        return 0
    scenes = args.scenes.split(",") if args.scenes else list(SCENES)
    unknown = sorted(set(scenes) - set(SCENES))
    if unknown:
        raise SystemExit(f"error: unknown --scenes {unknown}; choose from {', '.join(SCENES)}")
    methods = real_methods(Path(args.models) if args.models else models_dir())
    if args.methods:
        wanted = args.methods.split(",")
        missing = sorted(set(wanted) - {name for name, _ in methods})
        if missing:
            raise SystemExit(f"error: --methods {missing} not available; choose from "
                             f"{', '.join(name for name, _ in methods)}")
        methods = [(name, spec) for name, spec in methods if name in wanted]
    results = Path(args.results)
    # results/real/ is the recordings' own people, who ignore the robot: a model trained among
    # attentive people plays there among invisible ones too (its own experiment says attentive).
    humans = args.humans or "invisible"
    if humans != "invisible":
        # Beside the paper's grid among the same humans (crowdnav seen): results/humans/<mode>/real/.
        from crowdnav_dsrnn.eval.registry import seen_dir

        results = seen_dir(results, humans)
    try:
        written = evaluate_real_crowds(scenes, methods, results, args.episodes, force=args.force,
                                       progress=not args.quiet, extend_tracks=args.extend_tracks, humans=humans)
    except FileNotFoundError as exc:
        raise SystemExit(f"error: {exc}") from None
    print(f"wrote {len(written)} files under {results / REAL_DIR}")
    return 0


def add_real_crowds_arguments(parser) -> None:
    from crowdnav_dsrnn.argtypes import finite_float, positive_int

    parser.add_argument("--scenes", help="comma-separated scenes (default: eth, hotel, univ, zara1, zara2)")
    parser.add_argument("--methods", help="comma-separated: orca, sf and shipped model stems such as dsrnn_fov360 "
                        "(default: all)")
    parser.add_argument("--episodes", type=positive_int, default=500, help="test cases per scene (default 500)")
    parser.add_argument("--results", default="results", help="results directory (files go to <results>/real/)")
    parser.add_argument("--models", help="directory of shipped models (default: the package's models/)")
    parser.add_argument("--force", action="store_true", help="evaluate again even where the file is up to date")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--extend-tracks", type=finite_float, default=0.0, metavar="S",
                        help="people also walk S seconds before and after their annotated track, straight on "
                        "(replay.extend_tracks; default 0, the committed results; give another --results)")
    from crowdnav_dsrnn.eval.evaluate import HUMANS_HELP
    from crowdnav_dsrnn.sim.config import HUMAN_AWARENESS

    parser.add_argument("--humans", choices=HUMAN_AWARENESS,
                        help="what the recorded people know of the robot: invisible (the default, the recordings' own "
                        "people, who ignore it; also for a model trained among attentive people), visible or attentive "
                        "(they step aside: sim.attention), which write under <results>/humans/<mode>/real/")
    parser.add_argument("--walking-speeds", action="store_true",
                        help=f"only measure how fast the simulated and the recorded people walk (<results>/real/{WALKING_SPEEDS})")
