"""Maps the team's world vouches for: with ``signed_maps``, a ``/map`` is taken only when the
world's signed digest of it has arrived.

A map is a ``nav_msgs/OccupancyGrid``, which a keyring cannot seal in place (the standard
message is what map_server, SLAM, Nav2 and RViz speak), and rclpy hands a callback no
publisher identity. So the world publishes, after each map, a sealed ``map_digest``
document (:data:`~spectral_allocator.ros.topics.MAP_DIGEST`) holding the map's SHA-256
(:func:`map_digest`: its size, resolution, origin and cells). A node with
``signed_maps`` (the mission launcher sets it with its keyring) holds each map that
arrives until a digest the keyring believes names it, and hands on only those; a map of
anyone else (another team's world, a stranger's node) is held, never taken, and logged.
Every node decides by the map's content, so the team agrees whatever the arrival order.

Without ``signed_maps`` (a real fleet whose map comes from map_server or SLAM, which do
not sign) every map is taken, as before.
"""

from __future__ import annotations

import hashlib
import time
from collections import OrderedDict, deque

import numpy as np
from std_msgs.msg import String

from spectral_allocator.ros import topics
from spectral_allocator.ros.mission_messages import decode_map_digest, map_digest_msg

#: The digests of this many newest maps are kept (a growing map's updates overtake each other).
KEEP_DIGESTS = 16
#: Seconds between two log lines about maps held without a digest.
LOG_PERIOD_S = 5.0
#: A map still without its digest this long after it arrived (wall s) is reported refused
#: (the world sends a digest right after each map; the two topics can arrive in either order).
DIGEST_GRACE_S = 2.0


def map_digest(msg) -> str:
    """Hex SHA-256 of an OccupancyGrid's size, resolution (as the wire's float32), origin
    and cells: the same on the publisher's side and on every receiver's."""
    info = msg.info
    position, orientation = info.origin.position, info.origin.orientation
    head = np.array([info.width, info.height], dtype=np.uint32).tobytes()
    head += np.float32(info.resolution).tobytes()
    head += np.array([position.x, position.y, position.z, orientation.x, orientation.y,
                      orientation.z, orientation.w], dtype=np.float64).tobytes()
    return hashlib.sha256(head + np.asarray(msg.data, dtype=np.int8).tobytes()).hexdigest()


class VouchedMapPublisher:
    """The world's map publisher: each map, then its sealed digest (when it signs)."""

    def __init__(self, node, map_publisher):
        self.publisher = map_publisher
        self._signing = node.signing
        self._digests = (node.signing.publisher(node, topics.MAP_DIGEST, topics.MAP_DIGEST.absolute)
                         if node.signing.signed else None)

    def publish(self, msg) -> None:
        self.publisher.publish(msg)
        if self._digests is not None:
            self._digests.publish(map_digest_msg(map_digest(msg)))

    def __getattr__(self, name):
        return getattr(self.publisher, name)


class SignedMaps:
    """A node's map input behind the world's digests (see the module docstring): ``on_map``
    is the map subscription's callback; ``callback(msg)`` gets each map the world vouched
    for, once, when both the map and its digest have arrived."""

    def __init__(self, node, callback):
        if not node.signing.signed:
            raise ValueError("signed_maps: needs a keyring (the world's digests are signed)")
        self._node, self._callback = node, callback
        self.vouched: deque[str] = deque(maxlen=KEEP_DIGESTS)
        #: Maps waiting for their digest, oldest first: digest -> [msg, arrival wall s, reported].
        self._pending: OrderedDict[str, list] = OrderedDict()
        self.held = 0     # maps never vouched for within DIGEST_GRACE_S (or superseded unvouched)
        self._logged = -LOG_PERIOD_S
        node.signing.subscribe(node, topics.MAP_DIGEST, topics.MAP_DIGEST.absolute, self.on_digest)
        node.create_timer(DIGEST_GRACE_S / 2, self._report_overdue)

    def on_map(self, msg) -> None:
        digest = map_digest(msg)
        if digest in self.vouched:
            self._take(digest, msg)
            return
        self._pending[digest] = [msg, time.monotonic(), False]
        self._pending.move_to_end(digest)
        while len(self._pending) > KEEP_DIGESTS:
            self._unvouched(*self._pending.popitem(last=False))

    def refuse_map_graph(self, msg: String) -> None:
        """A ``/map_graph`` callback: no digest vouches for a graph, so with signed maps none
        is taken (logged at most every 5 s)."""
        self._node.get_logger().warning("map graph refused: with signed_maps only a /map the team's "
                                        "world vouched for is taken", throttle_duration_sec=5.0)

    def on_digest(self, msg: String) -> None:
        try:
            digest = decode_map_digest(msg).sha256
        except ValueError as error:
            self._node.get_logger().error(f"map digest refused: {error}")
            return
        self.vouched.append(digest)
        if digest in self._pending:
            self._take(digest, self._pending[digest][0])

    def _take(self, digest: str, msg) -> None:
        """Hand on a vouched map; the maps held from before it are superseded by it: a
        stranger's among them counted as refused."""
        if digest in self._pending:
            for older in list(self._pending):
                entry = self._pending.pop(older)
                if older == digest:
                    break
                self._unvouched(older, entry)
        self._callback(msg)

    def _report_overdue(self) -> None:
        now = time.monotonic()
        for digest, entry in list(self._pending.items()):
            if now - entry[1] > DIGEST_GRACE_S:
                self._unvouched(digest, entry)

    def _unvouched(self, digest: str, entry: list) -> None:
        """Count and log (rate-limited) a map held past its grace, once."""
        if entry[2]:
            return
        entry[2] = True
        self.held += 1
        now = time.monotonic()
        if now - self._logged >= LOG_PERIOD_S:
            self._logged = now
            self._node.get_logger().warning(
                f"map refused ({self.held} so far): no signed digest from the team's world names "
                f"map {digest[:16]} (another world, or a stranger's node, on {topics.MAP.absolute})")
