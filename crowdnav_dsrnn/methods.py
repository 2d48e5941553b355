"""The one resolver of a method: a baseline name or a checkpoint -> the policy and the experiment.

Every entry point that runs "orca, sf or a model file" (``crowdnav sim``, ``crowdnav evaluate``,
the policy node, ``crowdnav graph``'s simulator comparison, the report's figures) resolves it
here, so they all drive the same policy on the same experiment. ``crowdnav graph``, which hands
the method to its policy node, reads what it names with :func:`method_source`.

A model plays its training experiment unless another one is given; then it must fit that robot
(:func:`check_model_fits`), and a holonomic model on a differential-drive robot goes through
:class:`~crowdnav_dsrnn.policies.DiffDriveAdapter` (:func:`model_policy`). Whatever it plays, a
model keeps the observation convention it was trained with, its heading rule
(:func:`with_model_convention`). Networks are wrapped in
:class:`~crowdnav_dsrnn.rl.rollout.TorchPolicyAdapter` (the mean action, hidden state kept).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any

from crowdnav_dsrnn.paths import experiment_stem, resolve_model
from crowdnav_dsrnn.policies import BASELINES, make_baseline
from crowdnav_dsrnn.sim.config import (SimConfig, from_dict, load_sim_config, to_dict, with_fidelity, with_humans,
                                       with_sensing)

BASELINE_NAMES = tuple(BASELINES)


@dataclass
class Method:
    """A resolved method: what :func:`~crowdnav_dsrnn.rl.rollout.run_episodes` and the policy
    node run."""

    policy: Any
    """An EpisodePolicy (``reset(num_envs)``, ``act(obs, done_mask)``)."""
    sim_config: SimConfig
    """The experiment it plays."""
    label: str
    """The baseline's name or the network's kind (``dsrnn``, ``rnn_attn``, ``cadrl``, ``om_sarl``, ``rgl``)."""
    description: str
    """One line for logs."""
    meta: dict[str, Any] | None = None
    """The checkpoint's metadata (:func:`~crowdnav_dsrnn.rl.checkpoint.load_policy`); None for a baseline."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Notes for an evaluation summary (the adapter used)."""
    experiment: str = "fov360"
    """The name of the experiment it plays (:func:`experiment_name`)."""


def experiment_name(given: str | os.PathLike | SimConfig | None, checkpoint: dict[str, Any] | None) -> str:
    """The name a method's experiment goes by in summaries: the ``given`` name or YAML path
    (:func:`~crowdnav_dsrnn.paths.experiment_stem`); else (None) a checkpoint's training experiment
    (``model`` if its training config names none), fov360 for a baseline (``checkpoint`` None);
    ``custom`` for a SimConfig."""
    if isinstance(given, SimConfig):
        return "custom"
    if given is not None:
        return experiment_stem(given)
    if checkpoint is None:
        return "fov360"
    return experiment_stem((checkpoint.get("config") or {}).get("experiment") or "model")


def with_model_convention(trained: SimConfig, target: SimConfig) -> SimConfig:
    """``target`` with the observation convention a model was trained with (``trained``): its
    heading rule (``fidelity.heading``), whatever the experiment or the command line asks for, so
    the network always sees the robot node's theta and the FoV the way it learned them. A
    checkpoint written before the switch existed has our rule (the default)."""
    if target.fidelity.heading == trained.fidelity.heading:
        return target
    return dataclasses.replace(target, fidelity=dataclasses.replace(target.fidelity, heading=trained.fidelity.heading))


def check_model_fits(path, trained: SimConfig, target: SimConfig) -> None:
    """A model trained with one robot cannot drive another: same kinematics and dt required
    (a holonomic model may drive a differential-drive robot through
    :class:`~crowdnav_dsrnn.policies.DiffDriveAdapter`).

    Raises
    ------
    SystemExit
        Naming the file and the mismatch (a user error of the command line).
    """
    adaptable = trained.robot.kinematics == "holonomic" and target.robot.kinematics == "diff_drive"
    if trained.robot.kinematics != target.robot.kinematics and not adaptable:
        raise SystemExit(f"error: {path} was trained with {trained.robot.kinematics} kinematics, "
                         f"the experiment uses {target.robot.kinematics}")
    if abs(trained.time_step - target.time_step) > 1e-9:
        raise SystemExit(f"error: {path} was trained with dt = {trained.time_step} s, the experiment uses "
                         f"dt = {target.time_step} s")


def model_policy(network, trained: SimConfig, sim_config: SimConfig):
    """The policy that runs ``network`` (trained on ``trained``) on ``sim_config``'s robot, the
    experiment it then plays, and notes for the summary. A holonomic model on a differential-drive
    robot goes through :class:`~crowdnav_dsrnn.policies.DiffDriveAdapter` and keeps the observation
    frame it was trained with."""
    from crowdnav_dsrnn.rl.rollout import TorchPolicyAdapter

    if trained.robot.kinematics == sim_config.robot.kinematics:
        return TorchPolicyAdapter(network), sim_config, {}
    from crowdnav_dsrnn.policies import DiffDriveAdapter

    sim_config = dataclasses.replace(sim_config, observation_frame=trained.observation_frame)
    return (DiffDriveAdapter(TorchPolicyAdapter(network, "cpu", True), sim_config), sim_config,
            {"adapter": "holonomic model on a diff-drive robot (DiffDriveAdapter)"})


def value_policy(network, meta: dict[str, Any], sim_config: SimConfig):
    """The planner that looks ahead with value ``network`` (CADRL, OM-SARL, RGL) on ``sim_config``,
    with the planner settings of its training config (``meta["config"]["planner"]``), the
    experiment it then plays and notes for the summary. On a differential-drive robot the
    planner's holonomic velocity goes through :class:`~crowdnav_dsrnn.policies.DiffDriveAdapter`."""
    from crowdnav_dsrnn.policies import DiffDriveAdapter
    from crowdnav_dsrnn.policies.value_planner import PlannerConfig, ValuePlannerPolicy

    planner = from_dict(PlannerConfig, (meta.get("config") or {}).get("planner") or {})
    extra = {"planner": to_dict(planner)}
    if sim_config.robot.kinematics == "holonomic":
        return ValuePlannerPolicy(network, sim_config, planner), sim_config, extra
    sim_config = dataclasses.replace(sim_config, observation_frame="world")
    holonomic = dataclasses.replace(sim_config, robot=dataclasses.replace(sim_config.robot, kinematics="holonomic"))
    return (DiffDriveAdapter(ValuePlannerPolicy(network, holonomic, planner), sim_config), sim_config,
            {**extra, "adapter": "holonomic planner on a diff-drive robot (DiffDriveAdapter)"})


@dataclass(frozen=True)
class MethodSource:
    """What a method spec names, read without building its policy (:func:`method_source`): for
    callers that hand the method on to another process, such as ``crowdnav graph``'s nodes."""

    spec: str
    """The baseline's name, or the checkpoint's absolute path."""
    experiment: str
    """The name of the experiment it plays by default: the stem of a model's training experiment
    (``model`` if its training config names none), fov360 for a baseline."""
    sim_config: dict[str, Any] | None
    """That experiment as the checkpoint stores it (the simulator's config as a dict); None for a
    baseline, whose fov360 is read from ``config/``."""


def method_source(spec: str | os.PathLike) -> MethodSource:
    """The baseline or checkpoint ``spec`` names (as :func:`load_method` resolves it) and the
    experiment it was trained on.

    Raises
    ------
    crowdnav_dsrnn.paths.ModelNotFoundError, crowdnav_dsrnn.rl.checkpoint.CheckpointError
        No such model file; not a checkpoint.
    """
    if str(spec) in BASELINE_NAMES:
        return MethodSource(str(spec), "fov360", None)
    from crowdnav_dsrnn.rl.checkpoint import load_checkpoint

    path = resolve_model(spec).resolve()
    payload = load_checkpoint(path)
    return MethodSource(str(path), experiment_name(None, payload), payload["sim_config"])


def load_method(spec: str | os.PathLike, experiment: str | os.PathLike | SimConfig | None = None,
                sensing: str | os.PathLike | None = None, fidelity: str | None = None,
                humans: str | None = None) -> Method:
    """The method ``spec`` names: ``orca``, ``sf``, or a checkpoint (a path, or a file in models/).

    Parameters
    ----------
    spec : the baseline name or the checkpoint (DS-RNN, RNN+Attn, or a value network of CADRL,
        OM-SARL or RGL, which plays with its planner, :func:`value_policy`).
    experiment : what it plays (a name, a YAML path or a SimConfig); default: a model's training
        experiment, fov360 for a baseline.
    sensing : a sensing model (name or YAML path) replacing the experiment's (None: keep it).
    fidelity : the reference-code switches replacing the experiment's: a preset (``ours``,
        ``reference``) or a comma-separated list of switches
        (:func:`~crowdnav_dsrnn.sim.config.fidelity_config`); None keeps the experiment's. A model
        keeps its own heading rule either way (:func:`with_model_convention`).
    humans : what the humans know of the robot (``invisible``, ``visible``, ``attentive``;
        :func:`~crowdnav_dsrnn.sim.config.with_humans`); None keeps the experiment's.

    Raises
    ------
    crowdnav_dsrnn.paths.ModelNotFoundError, crowdnav_dsrnn.rl.checkpoint.CheckpointError
        No such model file; not a checkpoint.
    SystemExit
        A model that does not fit the given experiment's robot (:func:`check_model_fits`).
    """
    def as_config(value) -> SimConfig:
        return value if isinstance(value, SimConfig) else load_sim_config(value)

    if str(spec) in BASELINE_NAMES:
        name = str(spec)
        sim_config = with_humans(with_fidelity(with_sensing(as_config(experiment if experiment is not None
                                                                      else "fov360"), sensing), fidelity), humans)
        where = experiment if isinstance(experiment, (str, os.PathLike)) else "the given experiment"
        return Method(make_baseline(name, sim_config), sim_config, name, f"{name} baseline on {where or 'fov360'}",
                      experiment=experiment_name(experiment, None))
    from crowdnav_dsrnn.rl.checkpoint import load_policy
    from crowdnav_dsrnn.rl.value_networks import VALUE_KINDS

    path = resolve_model(spec)
    network, meta = load_policy(path)
    trained = meta["sim_config"]
    target = with_humans(with_fidelity(with_sensing(trained if experiment is None else as_config(experiment), sensing),
                                       fidelity), humans)
    target = with_model_convention(trained, target)
    check_model_fits(path, trained, target)
    kind = meta["network_config"].kind
    if kind in VALUE_KINDS:
        policy, sim_config, extra = value_policy(network, meta, target)
    else:
        policy, sim_config, extra = model_policy(network, trained, target)
    return Method(policy, sim_config, kind, f"{kind} model {path}", meta, extra, experiment_name(experiment, meta))



def among_real_crowd(spec: str | os.PathLike, on_robot: Method, replay) -> Method:
    """The method ``spec`` (a baseline name or a checkpoint), resolved on its robot as ``on_robot``
    (its robot, sensing, dt and time limit are kept), among the recorded crowd ``replay`` (a
    :class:`~crowdnav_dsrnn.sim.recordings.ReplayConfig`; :func:`~crowdnav_dsrnn.sim.replay.replay_sim_config`).

    Raises
    ------
    FileNotFoundError
        The recording is missing.
    """
    from crowdnav_dsrnn.sim.replay import replay_sim_config

    return load_method(spec, replay_sim_config(on_robot.sim_config, replay), None)
