"""A depth-first coverage walk of a region: every step to a neighbour (pure).

The scale harness (:mod:`ppo_explorer.benchmarks.scale`) moves emulated
robots along such walks, so their progress messages come from routes a robot can
drive (each step one edge) rather than from jumps; tests use them for the same
reason. It is not a good tour (up to twice the spanning tree's length: the planner of
:mod:`ppo_explorer.core.tours` is that), only a physically possible one.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import depth_first_order


def coverage_walk(adjacency, start: int, nodes: np.ndarray | None = None) -> np.ndarray:
    """Node indices of a walk from ``start`` through every node of its component.

    ``nodes``: restrict the walk to these node indices (a region); nodes the region's
    induced subgraph does not connect to ``start`` are left out. Consecutive entries
    are adjacent; each tree edge is walked twice at most (down and back up).
    """
    adjacency = adjacency.tocsr()
    if nodes is not None:
        nodes = np.asarray(nodes, dtype=np.int64)
        local = {int(v): i for i, v in enumerate(nodes.tolist())}
        if int(start) not in local:
            raise ValueError(f"start: node {start} is not in the region")
        walk = coverage_walk(adjacency[nodes][:, nodes], local[int(start)])
        return nodes[walk]
    order, parent = depth_first_order(adjacency, int(start), directed=False, return_predecessors=True)
    walk = [int(order[0])]
    stack = [int(order[0])]
    for v in order[1:].tolist():
        up = int(parent[v])
        while stack[-1] != up:      # back up the tree to v's parent
            stack.pop()
            walk.append(stack[-1])
        stack.append(v)
        walk.append(v)
    return np.asarray(walk, dtype=np.int64)


__all__ = ["coverage_walk"]
