"""Recording and playing bags on a ROS graph: the rclpy side of :mod:`crowdnav_dsrnn.bags`.

:class:`BagRecorder` subscribes raw (CDR bytes, no deserialisation) to a list of topics on a node
of the caller's and writes every message to a :class:`~crowdnav_dsrnn.bags.BagWriter`. A
message's log time is its DDS source timestamp, the publisher's send time: on one host it orders
the graph's messages by cause and effect (a command after the state it answers), which the
receive times of a busy recorder do not.

:class:`BagPlayer` publishes a :class:`~crowdnav_dsrnn.bags.Playlist` from a bag (raw bytes,
the recorded QoS) at a rate factor, with its clock, optionally in lockstep with the answers of the
running nodes.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from crowdnav_dsrnn import bags
from crowdnav_dsrnn import ros_interface as ri

RECORD_DEPTH = 1000
"""History depth of the recorder's subscriptions: a recorder that falls behind loses nothing."""
CLOCK_HZ = 40.0
"""Rate of the made-up /clock while a paced replay waits for its next message (ros2 bag play --clock's default)."""
ACK_TIMEOUT_S = 5.0
"""Wall seconds the player waits at the end for its reliable messages to be acknowledged."""

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def to_rclpy_qos(profile: bags.TopicQos) -> QoSProfile:
    """The rclpy profile of a (playable) :class:`~crowdnav_dsrnn.bags.TopicQos`."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(1, profile.depth),
                      reliability=_RELIABILITY[profile.reliability], durability=_DURABILITY[profile.durability])


def from_rclpy_qos(profile: QoSProfile) -> bags.TopicQos:
    """A publisher's offered profile (as ``get_publishers_info_by_topic`` reports it) for a bag."""
    return bags.qos_from_enums(profile.reliability, profile.durability, profile.history, profile.depth)


class BagRecorder:
    """Records ``topics`` seen by ``node`` into ``writer`` (the caller spins the node).

    Parameters
    ----------
    node : the node that subscribes.
    writer : an open :class:`~crowdnav_dsrnn.bags.BagWriter` (the caller closes it).
    topics : (absolute name, message class, QoS) per topic: the QoS the publishers offer, so that
        the subscription matches them (a TRANSIENT_LOCAL one also gets what was latched before);
        its depth is raised to :data:`RECORD_DEPTH`.
    """

    def __init__(self, node: Node, writer: bags.BagWriter, topics: Sequence[tuple[str, type, QoSProfile]]):
        self._node = node
        self._writer = writer
        self._types = {}
        self._subscriptions = []
        for name, msg_type, qos_profile in topics:
            profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(RECORD_DEPTH, qos_profile.depth),
                                 reliability=qos_profile.reliability, durability=qos_profile.durability)
            self._types[name] = msg_type
            self._subscriptions.append(node.create_subscription(
                msg_type, name, lambda data, info, name=name: self._on_message(name, data, info), profile, raw=True))

    def connected(self, topics: Sequence[str]) -> bool:
        """Every subscription of ``topics`` (absolute names) has matched a publisher."""
        wanted = set(topics)
        return all(sub.get_publisher_count() > 0 for sub in self._subscriptions if sub.topic_name in wanted)

    @property
    def counts(self) -> dict[str, int]:
        """Messages recorded per topic (topics without any are absent)."""
        return {name: count for name, count in self._writer.counts.items() if count}

    def _on_message(self, topic: str, data: bytes, info: dict) -> None:
        if not self._writer.has_topic(topic):
            # The channel is written with the first message: by then its publishers are known.
            offered = [from_rclpy_qos(p.qos_profile) for p in self._node.get_publishers_info_by_topic(topic)]
            self._writer.add_topic(topic, self._types[topic], offered)
        sent = int(info.get("source_timestamp") or 0)
        received = int(info.get("received_timestamp") or 0) or time.time_ns()
        self._writer.write(topic, data, sent or received, sent or received)

    def destroy(self) -> None:
        for subscription in self._subscriptions:
            self._node.destroy_subscription(subscription)
        self._subscriptions = []


class BagPlayer(Node):
    """Publishes a playlist's topics (and /clock made from the log time, unless the bag's own is
    played); counts the running nodes' answers on the playlist's answer topics.

    Parameters
    ----------
    playlist : what to play (:class:`~crowdnav_dsrnn.bags.Playlist`).
    start_paused : wait for a call of the ``~/resume`` service (std_srvs/Trigger) before playing,
        as ``ros2 bag play --start-paused`` does: a subscription counted on this side may not yet
        know the player on its own, and would lose the first messages; whoever started the nodes
        can check that and resume.
    """

    def __init__(self, playlist: bags.Playlist, start_paused: bool = False, **kwargs):
        super().__init__("crowdnav_replay", **kwargs)
        self.playlist = playlist
        self.paused = start_paused
        if start_paused:
            self.create_service(Trigger, "~/resume", self._on_resume)
        self._outputs = {}
        for source, played in playlist.played.items():
            self._outputs[source] = self.create_publisher(bags.message_class(played.type_name), played.name,
                                                          to_rclpy_qos(played.qos))
        self._clock_pub = None
        if not playlist.bag_clock:
            self._clock_pub = self.create_publisher(Clock, ri.CLOCK, QoSProfile(depth=10))
        self._clock_ns = -1
        self.answers = {topic: 0 for topic in playlist.answer_topics}
        """Answers received per answer topic (since :meth:`reset_answers`)."""
        # VOLATILE whatever the publisher offers: a latched value from before the replay is no answer.
        for topic in playlist.answer_topics:
            self.create_subscription(bags.message_class(playlist.topics[topic].type_name), topic,
                                     lambda _data, topic=topic: self._on_answer(topic), QoSProfile(depth=100),
                                     raw=True)

    def _on_resume(self, _request, response):
        response.success, response.message = self.paused, "resumed" if self.paused else "already playing"
        self.paused = False
        return response

    def _on_answer(self, topic: str) -> None:
        self.answers[topic] += 1

    def reset_answers(self) -> None:
        """Count from zero: what the nodes published before the replay starts is their start-up."""
        self.answers = dict.fromkeys(self.answers, 0)

    def ready(self, topics: Sequence[str]) -> bool:
        """Each of ``topics`` (published names) has a subscriber, and each answer topic a publisher."""
        by_name = {p.name: self._outputs[s] for s, p in self.playlist.played.items()}
        if self._clock_pub is not None:
            by_name[ri.CLOCK] = self._clock_pub
        return (all(by_name[bags.absolute(t)].get_subscription_count() > 0 for t in topics)
                and all(self.count_publishers(t) > 0 for t in self.playlist.answer_topics))

    def publish(self, message: bags.BagMessage) -> None:
        """Publish one bag message (after the made-up clock reached its log time)."""
        self.publish_clock(message.log_time_ns)
        self._outputs[message.topic].publish(message.data)

    def publish_clock(self, log_time_ns: int) -> None:
        """Advance the made-up /clock to ``log_time_ns`` (never back; nothing when the bag's own
        /clock plays)."""
        if self._clock_pub is not None and log_time_ns > self._clock_ns:
            self._clock_ns = int(log_time_ns)
            self._clock_pub.publish(Clock(clock=ri.ns_to_stamp(self._clock_ns)))

    def wait_for_acks(self) -> None:
        """Give the last reliable messages time to arrive before the node goes away."""
        for publisher in self._outputs.values():
            publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))


def play(player: BagPlayer, executor, reader: bags.BagReader, *, rate: float = 1.0,
         wait_subscribers: Sequence[str] = (), answer_timeout: float = 10.0) -> dict[str, Any]:
    """Play ``player.playlist`` from ``reader``, spinning ``executor`` (which holds ``player``).

    Parameters
    ----------
    rate : times the recorded pace (log time); 0 = as fast as possible (in lockstep: as fast as
        the nodes answer).
    wait_subscribers : start once each of these topics (published names) has a subscriber (and
        each answer topic a publisher), and the player is resumed if it started paused.
    answer_timeout : wall seconds to wait for the answers due before a message; then the player
        warns and goes on, expecting that many answers less from then on.

    Returns
    -------
    dict with ``messages`` (played) and per answer topic ``answers`` (received), ``expected`` (in
    the bag) and ``missed`` (given up waiting for).
    """
    playlist = player.playlist
    logger = player.get_logger()
    played_topics = list(playlist.played)
    first = next((m.log_time_ns for m in reader.messages(played_topics)), 0)
    playlist.set_answers({topic: [m.log_time_ns for m in reader.messages([topic])]
                          for topic in playlist.answer_topics}, first)
    if not player.ready(wait_subscribers):
        logger.info("waiting for subscribers on " + ", ".join(bags.absolute(t) for t in wait_subscribers)
                    + "".join(f", a publisher on {t}" for t in playlist.answer_topics))
    if player.paused:
        logger.info(f"paused: call {player.get_fully_qualified_name()}/resume (std_srvs/srv/Trigger) to play")
    while player.paused or not player.ready(wait_subscribers):
        executor.spin_once(timeout_sec=0.05)
    player.reset_answers()
    missed = dict.fromkeys(playlist.answer_topics, 0)

    def await_answers(due: dict[str, int]) -> None:
        deadline = time.monotonic() + answer_timeout
        while any(player.answers[t] < n - missed[t] for t, n in due.items()):
            if time.monotonic() > deadline:
                for topic, n in due.items():
                    short = n - missed[topic] - player.answers[topic]
                    if short > 0:
                        missed[topic] += short
                        logger.warning(f"no answer on {topic} within {answer_timeout:g} s "
                                       f"({player.answers[topic]} of {n - missed[topic] + short}): going on")
                return
            executor.spin_once(timeout_sec=0.05)

    played = 0
    start = time.monotonic()
    for message in reader.messages(played_topics):
        due = bags.due_wall_time(message.log_time_ns, first, start, rate)
        while (now := time.monotonic()) < due:
            executor.spin_once(timeout_sec=min(due - now, 1.0 / CLOCK_HZ))
            player.publish_clock(min(bags.bag_time_at(time.monotonic(), first, start, rate), message.log_time_ns))
        await_answers(playlist.answers_due(message.log_time_ns))
        player.publish(message)
        played += 1
    expected = playlist.answers_total()
    await_answers(expected)
    player.wait_for_acks()
    return {"messages": played, "answers": {topic: {"answers": player.answers[topic], "expected": n,
                                                    "missed": missed[topic]} for topic, n in expected.items()}}


def graph_recorder(node: Node, writer: bags.BagWriter, topics: dict, on_demand: bool = False) -> BagRecorder:
    """A :class:`BagRecorder` of a graph's topics (:func:`crowdnav_dsrnn.launch_spec.published_topics`),
    each subscribed with the profile its publisher offers; ``on_demand`` topics (published only
    while subscribed, e.g. perception's annotated image) only if asked for, since subscribing makes
    their publisher do the work."""
    from crowdnav_dsrnn.nodes import qos

    return BagRecorder(node, writer, [(name, bags.message_class(topic.type), getattr(qos, topic.qos))
                                      for name, topic in sorted(topics.items()) if on_demand or not topic.on_demand])
