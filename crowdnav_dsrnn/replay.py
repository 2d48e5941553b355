"""``crowdnav replay BAG``: play an MCAP bag, with its clock, into running nodes (``ros2 bag play``
is not on PyPI; on a ROS install ``ros2 bag play BAG --clock`` does the same for a bag without a
/clock topic, and ``ros2 bag play BAG`` for one with it).

So a bag recorded on the robot (``ros2 bag record -s mcap``, or ``crowdnav graph --record``)
re-runs offline through perception_node and policy_node (started with ``use_sim_time:=true``):
``--topics`` / ``--exclude`` choose what plays, ``--remap`` renames, ``--rate`` paces (0: as fast
as possible), and ``--answer-topics /cmd_vel /crowdnav/goal_status`` plays in lockstep with the
nodes' answers (:class:`crowdnav_dsrnn.bags.Playlist`); ``--start-paused`` waits for a call of
``/crowdnav_replay/resume``. ``--info`` lists the bag's topics.
"""

from __future__ import annotations

import sys
from pathlib import Path

from crowdnav_dsrnn import bags


def add_replay_arguments(parser) -> None:
    """Arguments of ``crowdnav replay``."""
    from crowdnav_dsrnn.argtypes import finite_float

    parser.add_argument("bag", type=Path, help="the .mcap file")
    parser.add_argument("--info", action="store_true", help="list the bag's topics, types and counts, then exit")
    parser.add_argument("--rate", type=finite_float, default=1.0,
                        help="times the recorded pace (default 1; 0 = as fast as possible, or as the nodes answer)")
    parser.add_argument("--topics", nargs="+", default=(), metavar="TOPIC", help="play only these topics")
    parser.add_argument("--exclude", nargs="+", default=(), metavar="TOPIC", help="do not play these topics")
    parser.add_argument("--remap", nargs="+", default=(), metavar="FROM:=TO", help="publish FROM under the name TO")
    parser.add_argument("--answer-topics", nargs="+", default=(), metavar="TOPIC",
                        help="lockstep: before each message, wait until the nodes have published on each TOPIC as "
                             "many messages as the bag holds before it (these are not played), e.g. /cmd_vel "
                             "/crowdnav/goal_status")
    parser.add_argument("--answer-timeout", type=finite_float, default=10.0,
                        help="wall seconds to wait for one answer before going on (default 10)")
    parser.add_argument("--wait-subscribers", nargs="+", default=(), metavar="TOPIC",
                        help="start once each of these (published) topics has a subscriber")
    parser.add_argument("--start-paused", action="store_true",
                        help="wait for a call of /crowdnav_replay/resume (std_srvs/srv/Trigger) before playing")
    parser.add_argument("--domain-id", type=int, help="ROS domain (default: ROS_DOMAIN_ID)")


def format_info(reader: bags.BagReader) -> str:
    """The bag's topics, one line each (``ros2 bag info``'s content)."""
    width = max(len(t) for t in reader.topics) if reader.topics else 5
    lines = [f"{reader.path}: {sum(t.count for t in reader.topics.values())} messages"]
    for name, topic in sorted(reader.topics.items()):
        qos = ", ".join(sorted({f"{q.reliability}/{q.durability}" for q in topic.offered_qos})) or "QoS unknown"
        lines.append(f"  {name:<{width}s} {topic.count:7d}  {topic.type_name}  ({qos})")
    return "\n".join(lines)


def main_replay(args) -> int:
    """``crowdnav replay``: validate the bag and the options (one-line errors), then play."""
    if args.rate < 0.0:
        raise ValueError(f"--rate must be >= 0, got {args.rate:g}")
    if args.answer_timeout <= 0.0:
        raise ValueError(f"--answer-timeout must be > 0, got {args.answer_timeout:g}")
    with bags.BagReader(args.bag) as reader:
        if args.info:
            print(format_info(reader))
            return 0
        playlist = bags.Playlist(reader.topics, only=args.topics, exclude=args.exclude,
                                 remaps=[bags.parse_remap(r) for r in args.remap], answer_topics=args.answer_topics)
        published = {p.name for p in playlist.played.values()} | {bags.CLOCK_TOPIC}
        missing = sorted(bags.absolute(t) for t in args.wait_subscribers if bags.absolute(t) not in published)
        if missing:
            raise ValueError(f"--wait-subscribers names topics that are not played: {', '.join(missing)}")
        for played in playlist.played.values():
            bags.message_class(played.type_name)  # a type that is not installed fails here, in one line
        stats = _play(playlist, reader, args)
    if stats is None:
        print("replay interrupted", file=sys.stderr)
        return 130
    print(f"played {stats['messages']} messages on {len(playlist.played)} topics"
          + "".join(f"; {a['answers']} answers on {topic} (bag: {a['expected']}, missed: {a['missed']})"
                    for topic, a in stats["answers"].items()))
    return 0


def _play(playlist: bags.Playlist, reader: bags.BagReader, args) -> dict | None:
    """Play in a ROS context of its own; None if interrupted (Ctrl-C)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from crowdnav_dsrnn.nodes.bag import BagPlayer, play

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=args.domain_id)
    player = BagPlayer(playlist, start_paused=args.start_paused, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(player)
    try:
        return play(player, executor, reader, rate=args.rate, wait_subscribers=args.wait_subscribers,
                    answer_timeout=args.answer_timeout)
    except (KeyboardInterrupt, ExternalShutdownException):
        return None
    finally:
        executor.shutdown()
        player.destroy_node()
        rclpy.try_shutdown(context=context)
