"""``--record``: every mission topic into ``OUT/mission_bag``, a rosbag2 bag (MCAP storage).

The recorder is a node of the launcher's own process (``mission_recorder``, on the
runner's context) that subscribes to each topic of :func:`mission_topics` (every
topic of the topic table, :mod:`spectral_allocator.ros.topics`: the team's and each
robot's, ``/diagnostics``, plans and tours included) with
``raw=True``: rclpy hands over the CDR bytes as they came off the wire (the 4-byte
encapsulation header included), which is what rosbag2 stores, so nothing is
deserialized or serialized again.

Timestamps (ns since the epoch, :func:`bag_stamp`): a message on a volatile topic is
stamped with the middleware's receive time (``received_timestamp`` of the message info,
as ``ros2 bag record`` does since Iron). A latched topic's sample is stamped with its
publication time (``source_timestamp``, the writer's clock: one host, one clock): such a
sample can reach the recorder long after it was published, handed over from the
writer's history when the recorder's reader matches it (a node discovered a few seconds
late on a loaded machine), and its receive time would then put the allocation after
the goals it caused. Live, the two differ by the transport's latency. Like
``ros2 bag record``, a volatile message sent before the recorder matched its writer is
in no bag.

The bag is written with the ``rosbags`` library (pure Python, no rosbag2 install):
metadata version 9 (Jazzy's), storage ``mcap`` (Jazzy's default storage, what Foxglove
opens directly, and one file instead of a SQLite database and its journal). Each
connection carries the topic, the type name (``std_msgs/msg/String``), the message
definition and RIHS01 hash from the ROS 2 Jazzy type store, serialization format
``cdr`` and the QoS profile the project's publishers offer
(:mod:`spectral_allocator.ros.qos`, the one both sides import), as rosbag2 writes it
into ``metadata.yaml`` (``ros2 bag play`` replays latched topics latched from it).

It spins on a thread of its own (its own executor on the runner's context): the runner's
loop runs one callback per turn, and a pose stream at the world's rate must not queue
in front of the monitor's status. It stops, and the bag is closed, when the mission loop
ends (``RunHooks.loop_ended``), before the children are stopped.
"""

from __future__ import annotations

import shutil
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

#: The bag's folder under the mission's ``--out``.
BAG_NAME = "mission_bag"

#: How rosbag2 writes a duration the publisher leaves at its default (infinite).
INFINITE = (9223372036, 854775807)


@dataclass(frozen=True)
class BagTopic:
    """One recorded topic: its final name, type name and the name of its QoS profile."""

    name: str
    type_name: str
    qos: str

    @property
    def latched(self) -> bool:
        """Its profile is transient local (late joiners get the writer's history)."""
        from spectral_allocator.ros import qos

        return getattr(qos, self.qos).durability.name == "TRANSIENT_LOCAL"


def mission_topics(robots: Sequence[str]) -> list[BagTopic]:
    """Every topic of the topic table (:mod:`spectral_allocator.ros.topics`) in a mission
    of ``robots``: the team's, then each robot's."""
    from spectral_allocator.ros import topics

    return [BagTopic(name, topic.type_name, topic.qos) for name, topic in topics.mission_topics(robots)]


def bag_qos(profile):
    """An rclpy ``QoSProfile`` as the ``rosbags`` Qos of a connection's offered profiles."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    def duration(value) -> QosTime:
        nanoseconds = value.nanoseconds
        if nanoseconds <= 0:
            return QosTime(*INFINITE)
        return QosTime(nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000)

    return Qos(history=QosHistory[profile.history.name], depth=profile.depth,
               reliability=QosReliability[profile.reliability.name],
               durability=QosDurability[profile.durability.name],
               deadline=duration(profile.deadline), lifespan=duration(profile.lifespan),
               liveliness=QosLiveliness[profile.liveliness.name],
               liveliness_lease_duration=duration(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


def bag_stamp(latched: bool, info: dict | None) -> int:
    """A message's time in the bag (ns since the epoch) from rclpy's message info: the
    publication time on a latched topic, the receive time on a volatile one; the wall
    clock now if the middleware gave neither."""
    info = info or {}
    return (info.get("source_timestamp") if latched else info.get("received_timestamp")) or time.time_ns()


class MissionRecorder:
    """Writes the messages of ``topics`` into a new bag at ``path`` (emptied first).

    :meth:`write` is the whole per-message work (also what the unit test feeds);
    :meth:`join` subscribes on a context and starts the spin thread (a ``RunHooks.extra_nodes``);
    :meth:`close` stops the thread and closes the bag (a ``RunHooks.loop_ended``; again
    is a no-op). :meth:`summary` says how much was recorded and what writing cost.
    """

    def __init__(self, path: Path, topics: Sequence[BagTopic]):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        from spectral_allocator.ros import qos

        self.path, self.topics = Path(path), list(topics)
        if self.path.exists():
            shutil.rmtree(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self.connections = {
            topic.name: self._writer.add_connection(
                topic.name, topic.type_name, typestore=typestore, serialization_format="cdr",
                offered_qos_profiles=[bag_qos(getattr(qos, topic.qos))])
            for topic in self.topics}
        self.counts = dict.fromkeys(self.connections, 0)
        self.bytes = 0
        self.write_ns = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self._lock = threading.Lock()
        self._closed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._node = self._executor = self._context = None

    @property
    def node(self):
        """The recorder's node once :meth:`join` made it (None before)."""
        return self._node

    def write(self, topic: str, data: bytes, stamp: int) -> None:
        """Record ``data`` (CDR bytes) on ``topic`` at ``stamp`` (ns since the epoch)."""
        begin = time.perf_counter_ns()
        with self._lock:
            if self._closed:
                return
            self._writer.write(self.connections[topic], stamp, data)
            self.counts[topic] += 1
            self.bytes += len(data)
            self.first_ns = stamp if self.first_ns is None else min(self.first_ns, stamp)
            self.last_ns = stamp if self.last_ns is None else max(self.last_ns, stamp)
            self.write_ns += time.perf_counter_ns() - begin

    def _on_message(self, topic: str, latched: bool, data: bytes, info) -> None:
        self.write(topic, data, bag_stamp(latched, info))

    def join(self, context) -> list:
        """Subscribe to every topic on ``context`` and spin them on a thread; returns no
        node for the caller to spin (the recorder spins its own)."""
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from spectral_allocator.ros import qos
        from spectral_allocator.ros.topics import message_class

        self._context = context
        self._node = Node("mission_recorder", context=context)
        for topic in self.topics:
            self._node.create_subscription(
                message_class(topic.type_name), topic.name,
                lambda data, info, name=topic.name, latched=topic.latched:
                    self._on_message(name, latched, data, info),
                getattr(qos, topic.qos), raw=True)
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=self._spin, name="mission_recorder", daemon=True)
        self._thread.start()
        return []

    def _spin(self) -> None:
        # spin_once in a loop that the stop event ends (rclpy 7.1.6's Executor.shutdown
        # does not wait for a spin_once on another thread; see test/conftest.py).
        try:
            while not self._stop.is_set() and self._context.ok():
                self._executor.spin_once(timeout_sec=0.05)
        except Exception as error:  # the context shut down under it: the bag still closes
            if not self._stop.is_set():
                print(f"mission: recorder stopped: {error!r}", flush=True)

    def close(self, _wall_s: float | None = None) -> None:
        """Stop the spin thread, drop the node, close the bag."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
            try:
                self._executor.shutdown()
                self._node.destroy_node()
            except Exception as error:  # the runner's context already shut down: the bag comes first
                print(f"mission: recorder node not shut down cleanly: {error!r}", flush=True)
        with self._lock:
            if not self._closed:
                self._closed = True
                self._writer.close()

    def summary(self) -> dict:
        """Messages and bytes recorded, per topic, and what writing them cost."""
        messages = sum(self.counts.values())
        span_s = ((self.last_ns - self.first_ns) / 1e9) if messages > 1 else 0.0
        return {"path": str(self.path), "storage": "mcap", "messages": messages, "bytes": self.bytes,
                "topics": dict(self.counts), "span_s": round(span_s, 3),
                "messages_per_s": round(messages / span_s, 1) if span_s > 0 else 0.0,
                "write_us_per_message": round(self.write_ns / 1e3 / messages, 1) if messages else 0.0}


def summary_line(summary: dict) -> str:
    return (f"mission: recorded {summary['messages']} messages ({summary['bytes'] / 1e6:.2f} MB) on "
            f"{sum(1 for n in summary['topics'].values() if n)}/{len(summary['topics'])} topics "
            f"into {summary['path']} ({summary['storage']}): {summary['messages_per_s']:.0f} "
            f"messages/s over {summary['span_s']:.1f} s, {summary['write_us_per_message']:.0f} µs "
            "of writing per message")
