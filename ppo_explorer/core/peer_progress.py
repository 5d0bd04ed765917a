"""Which teammate ``/progress`` an agent applies (pure, no ROS).

* :func:`progress_char_limit`: the longest progress a teammate can send on a graph
  (every node id in its explored and unreachable lists, plus the other fields); a
  longer text is refused unparsed.
* :class:`PeerMotion`: physically possible progress. A teammate's newly claimed
  explored nodes, and the node it says it stands on, must lie within
  ``max_speed x elapsed + tolerance`` (Euclidean: a lower bound of any path) of where
  it last was, ``elapsed`` being the simulated time between its two messages; its
  clock may not run ahead of this robot's by more than ``clock_slack_s``. Its first
  message is measured from the node it claims, over its whole clock. A refused
  message changes nothing, so a real robot's next message, measured over a longer
  time, passes.
"""

from __future__ import annotations

import json
import math

import numpy as np

from spectral_allocator.core.progress_stream import decode_nodes, snapshot_max_chars

#: Characters of a progress document besides its two node id lists.
PROGRESS_FIELDS_CHARS = 4096
#: Simulated seconds a teammate's clock may run ahead of this robot's.
CLOCK_SLACK_S = 30.0


def progress_char_limit(graph) -> int:
    """The longest ``/progress`` text a teammate can send about ``graph``."""
    ids_chars = len(json.dumps(list(graph.node_ids), separators=(",", ":")))
    return PROGRESS_FIELDS_CHARS + 2 * ids_chars + 2 * snapshot_max_chars(graph.num_nodes)


def cell_size(graph) -> float:
    """The graph's cell size (m): its grid's, else its shortest edge (0 without edges)."""
    if graph.layout is not None:
        return float(graph.layout.cell_size)
    weights = graph.edge_list()[2]
    return float(weights.min()) if weights.size else 0.0


class PeerMotion:
    """Plausibility of the teammates' progress on one graph.

    Parameters
    ----------
    graph : MapGraph
    max_speed : float
        The fastest a teammate moves (m/s of simulated time).
    tolerance : float
        Metres added to every bound (poses between nodes, detections ahead of poses).
    clock_slack_s : float
        How far a teammate's clock may run ahead of this robot's (s).
    """

    def __init__(self, graph, max_speed: float, tolerance: float, clock_slack_s: float = CLOCK_SLACK_S):
        if not (math.isfinite(max_speed) and max_speed > 0):
            raise ValueError(f"max_peer_speed: {max_speed} must be > 0 (m/s)")
        self.graph = graph
        self.max_speed = float(max_speed)
        self.tolerance = float(tolerance)
        self.clock_slack_s = float(clock_slack_s)
        self._last: dict[str, tuple[float, int]] = {}       # name -> (time_s, node index)
        self._claimed: dict[str, np.ndarray] = {}           # name -> explored as it said
        self._seq: dict[str, int] = {}                      # name -> last accepted seq
        self._gap_origin: dict[str, tuple[float, int]] = {}  # name -> (time_s, node) before a loss

    def refusal(self, progress, own_time_s: float) -> str | None:
        """Why ``progress`` is impossible, or None (:meth:`check` without its snapshot's news)."""
        return self.check(progress, own_time_s)[0]

    def check(self, progress, own_time_s: float) -> tuple[str | None, dict]:
        """Why ``progress`` (a decoded ``mission_messages.Progress`` of this graph) is
        impossible (None if possible), and what its snapshot adds to what was heard of the
        teammate: ``{"explored": [ids], "unreachable": [ids]}`` (empty without a snapshot).

        A possible one becomes the teammate's last position (call only once per message).
        Nodes claimed in the message's delta are bounded from the teammate's last
        message; nodes only its snapshot holds (sent in messages lost here) from its last
        message before the loss.
        """
        name, time_s, graph = progress.robot, progress.time_s, self.graph
        nothing = {"explored": [], "unreachable": []}
        if time_s > own_time_s + self.clock_slack_s:
            return (f"{name}'s time {time_s:.1f} s is ahead of this robot's {own_time_s:.1f} s "
                    f"by more than {self.clock_slack_s:g} s"), nothing
        node = _index(graph, progress.node)
        claimed = self._claimed.get(name)
        if claimed is None:
            claimed = np.zeros(graph.num_nodes, dtype=bool)
        explored = np.array([i for i in map(lambda v: _index(graph, v), progress.explored)
                             if i is not None], dtype=np.int64)
        new = explored[~claimed[explored]] if explored.size else explored
        if node is not None:
            new = np.append(new, node)
        last_seq = self._seq.get(name)
        seq = progress.seq
        gap = last_seq is not None and seq > last_seq + 1
        gap_origin = self._gap_origin.get(name, self._last.get(name)) if gap or name in self._gap_origin \
            else None
        reason = self._reach_refusal(name, new, self._last.get(name), node, time_s)
        recovered, added = np.empty(0, dtype=np.int64), nothing
        if reason is None and progress.snapshot is not None:
            try:
                snapshot = progress.snapshot
                seen = {field: decode_nodes(getattr(snapshot, field), graph.num_nodes, f"snapshot.{field}")
                        for field in ("explored", "unreachable")}
            except ValueError as error:
                return str(error), nothing
            recovered = np.flatnonzero(seen["explored"] & ~claimed)
            recovered = recovered[~np.isin(recovered, explored)]
            reason = self._reach_refusal(name, recovered, gap_origin or self._last.get(name), node, time_s)
            added = {"explored": [graph.node_ids[i] for i in recovered.tolist()],
                     "unreachable": [graph.node_ids[i] for i in np.flatnonzero(seen["unreachable"]).tolist()]}
        if reason is not None:
            return reason, nothing
        claimed[explored] = True
        claimed[recovered] = True
        self._claimed[name] = claimed
        if progress.snapshot is not None:
            self._gap_origin.pop(name, None)
        elif gap and name not in self._gap_origin and name in self._last:
            self._gap_origin[name] = self._last[name]
        self._seq[name] = max(seq, last_seq if last_seq is not None else 0)
        if node is not None:
            self._last[name] = (max(time_s, self._last.get(name, (time_s,))[0]), node)
        return None, added

    def _reach_refusal(self, name: str, new: np.ndarray, last, node, time_s: float) -> str | None:
        """Why the nodes ``new`` are out of reach from ``last`` ((time, node) or None)."""
        if last is not None:
            origin, elapsed = last[1], max(0.0, time_s - last[0])
        elif node is not None:
            origin, elapsed = node, time_s
        else:
            return None
        if not new.size:
            return None
        reach = self.max_speed * elapsed + self.tolerance
        distance = np.hypot(*(self.graph.positions[new] - self.graph.positions[origin]).T)
        far = int(np.argmax(distance))
        if distance[far] > reach:
            return (f"{name} claims node {self.graph.node_ids[int(new[far])]!r} "
                    f"{distance[far]:.1f} m from where it was {elapsed:.1f} s before "
                    f"(at most {reach:.1f} m at {self.max_speed:g} m/s)")
        return None


def _index(graph, node_id) -> int | None:
    if node_id is None or isinstance(node_id, bool):
        return None
    try:
        return graph.index_of(node_id)
    except (KeyError, TypeError):
        return None
