"""The one rule for whether a team can work on a map: coordinator and agents apply it.

A map (a new ``/map`` mid-mission included) is accepted by every node of the team or
by none, so that the coordinator never allocates a map its agents refuse (and then
refuses their progress). :func:`check_team_graph` is that rule.
"""

from __future__ import annotations

from collections.abc import Sequence

from spectral_allocator.core.graph import MapGraph


def check_team_graph(graph: MapGraph, robots: Sequence) -> None:
    """Raise ``ValueError`` unless ``graph`` is one connected component with at least
    one node per robot.

    ``robots``: the team (names, or objects with a ``name``); only its size matters.
    """
    n, k = graph.num_nodes, len(robots)
    if n == 0:
        raise ValueError("map: the graph has no node (no free cell)")
    count, labels = graph.components()
    if count != 1:
        sizes = sorted((int((labels == c).sum()) for c in range(count)), reverse=True)
        shown = ", ".join(str(s) for s in sizes[:5]) + (", ..." if count > 5 else "")
        raise ValueError(f"map: the graph has {count} connected components (nodes: {shown}); "
                         "the team needs one, every node reachable from every start")
    if k > n:
        raise ValueError(f"robots: {k} robots for a graph of {n} nodes; at least one node per robot")


__all__ = ["check_team_graph"]
