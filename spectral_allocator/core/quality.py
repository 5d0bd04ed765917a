"""The quality report of an allocation: cut, balance, connectivity, region sizes.

Computed from the labels alone, with no Python loop over nodes or edges: on a 10^6-node
map it takes about 0.15 s of the partition command.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from spectral_allocator.core.balance import compact_labels, pieces_per_region, region_weights
from spectral_allocator.core.graph import MapGraph


@dataclass
class QualityReport:
    """How good an allocation is.

    ``imbalance`` is max over regions of workload / target (1.0 is perfect);
    ``max_deviation`` is max of |workload - target| / target; ``cut_length_m`` is
    the sum of the cut edges' lengths (m): how far a robot walks along borders.
    ``balance`` is what was balanced (``'nodes'`` or ``'time'``); with ``'time'``,
    ``targets`` are the workloads the time balance chose and ``region_times_s`` each
    robot's estimated time (s at capacity m/s:
    :func:`~spectral_allocator.core.time_balance.region_times`).
    """

    cut_edges: int
    imbalance: float
    max_deviation: float
    balanced: bool
    connected: bool
    pieces: list[int]
    region_nodes: list[int]
    region_weights: list[float]
    targets: list[float]
    unassigned_nodes: int
    unreached_components: list[dict] = field(default_factory=list)
    solver: str = ""
    cut_length_m: float = 0.0
    balance: str = "nodes"
    region_times_s: list[float] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)

    def format(self, names) -> str:
        timed = bool(self.region_times_s)
        lines = [
            f"cut edges: {self.cut_edges} ({self.cut_length_m:.1f} m)   "
            f"imbalance (max workload/target): {self.imbalance:.4f}   "
            f"max deviation: {100 * self.max_deviation:.2f} %   connected: {self.connected}   "
            f"solver: {self.solver}   balance: {self.balance}",
            f"{'robot':<16}{'nodes':>10}{'workload':>12}{'target':>12}{'pieces':>8}"
            + (f"{'time (s)':>10}" if timed else ""),
        ]
        times = self.region_times_s if timed else [None] * len(self.pieces)
        for name, nodes, weight, target, pieces, time_s in zip(
                names, self.region_nodes, self.region_weights, self.targets, self.pieces, times):
            lines.append(f"{name:<16}{nodes:>10}{weight:>12.1f}{target:>12.1f}{pieces:>8}"
                         + (f"{time_s:>10.1f}" if timed else ""))
        if self.unassigned_nodes:
            lines.append(f"unassigned nodes: {self.unassigned_nodes} in {len(self.unreached_components)} "
                         "component(s) that no robot can reach")
        return "\n".join(lines)


def _crossing(labels, assigned, u, v) -> np.ndarray:
    """Edges between two regions (not to a node of none)."""
    labels = compact_labels(labels)
    crossing = labels[u] != labels[v]
    if not assigned.all():
        crossing &= assigned[u] & assigned[v]
    return crossing


def quality_report(graph: MapGraph, labels: np.ndarray, robots, *, tolerance: float = 0.03,
                   unreached=()) -> QualityReport:
    """Cut edges and their length, imbalance, pieces per region and region sizes of ``labels``."""
    k = len(robots)
    weights = graph.node_weights
    assigned = labels >= 0
    u, v, length = graph.edge_list()
    crossing = _crossing(labels, assigned, u, v)
    cut = int(np.count_nonzero(crossing))
    region_weight = region_weights(labels, weights, k)
    reached_weight = weights[assigned].sum()
    capacities = np.array([robot.capacity for robot in robots])
    # Targets are per component in allocate(); recompute them the same way here.
    targets = np.zeros(k)
    count, component = graph.components()
    # (component, robot) pairs that occur, by counting where the table is small (a
    # sort of 10^6 labels took 0.1 s), else by a sort of the keys.
    keys = component[assigned].astype(np.int64) * k + labels[assigned]
    pairs = np.flatnonzero(np.bincount(keys)) if count * k <= 4 * labels.size else np.unique(keys)
    pair_comp, pair_robot = np.divmod(pairs, k)
    comp_weights = np.bincount(component, weights=weights, minlength=count)
    comp_sizes = np.bincount(component, minlength=count)
    for comp in set(pair_comp.tolist()):   # at most k components hold robots
        team = pair_robot[pair_comp == comp]
        comp_weight = comp_weights[comp] if comp_weights[comp] > 0 else float(comp_sizes[comp])
        targets[team] = comp_weight * capacities[team] / capacities[team].sum()
    if reached_weight <= 0:
        region_weight = np.bincount(labels[assigned], minlength=k).astype(float)
    safe = np.where(targets > 0, targets, 1.0)
    pieces = pieces_per_region(graph.adjacency, labels, k)
    deviation = float(np.max(np.abs(region_weight - targets) / safe))
    return QualityReport(
        cut_edges=cut,
        cut_length_m=float(length[crossing].sum()),
        imbalance=float(np.max(region_weight / safe)),
        max_deviation=deviation,
        balanced=bool(deviation <= tolerance + 1e-12),
        connected=bool(np.all(pieces == 1)),
        pieces=pieces.tolist(),
        region_nodes=np.bincount(labels[assigned], minlength=k).tolist(),
        region_weights=region_weight.tolist(),
        targets=targets.tolist(),
        unassigned_nodes=int(np.count_nonzero(~assigned)),
        unreached_components=list(unreached),
    )
