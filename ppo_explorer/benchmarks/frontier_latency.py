"""Decision latency of the learned frontier explorer on an agent, the map growing.

.. code-block:: sh

    python -m ppo_explorer.benchmarks.frontier_latency            # offices of ~2,500 and ~10,000 nodes
    python -m ppo_explorer.benchmarks.frontier_latency --sizes 40 25 --repeat 3

A generated office is revealed as a team reveals it
(:func:`~ppo_explorer.benchmarks.team_maps.growing_maps`: the range sensor's views from
the true graph's nodes in breadth-first order from the entrance, stage by stage). At
each stage the agent's state is built as the agent builds it: the graph of the team
map by the recipe (1 m cells), its frontier marks
(:func:`~ppo_explorer.core.growing_maps.switch_map`'s rule: every node that is not a
frontier node explored), the team's model
(:func:`~ppo_explorer.core.brain.team_engine`, 4 robots on the newest places). Then
each robot's decision is timed, ``--repeat`` times each, with three choosers on the
same state:

* ``learned``: :class:`~ppo_explorer.core.agent_frontier.FrontierPolicyExplorer` with
  the shipped frontier policy (``--policy``): candidates, features, one forward;
* ``frontier``: :class:`~ppo_explorer.core.growing_maps.FrontierChooser`, the agent's
  best gain per metre among its region's candidates;
* ``greedy``: the nearest unexplored node of the region.

Prints, per stage, the known nodes, the frontier nodes, the median and 95th percentile
milliseconds of a decision per chooser and the learned one's ratio to ``frontier``;
``--out DIR`` writes ``frontier_latency.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ppo_explorer.benchmarks.team_maps import growing_maps
from ppo_explorer.core.agent_frontier import FrontierPolicyExplorer
from ppo_explorer.core.baselines import greedy
from ppo_explorer.core.brain import team_engine
from ppo_explorer.core.growing_maps import FrontierChooser
from spectral_allocator.benchmarks.common import machine_line, output_folder, table_lines
from spectral_allocator.core.frontiers import frontier_marks
from spectral_allocator.core.occupancy_graph import GraphRecipe

#: (width, height) m of the offices: about 2,500 and 10,000 nodes at 1 m cells.
SIZES = ((60.0, 45.0), (120.0, 90.0))
STAGES = (0.25, 0.5, 1.0)
ROBOTS = 4
POLICY = Path(__file__).resolve().parents[1] / "policies" / "frontier.pt"


def agent_state(grown, robots: int):
    """(graph, marks, engine, labels, robot nodes) of an agent on ``grown``'s team map."""
    graph, _ = GraphRecipe(cell_size=1.0).build(grown.grid, resolution=0.05)
    marks = frontier_marks(graph, grown.grid)
    nodes = np.array([graph.nearest_node(x, y) for x, y in grown.robots_xy[:robots]], dtype=np.int64)
    # Each node's region: the nearest robot's (a stand-in for the coordinator's regions).
    gap = np.linalg.norm(graph.positions[:, None, :] - graph.positions[nodes][None], axis=2)
    labels = np.argmin(gap, axis=1)
    engine = team_engine(graph, nodes, 0.5, labels.astype(np.int64))
    engine.observe_explored(np.flatnonzero(~marks.nodes), 0)
    return graph, marks, engine, labels, nodes


def time_choosers(state, policy, repeat: int) -> dict[str, list[float]]:
    """Seconds of each decision per chooser (every robot, ``repeat`` times)."""
    graph, marks, engine, labels, nodes = state
    learned = FrontierPolicyExplorer(policy)
    learned.set_marks(graph, marks)
    frontier = FrontierChooser()
    frontier.set_marks(graph, marks)
    out = {"learned": [], "frontier": [], "greedy": []}
    for _ in range(repeat):
        for robot, node in enumerate(nodes):
            engine.observe_robot(robot, int(node), None, active=True)
            began = time.perf_counter()
            learned.goal(engine, robot, labels == robot)
            out["learned"].append(time.perf_counter() - began)
            for name, chooser in (("frontier", frontier), ("greedy", greedy)):
                engine.forget_candidates()
                began = time.perf_counter()
                if engine.region_left(robot):
                    engine.candidates(robot)
                    chooser(engine, robot)
                out[name].append(time.perf_counter() - began)
    return out


def run(sizes, repeat: int, policy_path: Path) -> list[dict]:
    import torch

    from ppo_explorer.core.policy import FRONTIER_FEATURES, load_policy

    torch.set_num_threads(1)
    policy = load_policy(policy_path, feature_set=FRONTIER_FEATURES)
    rows = []
    for width, height in sizes:
        _, stages = growing_maps(width, height, 0, ROBOTS, stages=STAGES)
        for grown in stages:
            state = agent_state(grown, ROBOTS)
            times = time_choosers(state, policy, repeat)
            row = {"office": f"{width:g} x {height:g} m", "stage": grown.stage,
                   "known_nodes": state[0].num_nodes,
                   "frontier_nodes": int(state[1].nodes.sum())}
            for name, values in times.items():
                row[f"{name}_ms"] = 1e3 * float(np.median(values))
                row[f"{name}_p95_ms"] = 1e3 * float(np.percentile(values, 95))
            rows.append(row)
            print(f"{row['office']} stage {grown.stage:.2f}: {row['known_nodes']} nodes, learned "
                  f"{row['learned_ms']:.2f} ms", file=sys.stderr)
    return rows


def table(rows: list[dict]) -> list[str]:
    return table_lines(("office", "stage", "known nodes", "frontier nodes", "learned ms (p95)",
                        "frontier ms (p95)", "greedy ms (p95)", "learned / frontier"), [
        (r["office"], f"{r['stage']:.2f}", r["known_nodes"], r["frontier_nodes"],
         f"{r['learned_ms']:.2f} ({r['learned_p95_ms']:.2f})",
         f"{r['frontier_ms']:.2f} ({r['frontier_p95_ms']:.2f})",
         f"{r['greedy_ms']:.2f} ({r['greedy_p95_ms']:.2f})", f"{r['learned_ms'] / r['frontier_ms']:.2f}")
        for r in rows], align="lrrrrrrr")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.benchmarks.frontier_latency",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs=2, action="append", metavar=("W", "H"), default=None,
                        help="office width and height (m); repeat for more (default 60 45 and 120 90)")
    parser.add_argument("--repeat", type=int, default=10, help="decisions per robot and stage")
    parser.add_argument("--policy", type=Path, default=POLICY, help="frontier policy file")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    rows = run(args.sizes or SIZES, args.repeat, args.policy)
    print(f"{machine_line()}; {ROBOTS} robots, {args.repeat} decisions per robot and stage\n")
    print("\n".join(table(rows)))
    if args.out is not None:
        (output_folder(args.out) / "frontier_latency.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
