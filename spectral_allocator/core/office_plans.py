"""Seeded office floor plans at map_server resolution, for maps that look like real buildings.

:func:`office_plan` draws the kind of map a SLAM run of an office floor gives: thin
walls (0.15 m) at 0.05 m cells, rooms of random sizes off one or two corridors, doors
0.9 to 1.2 m wide at random places along the walls (so a coarse graph grid never lines
up with them, unlike :func:`~spectral_allocator.core.generators.floor_plan`), some
furniture in the rooms, and a band of unknown cells outside the outer walls.

Furniture never shuts a robot out: the free space eroded by the robot's radius (what the
robot's centre can reach) is checked to be one connected component, and furniture is
dropped room by room until it is.

The grid follows ``nav_msgs/OccupancyGrid``: int8, 0 free, 100 occupied, -1 unknown,
row ``i`` is y index ``i``; the origin (x, y, yaw) is that of cell (0, 0)'s corner.
Same arguments, same plan, bit for bit (numpy's PCG64 via ``np.random.default_rng``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

FREE, OCCUPIED, UNKNOWN = 0, 100, -1

#: Office defaults (m).
RESOLUTION_M = 0.05
WALL_THICKNESS_M = 0.15
DOOR_WIDTH_M = (0.9, 1.2)
ROOM_WIDTH_M = (2.5, 6.0)
CORRIDOR_WIDTH_M = (1.6, 2.4)
ROBOT_RADIUS_M = 0.2
UNKNOWN_MARGIN_M = 0.5
#: Room depth (m) below which a band of rooms is not drawn.
MIN_ROOM_DEPTH_M = 2.5
#: Gap (m) between a door and the wall across its end, so a door never opens at a corner.
DOOR_JAMB_M = 0.1
#: Kept free of furniture in front of a door (m): beside it and into the room.
DOOR_CLEARANCE_M = (0.3, 1.0)
#: (long side, short side) ranges (m) of the pieces of furniture: tables, cabinets.
FURNITURE_SIZES_M = (((0.8, 2.0), (0.6, 1.2)), ((0.8, 2.0), (0.4, 0.6)))


@dataclass(frozen=True)
class Door:
    """An opening in a wall (metres, map frame).

    Attributes
    ----------
    centre_xy : (float, float)
        Centre of the opening.
    width_m : float
        Width of the opening, as drawn in the grid (whole cells).
    along : str
        ``"x"`` when the opening spans x (a door in a wall running east-west), ``"y"``
        when it spans y.
    room : int
        Index of the room it opens from.
    to : int
        Index of the room on the other side, or -1 for a corridor.
    """

    centre_xy: tuple[float, float]
    width_m: float
    along: str
    room: int
    to: int = -1


@dataclass(frozen=True)
class OfficePlan:
    """A generated office floor.

    Attributes
    ----------
    grid : ndarray of int8, shape (rows, cols)
        0 free, 100 occupied, -1 unknown; row ``i`` = y index ``i``.
    resolution : float
        Metres per cell.
    origin : (float, float, float)
        (x, y, yaw) of cell (0, 0)'s corner.
    rooms : int
        Number of rooms.
    doors : tuple of Door
    room_boxes : tuple of (x0, y0, x1, y1)
        Each room's free rectangle (m, map frame), in room index order.
    corridors : int
        1 or 2.
    furniture : int
        Pieces of furniture left in the rooms.
    entrance_xy : (float, float)
        The west end of the first corridor (m): where a team arrives.
    """

    grid: np.ndarray
    resolution: float
    origin: tuple[float, float, float]
    rooms: int
    doors: tuple[Door, ...]
    room_boxes: tuple[tuple[float, float, float, float], ...]
    corridors: int
    furniture: int
    entrance_xy: tuple[float, float]


def office_plan(width_m: float = 40.0, height_m: float = 25.0, seed: int = 0, *,
                resolution: float = RESOLUTION_M, corridors: int | None = None,
                wall_thickness_m: float = WALL_THICKNESS_M,
                door_width_m: tuple[float, float] = DOOR_WIDTH_M,
                room_width_m: tuple[float, float] = ROOM_WIDTH_M,
                corridor_width_m: tuple[float, float] = CORRIDOR_WIDTH_M,
                furniture_per_room: tuple[int, int] = (0, 3),
                connecting_door_prob: float = 0.25,
                robot_radius_m: float = ROBOT_RADIUS_M,
                unknown_margin_m: float = UNKNOWN_MARGIN_M) -> OfficePlan:
    """An office floor of ``width_m`` x ``height_m`` (the whole map, unknown margin included).

    Layout: horizontal corridors run between the west and east outer walls with a row
    of rooms on each side; with two corridors, the two rows between them stand back to
    back and a cross corridor at a random place joins the corridors. Room widths are
    uniform in ``room_width_m``, row depths share the height at random. Every room has a
    door onto its corridor; with probability ``connecting_door_prob`` one into its east
    neighbour. Door widths are uniform in ``door_width_m`` and their places along the
    wall uniform (at least 0.1 m from the walls across their ends).

    Parameters
    ----------
    width_m, height_m : float
        Size of the map (m).
    seed : int
    resolution : float
        Metres per cell.
    corridors : int, optional
        1 or 2; by default two when the height holds four rows of rooms, chosen at random.
    wall_thickness_m : float
    door_width_m, room_width_m, corridor_width_m : (float, float)
        Ranges (min, max) in metres.
    furniture_per_room : (int, int)
        Range of the number of pieces drawn per room (before any are dropped).
    connecting_door_prob : float
        Chance of a door between neighbouring rooms (loops in the graph).
    robot_radius_m : float
        Radius of the robot whose reachable free space must stay connected.
    unknown_margin_m : float
        Width of the unknown band outside the outer walls (0 for none).

    Raises
    ------
    ValueError
        Naming the parameter and its value when one is out of range, or the height or
        width when the plan does not fit.
    """
    spec = _OfficeCells.of(width_m, height_m, resolution, corridors, wall_thickness_m, door_width_m,
                           room_width_m, corridor_width_m, furniture_per_room, connecting_door_prob,
                           robot_radius_m, unknown_margin_m)
    rng = _rng(seed)
    drawing = _Drawing(spec, rng)
    drawing.outline()
    drawing.rows_and_corridors(spec.corridors if spec.corridors else drawing.pick_corridors())
    drawing.furnish()
    return drawing.result()


def reachable_free_space(grid: np.ndarray, resolution: float, robot_radius_m: float) -> np.ndarray:
    """Cells where a disc of ``robot_radius_m`` centred on the cell touches no non-free cell.

    The free space eroded by the robot's radius: the distance from a free cell's centre
    to the nearest non-free (occupied or unknown) cell's centre must exceed the radius.
    """
    return ndimage.distance_transform_edt(grid == FREE) * resolution > robot_radius_m


def reachable_components(grid: np.ndarray, resolution: float, robot_radius_m: float) -> int:
    """Number of 4-connected components of :func:`reachable_free_space`."""
    return int(ndimage.label(reachable_free_space(grid, resolution, robot_radius_m))[1])


# --------------------------------------------------------------------------- checks

def _rng(seed) -> np.random.Generator:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: {seed!r} must be an integer >= 0")
    return np.random.default_rng(int(seed))


def _positive(value, name: str, *, zero_ok: bool = False) -> float:
    is_number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not is_number or not math.isfinite(value) or value < 0 or (value == 0 and not zero_ok):
        bound = ">= 0" if zero_ok else "> 0"
        raise ValueError(f"{name}: {value!r} must be a finite number {bound}")
    return float(value)


def _span(value, name: str) -> tuple[float, float]:
    try:
        low, high = (_positive(v, name) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: {value!r} must be (min, max) with 0 < min <= max") from None
    if low > high:
        raise ValueError(f"{name}: {value!r} must be (min, max) with 0 < min <= max")
    return low, high


@dataclass(frozen=True)
class _OfficeCells:
    """The checked parameters, lengths in whole cells where the drawing needs them."""

    rows: int
    cols: int
    resolution: float
    corridors: int | None
    margin: int
    wall: int
    door: tuple[int, int]
    room_width: tuple[int, int]
    corridor: tuple[int, int]
    room_depth: int
    jamb: int
    furniture_per_room: tuple[int, int]
    connecting_door_prob: float
    robot_radius_m: float

    @classmethod
    def of(cls, width_m, height_m, resolution, corridors, wall_thickness_m, door_width_m, room_width_m,
           corridor_width_m, furniture_per_room, connecting_door_prob, robot_radius_m, unknown_margin_m):
        width_m, height_m = _positive(width_m, "width_m"), _positive(height_m, "height_m")
        resolution = _positive(resolution, "resolution")
        wall_m = _positive(wall_thickness_m, "wall_thickness_m")
        if wall_m < resolution:
            raise ValueError(f"wall_thickness_m: {wall_thickness_m!r} is thinner than one cell "
                             f"({resolution} m)")
        robot_radius_m = _positive(robot_radius_m, "robot_radius_m")
        door_m = _span(door_width_m, "door_width_m")
        if door_m[0] <= 2 * robot_radius_m + 2 * resolution:
            raise ValueError(f"door_width_m: {door_width_m!r} leaves no room for a robot of radius "
                             f"{robot_radius_m} m")
        room_m = _span(room_width_m, "room_width_m")
        if room_m[0] < door_m[1] + 2 * DOOR_JAMB_M:
            raise ValueError(f"room_width_m: {room_width_m!r} is narrower than the widest door "
                             f"{door_m[1]} m plus {DOOR_JAMB_M} m on each side")
        corridor_m = _span(corridor_width_m, "corridor_width_m")
        whole = isinstance(corridors, (int, np.integer)) and not isinstance(corridors, bool)
        if corridors is not None and not (whole and corridors in (1, 2)):
            raise ValueError(f"corridors: {corridors!r} must be 1, 2 or None")
        pieces = tuple(furniture_per_room) if isinstance(furniture_per_room, (tuple, list)) else ()
        if len(pieces) != 2 or not all(isinstance(p, (int, np.integer)) and not isinstance(p, bool)
                                       for p in pieces) or not 0 <= pieces[0] <= pieces[1]:
            raise ValueError(f"furniture_per_room: {furniture_per_room!r} must be (min, max) "
                             "integers with 0 <= min <= max")
        if not isinstance(connecting_door_prob, (int, float)) or not 0.0 <= connecting_door_prob <= 1.0:
            raise ValueError(f"connecting_door_prob: {connecting_door_prob!r} must be in [0, 1]")
        margin_m = _positive(unknown_margin_m, "unknown_margin_m", zero_ok=True)

        def cells(metres: float) -> int:
            return max(1, round(metres / resolution))

        # Doors are whole cells inside the requested range, so the grid shows what is recorded.
        door = (math.ceil(door_m[0] / resolution - 1e-9), math.floor(door_m[1] / resolution + 1e-9))
        if door[0] > door[1]:
            raise ValueError(f"door_width_m: {door_width_m!r} holds no whole number of "
                             f"{resolution} m cells")
        spec = cls(rows=round(height_m / resolution), cols=round(width_m / resolution),
                   resolution=resolution, corridors=corridors, margin=round(margin_m / resolution),
                   wall=cells(wall_m), door=door, room_width=(cells(room_m[0]), cells(room_m[1])),
                   corridor=(cells(corridor_m[0]), cells(corridor_m[1])),
                   room_depth=cells(max(MIN_ROOM_DEPTH_M, door_m[1] + 2 * DOOR_JAMB_M)),
                   jamb=cells(DOOR_JAMB_M), furniture_per_room=(int(pieces[0]), int(pieces[1])),
                   connecting_door_prob=float(connecting_door_prob), robot_radius_m=robot_radius_m)
        need_rows, need_cols = spec.rows_needed(corridors or 1), spec.cols_needed(corridors or 1)
        if spec.rows < need_rows:
            raise ValueError(f"height_m: {height_m!r} is too small for {corridors or 1} corridor(s); "
                             f"the minimum is {need_rows * resolution:.2f} m")
        if spec.cols < need_cols:
            raise ValueError(f"width_m: {width_m!r} is too small; the minimum is "
                             f"{need_cols * resolution:.2f} m")
        return spec

    def rows_needed(self, corridors: int) -> int:
        # Margins, outer walls, widest corridors, the rows of rooms and the walls between.
        room_rows = 2 * corridors
        inner_walls = room_rows + corridors - 1
        return (2 * self.margin + 2 * self.wall + corridors * self.corridor[1]
                + room_rows * self.room_depth + inner_walls * self.wall)

    def cols_needed(self, corridors: int) -> int:
        # With two corridors the middle rows hold a room on each side of the cross corridor.
        rooms = 1 if corridors == 1 else 2
        return (2 * self.margin + 2 * self.wall + rooms * self.room_width[1]
                + (corridors - 1) * (self.corridor[1] + 2 * self.wall))


# --------------------------------------------------------------------------- drawing

class _Drawing:
    """One plan being drawn: the grid, its rooms and doors, and the random generator."""

    def __init__(self, spec: _OfficeCells, rng: np.random.Generator):
        self.spec, self.rng = spec, rng
        self.grid = np.full((spec.rows, spec.cols), UNKNOWN, dtype=np.int8)
        self.rooms: list[tuple[int, int, int, int]] = []  # (row0, row1, col0, col1), half-open
        self.doors: list[Door] = []
        self.keep_clear: list[list[tuple[int, int, int, int]]] = []  # per room, no furniture there
        self.pieces: list[list[tuple[int, int, int, int]]] = []
        self.corridor_count = 0
        self.first_corridor = (0, 0)
        # Interior rows and columns (half-open), inside the outer walls.
        self.top, self.bottom = spec.margin + spec.wall, spec.rows - spec.margin - spec.wall
        self.left, self.right = spec.margin + spec.wall, spec.cols - spec.margin - spec.wall

    # --- structure

    def outline(self) -> None:
        spec, m = self.spec, self.spec.margin
        self.grid[m:spec.rows - m, m:spec.cols - m] = OCCUPIED
        self.grid[self.top:self.bottom, self.left:self.right] = FREE

    def pick_corridors(self) -> int:
        fits_two = self.spec.rows >= self.spec.rows_needed(2) and self.spec.cols >= self.spec.cols_needed(2)
        return 2 if fits_two and self.rng.random() < 0.5 else 1

    def rows_and_corridors(self, corridors: int) -> None:
        """Stack the rows of rooms and the corridors from south to north, then the rooms."""
        spec, wall = self.spec, self.spec.wall
        self.corridor_count = corridors
        widths = [int(self.rng.integers(spec.corridor[0], spec.corridor[1] + 1)) for _ in range(corridors)]
        room_rows = 2 * corridors
        walls = (room_rows + corridors - 1) * wall
        depths = self._share(self.bottom - self.top - sum(widths) - walls, room_rows, spec.room_depth)
        # South to north: rooms, corridor, rooms [, rooms, corridor, rooms]; each room row
        # has its doors on the side that faces its corridor.
        bands, y = [], self.top
        layout = ["rooms_up", "corridor", "rooms_down"] + (
            ["rooms_up", "corridor", "rooms_down"] if corridors == 2 else [])
        for kind in layout:
            size = widths.pop(0) if kind == "corridor" else depths.pop(0)
            bands.append((kind, y, y + size))
            if y + size < self.bottom:
                self.grid[y + size:y + size + wall, self.left:self.right] = OCCUPIED
            y += size + wall
        corridor_rows = [(a, b) for kind, a, b in bands if kind == "corridor"]
        self.first_corridor = corridor_rows[0]
        segments = [(self.left, self.right)]
        cross = None
        if corridors == 2:
            cross = self._cross_corridor(corridor_rows)
            segments = [(self.left, cross[0] - wall), (cross[1] + wall, self.right)]
        for index, (kind, a, b) in enumerate(bands):
            if kind == "corridor":
                continue
            middle = cross is not None and 0 < index < len(bands) - 1
            door_row = b if kind == "rooms_up" else a - wall
            for c0, c1 in (segments if middle else [(self.left, self.right)]):
                self._room_row(a, b, c0, c1, door_row)

    def _cross_corridor(self, corridor_rows) -> tuple[int, int]:
        """A north-south corridor through the middle rows, joining the two corridors."""
        spec, wall = self.spec, self.spec.wall
        width = int(self.rng.integers(spec.corridor[0], spec.corridor[1] + 1))
        low = self.left + spec.room_width[0] + wall
        high = self.right - spec.room_width[0] - wall - width
        c0 = int(self.rng.integers(low, high + 1))
        south, north = corridor_rows[0][1], corridor_rows[1][0]
        self.grid[south:north, c0 - wall:c0 + width + wall] = OCCUPIED
        self.grid[south:north, c0:c0 + width] = FREE
        return c0, c0 + width

    def _room_row(self, r0: int, r1: int, c0: int, c1: int, door_row: int) -> None:
        """Rooms side by side in rows r0..r1 between columns c0..c1, doors in door_row."""
        spec, wall = self.spec, self.spec.wall
        lo, hi = spec.room_width
        widths, left = [], c1 - c0
        while left > 0:
            width = int(self.rng.integers(lo, hi + 1))
            if left - width < lo + wall:  # what would be left is too narrow for a room
                width = left
            widths.append(width)
            left -= width + wall
        first_room = len(self.rooms)
        x = c0
        for i, width in enumerate(widths):
            room = len(self.rooms)
            self.rooms.append((r0, r1, x, x + width))
            self.keep_clear.append([])
            self.pieces.append([])
            if i < len(widths) - 1:
                self.grid[r0:r1, x + width:x + width + wall] = OCCUPIED
            into = 1 if door_row < r0 else -1  # the room lies north (+1) or south of its door
            self._door_in_wall(room, -1, door_row, x, x + width, "x", into)
            x += width + wall
        for room in range(first_room, len(self.rooms) - 1):
            if self.rng.random() < spec.connecting_door_prob:
                _, _, _, east_edge = self.rooms[room]
                self._door_in_wall(room, room + 1, east_edge, r0, r1, "y", 0)

    def _door_in_wall(self, room: int, to: int, wall_at: int, a: int, b: int, along: str,
                      into: int) -> None:
        """A door of random width at a random place in cells a..b of the wall at ``wall_at``.

        ``along`` "x": the wall runs east-west in rows wall_at..+wall; "y": north-south in
        those columns. ``into`` says which side of the wall the room is (+1 beyond, -1
        before, 0: rooms on both sides), to keep furniture out of the door's way.
        """
        spec, res, wall = self.spec, self.spec.resolution, self.spec.wall
        width = int(self.rng.integers(spec.door[0], spec.door[1] + 1))
        start = int(self.rng.integers(a + spec.jamb, b - spec.jamb - width + 1))
        beside, depth = (max(1, round(m / res)) for m in DOOR_CLEARANCE_M)
        span = (start - beside, start + width + beside)
        if along == "x":
            self.grid[wall_at:wall_at + wall, start:start + width] = FREE
            centre = ((start + width / 2) * res, (wall_at + wall / 2) * res)
            if into >= 0:
                self.keep_clear[room].append((wall_at + wall, wall_at + wall + depth, *span))
            if into <= 0:
                self.keep_clear[room].append((wall_at - depth, wall_at, *span))
        else:
            self.grid[start:start + width, wall_at:wall_at + wall] = FREE
            centre = ((wall_at + wall / 2) * res, (start + width / 2) * res)
            self.keep_clear[room].append((*span, wall_at - depth, wall_at))
            self.keep_clear[to].append((*span, wall_at + wall, wall_at + wall + depth))
        # Rounded to a micrometre so that 19 * 0.05 reads 0.95, not 0.9500000000000001.
        self.doors.append(Door(centre_xy=(round(centre[0], 6), round(centre[1], 6)),
                               width_m=round(width * res, 6), along=along, room=room, to=to))

    def _share(self, total: int, parts: int, minimum: int) -> list[int]:
        """``total`` cells in ``parts`` random shares (0.8 to 1.2 of even), each >= minimum."""
        weights = self.rng.uniform(0.8, 1.2, size=parts)
        spare = total - parts * minimum
        extra = np.floor(spare * weights / weights.sum()).astype(int)
        extra[-1] += spare - int(extra.sum())
        return [minimum + int(e) for e in extra]

    # --- furniture

    def furnish(self) -> None:
        """Draw furniture in every room, then drop it where it cuts off reachable space."""
        spec = self.spec
        for room, (r0, r1, c0, c1) in enumerate(self.rooms):
            count = int(self.rng.integers(spec.furniture_per_room[0], spec.furniture_per_room[1] + 1))
            for _ in range(count):
                piece = self._place_piece(r0, r1, c0, c1, self.keep_clear[room])
                if piece is not None:
                    self.pieces[room].append(piece)
        while True:
            grid = self._furnished()
            labels, count = ndimage.label(reachable_free_space(grid, spec.resolution, spec.robot_radius_m))
            if count <= 1:
                break
            cut_off = self._rooms_cut_off(labels)
            if not cut_off:
                raise RuntimeError(f"office plan: {count} separate reachable areas without furniture "
                                   "to blame (a bug in the layout)")
            for room in cut_off:
                self.pieces[room].pop()  # the last piece first; the next round sees the rest
        self.grid = grid

    def _place_piece(self, r0, r1, c0, c1, keep_clear, tries: int = 10):
        """A random table or cabinet inside the room, clear of its doors; None if none fits."""
        res = self.spec.resolution
        for _ in range(tries):
            long_m, short_m = FURNITURE_SIZES_M[int(self.rng.integers(len(FURNITURE_SIZES_M)))]
            a = max(1, round(self.rng.uniform(*long_m) / res))
            b = max(1, round(self.rng.uniform(*short_m) / res))
            height, width = (a, b) if self.rng.random() < 0.5 else (b, a)
            if height >= r1 - r0 or width >= c1 - c0:
                continue
            top = int(self.rng.integers(r0, r1 - height + 1))
            left = int(self.rng.integers(c0, c1 - width + 1))
            piece = (top, top + height, left, left + width)
            if not any(_overlap(piece, zone) for zone in keep_clear):
                return piece
        return None

    def _furnished(self) -> np.ndarray:
        grid = self.grid.copy()
        for pieces in self.pieces:
            for top, bottom, left, right in pieces:
                grid[top:bottom, left:right] = OCCUPIED
        return grid

    def _rooms_cut_off(self, labels: np.ndarray) -> list[int]:
        """Rooms with furniture that hold cells outside the largest reachable area."""
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        main = int(np.argmax(sizes))
        return [room for room, (r0, r1, c0, c1) in enumerate(self.rooms)
                if self.pieces[room] and np.any((labels[r0:r1, c0:c1] != 0) & (labels[r0:r1, c0:c1] != main))]

    # --- result

    def result(self) -> OfficePlan:
        res = self.spec.resolution
        boxes = tuple((c0 * res, r0 * res, c1 * res, r1 * res) for r0, r1, c0, c1 in self.rooms)
        a, b = self.first_corridor
        entrance = (self.left * res + 0.5, 0.5 * (a + b) * res)
        return OfficePlan(grid=np.ascontiguousarray(self.grid), resolution=res, origin=(0.0, 0.0, 0.0),
                          rooms=len(self.rooms), doors=tuple(self.doors), room_boxes=boxes,
                          corridors=self.corridor_count, furniture=sum(len(p) for p in self.pieces),
                          entrance_xy=entrance)


def _overlap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    """Whether two (row0, row1, col0, col1) half-open rectangles share a cell."""
    return a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]
