"""Incremental ``/progress``: deltas with sequence numbers and periodic snapshots (pure).

Version 1 of ``/progress`` carried each robot's cumulative explored list, so every
message grew with the mission and every receiver parsed it all (184 kB/s at 16 robots
on 10,078 nodes, docs/BENCHMARKS.md). Version 2 carries, per message:

* ``explored`` / ``unreachable``: the node ids added since the robot's previous
  message (the delta), and ``explored_count`` / ``unreachable_count``, the sizes of its
  cumulative sets after it;
* every ``snapshot_period`` s, and in the first message of a map, ``snapshot``: both
  cumulative sets as bitsets over the graph's node index order (:func:`encode_nodes`:
  ``numpy.packbits``, zlib, base64; ``map_id`` is the graph's content hash, so sender
  and receiver agree on the order).

A receiver applies deltas in any order (the sets only grow, so a delta after a loss
is still true) and detects a loss by the sequence number; what the lost messages held
arrives with the next snapshot (what they held was explored after the last message
before the loss, which bounds it: ``MissionTracker.on_progress``, ``PeerMotion``).
A late joiner or a restarted coordinator starts from a snapshot as well. Per-message
work is O(delta); a snapshot costs O(nodes / 8) bytes once per period.
"""

from __future__ import annotations

import base64
import binascii
import itertools
import math
import zlib
from dataclasses import dataclass

import numpy as np

#: Wall seconds between two snapshots of a robot's sets.
DEFAULT_SNAPSHOT_PERIOD_S = 2.0


def encode_nodes(mask: np.ndarray) -> str:
    """A boolean node mask as text: bits in node index order, zlib-compressed, base64."""
    bits = np.packbits(np.asarray(mask, dtype=bool))
    return base64.b64encode(zlib.compress(bits.tobytes(), 6)).decode("ascii")


def decode_nodes(text, num_nodes: int, what: str = "snapshot") -> np.ndarray:
    """The mask :func:`encode_nodes` wrote for a graph of ``num_nodes`` nodes.

    Raises ``ValueError`` naming ``what`` for text that is not base64, not zlib, of
    another length than the graph's (another map) or with bits set past its last node;
    the output is bounded before it is inflated (a small text cannot expand to more
    than the graph's bitset).
    """
    if not isinstance(text, str):
        raise ValueError(f"{what}: expected base64 text, got {type(text).__name__}")
    size = math.ceil(num_nodes / 8)
    try:
        packed = base64.b64decode(text.encode("ascii"), validate=True)
        inflater = zlib.decompressobj()
        raw = inflater.decompress(packed, size + 1)
    except (binascii.Error, UnicodeEncodeError, ValueError) as error:
        raise ValueError(f"{what}: not base64 ({error})") from None
    except zlib.error as error:
        raise ValueError(f"{what}: not a zlib stream ({error})") from None
    if len(raw) != size or not inflater.eof:
        raise ValueError(f"{what}: a bitset of {'more than ' if len(raw) > size else ''}{len(raw)} "
                         f"bytes, not the {size} of a graph of {num_nodes} nodes (another map?)")
    mask = np.unpackbits(np.frombuffer(raw, dtype=np.uint8), count=size * 8).astype(bool)
    if mask[num_nodes:].any():
        raise ValueError(f"{what}: bits set past node {num_nodes - 1}")
    return mask[:num_nodes]


def snapshot_max_chars(num_nodes: int) -> int:
    """The longest text :func:`encode_nodes` writes for ``num_nodes`` nodes (zlib's
    worst case on incompressible bits, then base64)."""
    deflated = math.ceil(num_nodes / 8) + math.ceil(num_nodes / 8000) * 5 + 64
    return 4 * math.ceil(deflated / 3)


@dataclass
class Outgoing:
    """What a robot's next progress message carries about its sets."""

    explored: list              # node ids new since the previous message
    unreachable: list
    explored_count: int
    unreachable_count: int
    snapshot: dict | None       # {"explored": text, "unreachable": text} or None


class ProgressSender:
    """The delta and snapshot bookkeeping of one robot's ``/progress`` stream.

    ``explored`` is the robot's ordered, append-only record of explored node ids (a
    dict used as an ordered set: its newest entries are read from its end, in
    O(delta)); ``unreachable`` may also lose entries (a node given up, then explored),
    so the ids already sent of it are remembered (it stays small).
    """

    def __init__(self, snapshot_period_s: float = DEFAULT_SNAPSHOT_PERIOD_S):
        if not (math.isfinite(snapshot_period_s) and snapshot_period_s > 0):
            raise ValueError(f"snapshot_period: {snapshot_period_s} must be > 0 (s)")
        self.snapshot_period_s = float(snapshot_period_s)
        self.reset()

    def reset(self) -> None:
        """A new map (or a restart): the next message sends everything as a snapshot."""
        self._explored_sent = 0
        self._unreachable_sent: set = set()
        self._snapshot_at = -math.inf

    def next(self, explored: dict, unreachable: dict, graph, now_s: float) -> Outgoing:
        """The fields of the message sent at wall time ``now_s`` about ``graph``."""
        if len(explored) < self._explored_sent:
            self.reset()    # the record was rebuilt (a new map): start over
        new_explored = list(itertools.islice(reversed(explored), len(explored) - self._explored_sent))
        new_explored.reverse()
        new_unreachable = [i for i in unreachable if i not in self._unreachable_sent]
        self._explored_sent = len(explored)
        self._unreachable_sent.update(new_unreachable)
        snapshot = None
        if now_s - self._snapshot_at >= self.snapshot_period_s:
            self._snapshot_at = now_s
            snapshot = {"explored": encode_nodes(_mask(graph, explored)),
                        "unreachable": encode_nodes(_mask(graph, unreachable))}
        return Outgoing(new_explored, new_unreachable, len(explored), len(unreachable), snapshot)


def _mask(graph, node_ids) -> np.ndarray:
    mask = np.zeros(graph.num_nodes, dtype=bool)
    if node_ids:
        mask[[graph.index_of(i) for i in node_ids]] = True
    return mask


__all__ = ["DEFAULT_SNAPSHOT_PERIOD_S", "Outgoing", "ProgressSender", "decode_nodes",
           "encode_nodes", "snapshot_max_chars"]
