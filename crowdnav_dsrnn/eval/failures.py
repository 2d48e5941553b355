"""Why episodes fail: the collisions and timeouts of an evaluation, re-played and classified.

``crowdnav failures EVAL.json`` reads an evaluation summary (``crowdnav evaluate --out``, a
``results/.../<method>.json``), re-plays each failed test case with the same method and simulator
config (its seed defines the case) while keeping every step's snapshot, and classifies it:

Collisions, by what the robot could know of the human it hit (the nearest human at impact):

- ``never seen``: the human was never in the robot's view before the impact;
- ``left the view``: seen earlier, but out of view for the last :data:`RECENT_S` seconds;
- ``appeared late``: the human had been in the scene for less than :data:`RECENT_S` seconds (a
  replayed recording lists a person only while annotated, so people can pop up beside the robot;
  simulated humans are there from the start), whatever the robot saw of it;
- ``came into view late``: in view within the last :data:`RECENT_S` seconds, but its last stretch
  in view began less than :data:`RECENT_S` seconds before the impact;
- ``in view``: in view for at least :data:`RECENT_S` seconds, until less than :data:`RECENT_S`
  before the impact: the robot had the information and still collided.

and, for each, who closed the gap in the last step: ``robot`` when the robot's own velocity
towards the human exceeds the human's towards the robot, else ``human`` (humans ignore the robot,
so this says whether the robot drove into the person or was run into). The bearing of the human
from the camera axis at impact and both speeds are kept per case.

Timeouts: ``stopped`` (the robot moved less than :data:`STOPPED_M` in its last 10 s),
``near goal`` (within 1 m of it at the end), else ``wandering``.

A case re-played with another outcome than the evaluation's (floating point differences between
batched and single-episode network inference can flip a marginal case) is listed as
``replay differs`` and left out of the classes.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_dsrnn.frames import wrap_angle
from crowdnav_dsrnn.strict_json import write_json

RECENT_S = 1.0
"""A human counts as seen "recently" if it was in view within this many seconds before impact."""
STOPPED_M = 0.5
"""A timed-out robot that moved less than this in its last 10 s counts as stopped."""
COLLISION_CLASSES = ("appeared late", "never seen", "left the view", "came into view late", "in view")
TIMEOUT_CLASSES = ("stopped", "near goal", "wandering")


def collision_class(last_seen_s: float | None, seen_for_s: float | None, present_for_s: float | None,
                    episode_s: float) -> str:
    """The class (:data:`COLLISION_CLASSES`) of a collision from the times :func:`classify_collision`
    measures: seconds before impact the person was last in view, the length of that last stretch in
    view (None: never seen), and how long the person had been in the scene (None: unknown, as in a
    failures file written before it was kept), of an episode ``episode_s`` long. A person in the
    scene for the whole episode never "appeared late", however short the episode."""
    if present_for_s is not None and present_for_s < min(RECENT_S, episode_s) - 1e-6:
        return "appeared late"
    if last_seen_s is None:
        return "never seen"
    if last_seen_s > RECENT_S + 1e-9:
        return "left the view"
    if seen_for_s < RECENT_S - 1e-9:
        return "came into view late"
    return "in view"


def reclassify(data: dict[str, Any]) -> int:
    """Bring the collision classes and counts of a failures JSON (``crowdnav failures --out``) up to
    :func:`collision_class` from the times each case keeps; returns how many cases changed class."""
    changed = 0
    for case in data["cases"]:
        if case["outcome"] != "collision" or case["class"] == "replay differs":
            continue
        klass = collision_class(case["last_seen_s"], case["seen_for_s"], case.get("present_for_s"), case["time"])
        changed += klass != case["class"]
        case["class"] = klass
    data["counts"] = failure_counts(data["cases"])
    return changed


def classify_collision(frames: list[dict], camera_yaw: float = 0.0) -> dict[str, Any]:
    """The class of a collision episode from its snapshots (``BatchCrowdSim.snapshot``; the last
    frame is the impact).

    Returns
    -------
    ``class``, ``closed_by`` (robot / human), ``bearing_deg`` (signed, from the camera axis),
    ``robot_speed`` and ``human_speed`` (m/s, last step), ``human`` (slot index among the
    episode's humans), ``last_seen_s`` (seconds before impact it was last in view; None if never),
    ``seen_for_s`` (length of that last stretch in view, counting its steps; None if never),
    ``present_for_s`` (how long it had been in the scene; the episode's time if there from the start).
    """
    last = frames[-1]
    gap = np.linalg.norm(last["human_pos"] - last["robot_pos"], axis=1) - last["human_radius"] - last["robot_radius"]
    i = int(np.argmin(gap))
    slot = int(last["human_slots"][i]) if "human_slots" in last else i

    def index_in(frame) -> int | None:
        """Where the person hit is listed in ``frame`` (None: not in the scene then)."""
        if "human_slots" not in frame:
            return i
        where = np.flatnonzero(frame["human_slots"] == slot)
        return int(where[0]) if len(where) else None

    prev = frames[-2] if len(frames) > 1 else last
    dt = max(last["time"] - prev["time"], 1e-9)
    j = index_in(prev)
    before = prev["human_pos"][j] if j is not None else last["human_pos"][i]
    human_vel = (last["human_pos"][i] - before) / dt
    robot_vel = (last["robot_pos"] - prev["robot_pos"]) / dt
    offset = before - prev["robot_pos"]
    towards = offset / max(float(np.linalg.norm(offset)), 1e-9)
    listed = [index_in(f) for f in frames[:-1]]
    visible = [k is not None and bool(f["human_visible"][k]) for f, k in zip(frames[:-1], listed)]
    present = len(listed)
    while present > 0 and listed[present - 1] is not None:
        present -= 1
    present_for = last["time"] - (frames[present]["time"] if present < len(listed) else last["time"])
    last_seen = seen_for = None
    if any(visible):
        end = max(k for k, v in enumerate(visible) if v)
        start = end
        while start > 0 and visible[start - 1]:
            start -= 1
        last_seen = last["time"] - frames[end]["time"]
        seen_for = frames[end]["time"] - frames[start]["time"] + dt
    klass = collision_class(last_seen, seen_for, present_for, last["time"] - frames[0]["time"])
    # From the FoV's centre line, which the reference's heading rule points along the velocity.
    view = prev.get("view_theta", prev["robot_theta"])
    bearing = wrap_angle(math.atan2(offset[1], offset[0]) - view - camera_yaw)
    return {"class": klass, "closed_by": "robot" if robot_vel @ towards > -(human_vel @ towards) else "human",
            "bearing_deg": math.degrees(float(bearing)), "robot_speed": float(np.linalg.norm(robot_vel)),
            "human_speed": float(np.linalg.norm(human_vel)), "human": slot, "last_seen_s": last_seen,
            "seen_for_s": seen_for, "present_for_s": present_for}


def classify_timeout(frames: list[dict]) -> dict[str, Any]:
    """The class of a timed-out episode from its snapshots."""
    last = frames[-1]
    window = [f for f in frames if f["time"] >= last["time"] - 10.0]
    moved = float(np.linalg.norm(window[-1]["robot_pos"] - window[0]["robot_pos"]))
    to_goal = float(np.linalg.norm(last["goal"] - last["robot_pos"]))
    klass = "stopped" if moved < STOPPED_M else "near goal" if to_goal < 1.0 else "wandering"
    return {"class": klass, "moved_last_10s_m": moved, "goal_distance_m": to_goal}


def replay_failures(summary: dict[str, Any], limit: int | None = None, progress: bool = True,
                    gif_dir: Path | None = None, gif_stem: str = "failure") -> dict[str, Any]:
    """Re-play and classify the failed cases of the evaluation ``summary`` (its ``records``,
    ``sim_config`` and ``model`` or ``method``); returns the failures JSON (see the module doc).

    ``gif_dir``: also write a GIF of the first case of each (outcome, class) there (not of a case
    whose re-play ends differently),
    ``<gif_stem>_case<k>_<class>.gif`` (its path in the case's ``gif``)."""
    from tqdm import tqdm

    from crowdnav_dsrnn.eval.record import record_episode
    from crowdnav_dsrnn.methods import load_method
    from crowdnav_dsrnn.sim.config import load_sim_config
    from crowdnav_dsrnn.sim.env import CrowdSimEnv

    records = summary.get("records")
    if not records:
        raise ValueError("the evaluation has no per-episode records (write it with crowdnav evaluate --out)")
    sim_config = load_sim_config(summary["sim_config"])
    spec = summary.get("model") or summary["method"]
    method = load_method(spec, sim_config)
    failed = [r for r in records if r["outcome"] != "success"][:limit]
    env = CrowdSimEnv(method.sim_config)
    cases = []
    drawn: set[tuple[str, str]] = set()
    for r in tqdm(failed, desc="re-playing failures", unit="episode", disable=not progress):
        episode = record_episode(env, method.policy, int(r["seed"]))
        case = {"case": r.get("case"), "seed": int(r["seed"]), "outcome": r["outcome"], "time": episode.time}
        if episode.outcome != r["outcome"]:
            case["class"] = "replay differs"
            case["replayed_outcome"] = episode.outcome
        elif r["outcome"] == "collision":
            case.update(classify_collision(episode.frames, method.sim_config.robot.camera_yaw))
        else:
            case.update(classify_timeout(episode.frames))
        key = (case["outcome"], case["class"])
        if gif_dir is not None and key not in drawn and case["class"] != "replay differs":
            drawn.add(key)
            from crowdnav_dsrnn.sim.render import save_gif

            name = f"{gif_stem}_case{case['case']}_{case['outcome']}_{case['class'].replace(' ', '_')}.gif"
            title = f"{summary.get('method')} {summary.get('experiment')} case {case['case']}: {case['class']}"
            case["gif"] = str(save_gif(episode.frames, Path(gif_dir) / name, title, stride=2, fps=4.0))
        cases.append(case)
    return {"source": {k: summary.get(k) for k in ("method", "experiment", "model", "episodes", "first_case",
                                                    "success_rate", "collision_rate", "timeout_rate")},
            "fov_deg": method.sim_config.robot.fov_deg, "recent_s": RECENT_S, "cases": cases,
            "counts": failure_counts(cases)}


def failure_counts(cases: list[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Counts per outcome, class, and (collisions) class and who closed the gap."""
    out: dict[str, dict[str, int]] = {}
    for outcome in ("collision", "timeout"):
        mine = [c for c in cases if c["outcome"] == outcome]
        counts = Counter(c["class"] for c in mine)
        if outcome == "collision":
            counts.update(f"{c['class']}, closed by {c['closed_by']}" for c in mine if "closed_by" in c)
        out[outcome] = dict(sorted(counts.items()))
    return out


def failures_markdown(data: dict[str, Any]) -> str:
    """A table of the classes of a failures JSON, with the median bearing and speeds per class."""
    cases = data["cases"]
    n = data["source"].get("episodes") or 0
    lines = ["| failure | class | cases | share of episodes | median |bearing| from the camera axis | "
             "median robot / human speed (m/s) |", "|---|---|---|---|---|---|"]
    for outcome, classes in (("collision", COLLISION_CLASSES), ("timeout", TIMEOUT_CLASSES)):
        for klass in (*classes, "replay differs"):
            mine = [c for c in cases if c["outcome"] == outcome and c["class"] == klass]
            if not mine:
                continue
            share = f"{len(mine) / n:.3f}" if n else ""
            if outcome == "collision" and klass != "replay differs":
                bearing = f"{np.median([abs(c['bearing_deg']) for c in mine]):.0f}°"
                speeds = (f"{np.median([c['robot_speed'] for c in mine]):.2f} / "
                          f"{np.median([c['human_speed'] for c in mine]):.2f}")
                by_robot = sum(c["closed_by"] == "robot" for c in mine)
                klass_text = f"{klass} (robot closed the gap in {by_robot})"
            else:
                bearing = speeds = ""
                klass_text = klass
            lines.append(f"| {outcome} | {klass_text} | {len(mine)} | {share} | {bearing} | {speeds} |")
    return "\n".join(lines)


def failure_files_markdown(files: list[Path], link_root: Path) -> list[str]:
    """Markdown lines for failures JSON files (``crowdnav failures --out``): per file a caption,
    the table of :func:`failures_markdown` and links to its GIFs, relative to ``link_root`` (the
    folder of the document that shows them)."""
    lines: list[str] = []
    for path in files:
        data = json.loads(path.read_text(encoding="utf-8"))
        src = data["source"]
        lines += ["", f"**{path.stem}** ({src['experiment']}, {src['episodes']} test cases from {src['first_case']}, "
                      f"success {src['success_rate']:.3f}, FoV {data['fov_deg']:g}°; {len(data['cases'])} failures "
                      "re-played):", "", failures_markdown(data)]
        gifs = [c for c in data["cases"] if "gif" in c]
        if gifs:
            links = ", ".join(f"[case {c['case']}, {c['outcome']}: {c['class']}]"
                              f"({Path(c['gif']).relative_to(link_root).as_posix()})" for c in gifs)
            lines += ["", f"GIFs: {links}."]
    return lines


def main_failures(args) -> int:
    """``crowdnav failures EVAL.json [--out F] [--limit N]``."""
    from crowdnav_dsrnn.outputs import check_output

    from crowdnav_dsrnn.eval.evaluate import read_summary

    path = Path(args.evaluation)
    check_output(args.out, kind="failures", inputs=[path])
    check_output(args.gifs, kind="directory", flag="--gifs")
    summary = read_summary(path)
    try:
        data = replay_failures(summary, args.limit, progress=not args.quiet,
                               gif_dir=Path(args.gifs) if args.gifs else None, gif_stem=f"{summary.get('experiment', 'eval')}_{path.stem}")
    except (KeyError, ValueError) as exc:
        raise SystemExit(f"error: {path}: {exc}") from None
    data["source"]["file"] = str(path)
    print(failures_markdown(data))
    if args.out:
        print(f"wrote {write_json(args.out, data)}")
    return 0


def add_failures_arguments(parser) -> None:
    from crowdnav_dsrnn.argtypes import positive_int

    parser.add_argument("evaluation", help="an evaluation summary with records (crowdnav evaluate --out F)")
    parser.add_argument("--out", help="write the classified cases (JSON)")
    parser.add_argument("--limit", type=positive_int, help="re-play at most this many failures")
    parser.add_argument("--gifs", metavar="DIR", help="also write a GIF of the first case of each class into DIR")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
