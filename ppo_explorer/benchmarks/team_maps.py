"""Team maps as a team reveals an office, stage by stage (shared by the benchmarks of the
growing map: ``repartition``, ``frontier_latency``; not a command).

:func:`growing_maps`: the team map (:class:`~ppo_explorer.core.range_sensor.TeamMap`)
holds what a 360-degree range sensor sees from the nodes of the true graph in
breadth-first order from the entrance, the first ``stage`` share of them; the robots
stand on the last nodes looked from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ppo_explorer.core.range_sensor import DEFAULT_SENSOR_RANGE_M, RangeSensor, TeamMap
from spectral_allocator.core.frontiers import node_cells
from spectral_allocator.core.occupancy_graph import GraphRecipe
from spectral_allocator.core.office_plans import office_plan

#: Shares of the true graph's nodes the team has looked from, stage by stage.
STAGES = (0.05, 0.15, 0.3, 0.5, 0.75, 1.0)
#: Graph cell size (m) of the unknown-map mode (the launcher's default).
CELL_M = 1.0


@dataclass(frozen=True)
class GrownMap:
    """One stage of a growing team map: the grid (-1 unknown), where the robots stand (m)."""

    stage: float
    grid: np.ndarray
    robots_xy: np.ndarray
    coverage: float


def growing_maps(width_m: float, height_m: float, seed: int, robots: int, *, stages=STAGES,
                 cell_m: float = CELL_M, range_m: float = DEFAULT_SENSOR_RANGE_M):
    """(office plan, [:class:`GrownMap`] per stage): the team map of an office as it grows
    (module docstring)."""
    plan = office_plan(width_m, height_m, seed)
    truth, _ = GraphRecipe(cell_size=cell_m).build(plan.grid, resolution=plan.resolution, origin=plan.origin)
    order = _breadth_first(truth, truth.nearest_node(*plan.entrance_xy))
    rows, cols = node_cells(truth)
    sensor = RangeSensor(plan.grid, plan.resolution, range_m)
    team = TeamMap(plan.grid, truth.layout.cell_nodes >= 0)
    out, done = [], 0
    for stage in stages:
        upto = max(1, int(round(stage * order.size)))
        for node in order[done:upto]:
            team.add(sensor.observe(rows[node], cols[node]))
        done = upto
        # The robots stand on the last places looked from, spread over the newest ones.
        picks = order[np.linspace(max(0, upto - 4 * robots), upto - 1, robots).astype(np.int64)]
        out.append(GrownMap(stage, team.grid(), truth.positions[picks].copy(), team.coverage))
    return plan, out


def _breadth_first(graph, start: int) -> np.ndarray:
    from scipy.sparse.csgraph import breadth_first_order

    order, _ = breadth_first_order(graph.adjacency, start, directed=False)
    return np.asarray(order, dtype=np.int64)
