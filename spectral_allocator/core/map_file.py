"""map_server map files: a YAML description plus a PGM/PNG image.

Follows the semantics of ``nav2_map_server`` (the ``map_io`` loader):

* ``image`` is relative to the YAML file; image row 0 is the top of the map, so it
  is flipped to make grid row 0 the bottom (y index 0), as in ``OccupancyGrid``;
* ``p = (max - v) / max`` (or ``v / max`` when ``negate`` is 1) is the occupancy
  probability of a pixel of value ``v``, ``max`` being the image's full scale: 255 for
  8-bit images, 65535 for 16-bit PNG and PGM (a PGM of another ``maxval`` is scaled
  to 16 bits on decoding), so the thresholds apply to the real values;
* ``mode: trinary`` (default): ``p > occupied_thresh`` -> 100, ``p < free_thresh`` -> 0,
  otherwise -1 (unknown); ``scale``: in-between values scale to 1..99; ``raw``: the
  pixel value at 8-bit scale (``round(v / max * 255)``) is the occupancy value;
* a fully transparent pixel (alpha 0) is unknown.

The YAML and the image must be regular files (a FIFO, a device or a symlink loop is a
named error, :mod:`spectral_allocator.core.files`); the YAML is UTF-8, or UTF-16 with a
byte-order mark, for every loader alike; numbers such as ``1e-09`` (YAML 1.2, no dot)
are numbers.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spectral_allocator.core.files import decode_text, open_regular_file, read_regular_file
from spectral_allocator.core.graph import (
    DEFAULT_MAX_NODES,
    MapGraph,
)
from spectral_allocator.core.occupancy_graph import OccupancyThresholds, graph_from_occupancy

MODES = ("trinary", "scale", "raw")
#: The fields map_server requires (``negate`` too: nav2_map_server refuses a map without it).
REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
#: Every field a map_server YAML may have: another (a typo such as ``free_thres``) is refused
#: by name, not ignored with its value.
KNOWN_KEYS = (*REQUIRED_KEYS, "mode")

#: Images above this many pixels are refused before being decoded.
DEFAULT_MAX_PIXELS = 100_000_000
#: A map YAML is a handful of lines; bigger files are refused before parsing.
MAX_YAML_BYTES = 1024 * 1024
#: Finer than this (m per pixel) the map is smaller than any robot and every clearance
#: in metres is astronomically many pixels (``1e-09``: 10^8 pixels per 0.1 m).
MIN_RESOLUTION_M = 1e-4
#: The coarsest map accepted (m per pixel): a building's map, and one nav_msgs/OccupancyGrid
#: (a float32 resolution) carries as it is; every tool refuses the same.
MAX_RESOLUTION_M = 100.0
#: Pillow modes of 16-bit grey images (PNG "I;16", PGM of maxval > 255 "I").
SIXTEEN_BIT_MODES = ("I", "I;16", "I;16B", "I;16L", "I;16N")
#: A float with an exponent and no dot (YAML 1.2's ``1e-09``, ``2E5``), which PyYAML's
#: YAML 1.1 rules read as a string.
_EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")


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
    from PIL import Image

    path = Path(path)
    meta = read_map_yaml(path)
    _check_fields(meta, path)
    resolution = _number(meta["resolution"], path, "resolution")
    if resolution <= 0:
        raise ValueError(f"{path}: resolution {resolution} must be > 0")
    if resolution < MIN_RESOLUTION_M:
        raise ValueError(f"{path}: resolution {resolution} m per pixel is below the smallest usable "
                         f"{MIN_RESOLUTION_M} m: a robot's radius or a graph cell, in metres, would "
                         f"span {0.1 / resolution:.3g} pixels per 0.1 m")
    if resolution > MAX_RESOLUTION_M:
        raise ValueError(f"{path}: resolution {resolution:g} m per pixel is above the largest usable "
                         f"{MAX_RESOLUTION_M:g} m (a building's map; nav_msgs/OccupancyGrid keeps it "
                         "as a float32)")
    origin = meta["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise ValueError(f"{path}: origin {origin!r} must be [x, y, yaw]")
    origin = tuple(_number(c, path, "origin") for c in origin)
    occupied, free = _thresholds(meta, path)
    negate = meta["negate"]
    if negate not in (0, 1, True, False):
        raise ValueError(f"{path}: negate {negate!r} must be 0 or 1")
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise ValueError(f"{path}: mode {mode!r} is not one of {MODES}")
    image_name = meta["image"]
    if not isinstance(image_name, str) or not image_name:
        raise ValueError(f"{path}: image {image_name!r} must be a file name")
    image_path = path.parent / image_name

    try:
        with open_regular_file(image_path, "image") as handle, Image.open(handle) as image:
            width, height = image.size
            if width * height > max_pixels:
                raise ValueError(f"{image_path}: {width} x {height} pixels exceed the limit {max_pixels}")
            value, alpha, full_scale = _grey_levels(image, image_path)
    except ValueError:
        raise
    except (OSError, Image.DecompressionBombError) as error:
        raise ValueError(f"{image_path}: cannot read image ({error})") from None

    if mode == "raw":
        grid = np.rint(value * (255.0 / full_scale)).astype(np.int16)
        grid[grid > 100] = -1
    else:
        p = value / full_scale if negate else (full_scale - value) / full_scale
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


def _grey_levels(image, image_path):
    """(grey value, alpha, full scale) of a decoded image, at the image's own depth."""
    if image.mode in SIXTEEN_BIT_MODES:
        value = np.asarray(image).astype(np.float64)
        if value.size and (value.min() < 0 or value.max() > 65535):
            raise ValueError(f"{image_path}: pixel values {value.min():g}..{value.max():g} are "
                             "outside 0..65535: not an 8- or 16-bit map image")
        return value, np.full(value.shape, 255, dtype=np.uint8), 65535.0
    if image.mode == "F":
        raise ValueError(f"{image_path}: a floating-point image; map_server reads 8- and 16-bit images")
    pixels = np.asarray(image.convert("LA"))
    return pixels[..., 0].astype(np.float64), pixels[..., 1], 255.0


def _check_fields(meta: dict, path: Path) -> None:
    """Every field map_server requires is there, and none it does not know."""
    missing = [key for key in REQUIRED_KEYS if key not in meta]
    if missing:
        raise ValueError(f"{path}: missing field(s) {', '.join(missing)}")
    unknown = [str(key) for key in meta if key not in KNOWN_KEYS]
    if unknown:
        raise ValueError(f"{path}: unknown field(s) {', '.join(unknown)} (a map_server YAML has "
                         f"{', '.join(KNOWN_KEYS)})")


def read_map_yaml(path) -> dict:
    """The mapping of a map_server YAML: a regular file of at most :data:`MAX_YAML_BYTES`,
    UTF-8 (or UTF-16/32 with a byte-order mark), with YAML 1.2 numbers such as ``1e-09``.
    Every loader reads it here, so one accepts what another does."""
    import yaml

    path = Path(path)
    text = decode_text(read_regular_file(path, "map file", max_bytes=MAX_YAML_BYTES), path, "map YAML")
    try:
        meta = yaml.load(text, Loader=_yaml_loader())  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as error:
        raise ValueError(f"{path}: not valid YAML ({error})") from None
    except RecursionError:
        raise ValueError(f"{path}: not a map YAML (nested too deeply)") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: expected a YAML mapping, got {type(meta).__name__}")
    return meta


@functools.lru_cache(maxsize=1)
def _yaml_loader():
    import yaml

    class MapYamlLoader(yaml.SafeLoader):
        """SafeLoader that also reads ``1e-09`` as a float (add_implicit_resolver copies
        the resolver table for the subclass: yaml.SafeLoader is left as it is)."""

    MapYamlLoader.add_implicit_resolver("tag:yaml.org,2002:float", _EXPONENT_FLOAT,
                                        list("-+0123456789."))
    return MapYamlLoader


def thresholds_from_map_file(path) -> OccupancyThresholds:
    """The occupancy thresholds a map file declares, in OccupancyGrid percent (read and
    checked as :func:`load_map_file` does)."""
    path = Path(path)
    occupied, free = _thresholds(read_map_yaml(path), path)
    return OccupancyThresholds(occupied=int(round(100 * occupied)), free=int(round(100 * free)))


def _thresholds(meta, path) -> tuple[float, float]:
    missing = [key for key in ("occupied_thresh", "free_thresh") if key not in meta]
    if missing:
        raise ValueError(f"{path}: missing field(s) {', '.join(missing)}")
    occupied = _number(meta["occupied_thresh"], path, "occupied_thresh")
    free = _number(meta["free_thresh"], path, "free_thresh")
    if not 0.0 <= free < occupied <= 1.0:
        raise ValueError(f"{path}: need 0 <= free_thresh ({free}) < occupied_thresh ({occupied}) <= 1")
    return occupied, free


def save_map_file(occupancy: OccupancyMap, yaml_path, *, image_name: str | None = None) -> Path:
    """Write ``occupancy`` as a map_server YAML + PGM pair (trinary, 0.65/0.196)."""
    from PIL import Image

    yaml_path = Path(yaml_path)
    image_name = image_name or yaml_path.with_suffix(".pgm").name
    grid = np.flipud(occupancy.grid)
    pixels = np.full(grid.shape, 205, dtype=np.uint8)  # map_saver's unknown grey
    pixels[grid == 0] = 254
    pixels[grid >= 65] = 0
    Image.fromarray(pixels, mode="L").save(yaml_path.parent / image_name)
    return write_map_yaml(yaml_path, image_name, mode="trinary", resolution=occupancy.resolution,
                          origin=occupancy.origin)


def write_map_yaml(yaml_path, image_name: str, *, mode: str, resolution: float, origin) -> Path:
    """The map_server YAML of an image already written (thresholds 0.65 / 0.196, no negate)."""
    import yaml

    meta = {
        "image": image_name,
        "mode": mode,
        "resolution": float(resolution),
        "origin": [float(c) for c in origin],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    yaml_path = Path(yaml_path)
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return yaml_path


def _number(value, path, name) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{path}: {name} {value!r} must be a finite number")
    return float(value)
