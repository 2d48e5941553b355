"""The ``crowdnav`` command line: one subcommand per task.

=============  ==================================================================
``sim``        run and render simulator episodes with a baseline or a trained model
``train``      PPO training of DS-RNN / RNN+Attn with resumable checkpoints
``train-dvl``  Deep V-Learning of the CADRL / OM-SARL / RGL value networks (imitation, then RL)
``evaluate``   the paper's protocol: a method on an experiment's test cases, summary JSON
``graph``      the whole ROS graph (three node processes) on simulator test cases
``replay``     play an MCAP bag (``graph --record``, ``ros2 bag record``) with its clock into nodes
``report``     the paper's figures and Table I from committed evaluation files
``failures``   re-play an evaluation's collisions and timeouts and classify them
``curve``      plot a training curve (progress.csv) as a PNG
``export``     ship a run's best checkpoint as models/<name>.pt with its config and curve
``demo``       the main job of the README (see :mod:`crowdnav_dsrnn.demo`)
``version``    print the package version
=============  ==================================================================
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import crowdnav_dsrnn
from crowdnav_dsrnn.argtypes import nonnegative_int, positive_int


def _version(args: argparse.Namespace) -> int:
    print(crowdnav_dsrnn.__version__)
    return 0


def make_method(spec: str, sim_config):
    """The method ``orca``, ``sf`` or a trained checkpoint, driving ``sim_config``'s robot, with
    the experiment it then plays (:func:`crowdnav_dsrnn.methods.load_method`: a model keeps its
    observation convention)."""
    from crowdnav_dsrnn.methods import load_method
    from crowdnav_dsrnn.paths import ModelNotFoundError

    try:
        return load_method(spec, sim_config)
    except ModelNotFoundError:
        raise SystemExit(f"error: policy {spec!r} is neither a baseline (orca, sf) nor an existing checkpoint "
                         f"file") from None


def _sim(args: argparse.Namespace) -> int:
    from crowdnav_dsrnn.eval.record import record_episode
    from crowdnav_dsrnn.seeds import case_seed
    from crowdnav_dsrnn.sim import render
    from crowdnav_dsrnn.sim.config import load_sim_config, with_fidelity, with_humans
    from crowdnav_dsrnn.outputs import check_output
    from crowdnav_dsrnn.sim.env import CrowdSimEnv

    check_output(args.out, kind="directory")
    method = make_method(args.policy, with_humans(with_fidelity(load_sim_config(args.experiment), args.fidelity),
                                                  args.humans))
    # The episodes play what the method resolved to (a model's heading rule, its observation frame).
    env = CrowdSimEnv(method.sim_config)
    policy = method.policy
    out = Path(args.out)
    print(f"{'case':>6s} {'seed':>6s} {'outcome':>10s} {'time (s)':>9s} {'return':>8s}")
    for k in range(args.episodes):
        case = args.first_case + k
        seed = case_seed(case)
        ep = record_episode(env, policy, seed)
        print(f"{case:6d} {seed:6d} {ep.outcome:>10s} {ep.time:9.2f} {ep.ret:8.2f}")
        title = f"{args.experiment} / {args.policy if args.policy in ('orca', 'sf') else Path(args.policy).stem}" \
                f" / case {case}: {ep.outcome}"
        stem = out / f"{args.experiment}_{Path(args.policy).stem}_case{case}"
        if not args.no_png:
            print(f"       wrote {render.save_png(ep.frames, stem.with_suffix('.png'), title)}")
        if args.gif:
            print(f"       wrote {render.save_gif(ep.frames, stem.with_suffix('.gif'), title, stride=args.gif_stride)}")
    return 0


def _curve(args: argparse.Namespace) -> int:
    from crowdnav_dsrnn.eval.curves import plot_training_curve

    run = Path(args.run)
    csv_path = run / "progress.csv" if run.is_dir() else run
    from crowdnav_dsrnn.outputs import check_output

    out = check_output(Path(args.out) if args.out else csv_path.with_suffix(".png"), kind="png", inputs=[csv_path])
    print(f"wrote {plot_training_curve(csv_path, out, args.title)}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from crowdnav_dsrnn.demo import main as demo_main

    return demo_main(args)


def _main_deploy(args) -> int:
    """``crowdnav deploy`` with the ROS graph (imported only when a closed loop runs) as its runner."""
    from crowdnav_dsrnn.eval.deploy import main_deploy

    def closed_loop(**kwargs):
        from crowdnav_dsrnn.graph import closed_loop_summary

        return closed_loop_summary(**kwargs)

    return main_deploy(args, closed_loop=closed_loop)


def _register(subparsers, name: str, add_arguments, run, help_text: str) -> None:
    """Subcommand ``name`` with the arguments ``add_arguments(parser)`` declares, run by ``run(args)``."""
    command = subparsers.add_parser(name, help=help_text)
    add_arguments(command)
    command.set_defaults(func=run)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    from crowdnav_dsrnn.eval.evaluate import FIDELITY_HELP, HUMANS_HELP
    from crowdnav_dsrnn.sim.config import HUMAN_AWARENESS

    parser = argparse.ArgumentParser(prog="crowdnav", description="Robot crowd navigation with DS-RNN.")
    # Read by main() wherever it stands; declared here so that --help lists it.
    parser.add_argument("--debug", action="store_true", help="show the traceback of a user error")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    version = subparsers.add_parser("version", help="print the package version")
    version.set_defaults(func=_version)

    sim = subparsers.add_parser("sim", help="run and render simulator episodes (test cases)")
    sim.add_argument("--experiment", default="fov360",
                     help="experiment name (fov90, fov180, fov360, group10, group15, group20) or YAML path")
    sim.add_argument("--policy", default="orca", help="orca, sf, or the path of a trained model")
    sim.add_argument("--fidelity", help=FIDELITY_HELP)
    sim.add_argument("--humans", choices=HUMAN_AWARENESS, help=HUMANS_HELP)
    sim.add_argument("--episodes", type=positive_int, default=1, help="number of test cases to run")
    sim.add_argument("--first-case", type=nonnegative_int, default=0, help="first test case k (seed 1000 + k)")
    sim.add_argument("--out", default="outputs/sim", help="directory for PNG/GIF files")
    sim.add_argument("--gif", action="store_true", help="also write an animated GIF per episode")
    sim.add_argument("--gif-stride", type=positive_int, default=1, help="use every n-th step in GIFs")
    sim.add_argument("--no-png", action="store_true", help="do not write the PNG of the final frame")
    sim.set_defaults(func=_sim)

    subparsers.add_parser(
        "train", help="train DS-RNN / RNN+Attn with PPO (crowdnav train --help for options)")
    subparsers.add_parser(
        "train-dvl", help="train CADRL / OM-SARL / RGL by Deep V-Learning (crowdnav train-dvl --help for options)")

    from crowdnav_dsrnn.eval.deploy import add_deploy_arguments
    from crowdnav_dsrnn.eval.evaluate import add_evaluate_arguments, add_merge_arguments, main_evaluate, main_merge
    from crowdnav_dsrnn.eval.failures import add_failures_arguments, main_failures
    from crowdnav_dsrnn.eval.lidar_detector import add_lidar_detector_arguments, main_lidar_detector
    from crowdnav_dsrnn.eval.perception_fit import add_perception_fit_arguments, main_perception_fit
    from crowdnav_dsrnn.eval.real_crowds import add_real_crowds_arguments, main_real_crowds
    from crowdnav_dsrnn.eval.reference import add_reference_arguments, main_reference
    from crowdnav_dsrnn.eval.report import add_report_arguments, main_report
    from crowdnav_dsrnn.eval.seen import add_seen_arguments, main_seen
    from crowdnav_dsrnn.eval.shipping import add_export_arguments, main_export
    from crowdnav_dsrnn.graph import add_graph_arguments, main_graph
    from crowdnav_dsrnn.replay import add_replay_arguments, main_replay

    for command in (
        ("evaluate", add_evaluate_arguments, main_evaluate,
         "run a method on an experiment's test cases, write a summary JSON"),
        ("graph", add_graph_arguments, main_graph,
         "the whole ROS graph (three node processes) on simulator test cases"),
        ("replay", add_replay_arguments, main_replay,
         "play an MCAP bag with its clock into running nodes "
         "(ros2 bag play --clock)"),
        ("report", add_report_arguments, main_report,
         "Fig. 5/6/7 and Table I from results/<experiment>/<method>.json"),
        ("perception-fit", add_perception_fit_arguments, main_perception_fit,
         "fit the simulator's sensing model to perception_node "
         "on the synthetic camera (writes config/sensing/d435_fitted.yaml)"),
        ("deploy", add_deploy_arguments, _main_deploy,
         "the TurtleBot deployment evaluation: sim, sim_noise and the "
         "real-time closed loop (results/deploy/)"),
        ("merge", add_merge_arguments, main_merge,
         "one summary of an evaluation run in pieces on consecutive cases"),
        ("reference", add_reference_arguments, main_reference,
         "the paper's grid under the reference code's rules "
         "(results/reference/<experiment>/<method>.json)"),
        ("seen", add_seen_arguments, main_seen,
         "the paper's grid among humans who see the robot "
         "(results/humans/<mode>/<experiment>/<method>.json)"),
        ("real-crowds", add_real_crowds_arguments, main_real_crowds,
         "every shipped method among the recorded ETH/UCY pedestrians "
         "(results/real/<scene>/<method>.json)"),
        ("lidar-detector", add_lidar_detector_arguments, main_lidar_detector,
         "train the 2D-lidar people detector on simulated scans and measure it on held-out ones "
         "(models/lidar_people_<profile>.json, results/lidar_detector/)"),
        ("failures", add_failures_arguments, main_failures,
         "re-play an evaluation's collisions and timeouts and classify them"),
        ("export", add_export_arguments, main_export, "ship a run's best checkpoint with its config and curve"),
    ):
        _register(subparsers, *command)

    curve = subparsers.add_parser("curve", help="plot a run's training curve (progress.csv) as a PNG")
    curve.add_argument("run", help="run directory or progress.csv")
    curve.add_argument("--out", help="PNG path (default: next to the CSV)")
    curve.add_argument("--title", help="figure title")
    curve.set_defaults(func=_curve)

    demo = subparsers.add_parser("demo", help="the README's main job")
    demo.add_argument("--episodes", type=positive_int, default=20, help="test cases run through the ROS graph")
    demo.add_argument("--sim-episodes", type=positive_int, default=100,
                      help="test cases per experiment in the batched simulator")
    demo.add_argument("--out", default="outputs/demo", help="output directory")
    demo.set_defaults(func=_demo)
    return parser


USAGE_ERROR = 2
"""Exit code of a user error (a bad option, file or config value), as argparse's own."""


def user_error_message(exc: BaseException) -> str | None:
    """One line for an exception that a user's input causes, or None for a bug.

    User errors: invalid values (``ValueError``, which config validation and
    :class:`~crowdnav_dsrnn.rl.checkpoint.CheckpointError` are), files that cannot be read or
    written (``OSError``), malformed YAML, and ``SystemExit("error: ...")``.
    """
    import yaml

    if isinstance(exc, SystemExit):
        return exc.code if isinstance(exc.code, str) else None
    if isinstance(exc, OSError) and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror or exc}"
    if isinstance(exc, yaml.YAMLError):
        mark = getattr(exc, "problem_mark", None)
        where = f"{mark.name}:{mark.line + 1}: " if mark is not None else ""
        return f"{where}malformed YAML: {getattr(exc, 'problem', None) or exc}"
    if isinstance(exc, (ValueError, OSError)):
        return str(exc)
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Run the subcommand named in ``argv`` (default: ``sys.argv[1:]``); return its exit code.

    A user error ends in one line on stderr and exit code 2; ``--debug`` (anywhere in ``argv``)
    shows its traceback instead.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    try:
        if argv[:1] == ["train"]:
            # `train` owns its options (argparse.REMAINDER cannot pass a leading "--help" through).
            from crowdnav_dsrnn.rl.ppo import main_train

            return main_train(argv[1:])
        if argv[:1] == ["train-dvl"]:
            from crowdnav_dsrnn.rl.dvl import main_train_dvl

            return main_train_dvl(argv[1:])
        args = build_parser().parse_args(argv)
        return args.func(args)
    except (SystemExit, Exception) as exc:
        message = None if debug else user_error_message(exc)
        if message is None:
            raise
        message = " ".join(message.removeprefix("error: ").split())
        print(f"crowdnav {argv[0] if argv else ''}: error: {message} (--debug shows the traceback)",
              file=sys.stderr)
        return USAGE_ERROR


if __name__ == "__main__":
    sys.exit(main())
