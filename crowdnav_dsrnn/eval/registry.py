"""The paper's evaluation grid, and where each of its pieces lives.

One registry for everything ``crowdnav report`` and ``crowdnav report --evaluate`` read:

- the experiments (:data:`FOV_EXPERIMENTS`, :data:`GROUP_EXPERIMENTS`) and methods
  (:data:`METHODS`) of the paper, with their labels and the paper's Table I;
- the shipped model of each (method, experiment) (:data:`MODEL_FILES`) and the shipped models of
  the deployment experiment (:data:`DEPLOYMENT_MODEL_FILES`);
- the result file of each (method, experiment): ``<results>/<experiment>/<method>.json``,
  written by ``crowdnav evaluate --out`` (:func:`result_path`, :func:`load_results`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from crowdnav_dsrnn.paths import EXPERIMENTS

FOV_EXPERIMENTS = tuple(e for e in EXPERIMENTS if e.startswith("fov"))
"""The FoV env with 5 humans at 90, 180 and 360 degrees (paper Fig. 5)."""
GROUP_EXPERIMENTS = tuple(e for e in EXPERIMENTS if e.startswith("group"))
"""The Group env with 10, 15 and 20 humans (paper Fig. 6)."""
METHODS = ("orca", "sf", "cadrl", "om_sarl", "rgl", "rnn_attn", "dsrnn")
VALUE_BASELINES = ("cadrl", "om_sarl", "rgl")
"""The Deep V-Learning baselines of :data:`METHODS` (issue 15)."""
METHOD_LABELS = {"orca": "ORCA", "sf": "SF", "cadrl": "CADRL", "om_sarl": "OM-SARL", "rgl": "RGL",
                 "rnn_attn": "RNN+Attn", "dsrnn": "DS-RNN"}
EXPERIMENT_LABELS = {"fov90": "FoV 90°", "fov180": "FoV 180°", "fov360": "FoV 360°",
                     "group10": "10 humans", "group15": "15 humans", "group20": "20 humans"}

PAPER_NAV_TIME = {
    "orca": (9.12, 9.96, 10.40, 15.94, 19.09, 19.66),
    "sf": (20.86, 24.28, 23.96, 24.60, 30.26, 31.12),
    "cadrl": (30.84, 27.54, 33.46, 32.62, 36.81, 41.75),
    "om_sarl": (18.32, 13.70, 21.04, 27.25, 23.79, 29.24),
    "rgl": (9.54, 9.48, 9.59, 13.22, 14.75, 16.44),
    "rnn_attn": (16.57, 14.00, 10.96, 16.01, 21.31, 25.55),
    "dsrnn": (11.83, 10.99, 11.79, 13.51, 15.64, 15.52),
}
"""Paper Table I: navigation time (s) per method, in the order of :data:`crowdnav_dsrnn.paths.EXPERIMENTS`
(from shared/REFERENCE.md)."""

MODEL_FILES = {
    ("dsrnn", "fov90"): "dsrnn_fov90_anneal.pt", ("dsrnn", "fov180"): "dsrnn_fov180_lr4e-5_anneal.pt",
    ("dsrnn", "fov360"): "dsrnn_fov360_anneal.pt", ("rnn_attn", "fov90"): "rnn_attn_fov90_anneal.pt",
    ("rnn_attn", "fov180"): "rnn_attn_fov180_lr4e-5.pt", ("rnn_attn", "fov360"): "rnn_attn_fov360_anneal.pt",
    **{("dsrnn", g): "dsrnn_group10_20_anneal.pt" for g in GROUP_EXPERIMENTS},
    **{("rnn_attn", g): "rnn_attn_group10_20_anneal.pt" for g in GROUP_EXPERIMENTS},
    ("dsrnn", "group10"): "dsrnn_group10_anneal.pt", ("rnn_attn", "group10"): "rnn_attn_group10_anneal.pt",
    ("cadrl", "fov90"): "cadrl_fov90.pt", ("cadrl", "fov180"): "cadrl_fov180.pt", ("cadrl", "fov360"): "cadrl_fov360.pt",
    **{("cadrl", g): "cadrl_group10_20.pt" for g in GROUP_EXPERIMENTS},
    ("om_sarl", "fov90"): "om_sarl_fov90.pt", ("om_sarl", "fov180"): "om_sarl_fov180.pt", ("om_sarl", "fov360"): "om_sarl_fov360.pt",
    **{("om_sarl", g): "om_sarl_group10_20.pt" for g in GROUP_EXPERIMENTS},
    ("rgl", "fov90"): "rgl_fov90.pt", ("rgl", "fov180"): "rgl_fov180.pt", ("rgl", "fov360"): "rgl_fov360.pt",
    **{("rgl", g): "rgl_group10_20.pt" for g in GROUP_EXPERIMENTS},
}
"""The model under ``models/`` that plays each (method, experiment); one model trained with 10-20
humans per episode plays the Group experiments, except DS-RNN's and RNN+Attn's 10 humans, which
have their own (``_group10_anneal``: that model fine-tuned among 10 humans only). A ``_anneal``
model is its starting model fine-tuned with a decaying learning rate, an ``_lr4e-5`` model the
same fine-tuned at the paper's constant 4e-5 (issue 16, part B; :data:`BASE_MODEL_FILES`,
:data:`STEP_MODEL_FILES`)."""

BASE_MODEL_FILES = ("dsrnn_fov90.pt", "rnn_attn_fov90.pt", "dsrnn_fov180.pt", "rnn_attn_fov180.pt",
                    "dsrnn_fov360.pt", "rnn_attn_fov360.pt", "dsrnn_group10_20.pt", "rnn_attn_group10_20.pt")
"""Paper-protocol models (constant lr 4e-4) replaced in the grid by their fine-tunes, and kept: they
are the fine-tunes' starting point (``init_from``), the warm start of the TurtleBot and real-crowd
models, and the holonomic models of the deployment and perception-loop tables."""

STEP_MODEL_FILES = ("dsrnn_fov180_lr4e-5.pt",)
"""Fine-tunes replaced in the grid by a further fine-tune of their own, and kept as its starting
point (``init_from``)."""

DEPLOYMENT_MODEL_FILES = ("dsrnn_turtlebot.pt", "dsrnn_turtlebot_perfect.pt", "dsrnn_turtlebot_360.pt",
                          "dsrnn_turtlebot_lidar.pt")
"""Shipped models of the deployment experiment (not a paper experiment: their results are the
deployment table's, :mod:`crowdnav_dsrnn.eval.deploy`)."""

REAL_CROWD_MODEL_FILES = ("dsrnn_real_mix.pt", "dsrnn_real_mix_fast.pt", "dsrnn_real_mix_fast_anneal_lr1e-4.pt",
                          "dsrnn_fov360_overtakers_anneal.pt")
"""Shipped models trained for recorded crowds (issue 17): among recorded crowds as well as ORCA
ones, or (dsrnn_fov360_overtakers_anneal) among ORCA walkers who catch the robot from behind;
their results are the "Real crowds" table's, :mod:`crowdnav_dsrnn.eval.real_crowds`."""

HEADROOM_MODEL_FILES = ("dsrnn_fov360_overtakers_robot_v1.5_anneal2.pt",)
"""Shipped models of a robot faster than the paper's (issue 17's speed-headroom question; here
``robot.v_pref`` 1.5 m/s against the paper's 1.0): not paper models, and not played on the paper's
robot; their results are the "Speed headroom" table's (results/levers/robot_v*/real/,
:mod:`crowdnav_dsrnn.eval.real_crowds`)."""

SEEN_GRID_MODEL_FILES: dict[tuple[str, str], str] = {}
"""Models trained among attentive humans (issue 34, ``humans.awareness: attentive``) that play the
paper's grid among humans who see the robot, as (row, experiment) -> file
(:mod:`crowdnav_dsrnn.eval.seen`; row ``dsrnn_attentive``). None yet: the FoV 360 run
(config/train/fov360_attentive.yaml) tied its start on re-validation (1.000 / 0.000 both), so the
grid plays the paper's model (results/NOTES.md)."""
SEEN_DEPLOYMENT_MODEL_FILES: tuple[str, ...] = ()
"""TurtleBot models trained among attentive humans (the deployment table among attentive humans).
None yet: the run of config/train/turtlebot_attentive.yaml re-validated 0.902 / 0.098 against its
start's 0.890 / 0.106 on the same 500 episodes, within the noise of the rule (results/NOTES.md)."""
SEEN_REAL_CROWD_MODEL_FILES = ("dsrnn_real_mix_attentive.pt",)
"""Recorded-crowd models trained among attentive people (issue 34, config/train/real_mix_attentive.yaml:
the overtaker ORCA crowd and eth, zara1, zara2, hotel and univ held out); their results are the
recorded-crowd table among attentive people (results/humans/attentive/real/)."""
SEEN_MODEL_FILES = (*SEEN_GRID_MODEL_FILES.values(), *SEEN_DEPLOYMENT_MODEL_FILES, *SEEN_REAL_CROWD_MODEL_FILES)

SHIPPED_MODEL_FILES = (*dict.fromkeys(MODEL_FILES.values()), *BASE_MODEL_FILES, *STEP_MODEL_FILES,
                       *DEPLOYMENT_MODEL_FILES, *REAL_CROWD_MODEL_FILES, *HEADROOM_MODEL_FILES, *SEEN_MODEL_FILES)
"""Every shipped model file, each once, in the order of the models table."""

Results = dict[tuple[str, str], dict[str, Any]]
"""(method, experiment) -> an evaluation summary without its per-episode records."""


def served_experiments(model_file: str) -> tuple[str, ...]:
    """The paper experiments that ``model_file`` plays (in the order of :data:`EXPERIMENTS`)."""
    return tuple(sorted({e for (_, e), f in MODEL_FILES.items() if f == model_file}, key=EXPERIMENTS.index))


SEEN_DIR = "humans"
"""Under the results directory: ``humans/<mode>/``, the results among humans who see the robot."""


def seen_dir(results_dir: Path, mode: str) -> Path:
    """Where the results among ``mode`` humans (visible, attentive) go: the paper's grid
    (:mod:`crowdnav_dsrnn.eval.seen`) and, under ``real/``, the recorded crowds."""
    return Path(results_dir) / SEEN_DIR / mode


def result_path(results_dir: Path, method: str, experiment: str) -> Path:
    """The summary file of ``method`` on ``experiment``."""
    return results_dir / experiment / f"{method}.json"


def replaced_result_path(results_dir: Path, model_file: str, method: str, experiment: str) -> Path:
    """The summary file of ``model_file`` on ``experiment``, kept when another model (its fine-tune)
    took its place there in the grid: ``<results>/levers/<experiment>_<tag>_<method>.json``. The tag
    is ``lr4e-4`` for a base model (:data:`BASE_MODEL_FILES`), otherwise the model's name without
    the method and, where it names it, the experiment: ``fov180_lr4e-5`` for
    ``dsrnn_fov180_lr4e-5.pt`` on fov180, ``group10_group10_20_anneal`` for
    ``dsrnn_group10_20_anneal.pt`` on group10."""
    if model_file in BASE_MODEL_FILES:
        tag = "lr4e-4"
    else:
        tag = Path(model_file).stem.removeprefix(f"{method}_")
        rest = tag.removeprefix(f"{experiment}_")
        if rest != tag and not rest[:1].isdigit():  # group10_20_... is another experiment's name
            tag = rest
    return results_dir / "levers" / f"{experiment}_{tag}_{method}.json"


def load_results(results_dir: Path, methods: tuple[str, ...] = METHODS) -> Results:
    """The summary of every (method, experiment) of ``methods`` whose file is present, records dropped.

    Raises
    ------
    ValueError
        A file that is not JSON, naming it.
    """
    out = {}
    for experiment in EXPERIMENTS:
        for method in methods:
            path = result_path(results_dir, method, experiment)
            if path.is_file():
                try:
                    data = json.loads(path.read_text())
                except json.JSONDecodeError as exc:
                    raise ValueError(f"{path}: not a summary JSON ({exc})") from None
                data.pop("records", None)
                out[(method, experiment)] = data
    return out
