"""``crowdnav demo``: the README's main job.

Runs test cases of the six paper experiments with the ORCA robot baseline in the batched
simulator, prints the outcome table and writes ``outputs/demo/results.json`` and a PNG and a GIF
of one Group-environment episode.
"""

from __future__ import annotations

import json
from pathlib import Path

from crowdnav_dsrnn.paths import EXPERIMENTS


def main(args) -> int:
    from crowdnav_dsrnn.eval.evaluate import evaluate, format_summary
    from crowdnav_dsrnn.eval.record import record_episode
    from crowdnav_dsrnn.policies import make_baseline
    from crowdnav_dsrnn.sim import render
    from crowdnav_dsrnn.sim.config import load_sim_config
    from crowdnav_dsrnn.sim.env import CrowdSimEnv

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    print(f"ORCA robot baseline, {args.episodes} test cases per experiment")
    for experiment in EXPERIMENTS:
        cfg = load_sim_config(experiment)
        summary = evaluate(make_baseline("orca", cfg), cfg, method="orca", experiment=experiment,
                           episodes=args.episodes, progress=False)
        summary.pop("records")
        summary.pop("sim_config")
        results[experiment] = summary
        print(format_summary(summary))
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out / 'results.json'}")

    env = CrowdSimEnv("group20")
    episode = record_episode(env, make_baseline("orca", env.config), seed=1000)
    title = f"group20 / orca / case 0: {episode.outcome}"
    print(f"wrote {render.save_png(episode.frames, out / 'group20_orca_case0.png', title)}")
    print(f"wrote {render.save_gif(episode.frames, out / 'group20_orca_case0.gif', title, stride=2)}")
    return 0
