"""Exploring buildings nobody has mapped: this project's regions against frontier explorers.

    python -m ppo_explorer.benchmarks.unknown [--quick] [--seeds N] [--robots 2 4 8] [--jobs J] [--out DIR]
        [--victim-prior {rooms,uniform}] [--victim-room-weight W] [--policy FILE]

Every mission runs in :class:`~ppo_explorer.core.unknown_engine.UnknownEngine`: the
true map hidden, each robot's 360-degree range sensor (4 m) filling the team map at
every node it reaches, robots planning over the known graph only, every robot at
1 m/s. On each building, for each team size, the same starts (the team arrives
together: an office's entrance, or a node drawn from the seed on Nav2's maps) and the
same 10 victims (drawn on reachable free cells) are given to each method
(:mod:`ppo_explorer.core.frontier_methods`, :mod:`ppo_explorer.core.known_map_method`).
The victims follow ``--victim-prior`` (:mod:`spectral_allocator.core.victim_prior`):
``rooms`` (the default) makes a room cell ``--victim-room-weight`` (5) times as likely
as a corridor cell, rooms being an office's own room boxes and, on Nav2's maps, the
cells the shape rule finds room-like; ``uniform`` draws every reachable cell alike.
The methods:

* ``explore_lite``: m-explore-ros2's rule, one per robot, no coordination;
* ``coordinated``: Burgard et al. (2005), utility discounted near teammates' goals;
* ``spectral``: this project's frontier-work regions, the coordinator's method;
* ``learned``: the learned explorer
  (:class:`~ppo_explorer.core.learned_frontier.LearnedFrontier`, the frontier policy
  of ``--policy``, by default the shipped ``ppo_explorer/policies/frontier.pt``);
* ``known_map``: the bound, the whole map known from the start (viewpoint cover,
  spectral regions, a tour per region).

Buildings: generated offices (:func:`~spectral_allocator.core.office_plans.office_plan`)
of random size (width 25-45 m, height 15-30 m), doors and furniture, from held-out
seeds (:data:`SEED_BASE`), and Nav2's depot and warehouse maps
(``test/data/maps/nav2``). Measures per mission: time to 90, 95 and 99 % coverage
(share of the true reachable free area observed), area covered per second up to 95 %,
time to find every victim and the mean time to find one, distance driven, the overlap
ratio (area seen by two robots or more over the area seen), the makespan (when the
last robot stopped) and, for ``spectral``, the nodes that changed hands per
re-partition. Prints the medians per (building family, team size, method), the
medians of the per-mission ratios between methods and the targets (median over
buildings and seeds; :mod:`ppo_explorer.benchmarks.unknown_report`).
``--out DIR`` writes ``unknown_rows.json``, one PNG of coverage over time per method
(``coverage_<method>.png``, every 4-robot mission), ``coverage_methods.png`` (the
methods on one office) and ``team_map_growth.png`` (one ``spectral`` mission's team
map as it grew).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ppo_explorer.benchmarks.unknown_report import (
    METHODS,
    learned_target_summary,
    ratio_summary,
    stability_summary,
    summary,
    target_summary,
)
from ppo_explorer.core.frontier_methods import Coordinated, ExploreLite, SpectralFrontier
from ppo_explorer.core.known_map_method import KnownMapPlanner
from ppo_explorer.core.unknown_engine import UnknownEngine
from ppo_explorer.core.unknown_world import UnknownWorld
from spectral_allocator.benchmarks import common
from spectral_allocator.benchmarks.common import output_folder, table_lines
from spectral_allocator.core.victim_prior import DEFAULT_ROOM_WEIGHT, PRIOR_NAMES, ROOMS, VictimPrior

#: Held-out seeds: office ``s`` has seed ``SEED_BASE + s`` (a block of its own in the
#: held-out range of :data:`spectral_allocator.benchmarks.common.HELD_OUT_FLOOR_SEED`).
SEED_BASE = common.HELD_OUT_FLOOR_SEED + 3_200
NAV2_MAPS = Path(__file__).resolve().parents[2] / "test" / "data" / "maps" / "nav2"
OFFICE_WIDTH_M, OFFICE_HEIGHT_M = (25.0, 45.0), (15.0, 30.0)
VICTIMS = 10
SPEED_M_S = 1.0
#: Simulated seconds after which a mission stops.
TIME_LIMIT_S = 3600.0
SHARES = (0.90, 0.95, 0.99)
SNAPSHOT_SHARES = (0.1, 0.3, 0.6, 0.9, 0.99)


#: The learned explorer's policy file (``--policy``; default the shipped frontier policy).
LEARNED_POLICY = Path(__file__).resolve().parents[1] / "policies" / "frontier.pt"


def make_method(name: str, seed: int, policy_path: Path | None = None):
    """A fresh method object of ``name`` (:data:`METHODS`)."""
    if name == "explore_lite":
        return ExploreLite()
    if name == "coordinated":
        return Coordinated()
    if name == "spectral":
        return SpectralFrontier(seed=seed)
    if name == "learned":
        import torch

        from ppo_explorer.core.learned_frontier import LearnedFrontier, PolicyChooser
        from ppo_explorer.core.policy import FRONTIER_FEATURES, load_policy

        torch.set_num_threads(1)     # one tiny forward per decision; processes run side by side
        policy = load_policy(policy_path or LEARNED_POLICY, feature_set=FRONTIER_FEATURES)
        return LearnedFrontier(PolicyChooser(policy), seed=seed)
    if name == "known_map":
        return KnownMapPlanner(seed=seed)
    raise ValueError(f"method: {name!r} is not one of {METHODS}")


@dataclass(frozen=True)
class Building:
    """One building of the benchmark: ``family`` office/depot/warehouse, its seed."""

    family: str
    seed: int
    quick: bool = False
    #: Where the victims hide (the same for every method).
    prior: VictimPrior = ROOMS
    #: The learned explorer's policy file (None: the shipped one).
    policy: Path | None = None

    @property
    def name(self) -> str:
        return f"office-{self.seed - SEED_BASE}" if self.family == "office" else f"{self.family}-{self.seed}"

    def victims(self, world: UnknownWorld) -> tuple[np.ndarray, np.ndarray]:
        """The building's :data:`VICTIMS` victims (rows, cols) on ``world`` by its prior
        (rooms: the office's room boxes, else the shape rule; see :meth:`UnknownWorld.room_mask
        <ppo_explorer.core.unknown_world.UnknownWorld.room_mask>`)."""
        return world.place_victims(VICTIMS, self.seed + 7, self.prior)

    def world(self) -> tuple[UnknownWorld, tuple[float, float] | None, str]:
        """(the world, where the team arrives or None, a line about the map)."""
        if self.family == "office":
            from spectral_allocator.core.office_plans import office_plan

            rng = np.random.default_rng(self.seed)
            width = 25.0 if self.quick else float(rng.uniform(*OFFICE_WIDTH_M))
            height = 18.0 if self.quick else float(rng.uniform(*OFFICE_HEIGHT_M))
            plan = office_plan(width, height, self.seed)
            world = UnknownWorld(plan.grid, plan.resolution, plan.origin, room_boxes=plan.room_boxes)
            return world, plan.entrance_xy, f"{width:.1f} x {height:.1f} m, {plan.rooms} rooms"
        from spectral_allocator.core.map_file import load_map_file

        occupancy = load_map_file(NAV2_MAPS / f"{self.family}.yaml")
        world = UnknownWorld(occupancy.grid, occupancy.resolution, occupancy.origin)
        height, width = occupancy.grid.shape
        return world, None, f"{width * occupancy.resolution:.1f} x {height * occupancy.resolution:.1f} m"


def mission_row(building: Building, world: UnknownWorld, entrance, k: int, method: str,
                snapshots: bool = False) -> tuple[dict, object]:
    """One mission's measures (and its result, for the pictures)."""
    starts = world.start_nodes(k, building.seed, entrance)
    victims = building.victims(world)
    engine = UnknownEngine(world, starts, speed_m_s=SPEED_M_S, victims=victims, time_limit_s=TIME_LIMIT_S,
                           snapshot_shares=SNAPSHOT_SHARES if snapshots else ())
    result = engine.run(make_method(method, building.seed, building.policy))
    row = {"building": building.name, "family": building.family, "seed": building.seed, "k": k,
           "method": method, "nodes": world.num_nodes, "area_m2": world.reachable_area_m2,
           "area_rate_95": result.area_rate(0.95), "all_victims_s": result.all_victims_s,
           "mean_victim_s": result.mean_victim_s, "distance_m": result.total_distance_m,
           "overlap": result.overlap, "end_s": result.end_s, "coverage": result.final_coverage,
           "wall_s": result.wall_s, "decisions": result.decisions, "timed_out": result.timed_out}
    for share in SHARES:
        row[f"t{round(share * 100)}_s"] = result.time_to(share)
    if result.region_changes:
        changes = np.array([c[1:] for c in result.region_changes[1:]], dtype=float).reshape(-1, 2)
        row["epochs"] = len(result.region_changes)
        shares = changes[:, 0] / np.maximum(changes[:, 1], 1)
        row["changed_share"] = float(np.median(shares)) if shares.size else 0.0
    return row, result


def building_rows(job) -> tuple[list[dict], dict]:
    """Every mission of one building (each team size, each method) and what the pictures
    need: coverage curves of its 4-robot missions and one map's growth."""
    building, robots, pictures = job
    world, entrance, line = building.world()
    rows, curves, growth = [], {}, None
    for k in robots:
        for method in METHODS:
            want_growth = pictures and method == "spectral" and k == max(robots)
            row, result = mission_row(building, world, entrance, k, method, snapshots=want_growth)
            row["map"] = line
            rows.append(row)
            if k == 4 or (4 not in robots and k == robots[0]):
                curves[method] = (result.times_s.tolist(), result.coverage.tolist())
            if want_growth:
                growth = {"k": k, "grid": world.grid, "snapshots": result.snapshots,
                          "positions": world.graph.positions, "origin": world.origin,
                          "resolution": world.resolution}
    return rows, {"building": building.name, "curves": curves, "growth": growth}


def buildings(quick: bool, seeds: int, prior: VictimPrior = ROOMS,
              policy: Path | None = None) -> list[Building]:
    """The benchmark's buildings (module docstring), their victims by ``prior``."""
    if quick:
        return [Building("office", SEED_BASE, quick=True, prior=prior, policy=policy),
                Building("depot", SEED_BASE, prior=prior, policy=policy)]
    offices = [Building("office", SEED_BASE + s, prior=prior, policy=policy) for s in range(seeds)]
    depots = [Building("depot", SEED_BASE + s, prior=prior, policy=policy) for s in range(max(1, seeds // 3))]
    return offices + depots + [Building("warehouse", SEED_BASE, prior=prior, policy=policy)]


def run_all(quick: bool, seeds: int, robots, jobs: int, prior: VictimPrior = ROOMS,
            policy: Path | None = None) -> tuple[list[dict], list[dict]]:
    """Every building's rows and pictures, over ``jobs`` processes."""
    work = [(b, tuple(robots), i == 0) for i, b in enumerate(buildings(quick, seeds, prior, policy))]
    rows, pictures = [], []
    if jobs <= 1:
        outcomes = (building_rows(job) for job in work)
        pool = None
    else:
        pool = multiprocessing.get_context("fork").Pool(jobs)
        outcomes = pool.imap(building_rows, work)
    try:
        for building_row, picture in tqdm(outcomes, total=len(work), desc="buildings", unit="building",
                                          file=sys.stderr):
            rows.extend(building_row)
            pictures.append(picture)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    return rows, pictures


def speed_rows(seed: int = SEED_BASE) -> list[dict]:
    """Wall seconds of a 4-robot mission on a 40 x 25 m office, per method (world built apart)."""
    from spectral_allocator.core.office_plans import office_plan

    plan = office_plan(40.0, 25.0, seed)
    began = time.perf_counter()
    world = UnknownWorld(plan.grid, plan.resolution, plan.origin)
    built = time.perf_counter() - began
    starts = world.start_nodes(4, seed, plan.entrance_xy)
    out = []
    for method in METHODS:
        engine = UnknownEngine(world, starts, victims=world.place_victims(VICTIMS, seed))
        result = engine.run(make_method(method, seed))
        out.append({"method": method, "wall_s": result.wall_s, "world_s": built, "nodes": world.num_nodes,
                    "end_s": result.end_s, "decisions": result.decisions})
    return out


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def coverage_pictures(pictures: list[dict], folder: Path) -> list[Path]:
    """``coverage_<method>.png`` (each building's curve) and ``coverage_methods.png``."""
    plt = _pyplot()
    paths = []
    for method in METHODS:
        fig, ax = plt.subplots(figsize=(7, 4))
        for picture in pictures:
            if method in picture["curves"]:
                times, coverage = picture["curves"][method]
                ax.step(times, coverage, where="post", lw=1.0, label=picture["building"])
        ax.set(xlabel="time (s)", ylabel="coverage", title=f"{method}: coverage over time", ylim=(0, 1.01))
        ax.legend(fontsize=6, ncol=2)
        fig.tight_layout()
        paths.append(folder / f"coverage_{method}.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    for method, (times, coverage) in pictures[0]["curves"].items():
        ax.step(times, coverage, where="post", lw=1.5, label=method)
    ax.set(xlabel="time (s)", ylabel="coverage", title=f"{pictures[0]['building']}: the methods",
           ylim=(0, 1.01))
    ax.legend()
    fig.tight_layout()
    paths.append(folder / "coverage_methods.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def growth_picture(growth: dict, folder: Path) -> Path:
    """``team_map_growth.png``: the team map at each snapshot, robots in red."""
    plt = _pyplot()
    snapshots = growth["snapshots"]
    fig, axes = plt.subplots(1, len(snapshots), figsize=(3.2 * len(snapshots), 2.8), squeeze=False)
    truth = growth["grid"]
    ox, oy = growth["origin"][0], growth["origin"][1]
    height, width = truth.shape
    extent = (ox, ox + width * growth["resolution"], oy, oy + height * growth["resolution"])
    for ax, snap in zip(axes[0], snapshots):
        shade = np.full(truth.shape, 0.6)                     # unknown: grey
        shade[snap.observed & (truth >= 0) & (truth < 50)] = 1.0
        shade[snap.observed & (truth >= 50)] = 0.0
        ax.imshow(shade, cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent, interpolation="nearest")
        xy = growth["positions"][snap.robot_nodes]
        ax.plot(xy[:, 0], xy[:, 1], "o", color="red", ms=3)
        ax.set_title(f"t = {snap.time_s:.0f} s, {snap.coverage:.0%}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"spectral, {growth['k']} robots: the team map as it grew", fontsize=9)
    fig.tight_layout()
    path = folder / "team_map_growth.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def report(rows: list[dict], speed: list[dict]) -> str:
    """Every table of the run, as markdown."""
    speed_table = "\n".join(table_lines(("method", "mission wall s", "world built s", "nodes", "makespan s",
                                         "decisions"), [
        (r["method"], f"{r['wall_s']:.2f}", f"{r['world_s']:.2f}", r["nodes"], f"{r['end_s']:.0f}",
         r["decisions"])
        for r in speed], align="lrrrrr"))
    return "\n\n".join((summary(rows), ratio_summary(rows), target_summary(rows),
                        learned_target_summary(rows),
                        stability_summary(rows),
                        "4 robots on a 40 x 25 m office:\n\n" + speed_table))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.benchmarks.unknown",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one small office and the depot, 2 and 4 robots")
    parser.add_argument("--seeds", type=int, default=6, help="generated offices (depot: a third as many)")
    parser.add_argument("--robots", type=int, nargs="+", default=None, help="team sizes (default 2 4 8)")
    parser.add_argument("--jobs", type=int, default=1, help="buildings run at once, each in its own process")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--policy", type=Path, default=None,
                        help="the learned explorer's frontier policy (default the shipped frontier.pt)")
    parser.add_argument("--victim-prior", choices=PRIOR_NAMES, default="rooms",
                        help="where victims hide: rooms (a room cell --victim-room-weight times as "
                             "likely as a corridor cell) or uniform")
    parser.add_argument("--victim-room-weight", type=float, default=DEFAULT_ROOM_WEIGHT, metavar="W",
                        help="--victim-prior rooms: a room cell's weight against a corridor cell's (> 0)")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.jobs < 1:
        parser.error("--seeds and --jobs must be >= 1")
    try:
        prior = VictimPrior.from_name(args.victim_prior, args.victim_room_weight)
    except ValueError as error:
        parser.error(f"--victim-room-weight: {error}")
    robots = args.robots or ([2, 4] if args.quick else [2, 4, 8])
    if min(robots) < 1:
        parser.error("--robots: team sizes must be >= 1")
    began = time.perf_counter()
    rows, pictures = run_all(args.quick, args.seeds, robots, args.jobs, prior, args.policy)
    speed = speed_rows()
    print(f"{common.machine_line()}; {len(rows)} missions in {time.perf_counter() - began:.0f} s; "
          f"victims: {prior.name} (room weight {prior.room_weight:g})\n")
    print(report(rows, speed))
    if args.out is not None:
        folder = output_folder(args.out)
        (folder / "unknown_rows.json").write_text(json.dumps({"missions": rows, "speed": speed}, indent=1))
        paths = coverage_pictures(pictures, folder)
        if pictures and pictures[0]["growth"] is not None:
            paths.append(growth_picture(pictures[0]["growth"], folder))
        print("\nwrote " + ", ".join(str(p) for p in paths), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
