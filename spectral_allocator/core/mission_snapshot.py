"""A tracker's mission in the store, without ROS: the snapshot a mission begins with, and
the tracker rebuilt from a stored mission (``MissionStore.load()``).

The store itself (:mod:`.mission_store`) keeps the rows; the tracker's pieces commit
each change there as it happens (:mod:`.coverage`, :mod:`.victim_record`).
"""

from __future__ import annotations

import numpy as np


def begin(store, tracker) -> None:
    """``tracker``'s whole mission written to ``store`` as a new mission."""
    store.begin_mission(tracker.map_id, tracker.allocation, tracker.labels.tolist(),
                        explored=np.flatnonzero(tracker.explored).tolist(), victims=tracker.victims,
                        reports_received=tracker.reports_received,
                        unreachable=np.flatnonzero(tracker.given_up).tolist(),
                        given_up={name: np.flatnonzero(mask).tolist()
                                  for name, mask in tracker.give_ups.by_robot.items()},
                        reallocations=tracker.reallocations, time_s=tracker.time_s,
                        sightings=tracker.record.all_sightings())


def _check_nodes(what: str, nodes: np.ndarray, graph) -> None:
    n = graph.num_nodes
    bad = nodes[(nodes < 0) | (nodes >= n)]
    if bad.size:
        raise ValueError(f"stored {what} nodes: row node = {int(bad[0])} of table {what} "
                         f"is not a node of map {graph.map_id()} (0..{n - 1}); "
                         f"{bad.size} such row(s)")


def restore(tracker, state: dict) -> None:
    """``tracker`` (new, of the stored allocation, no store) given the stored mission ``state``.

    Raises ``ValueError`` naming the first stored row that does not fit the graph.
    """
    graph = tracker.graph
    labels = np.asarray(state["labels"], dtype=np.int64)
    explored = np.asarray(state["explored"], dtype=np.int64)
    n, k = graph.num_nodes, len(tracker.names)
    if labels.shape != (n,) or labels.min(initial=-1) < -1 or labels.max(initial=-1) >= k:
        raise ValueError(f"stored labels (table mission, row id 1): {labels.shape} labels in "
                         f"-1..{k - 1} expected for {n} nodes")
    unreachable = np.asarray(state.get("unreachable", []), dtype=np.int64)
    given_up = {robot: np.asarray(nodes, dtype=np.int64)
                for robot, nodes in (state.get("given_up") or {}).items()}
    for what, nodes in [("explored", explored), ("unreachable", unreachable),
                        *(("given_up", nodes) for nodes in given_up.values())]:
        _check_nodes(what, nodes, graph)
    if set(given_up) - set(tracker.robots):
        raise ValueError(f"stored given_up nodes: robots {sorted(set(given_up) - set(tracker.robots))} "
                         f"of table given_up are not in the team {tracker.names}")
    tracker.labels = labels
    tracker.explored[explored] = True
    tracker.give_ups.latch(unreachable)
    for robot, nodes in given_up.items():
        tracker.give_ups.add(robot, nodes)
    tracker.record.restore(state)
    tracker.reallocations = int(state["reallocations"])
    tracker.coverage.time_s = float(state["time_s"])


__all__ = ["begin", "restore"]
