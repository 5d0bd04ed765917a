"""map_server map files: a YAML description plus a PGM/PNG image.

Follows the semantics of ``nav2_map_server`` (the ``map_io`` loader):

* ``image`` is relative to the YAML file; image row 0 is the top of the map, so it
  is flipped to make grid row 0 the bottom (y index 0), as in ``OccupancyGrid``;
* ``p = (255 - v) / 255`` (or ``v / 255`` when ``negate`` is 1) is the occupancy
  probability of a pixel of value ``v``;
* ``mode: trinary`` (default): ``p > occupied_thresh`` -> 100, ``p < free_thresh`` -> 0,
  otherwise -1 (unknown); ``scale``: in-between values scale to 1..99; ``raw``: the
  pixel value is the occupancy value;
* a fully transparent pixel (alpha 0) is unknown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spectral_allocator.core.graph import (
    DEFAULT_MAX_NODES,
    MapGraph,
    OccupancyThresholds,
    graph_from_occupancy,
)

MODES = ("trinary", "scale", "raw")
REQUIRED_KEYS = ("image", "resolution", "origin", "occupied_thresh", "free_thresh")

#: Images above this many pixels are refused before being decoded.
DEFAULT_MAX_PIXELS = 100_000_000
#: A map YAML is a handful of lines; bigger files are refused before parsing.
MAX_YAML_BYTES = 1024 * 1024


@dataclass(frozen=True)
class OccupancyMap:
    """An occupancy grid with its placement in the map frame.

    ``grid`` is (height, width) int8 with 0..100 and -1 unknown, row 0 at the
    bottom (y index 0); ``origin`` is (x, y, yaw) of cell (0, 0)'s corner.
    """

    grid: np.ndarray
    resolution: float
    origin: tuple[float, float, float]
    frame_id: str = "map"

    def to_graph(self, *, cell_size=None, connectivity=8, max_nodes=DEFAULT_MAX_NODES,
                 thresholds: OccupancyThresholds = OccupancyThresholds()) -> MapGraph:
        return graph_from_occupancy(self.grid, resolution=self.resolution, origin=self.origin,
                                    cell_size=cell_size, connectivity=connectivity,
                                    thresholds=thresholds, frame_id=self.frame_id,
                                    max_nodes=max_nodes)


def load_map_file(path, *, max_pixels: int = DEFAULT_MAX_PIXELS) -> OccupancyMap:
    """Read a map_server YAML file and its image into an :class:`OccupancyMap`.

    Raises ``ValueError`` naming the file and the field for anything that does not
    parse or is out of range.
    """
    import yaml
    from PIL import Image

    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise ValueError(f"{path}: {size} bytes exceed the limit of {MAX_YAML_BYTES} for a map YAML")
        meta = yaml.safe_load(path.read_bytes())
    except OSError as error:
        raise ValueError(f"{path}: cannot read map file ({error.strerror or error})") from None
    except yaml.YAMLError as error:
        raise ValueError(f"{path}: not valid YAML ({error})") from None
    except RecursionError:
        raise ValueError(f"{path}: not a map YAML (nested too deeply)") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: expected a YAML mapping, got {type(meta).__name__}")
    missing = [key for key in REQUIRED_KEYS if key not in meta]
    if missing:
        raise ValueError(f"{path}: missing field(s) {', '.join(missing)}")

    resolution = _number(meta["resolution"], path, "resolution")
    if resolution <= 0:
        raise ValueError(f"{path}: resolution {resolution} must be > 0")
    origin = meta["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise ValueError(f"{path}: origin {origin!r} must be [x, y, yaw]")
    origin = tuple(_number(c, path, "origin") for c in origin)
    occupied = _number(meta["occupied_thresh"], path, "occupied_thresh")
    free = _number(meta["free_thresh"], path, "free_thresh")
    if not 0.0 <= free < occupied <= 1.0:
        raise ValueError(f"{path}: need 0 <= free_thresh ({free}) < occupied_thresh ({occupied}) <= 1")
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise ValueError(f"{path}: negate {negate!r} must be 0 or 1")
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise ValueError(f"{path}: mode {mode!r} is not one of {MODES}")
    image_name = meta["image"]
    if not isinstance(image_name, str) or not image_name:
        raise ValueError(f"{path}: image {image_name!r} must be a file name")
    image_path = (path.parent / image_name).resolve()

    try:
        with Image.open(image_path) as image:
            width, height = image.size
            if width * height > max_pixels:
                raise ValueError(f"{image_path}: {width} x {height} pixels exceed the limit {max_pixels}")
            image = image.convert("LA") if mode != "raw" else image.convert("L")
            pixels = np.asarray(image)
    except ValueError:
        raise
    except (OSError, Image.DecompressionBombError) as error:
        raise ValueError(f"{image_path}: cannot read image ({error})") from None

    if mode == "raw":
        grid = pixels.astype(np.int16)
        grid[grid > 100] = -1
    else:
        value, alpha = pixels[..., 0].astype(np.float64), pixels[..., 1]
        p = value / 255.0 if negate else (255.0 - value) / 255.0
        grid = np.full(p.shape, -1, dtype=np.int16)
        grid[p > occupied] = 100
        grid[p < free] = 0
        if mode == "scale":
            between = (p >= free) & (p <= occupied)
            grid[between] = np.rint(1 + 98 * (p[between] - free) / (occupied - free))
        grid[alpha == 0] = -1
    # Image row 0 is the top of the map; grid row 0 must be y index 0 (the bottom).
    grid = np.flipud(grid).astype(np.int8)
    return OccupancyMap(grid=np.ascontiguousarray(grid), resolution=resolution, origin=origin)


def thresholds_from_map_file(path) -> OccupancyThresholds:
    """The occupancy thresholds a map file declares, in OccupancyGrid percent."""
    import yaml

    meta = yaml.safe_load(Path(path).read_text())
    return OccupancyThresholds(occupied=int(round(100 * meta["occupied_thresh"])),
                               free=int(round(100 * meta["free_thresh"])))


def save_map_file(occupancy: OccupancyMap, yaml_path, *, image_name: str | None = None) -> Path:
    """Write ``occupancy`` as a map_server YAML + PGM pair (trinary, 0.65/0.196)."""
    import yaml
    from PIL import Image

    yaml_path = Path(yaml_path)
    image_name = image_name or yaml_path.with_suffix(".pgm").name
    grid = np.flipud(occupancy.grid)
    pixels = np.full(grid.shape, 205, dtype=np.uint8)  # map_saver's unknown grey
    pixels[grid == 0] = 254
    pixels[grid >= 65] = 0
    Image.fromarray(pixels, mode="L").save(yaml_path.parent / image_name)
    meta = {
        "image": image_name,
        "mode": "trinary",
        "resolution": float(occupancy.resolution),
        "origin": [float(c) for c in occupancy.origin],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return yaml_path


def _number(value, path, name) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{path}: {name} {value!r} must be a finite number")
    return float(value)
