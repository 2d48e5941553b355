"""Bags: ROS 2 messages in an MCAP file laid out as rosbag2's MCAP storage lays them out, and back.

No rclpy here: messages stay CDR bytes (a raw subscription gives them, a publisher takes them);
the node side is :mod:`crowdnav_dsrnn.nodes.bag`.

Layout (the MCAP ``ros2`` profile, which ``ros2 bag record -s mcap`` writes and ``ros2 bag
play`` reads):

- one Schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data the message
  definition with its dependencies (:func:`message_definition`);
- one Channel per topic (absolute name): message encoding ``cdr``, metadata
  ``offered_qos_profiles``, the publishers' QoS as rosbag2's YAML (:func:`qos_to_yaml`);
- Messages: the CDR bytes, ``log_time`` and ``publish_time`` in integer nanoseconds.

:class:`Playlist` is the player's logic: which topics play under which names, in which order,
when (a rate factor on the log time), whether /clock comes from the bag or is made from the log
time, and, in lockstep replay, how many answers the running nodes must have given before the next
message goes out.
"""

from __future__ import annotations

import bisect
import importlib
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

CLOCK_TOPIC = "/clock"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
PROFILE = "ros2"
DEFINITION_SEPARATOR = "=" * 80
"""Line between a type's definition and each of its dependencies' (``MSG: pkg/Type`` follows)."""
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}
"""rosbag2's YAML for an infinite deadline, lifespan or lease (RMW_DURATION_INFINITE)."""


class BagError(ValueError):
    """A file that is not a bag this module can read or play; the message names the file."""


# -- message types --------------------------------------------------------------------------------
def type_name(msg_type: type) -> str:
    """``pkg/msg/Type`` of a generated message class (rosbag2's topic type)."""
    package = msg_type.__module__.split(".")[0]
    return f"{package}/msg/{msg_type.__name__}"


def message_class(name: str) -> type:
    """The message class of ``pkg/msg/Type`` (or ``pkg/Type``); BagError if it is not installed."""
    parts = name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise BagError(f"{name!r} is not a message type name (pkg/msg/Type)")
    package, _, type_ = parts
    try:
        return getattr(importlib.import_module(f"{package}.msg"), type_)
    except (ImportError, AttributeError):
        raise BagError(f"message type {name} is not installed (no {package}.msg.{type_})") from None


_IDL_TO_MSG = {"boolean": "bool", "octet": "byte", "float": "float32", "double": "float64"}
_SEQUENCE = re.compile(r"^sequence<(.+?)(?:, (\d+))?>$")
_ARRAY = re.compile(r"^(.+)\[(\d+)\]$")


def _msg_field_type(idl: str) -> tuple[str, str | None]:
    """(the .msg spelling, the nested ``pkg/Type`` or None) of a rosidl field type string."""
    suffix = ""
    match = _SEQUENCE.match(idl)
    if match:
        idl, bound = match.group(1), match.group(2)
        suffix = f"[<={bound}]" if bound else "[]"
    else:
        match = _ARRAY.match(idl)
        if match:
            idl, suffix = match.group(1), f"[{match.group(2)}]"
    nested = idl if "/" in idl else None
    return _IDL_TO_MSG.get(idl, idl) + suffix, nested


def message_definition(msg_type: type) -> str:
    """The ``ros2msg`` schema text of a message class: its fields, then for each nested type (in
    the order first met) a separator line, ``MSG: pkg/Type`` and that type's fields.

    Built from the class's own field list, so it needs no .msg files (which a pip install of the
    wheels has in ``<prefix>/share`` and a ROS install in ``/opt/ros/<distro>/share``); comments
    and constants are left out, decoders do not need them.
    """
    sections, seen, queue = [], {type_name(msg_type)}, [msg_type]
    while queue:
        current = queue.pop(0)
        lines = []
        for field_name, idl in current.get_fields_and_field_types().items():
            spelled, nested = _msg_field_type(idl)
            lines.append(f"{spelled} {field_name}")
            if nested is not None:
                package, type_ = nested.split("/")
                full = f"{package}/msg/{type_}"
                if full not in seen:
                    seen.add(full)
                    queue.append(message_class(full))
        body = "\n".join(lines)
        if current is msg_type:
            sections.append(body)
        else:
            package = current.__module__.split(".")[0]
            sections.append(f"{DEFINITION_SEPARATOR}\nMSG: {package}/{current.__name__}\n{body}")
    return "\n".join(sections) + "\n"


# -- QoS --------------------------------------------------------------------------------------------
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}


@dataclass(frozen=True)
class TopicQos:
    """The QoS policies of one endpoint that decide whether publishers and subscriptions match
    (names as rosbag2 and ``ros2 topic info -v`` write them)."""

    reliability: str = "reliable"
    """reliable | best_effort (| system_default, unknown, best_available as recorded)."""
    durability: str = "volatile"
    """volatile | transient_local (| system_default, unknown, best_available as recorded)."""
    history: str = "keep_last"
    """keep_last | keep_all (| system_default, unknown)."""
    depth: int = 10
    """History depth (keep_last)."""


def qos_from_enums(reliability: int, durability: int, history: int, depth: int) -> TopicQos:
    """A :class:`TopicQos` from the RMW enums' integers (what rclpy's QoSProfile holds)."""
    return TopicQos(reliability=_RELIABILITY.get(int(reliability), "unknown"),
                    durability=_DURABILITY.get(int(durability), "unknown"),
                    history=_HISTORY.get(int(history), "unknown"), depth=int(depth))


def _policy(value: Any, names: dict[int, str], what: str) -> str:
    """A policy as rosbag2 writes it: a name (metadata version 9 on) or the RMW enum's integer."""
    if isinstance(value, bool):
        raise BagError(f"offered_qos_profiles: invalid {what} {value!r}")
    if isinstance(value, int):
        if value not in names:
            raise BagError(f"offered_qos_profiles: unknown {what} {value}")
        return names[value]
    if isinstance(value, str) and value in names.values():
        return value
    raise BagError(f"offered_qos_profiles: unknown {what} {value!r}")


def qos_to_yaml(profiles: Sequence[TopicQos]) -> str:
    """The channel metadata ``offered_qos_profiles``: a YAML list in rosbag2's format (policy names;
    deadline, lifespan and lease infinite, liveliness automatic)."""
    return yaml.safe_dump([{"history": p.history, "depth": int(p.depth), "reliability": p.reliability,
                            "durability": p.durability, "deadline": INFINITE_DURATION,
                            "lifespan": INFINITE_DURATION, "liveliness": "automatic",
                            "liveliness_lease_duration": INFINITE_DURATION,
                            "avoid_ros_namespace_conventions": False} for p in profiles], sort_keys=False)


def qos_from_yaml(text: str) -> tuple[TopicQos, ...]:
    """The profiles of an ``offered_qos_profiles`` value (names or, from older rosbag2, integers)."""
    if not text.strip():
        return ()
    try:
        entries = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagError(f"offered_qos_profiles is not YAML: {exc}") from None
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise BagError("offered_qos_profiles is not a list of QoS profiles")
    return tuple(TopicQos(reliability=_policy(e.get("reliability", "reliable"), _RELIABILITY, "reliability"),
                          durability=_policy(e.get("durability", "volatile"), _DURABILITY, "durability"),
                          history=_policy(e.get("history", "keep_last"), _HISTORY, "history"),
                          depth=int(e.get("depth", 0) or 0))
                 for e in entries)


def playback_qos(offered: Sequence[TopicQos]) -> TopicQos:
    """What a player offers for a topic recorded with ``offered`` (rosbag2's rule): the recorded
    reliability and durability when all publishers agreed on them, otherwise reliable and
    volatile; depth the largest recorded (10 when none is known)."""
    known = [p for p in offered if p.reliability in ("reliable", "best_effort")
             and p.durability in ("volatile", "transient_local")]
    depth = max([p.depth for p in offered if p.history == "keep_last"] + [0]) or 10
    if known and len(known) == len(offered) and len({(p.reliability, p.durability) for p in known}) == 1:
        return TopicQos(known[0].reliability, known[0].durability, "keep_last", depth)
    return TopicQos(depth=depth)


# -- files ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BagTopic:
    """One recorded topic."""

    name: str
    """Absolute topic name."""
    type_name: str
    """``pkg/msg/Type``."""
    offered_qos: tuple[TopicQos, ...] = ()
    """The recorded publishers' QoS."""
    count: int = 0
    """Number of messages."""


@dataclass(frozen=True)
class BagMessage:
    """One recorded message."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    """CDR, as rclpy.serialization.serialize_message gives it."""


class BagWriter:
    """Writes a bag (see the module docstring); use as a context manager or call :meth:`close`.

    Parameters
    ----------
    path : the .mcap file (created or overwritten; its directory must exist).
    library : the writer's name in the file header.
    """

    def __init__(self, path: str | Path, library: str = "crowdnav_dsrnn"):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=library)
        # What rosbag2 writes beside its topics; `ros2 bag info` reports the distro from it.
        self._writer.add_metadata("rosbag2", {"ROS_DISTRO": "jazzy"})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        """Messages written per topic."""

    def add_topic(self, topic: str, msg_type: type, offered_qos: Sequence[TopicQos]) -> None:
        """Register ``topic`` (absolute name) with its type and the QoS its publishers offer."""
        name = type_name(msg_type)
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(name, SCHEMA_ENCODING,
                                                               message_definition(msg_type).encode())
        self._channels[topic] = self._writer.register_channel(
            topic, MESSAGE_ENCODING, self._schemas[name], {"offered_qos_profiles": qos_to_yaml(offered_qos)})
        self.counts[topic] = 0

    def has_topic(self, topic: str) -> bool:
        return topic in self._channels

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one message of a registered topic."""
        self._writer.add_message(self._channels[topic], log_time=int(log_time_ns), data=bytes(data),
                                 publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
                                 sequence=self.counts[topic])
        self.counts[topic] += 1

    def close(self) -> None:
        """Write the summary (index, statistics) and close the file."""
        if self._file.closed:
            return
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class BagReader:
    """Reads a bag written by :class:`BagWriter` or by ``ros2 bag record -s mcap``.

    Raises
    ------
    OSError
        The file cannot be opened.
    BagError
        It is not an MCAP file, or not a ROS 2 one (CDR messages, ros2msg schemas).
    """

    def __init__(self, path: str | Path):
        from mcap.exceptions import McapError
        from mcap.reader import make_reader

        self.path = Path(path)
        self._file = open(self.path, "rb")
        self.topics: dict[str, BagTopic] = {}
        """Absolute topic name -> :class:`BagTopic`."""
        try:
            self._reader = make_reader(self._file)
            summary = self._reader.get_summary()
            if summary is None:  # a file written without its summary section: scan it
                channels, counts = {}, {}
                for schema, channel, _ in self._reader.iter_messages(log_time_order=False):
                    channels[channel.id] = (schema, channel)
                    counts[channel.id] = counts.get(channel.id, 0) + 1
            else:
                channels = {cid: (summary.schemas.get(c.schema_id), c) for cid, c in summary.channels.items()}
                stats = summary.statistics
                counts = dict(stats.channel_message_counts) if stats is not None else {}
            for channel_id, (schema, channel) in channels.items():
                if channel.message_encoding != MESSAGE_ENCODING or schema is None:
                    raise BagError(f"{self.path}: topic {channel.topic} is not a ROS 2 topic (message encoding "
                                   f"{channel.message_encoding!r}); only CDR bags (ros2 bag -s mcap) play")
                try:
                    qos = qos_from_yaml(channel.metadata.get("offered_qos_profiles", ""))
                except BagError as exc:
                    raise BagError(f"{self.path}: topic {channel.topic}: {exc}") from None
                self.topics[channel.topic] = BagTopic(channel.topic, schema.name, qos, counts.get(channel_id, 0))
        except McapError as exc:
            self._file.close()
            raise BagError(f"{self.path}: not a readable MCAP file ({exc})") from None
        except BagError:
            self._file.close()
            raise

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """The messages of ``topics`` (default all) in log-time order."""
        selected = None if topics is None else list(topics)
        for _, channel, message in self._reader.iter_messages(topics=selected, log_time_order=True):
            yield BagMessage(channel.topic, message.log_time, message.publish_time, message.data)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# -- playing --------------------------------------------------------------------------------------
def absolute(topic: str) -> str:
    """A topic name as bags store it (with the leading slash)."""
    return topic if topic.startswith("/") else "/" + topic


def parse_remap(text: str) -> tuple[str, str]:
    """``FROM:=TO`` (ros2 bag play's --remap syntax) as two absolute names; BagError otherwise."""
    source, sep, target = text.partition(":=")
    if not sep or not source or not target:
        raise BagError(f"remap {text!r} is not FROM:=TO")
    return absolute(source), absolute(target)


@dataclass(frozen=True)
class PlayedTopic:
    """A bag topic as the player publishes it."""

    source: str
    """Name in the bag."""
    name: str
    """Name it is published under (after remaps)."""
    type_name: str
    qos: TopicQos


@dataclass
class Playlist:
    """What a replay plays, and when (see the module docstring).

    Parameters
    ----------
    topics : the bag's topics (:attr:`BagReader.topics`).
    only : play only these topics (bag names; default all).
    exclude : never play these.
    remaps : (bag name, published name) pairs.
    answer_topics : lockstep replay: the topics the running nodes answer on (e.g. /cmd_vel, and
        /crowdnav/goal_status, with which the policy acknowledges a goal before the simulator
        sends the episode's first state). They are not played; before each message the player
        waits until the nodes have published on each as many messages as the bag holds between
        the first played message and that one (:meth:`answers_due`). What the nodes published
        before the first played message (their start-up) is not counted on either side.
    """

    topics: dict[str, BagTopic]
    only: Sequence[str] = ()
    exclude: Sequence[str] = ()
    remaps: Sequence[tuple[str, str]] = ()
    answer_topics: Sequence[str] = ()
    played: dict[str, PlayedTopic] = field(init=False)
    """Bag name -> how it is played."""
    _answer_times: dict[str, list[int]] = field(init=False, default_factory=dict)
    _start_ns: int | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        only = [absolute(t) for t in self.only]
        self.answer_topics = tuple(dict.fromkeys(absolute(t) for t in self.answer_topics))
        exclude = {absolute(t) for t in self.exclude} | set(self.answer_topics)
        named = set(only) | exclude | {source for source, _ in self.remaps}
        unknown = sorted(named - set(self.topics))
        if unknown:
            raise BagError(f"not in the bag: {', '.join(unknown)} (it has {', '.join(sorted(self.topics))})")
        remap = dict(self.remaps)
        self.played = {name: PlayedTopic(name, remap.get(name, name), topic.type_name,
                                         playback_qos(topic.offered_qos))
                       for name, topic in sorted(self.topics.items())
                       if (not only or name in only) and name not in exclude}
        if not self.played:
            raise BagError("no topic left to play")
        clocks = [p.source for p in self.played.values() if p.name == CLOCK_TOPIC]
        if clocks and self.topics[clocks[0]].type_name != CLOCK_TYPE:
            raise BagError(f"{clocks[0]} is played as {CLOCK_TOPIC} but is a {self.topics[clocks[0]].type_name}")

    @property
    def bag_clock(self) -> bool:
        """The bag's own /clock is played: it is the clock. Otherwise the player publishes /clock
        from the log time (``ros2 bag play --clock``)."""
        return any(p.name == CLOCK_TOPIC for p in self.played.values())

    def set_answers(self, log_times_ns: dict[str, Iterable[int]], start_ns: int) -> None:
        """The log times of the bag's messages on each answer topic, and the first played
        message's log time (the answers before it are the nodes' start-up)."""
        self._answer_times = {topic: sorted(int(t) for t in log_times_ns.get(topic, ()))
                              for topic in self.answer_topics}
        self._start_ns = int(start_ns)

    def answers_due(self, log_time_ns: int) -> dict[str, int]:
        """Answer topic -> how many answers the bag holds from the first played message until just
        before ``log_time_ns``: the nodes must have given as many before that message plays."""
        if self._start_ns is None:
            raise RuntimeError("set_answers() first")
        return {topic: bisect.bisect_left(times, int(log_time_ns)) - bisect.bisect_left(times, self._start_ns)
                for topic, times in self._answer_times.items()}

    def answers_total(self) -> dict[str, int]:
        """Answer topic -> all the answers the bag holds from the first played message on."""
        return self.answers_due(2**63 - 1)


def due_wall_time(log_time_ns: int, first_log_time_ns: int, start_wall: float, rate: float) -> float:
    """When (wall seconds, the clock of ``start_wall``) a message is due at ``rate`` times the
    recorded pace; ``rate`` 0 plays as fast as it can (everything is due at once)."""
    if rate <= 0.0:
        return start_wall
    return start_wall + (int(log_time_ns) - int(first_log_time_ns)) / 1e9 / rate


def bag_time_at(wall: float, first_log_time_ns: int, start_wall: float, rate: float) -> int:
    """The bag's log time (ns) that the wall time ``wall`` plays at ``rate`` > 0."""
    return int(first_log_time_ns) + int(round((wall - start_wall) * rate * 1e9))
