"""Map loaders: MovingAI `.map` and `.scen` files, ASCII art, and polygon obstacles.

Every loader returns a `planner.types.Grid` or raises `MapError` naming the file and
line (or the polygon) that is wrong, so a user sees one clear line for a bad map. No
loader allocates a grid of more than `MAX_GRID_CELLS` cells, and polygon coordinates
must be finite and within `MAX_COORD_M` of the origin.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from planner.errors import MapError, SwarmError
from planner.types import Cell, Grid

MOVINGAI_FREE = frozenset(".GS")
MOVINGAI_BLOCKED = frozenset("@OTW")
ASCII_FREE = frozenset(".GS ")
ASCII_BLOCKED = frozenset("#@OTWX")
MAX_GRID_CELLS = 16 * 1024 * 1024
"""The largest map a loader builds (16 M cells, 16 MiB of occupancy; planning needs a few
times that): a bigger one is refused before anything is allocated."""
MAX_COORD_M = 1e6
"""Obstacle coordinates must lie within this distance (m) of the map frame's origin."""
_RASTER_CHUNK = 1 << 20  # cells tested against one polygon at a time (bounds memory)


def check_grid_size(width: float, height: float, what: str, *, path: str | None = None,
                    line: int | None = None) -> None:
    """MapError unless a ``width`` x ``height`` grid has at most MAX_GRID_CELLS cells."""
    if not (width * height <= MAX_GRID_CELLS):  # also refuses NaN
        raise MapError(f"{what} is {width:.6g} x {height:.6g} cells, more than the "
                       f"{MAX_GRID_CELLS} cells a map may have", path=path, line=line)


@dataclass(frozen=True)
class ScenarioQuery:
    """One line of a MovingAI `.scen` file: cells are (x, y) = (column, row)."""

    bucket: int
    map_name: str
    width: int
    height: int
    start: Cell
    goal: Cell
    optimal: float
    line: int
    optimal_text: str = ""

    @property
    def tolerance(self) -> float:
        """How far a correct length may differ from ``optimal`` as printed: 1e-4, or one
        unit in the sixth significant digit for files that print six digits (their data
        README says half a unit, but e.g. den520d line 686 prints 273.764 for an exact
        273.76450198..., so some values were truncated rather than rounded)."""
        digits = sum(c.isdigit() for c in self.optimal_text.lstrip("0.")) or 1
        if digits > 6 or self.optimal <= 0:
            return 1e-4
        return max(1e-4, 10 ** (math.floor(math.log10(self.optimal)) - 5) * 1.001)


def read_text_file(path: FsPath, what: str, encoding: str = "utf-8",
                   error: Callable[..., SwarmError] = MapError) -> str:
    """The text of ``path``, or ``error`` (given ``path=``) naming ``what`` when the file
    is missing, unreadable (a directory, no permission) or not in ``encoding``."""
    try:
        return path.read_text(encoding=encoding)
    except FileNotFoundError:
        raise error(f"{what} not found", path=str(path)) from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:  # ValueError: NUL in the name
        raise error(f"cannot read {what}: {exc}", path=str(path)) from None


def load_movingai(path: str | FsPath, resolution_m: float = 1.0) -> Grid:
    """Read a MovingAI `.map` file (`type octile`, `height`, `width`, `map`, rows)."""
    p = FsPath(path)
    text = read_text_file(p, "map file", encoding="ascii")
    lines = text.splitlines()
    header: dict[str, str] = {}
    row0 = None
    for i, raw in enumerate(lines[:16]):
        line = raw.strip()
        if line == "map":
            row0 = i + 1
            break
        parts = line.split()
        if len(parts) != 2 or parts[0] not in ("type", "height", "width"):
            raise MapError(
                f"unexpected header line {raw!r}; a MovingAI map starts with "
                "'type octile', 'height H', 'width W', 'map'",
                path=str(p), line=i + 1,
            )
        header[parts[0]] = parts[1]
    if row0 is None:
        raise MapError("no 'map' line after the header (is this a MovingAI .map file?)",
                       path=str(p), line=1)
    for key in ("type", "height", "width"):
        if key not in header:
            raise MapError(f"header has no '{key}' line", path=str(p), line=row0)
    if header["type"] != "octile":
        raise MapError(f"map type {header['type']!r} is not supported (only 'octile')",
                       path=str(p), line=1)
    try:
        height, width = int(header["height"]), int(header["width"])
    except ValueError:
        raise MapError("height and width must be whole numbers", path=str(p), line=2) from None
    if height <= 0 or width <= 0:
        raise MapError(f"empty map ({width} x {height})", path=str(p), line=2)
    check_grid_size(width, height, "the map", path=str(p), line=2)
    rows = lines[row0:]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) != height:
        raise MapError(f"header says height {height} but {len(rows)} map rows follow",
                       path=str(p), line=row0 + min(len(rows), height) + 1)
    occ = np.zeros((height, width), dtype=bool)
    for y, row in enumerate(rows):
        row = row.rstrip("\r")
        if len(row) != width:
            raise MapError(f"row {y} has {len(row)} cells, header says width {width}",
                           path=str(p), line=row0 + y + 1)
        chars = set(row)
        bad = chars - MOVINGAI_FREE - MOVINGAI_BLOCKED
        if bad:
            c = sorted(bad)[0]
            raise MapError(f"unknown map character {c!r} at column {row.index(c)} "
                           "(passable: . G S; blocked: @ O T W)",
                           path=str(p), line=row0 + y + 1)
        codes = np.frombuffer(row.encode("ascii"), dtype=np.uint8)
        occ[y] = np.isin(codes, np.frombuffer(b"@OTW", dtype=np.uint8))
    return Grid(occ, resolution_m, (0.0, 0.0), p.name)


def load_scenarios(path: str | FsPath) -> list[ScenarioQuery]:
    """Read a MovingAI `.scen` file (`version 1`, then tab-separated queries)."""
    p = FsPath(path)
    lines = read_text_file(p, "scenario file").splitlines()
    if not lines or not lines[0].strip().startswith("version"):
        raise MapError("a MovingAI scenario file starts with 'version 1'", path=str(p), line=1)
    out = []
    for i, raw in enumerate(lines[1:], start=2):
        if not raw.strip():
            continue
        parts = raw.split("\t") if "\t" in raw else raw.split()
        if len(parts) != 9:
            raise MapError(f"expected 9 tab-separated fields, found {len(parts)}",
                           path=str(p), line=i)
        try:
            b, w, h, sx, sy, gx, gy = (int(v) for v in (parts[0], *parts[2:8]))
            opt = float(parts[8])
        except ValueError:
            raise MapError("bucket, size and coordinates must be integers and the optimal "
                           "length a number", path=str(p), line=i) from None
        out.append(ScenarioQuery(b, parts[1], w, h, (sx, sy), (gx, gy), opt, i, parts[8].strip()))
    return out


def grid_from_ascii(text: str, resolution_m: float = 1.0,
                    origin_m: tuple[float, float] = (0.0, 0.0), name: str = "ascii") -> Grid:
    """ASCII art, one row per line: `.` (or space, S, G) free; `#` `@` `O` `T` `W` `X` blocked."""
    rows = text.strip("\n").splitlines()
    if not rows or not any(r.strip() for r in rows):
        raise MapError("empty ASCII map", path=name)
    width = max(len(r) for r in rows)
    check_grid_size(width, len(rows), "the ASCII map", path=name)
    occ = np.zeros((len(rows), width), dtype=bool)
    for y, row in enumerate(rows):
        for x, c in enumerate(row):
            if c in ASCII_BLOCKED:
                occ[y, x] = True
            elif c not in ASCII_FREE:
                raise MapError(f"unknown map character {c!r} at column {x} "
                               "(free: . S G space; blocked: # @ O T W X)", path=name, line=y + 1)
    return Grid(occ, resolution_m, origin_m, name)


def grid_from_polygons(polygons: Iterable[Any], size_m: tuple[float, float],
                       resolution_m: float, origin_m: tuple[float, float] = (0.0, 0.0),
                       name: str = "polygons") -> Grid:
    """Rasterise obstacles (shapely geometries, GeoJSON geometry dicts, or coordinate lists
    [[x, y], ...]) in map-frame metres: a cell is blocked when an obstacle overlaps the
    interior of its square (touching an edge does not block)."""
    import shapely
    from shapely.geometry import Polygon, shape

    if not (resolution_m > 0 and size_m[0] > 0 and size_m[1] > 0):
        raise MapError("map size and resolution must be > 0", path=name)
    if not all(math.isfinite(v) for v in (resolution_m, *size_m, *origin_m)):
        raise MapError("map size, resolution and origin must be finite", path=name)
    w_cells, h_cells = size_m[0] / resolution_m - 1e-9, size_m[1] / resolution_m - 1e-9
    check_grid_size(math.ceil(w_cells) if math.isfinite(w_cells) else w_cells,
                    math.ceil(h_cells) if math.isfinite(h_cells) else h_cells,
                    f"a {size_m[0]:g} x {size_m[1]:g} m map at {resolution_m:g} m", path=name)
    width, height = int(math.ceil(w_cells)), int(math.ceil(h_cells))
    occ = np.zeros((height, width), dtype=bool)
    for k, item in enumerate(polygons):
        try:
            if isinstance(item, dict):
                geom = shape(item.get("geometry", item))
            elif hasattr(item, "geom_type"):
                geom = item
            else:
                geom = Polygon(item)
        except Exception as exc:  # shapely raises several types for bad coordinates
            raise MapError(f"obstacle {k} is not a valid geometry: {exc}", path=name) from None
        coords = shapely.get_coordinates(geom)
        if not (np.isfinite(coords).all() and (np.abs(coords) <= MAX_COORD_M).all()):
            # checked before is_valid: GEOS warns on NaN and overflows on huge values
            raise MapError(f"obstacle {k} has a coordinate that is not finite or farther "
                           f"than {MAX_COORD_M:g} m from the origin", path=name)
        if geom.is_empty or not geom.is_valid:
            raise MapError(f"obstacle {k} is empty or self-intersecting", path=name)
        minx, miny, maxx, maxy = geom.bounds
        x0 = min(max(int(math.floor((minx - origin_m[0]) / resolution_m)), 0), width)
        y0 = min(max(int(math.floor((miny - origin_m[1]) / resolution_m)), 0), height)
        x1 = max(min(int(math.ceil((maxx - origin_m[0]) / resolution_m)), width), 0)
        y1 = max(min(int(math.ceil((maxy - origin_m[1]) / resolution_m)), height), 0)
        if x1 <= x0 or y1 <= y0:
            continue
        shapely.prepare(geom)
        rows_per_chunk = max(1, _RASTER_CHUNK // (x1 - x0))
        for ya in range(y0, y1, rows_per_chunk):
            xs, ys = np.meshgrid(np.arange(x0, x1), np.arange(ya, min(ya + rows_per_chunk, y1)))
            bx = origin_m[0] + xs.ravel() * resolution_m
            by = origin_m[1] + ys.ravel() * resolution_m
            boxes = shapely.box(bx, by, bx + resolution_m, by + resolution_m)
            hit = shapely.intersects(geom, boxes) & ~shapely.touches(geom, boxes)
            occ[ys.ravel()[hit], xs.ravel()[hit]] = True
    return Grid(occ, resolution_m, origin_m, name)


def load_geojson(path: str | FsPath, size_m: tuple[float, float], resolution_m: float,
                 origin_m: tuple[float, float] = (0.0, 0.0),
                 to_map_m: Callable[[float, float], tuple[float, float]] | None = None) -> Grid:
    """A GeoJSON FeatureCollection (or geometry) of obstacles: in map-frame metres, or,
    with ``to_map_m`` (lon_deg, lat_deg -> x, y metres), in WGS84 longitude and latitude
    as RFC 7946 has them."""
    p = FsPath(path)
    try:
        data = json.loads(read_text_file(p, "GeoJSON file"))
    except json.JSONDecodeError as exc:
        raise MapError(f"invalid JSON: {exc.msg}", path=str(p), line=exc.lineno) from None
    feats: Sequence[Any]
    if isinstance(data, dict) and data.get("type") == "FeatureCollection":
        feats = data.get("features", [])
    elif isinstance(data, dict) and "type" in data:
        feats = [data]
    else:
        raise MapError("expected a GeoJSON FeatureCollection or geometry", path=str(p))
    if to_map_m is not None:
        try:
            feats = [_mapped(f, to_map_m) for f in feats]
        except (TypeError, ValueError, IndexError):
            raise MapError("a coordinate is not a [longitude, latitude] pair of numbers",
                           path=str(p)) from None
    return grid_from_polygons(feats, size_m, resolution_m, origin_m, name=p.name)


def _mapped(node: Any, to_map_m: Callable[[float, float], tuple[float, float]]) -> Any:
    """A GeoJSON object with every position of its ``coordinates`` passed through
    ``to_map_m`` (an RFC 7946 position is [longitude, latitude, (altitude)])."""
    def convert(c: Any) -> Any:
        if isinstance(c, list) and c and isinstance(c[0], (int, float)):
            return list(to_map_m(float(c[0]), float(c[1])))
        if isinstance(c, list):
            return [convert(x) for x in c]
        raise ValueError("not a position")

    if isinstance(node, dict):
        return {k: (convert(v) if k == "coordinates" else _mapped(v, to_map_m))
                for k, v in node.items()}
    if isinstance(node, list):
        return [_mapped(x, to_map_m) for x in node]
    return node


def load_map(path: str | FsPath, resolution_m: float = 1.0) -> Grid:
    """Pick the loader by file suffix: `.map` (MovingAI) or `.txt`/`.ascii` (ASCII art)."""
    p = FsPath(path)
    suffix = p.suffix.lower()
    if suffix == ".map":
        return load_movingai(p, resolution_m)
    if suffix in (".txt", ".ascii"):
        return grid_from_ascii(read_text_file(p, "map file"), resolution_m, name=str(p))
    raise MapError(f"unknown map format {suffix or '(no suffix)'!r}; use a MovingAI .map, "
                   "an ASCII .txt, or obstacles in a mission file", path=str(p))
