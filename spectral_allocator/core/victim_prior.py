"""Where victims are likely: rooms more than corridors.

People trapped in a building are mostly where people stay (offices, rooms, halls), rarely
in the corridors between them. :class:`VictimPrior` says how much more likely: a victim
is ``room_weight`` times as likely per square metre in a room cell as in a corridor cell
(1.0: uniform over the free space). :func:`room_cells` says which free cells are
room-like, exactly from a generated office's room boxes
(:attr:`~spectral_allocator.core.office_plans.OfficePlan.room_boxes`) or, for any other
map, by a shape rule on the grid alone.

Grids follow ``nav_msgs/OccupancyGrid``: row ``i`` is y index ``i``, the origin is cell
(0, 0)'s corner in the map frame (m). Draws are seeded: same arguments, same victims.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from spectral_allocator.core.occupancy_graph import OccupancyThresholds

#: A free cell farther than this (m) from every obstacle belongs to a space's core: the
#: cores of two spaces joined by a door (0.9 to 1.2 m in offices, narrower than twice
#: this) are apart, those of one space (a corridor is 1.6 m wide or more) are one.
CORE_CLEARANCE_M = 0.65
#: A core whose area is at least this many times the square of its width (twice its
#: largest distance to an obstacle) is corridor-like: long and narrow.
CORRIDOR_ELONGATION = 6.0
#: A free cell covered by a free disk of this radius (m) is room-like even in a long
#: space: wider than an office corridor (at most 2.4 m) by a margin.
WIDE_RADIUS_M = 1.5
#: Prior names :meth:`VictimPrior.from_name` takes.
PRIOR_NAMES = ("uniform", "rooms")
DEFAULT_ROOM_WEIGHT = 5.0


def free_cells(grid, thresholds: OccupancyThresholds = OccupancyThresholds()) -> np.ndarray:
    """Boolean image of the known free cells (0 <= value <= ``thresholds.free``)."""
    values = np.asarray(grid).astype(np.int16)
    return (values >= 0) & (values <= thresholds.free)


def room_cells(grid, resolution: float, *, thresholds: OccupancyThresholds = OccupancyThresholds(),
               room_boxes=None, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Boolean image of the free cells of ``grid`` that are room-like (the rest of the
    free cells are corridor-like; occupied and unknown cells are False).

    With ``room_boxes`` ((x0, y0, x1, y1) per room, m, map frame, as
    :attr:`OfficePlan.room_boxes <spectral_allocator.core.office_plans.OfficePlan.room_boxes>`)
    it is exact: the free cells whose centre lies inside a box. Without them, the shape
    rule of :func:`shape_room_cells`.
    """
    if not (isinstance(resolution, (int, float)) and math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution: {resolution!r} must be a number > 0 (m per cell)")
    free = free_cells(grid, thresholds)
    if room_boxes is None:
        return shape_room_cells(free, float(resolution))
    rows, cols = free.shape
    xs = origin[0] + (np.arange(cols) + 0.5) * resolution
    ys = origin[1] + (np.arange(rows) + 0.5) * resolution
    inside = np.zeros_like(free)
    for box in room_boxes:
        x0, y0, x1, y1 = (float(v) for v in box)
        inside |= ((ys >= y0) & (ys <= y1))[:, None] & ((xs >= x0) & (xs <= x1))[None, :]
    return free & inside


def shape_room_cells(free: np.ndarray, resolution: float) -> np.ndarray:
    """The shape rule: which cells of the free image ``free`` are room-like.

    1. The *cores*: the free cells farther than :data:`CORE_CLEARANCE_M` from any
       obstacle (a Euclidean distance transform). Doors are narrower than twice that,
       so each room, hall and corridor has a core of its own; a corridor, at least
       1.6 m wide, keeps a thin but connected core.
    2. Each core (a connected component) is corridor-like when it is long and narrow:
       its area at least :data:`CORRIDOR_ELONGATION` times the square of its width
       (twice the largest obstacle distance in it). A room of 3 x 5 m scores about 1.7,
       a 2 m corridor of 40 m about 20; a hall of any size scores low.
    3. Every other free cell (doorways, gaps beside furniture and walls) takes the
       class of the core it is joined to through free space (labels grown through free
       cells only, never through a wall); a free cell joined to no core (a passage
       narrower than twice the clearance everywhere) is corridor-like.

    Why this rule: it looks at connected spaces, not at windows that would see through
    walls, so a corridor in front of a door stays a corridor and a room behind a thin
    wall stays a room; it needs no threshold on the width of a room (office rooms and
    corridors overlap in width, not in elongation); and furniture only splits a room's
    core into parts that are still short.
    """
    free = np.asarray(free, dtype=bool)
    if not free.any():
        return np.zeros_like(free)
    clearance = ndimage.distance_transform_edt(free) * resolution
    labels, count = ndimage.label(clearance > CORE_CLEARANCE_M, structure=np.ones((3, 3)))
    if count == 0:
        return np.zeros_like(free)
    index = np.arange(1, count + 1)
    width = 2.0 * ndimage.maximum(clearance, labels, index)
    spaces = _grow_labels(labels, free)
    area = ndimage.sum_labels(free, spaces, index) * resolution ** 2
    elongated = np.concatenate(([True], area >= CORRIDOR_ELONGATION * width ** 2))
    # Covered by a free disk of radius WIDE_RADIUS_M: the open part of a long space
    # (a warehouse's floor between its aisles), room-like whatever the space's shape.
    wide = ndimage.distance_transform_edt(clearance <= WIDE_RADIUS_M) * resolution <= WIDE_RADIUS_M
    return free & ~(elongated[spaces] & ~wide)


def _grow_labels(labels: np.ndarray, free: np.ndarray) -> np.ndarray:
    """``labels`` grown one cell a step through ``free`` cells until nothing changes
    (where two meet, the larger label wins: deterministic)."""
    labels = labels.copy()
    footprint = np.ones((3, 3), dtype=bool)
    while True:
        open_cells = free & (labels == 0)
        grown = ndimage.grey_dilation(labels, footprint=footprint)
        take = open_cells & (grown > 0)
        if not take.any():
            return labels
        labels[take] = grown[take]


@dataclass(frozen=True)
class VictimPrior:
    """How likely a victim is in a room cell against a corridor cell.

    Attributes
    ----------
    room_weight : float
        A victim is this many times as likely per square metre in a room cell as in a
        corridor cell; 1.0 is uniform over the free cells. Finite and > 0.
    """

    room_weight: float

    def __post_init__(self):
        value = self.room_weight
        if (isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating))
                or not math.isfinite(value) or value <= 0):
            raise ValueError(f"room_weight: {value!r} must be a finite number > 0 (1 = uniform)")
        object.__setattr__(self, "room_weight", float(value))

    @property
    def uniform(self) -> bool:
        return self.room_weight == 1.0

    @property
    def name(self) -> str:
        """``"uniform"`` or ``"rooms"`` (:meth:`from_name`'s names)."""
        return "uniform" if self.uniform else "rooms"

    @classmethod
    def from_name(cls, name: str, room_weight: float | None = None) -> VictimPrior:
        """``"uniform"`` (:data:`UNIFORM`; ``room_weight`` is the room prior's and is
        not used) or ``"rooms"`` (``room_weight``, default :data:`DEFAULT_ROOM_WEIGHT`)."""
        if name == "uniform":
            return UNIFORM
        if name == "rooms":
            return cls(DEFAULT_ROOM_WEIGHT if room_weight is None else room_weight)
        raise ValueError(f"victim prior: {name!r} is not one of {PRIOR_NAMES}")

    def cell_weights(self, free_mask, room_mask) -> np.ndarray:
        """Relative likelihood of a victim per cell: ``room_weight`` in room cells, 1 in
        the other free cells, 0 outside ``free_mask`` (any shape, the two alike)."""
        free = np.asarray(free_mask, dtype=bool)
        room = np.asarray(room_mask, dtype=bool)
        if free.shape != room.shape:
            raise ValueError(f"room_mask: shape {room.shape} is not the free mask's {free.shape}")
        return np.where(free, np.where(room, self.room_weight, 1.0), 0.0)

    def expected_room_share(self, cells_mask, room_mask) -> float:
        """The share of victims in room cells a draw over ``cells_mask`` expects:
        ``w A_room / (w A_room + A_corridor)``."""
        cells = np.asarray(cells_mask, dtype=bool)
        rooms = np.count_nonzero(cells & np.asarray(room_mask, dtype=bool))
        others = np.count_nonzero(cells) - rooms
        total = self.room_weight * rooms + others
        return float(self.room_weight * rooms / total) if total > 0 else 0.0

    def draw(self, cells_mask, room_mask, count: int, seed) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of ``min(count, cells)`` distinct cells of ``cells_mask``, drawn
        from ``seed`` with :meth:`cell_weights`, in row-major order.

        The uniform prior draws as ``numpy.random.Generator.choice`` over the cells'
        flat indices with no weights, so it equals an unweighted draw of the same seed.
        """
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
            raise ValueError(f"count: {count!r} must be an integer >= 0")
        cells_mask = np.asarray(cells_mask, dtype=bool)
        cells = np.flatnonzero(cells_mask.ravel())
        size = min(int(count), cells.size)
        rng = np.random.default_rng(seed)
        if self.uniform:
            picked = rng.choice(cells, size=size, replace=False)
        else:
            weights = self.cell_weights(cells_mask, room_mask).ravel()[cells]
            picked = rng.choice(cells, size=size, replace=False, p=weights / weights.sum())
        return np.divmod(np.sort(picked), cells_mask.shape[1])


#: Victims anywhere in the free space, each square metre alike.
UNIFORM = VictimPrior(room_weight=1.0)
#: The default room prior: a room cell five times as likely as a corridor cell.
ROOMS = VictimPrior(room_weight=DEFAULT_ROOM_WEIGHT)
