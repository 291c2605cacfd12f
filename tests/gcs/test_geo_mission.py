"""Geographic missions (issue 12.4): starts, goals and GeoJSON obstacles in WGS84 about
`[map] geo_origin` (GeoJSON as RFC 7946: [longitude, latitude]); without geo_origin a
GeoJSON file stays in map-frame metres; report.json carries both frames."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from gcs.geo import geo_to_map_m, map_to_geo
from gcs.mission import MissionError, load_mission

ORIGIN = (47.397742, 8.545594)
REPO = Path(__file__).resolve().parents[2]


def at_m(x: float, y: float) -> list[float]:
    """[lat, lon] of map point x east, y north of ORIGIN."""
    return list(map_to_geo(ORIGIN, x, y))


def mission(tmp_path: Path, *, geo: bool = True, start: str | None = None,
            goal: str | None = None, geojson: dict | None = None) -> Path:
    start = start or f"start_geo = {at_m(2.0, 2.0)}"
    goal = goal or f"goal_geo = {at_m(26.0, 24.0)}"
    lines = ['[mission]', 'name = "geo"', '', '[map]', 'size_m = [30, 30]',
             'resolution_m = 0.5']
    if geo:
        lines.append(f"geo_origin = {list(ORIGIN)}")
    if geojson is not None:
        (tmp_path / "b.geojson").write_text(json.dumps(geojson))
        lines.append('geojson = "b.geojson"')
    lines += ['', '[[vehicles]]', 'id = 1', start, goal, 'altitude_m = 5', 'radius_m = 0.4']
    p = tmp_path / "geo.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_the_conversions_invert_each_other_to_a_millimetre():
    x, y = geo_to_map_m(ORIGIN, *map_to_geo(ORIGIN, 1234.5, -678.9))
    assert (abs(x - 1234.5) < 1e-3, abs(y + 678.9) < 1e-3) == (True, True)


def test_start_and_goal_in_degrees_become_map_metres(tmp_path):
    v = load_mission(mission(tmp_path)).vehicles[0]
    assert (math.dist(v.start_m, (2.0, 2.0)) < 1e-6, math.dist(v.goal_m, (26.0, 24.0)) < 1e-6) \
        == (True, True)


def test_a_thousandth_of_a_degree_north_is_111_m():
    """The scale is the Earth's, not a unit mix-up: 0.001 deg of latitude is 111.3 m."""
    _, y = geo_to_map_m(ORIGIN, ORIGIN[0] + 0.001, ORIGIN[1])
    assert 111.0 < y < 111.5


def test_degrees_without_geo_origin_are_refused_in_one_line(tmp_path):
    with pytest.raises(MissionError, match=r"start_geo.*needs \[map\] geo_origin"):
        load_mission(mission(tmp_path, geo=False))


def test_start_and_start_geo_together_are_refused(tmp_path):
    both = f"start = [2, 2]\nstart_geo = {at_m(2.0, 2.0)}"
    with pytest.raises(MissionError, match="not both"):
        load_mission(mission(tmp_path, start=both))


@pytest.mark.parametrize("lat", [90.0, -91.0])
def test_a_latitude_out_of_range_is_refused(tmp_path, lat):
    with pytest.raises(MissionError, match="lat_deg in"):
        load_mission(mission(tmp_path, goal=f"goal_geo = [{lat}, 8.5]"))


def building(corners_m: list[tuple[float, float]], geo: bool) -> dict:
    ring = [([*reversed(map_to_geo(ORIGIN, x, y))] if geo else [x, y])
            for x, y in [*corners_m, corners_m[0]]]
    return {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {},
         "geometry": {"type": "Polygon", "coordinates": [ring]}}]}


BOX = [(10.0, 10.0), (16.0, 10.0), (16.0, 14.0), (10.0, 14.0)]


def blocked(mission_path: Path, xy: tuple[float, float]) -> bool:
    grid = load_mission(mission_path).grid
    col, row = grid.world_to_cell(xy)
    return bool(grid.occupancy[row, col])


def test_geojson_in_lon_lat_blocks_the_building_where_it_stands(tmp_path):
    p = mission(tmp_path, geojson=building(BOX, geo=True))
    assert (blocked(p, (13.0, 12.0)), blocked(p, (13.0, 16.0)), blocked(p, (8.0, 12.0))) == \
        (True, False, False)


def test_geojson_without_geo_origin_stays_in_map_metres(tmp_path):
    p = mission(tmp_path, geo=False, start="start = [2, 2]", goal="goal = [26, 24]",
                geojson=building(BOX, geo=False))
    assert (blocked(p, (13.0, 12.0)), blocked(p, (13.0, 16.0))) == (True, False)


def test_run_report_carries_both_frames(tmp_path):
    """swarm run --lockstep on the geographic mission (fake vehicles, real UDP MAVLink):
    the report gives geo_origin and each point in metres and in degrees, and validates;
    the tlog has LOCAL_POSITION_NED and GLOBAL_POSITION_INT."""
    from tests.gcs.test_report_schema import errors
    from tests.gcs.test_run import swarm_run

    proc, report, _ = swarm_run(mission(tmp_path, goal=f"goal_geo = {at_m(10.0, 6.0)}"),
                                tmp_path / "out", "--lockstep")
    assert proc.returncode == 0, proc.stderr[-2000:]
    v = report["vehicles"][0]
    assert (report["geo_origin"], v["start_m"], v["goal_m"]) == \
        (list(ORIGIN), [2.0, 2.0], [10.0, 6.0])
    assert max(abs(a - b) for a, b in zip(v["goal_geo"], at_m(10.0, 6.0), strict=True)) < 1e-7
    assert errors("run", report) == []
    # the tlog holds the vehicle's positions in both frames too, as it sent them
    from tests.gcs.test_run import tlog_types

    (tlog,) = (tmp_path / "out").glob("*.tlog")
    assert {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"} <= tlog_types(tlog)
