"""PNG pictures of allocations: the map with regions coloured and robot starts marked."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from spectral_allocator.core.forked import ForkedWorker

#: Above this many edges a graph plot draws nodes only (an edge plot would be a blur).
MAX_EDGES_DRAWN = 20_000


def region_colours(k: int) -> np.ndarray:
    """k distinct RGBA colours (tab10, then tab20, then a sampled hsv)."""
    from matplotlib import colormaps

    if k <= 10:
        return colormaps["tab10"](np.arange(k))
    if k <= 20:
        return colormaps["tab20"](np.arange(k))
    return colormaps["hsv"](np.linspace(0, 1, k, endpoint=False))


def plot_allocation(allocation, path, *, title: str | None = None, ax=None):
    """Draw ``allocation`` (see :class:`spectral_allocator.core.allocation.Allocation`) to ``path``.

    Grid maps are drawn as an image in the map frame (metres), others as a node-link
    drawing. Unassigned nodes are grey; each robot's start is a black-edged star.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = region_colours(len(allocation.robots))
    own_figure = ax is None
    if own_figure:
        fig, ax = _figure_for(allocation.graph)
    if _paints_cells(allocation.graph.layout):
        _draw_cells(ax, allocation, colours)
    else:
        _draw_nodes(ax, allocation.graph, allocation.labels, colours)
    _mark_starts(ax, allocation, colours)
    _annotate(ax, allocation, colours, title)
    if own_figure:
        fig.tight_layout()
        fig.savefig(Path(path), dpi=110)
        plt.close(fig)
    return ax


def _figure_for(graph):
    """(figure, axes) 10 inches wide, as tall as the map's aspect asks (clipped to
    0.3 to 3, so a corridor map still shows), with room for the title."""
    import matplotlib.pyplot as plt

    # Column by column: numpy's reduction along axis 0 of an (n, 2) array took
    # 0.07 s on 10^6 nodes, thirty times this.
    span = np.array([np.ptp(graph.positions[:, 0]), np.ptp(graph.positions[:, 1])]) + 1e-9
    aspect = float(np.clip(span[1] / span[0], 0.3, 3.0))
    return plt.subplots(figsize=(10, 10 * aspect + 1.0))


def _paints_cells(layout) -> bool:
    """Whether the graph's map cells can be painted as an axis-aligned image: it came
    from a grid that records its cells' nodes, and the grid is not rotated."""
    return layout is not None and layout.cell_nodes is not None and abs(layout.origin[2]) < 1e-9


def _draw_cells(ax, allocation, colours) -> None:
    """Paint the map cells in their regions' colours (cells of no node dark, nodes no
    robot got grey).

    Painted from the region label image of the map cells (a graph cell may hold
    several nodes, one per piece of free space it contains): one palette lookup per
    cell, no marker per node.
    """
    from spectral_allocator.core.allocation_file import region_label_image

    layout = allocation.graph.layout
    k = len(allocation.robots)
    palette = np.vstack([[0.15, 0.15, 0.15, 1.0], colours[:, :4], [0.75, 0.75, 0.75, 1.0]])
    image = (palette * 255).round().astype(np.uint8)[region_label_image(allocation,
                                                                        unassigned=k + 1)]
    ox, oy, _ = layout.origin
    height, width = image.shape[:2]
    ax.imshow(image, origin="lower", interpolation="nearest",
              extent=(ox, ox + width * layout.resolution, oy, oy + height * layout.resolution))


def _draw_nodes(ax, graph, labels, colours) -> None:
    """A node-link drawing: nodes in their regions' colours (unassigned grey), edges
    in light grey while there are at most :data:`MAX_EDGES_DRAWN` of them."""
    from matplotlib.collections import LineCollection

    u, v, _ = graph.edge_list()
    if u.size <= MAX_EDGES_DRAWN:
        segments = np.stack([graph.positions[u], graph.positions[v]], axis=1)
        ax.add_collection(LineCollection(segments, colors="0.7", linewidths=0.6, zorder=1))
    node_colours = np.where(labels[:, None] >= 0, colours[np.maximum(labels, 0)],
                            np.array([0.75, 0.75, 0.75, 1.0]))
    size = float(np.clip(4000 / max(graph.num_nodes, 1), 2, 60))
    ax.scatter(graph.positions[:, 0], graph.positions[:, 1], c=node_colours, s=size, zorder=2)


def _mark_starts(ax, allocation, colours) -> None:
    """A star in the region's colour, with the robot's name, at every known start."""
    for r, (robot, node) in enumerate(zip(allocation.robots, allocation.start_nodes)):
        if node is None:
            continue
        x, y = robot.start
        ax.plot(x, y, marker="*", markersize=18, color=colours[r], markeredgecolor="black", zorder=5)
        ax.annotate(robot.name, (x, y), textcoords="offset points", xytext=(8, 8), fontsize=9,
                    zorder=6, bbox=dict(boxstyle="round,pad=0.2", fc="white", alpha=0.8))


def _annotate(ax, allocation, colours, title: str | None) -> None:
    """Legend (each robot's colour and node count), title (by default the quality
    figures a reader checks first), axis labels in the map frame, equal scales."""
    import matplotlib.pyplot as plt

    robots, q = allocation.robots, allocation.quality
    handles = [plt.Line2D([], [], marker="s", linestyle="", color=colours[r],
                          label=f"{robot.name}: {n} nodes")
               for r, (robot, n) in enumerate(zip(robots, q.region_nodes))]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)
    ax.set_title(title or f"{len(robots)} regions, cut {q.cut_edges} edges, "
                          f"imbalance {q.imbalance:.3f}, connected: {q.connected}")
    ax.set_xlabel(f"x [m] ({allocation.graph.frame_id})")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.autoscale_view()


class BackgroundPicture(ForkedWorker):
    """:func:`plot_allocation` in a forked child (:mod:`spectral_allocator.core.forked`),
    started before the allocation: matplotlib is imported while the parent partitions,
    and the picture drawn while the parent writes the other files.

    ``picture = BackgroundPicture(graph)``, later ``picture.draw(allocation, path)`` and
    ``error = picture.wait()`` (None, or why the picture was not written);
    ``picture.cancel()`` when there is nothing to draw.
    """

    def __init__(self, graph):
        super().__init__(load_matplotlib, functools.partial(_draw, graph),
                         name="allocation picture")

    def draw(self, allocation, path) -> None:
        self.send((allocation.robots, allocation.labels, allocation.start_nodes,
                   allocation.quality, str(path)))


def load_matplotlib() -> None:
    """Import matplotlib's Agg backend and pyplot (about 0.5 s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401


def _draw(graph, _prepared, message) -> None:
    from spectral_allocator.core.allocation import Allocation

    robots, labels, start_nodes, quality, path = message
    plot_allocation(Allocation(graph=graph, robots=robots, labels=labels,
                               start_nodes=start_nodes, quality=quality), path)
