"""Map loaders, typed map errors, inflation and the distance field."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from planner.errors import MapError
from planner.grid import (
    grid_from_ascii,
    grid_from_polygons,
    load_geojson,
    load_map,
    load_movingai,
    load_scenarios,
)
from planner.types import Grid


def test_movingai_map_loads_with_blocked_characters(movingai_dir):
    grid = load_movingai(movingai_dir / "arena.map")
    assert (grid.width, grid.height) == (49, 49)
    rows = (movingai_dir / "arena.map").read_text().splitlines()[4:]
    for y, row in enumerate(rows):
        for x, c in enumerate(row):
            assert grid.occupancy[y, x] == (c in "@OTW")


def test_scenarios_load(movingai_dir):
    qs = load_scenarios(movingai_dir / "den520d.map.scen")
    assert qs[0].start == (10, 139) and qs[0].goal == (10, 141) and qs[0].optimal == 2
    assert all(q.width == 256 and q.height == 257 for q in qs)


def write(tmp_path, text, name="m.map"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("text", "message", "line"),
    [
        ("type octile\nheight 2\nwidth 2\nmap\n..\n", "header says height 2 but 1 map rows", 6),
        ("type octile\nheight 2\nwidth 3\nmap\n..\n...\n", "row 0 has 2 cells", 5),
        ("type octile\nheight 1\nwidth 2\nmap\n.x\n", "unknown map character 'x'", 5),
        ("type hex\nheight 1\nwidth 1\nmap\n.\n", "not supported", 1),
        ("type octile\nheight 0\nwidth 0\nmap\n", "empty map", 2),
        ("hello\n", "unexpected header", 1),
        ("type octile\nheight 1\nwidth 1\n", "no 'map' line", 1),
    ],
)
def test_bad_movingai_files_name_file_and_line(tmp_path, text, message, line):
    p = write(tmp_path, text)
    with pytest.raises(MapError) as err:
        load_movingai(p)
    assert message in str(err.value)
    assert str(err.value).startswith(f"{p}:{line}: ")


def test_unknown_format_and_missing_file(tmp_path):
    with pytest.raises(MapError, match="unknown map format"):
        load_map(write(tmp_path, "x", "m.png"))
    with pytest.raises(MapError, match="not found"):
        load_map(tmp_path / "missing.map")


def test_unreadable_map_files_give_one_typed_error(tmp_path):
    """A directory where a map should be, or bytes that are not text: MapError naming
    the file, for every map format (the ASCII and GeoJSON loaders used to let the
    OSError or UnicodeDecodeError through)."""
    (tmp_path / "dir.txt").mkdir()
    with pytest.raises(MapError, match=r"dir.txt: cannot read map file"):
        load_map(tmp_path / "dir.txt")
    binary = tmp_path / "obstacles.geojson"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(MapError, match=r"obstacles.geojson: cannot read GeoJSON file"):
        load_geojson(binary, (10.0, 10.0), 1.0)
    with pytest.raises(MapError, match="scenario file not found"):
        load_scenarios(tmp_path / "missing.scen")


def test_bad_scenario_line(tmp_path):
    p = write(tmp_path, "version 1\n0\tm.map\t2\t2\t0\t0\t1\n", "m.scen")
    with pytest.raises(MapError, match=r"m.scen:2: expected 9"):
        load_scenarios(p)


def test_ascii_map_and_cell_world_round_trip():
    grid = grid_from_ascii("..#\n.#.\n...", resolution_m=0.5, origin_m=(1.0, 2.0))
    assert grid.occupancy.tolist() == [[False, False, True], [False, True, False], [False] * 3]
    assert grid.cell_to_world((2, 1)) == (2.25, 2.75)
    assert grid.world_to_cell((2.25, 2.75)) == (2, 1)
    with pytest.raises(MapError, match="column 1"):
        grid_from_ascii("..\n.?")


def test_polygons_rasterise_interior_overlap_only():
    # A square from 2 to 4 m covers cells 2 and 3 exactly; touching cells stay free.
    grid = grid_from_polygons([box(2, 2, 4, 4)], size_m=(6, 6), resolution_m=1.0)
    expected = np.zeros((6, 6), dtype=bool)
    expected[2:4, 2:4] = True
    assert (grid.occupancy == expected).all()
    tri = grid_from_polygons([[(0, 0), (6, 0), (0, 6)]], size_m=(6, 6), resolution_m=0.5)
    assert tri.occupancy[0, 0] and not tri.occupancy[-1, -1]
    with pytest.raises(MapError, match="self-intersecting"):
        grid_from_polygons([Polygon([(0, 0), (2, 2), (2, 0), (0, 2)])], (4, 4), 1.0)


def test_geojson_obstacles(tmp_path):
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {},
         "geometry": {"type": "Polygon", "coordinates": [[[1, 1], [3, 1], [3, 2], [1, 2], [1, 1]]]}}
    ]}
    p = tmp_path / "obs.geojson"
    p.write_text(json.dumps(fc))
    grid = load_geojson(p, size_m=(4, 4), resolution_m=1.0)
    assert np.argwhere(grid.occupancy).tolist() == [[1, 1], [1, 2]]
    p.write_text("{ not json")
    with pytest.raises(MapError, match="obs.geojson:1: invalid JSON"):
        load_geojson(p, size_m=(4, 4), resolution_m=1.0)


def test_inflation_keeps_radius_from_every_obstacle_centre():
    occ = np.zeros((21, 21), dtype=bool)
    occ[10, 10] = True
    grid = Grid(occ, resolution_m=0.5)
    radius = 1.2
    inflated = grid.inflated(radius)
    ys, xs = np.nonzero(~inflated.occupancy)
    # Gap from each free cell's centre of the copy to the obstacle's square.
    gap = np.hypot(np.maximum(np.abs(xs - 10) - 0.5, 0), np.maximum(np.abs(ys - 10) - 0.5, 0)) * 0.5
    assert gap.min() >= radius
    # Not over-inflated: a cell whose centre is >= radius away stays free.
    assert not inflated.occupancy[10, 10 + 3]  # centre gap = 2.5 cells = 1.25 m
    assert inflated.occupancy[10, 10 + 2]      # centre gap = 0.75 m < 1.2 m
    assert inflated.clearance_radius_m == radius
    assert inflated.clearance_obstacles is not None and inflated.clearance_obstacles[10, 10]


def test_distance_field_is_a_lower_bound_on_true_clearance():
    rng = np.random.default_rng(3)
    occ = rng.random((30, 40)) < 0.1
    grid = Grid(occ, resolution_m=0.25)
    field = grid.distance_field_m
    assert (field[occ] == 0).all()
    blocked = np.argwhere(occ)
    for y, x in np.argwhere(~occ)[::7]:
        px, py = x + 0.5, y + 0.5
        # exact distance from the centre to every blocked square and to the map edge
        d_sq = np.hypot(np.maximum(np.abs(blocked[:, 1] + 0.5 - px) - 0.5, 0),
                        np.maximum(np.abs(blocked[:, 0] + 0.5 - py) - 0.5, 0)).min()
        d_edge = min(px, py, 40 - px, 30 - py)
        true = min(d_sq, d_edge) * 0.25
        assert field[y, x] <= true + 1e-9
        assert field[y, x] >= true - math.sqrt(0.5) * 0.25 - 1e-9
    pts = grid.cells_to_world(np.array([[5.5, 5.5], [-1.0, 2.0]]))
    assert grid.clearance_m(pts)[1] == 0.0
