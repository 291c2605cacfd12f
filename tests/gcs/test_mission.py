"""Mission files: valid examples load; every kind of bad file gives one located line."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from gcs.mission import MissionError, controller_params, load_mission
from gcs.routes import plan_routes

REPO = Path(__file__).resolve().parents[2]
SWARM = shutil.which("swarm", path=str(Path(sys.executable).parent)) or "swarm"

BASE = """
[mission]
name = "t"

[map]
size_m = [20, 10]
resolution_m = 0.5
obstacles = [ { box = [9, 0, 11, 7] } ]

[[vehicles]]
id = 1
start = [2, 2]
goal = [18, 2]

[[vehicles]]
id = 2
start = [2, 8]
goal = [18, 8]
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "mission.toml"
    p.write_text(textwrap.dedent(text))
    return p


@pytest.mark.parametrize("name", ["single", "crossing3", "swap8"])
def test_examples_load_and_plan(name):
    mission = load_mission(REPO / "examples" / f"{name}.toml")
    routes = plan_routes(mission)
    assert set(routes) == {v.vehicle_id for v in mission.vehicles}
    for v in mission.vehicles:
        wp = routes[v.vehicle_id].waypoints_m
        assert tuple(wp[0]) == v.start_m and tuple(wp[-1]) == v.goal_m
        # every segment, the moved end segments included, keeps radius + margin from
        # every blocked square of the map
        grid = mission.planning_grid(v.radius_m)
        assert all(grid.segment_clear_m(a, b) for a, b in zip(wp[:-1], wp[1:], strict=True))
    params = controller_params(mission)
    assert params.dwa.max_speed_m_s == mission.limits.max_speed_m_s
    assert params.conflict.fleet_max_speed_m_s == mission.limits.max_speed_m_s


def test_route_goes_around_the_obstacle(tmp_path):
    mission = load_mission(write(tmp_path, BASE))
    wp = plan_routes(mission)[1].waypoints_m
    assert wp[:, 1].max() >= 7.0 + 0.5  # passes above the wall's end at y = 7 with clearance


def fail_line(tmp_path, text, *, replace=None):
    body = BASE if replace is None else BASE.replace(*replace)
    p = write(tmp_path, body + text if replace is None else body)
    with pytest.raises(MissionError) as err:
        plan_routes(load_mission(p))
    return str(err.value)


@pytest.mark.parametrize(
    ("replace", "expected"),
    [
        (('id = 2', 'id = 1'), "mission.toml:16: [[vehicles]] #2 field 'id': duplicate vehicle id 1"),
        (('start = [2, 8]', 'start = [10, 3]'), "field 'start': point 10,3 m is inside an obstacle"),
        (('goal = [18, 8]', 'goal = [30, 8]'), "field 'goal': point 30,8 m is outside"),
        (('goal = [18, 8]', 'goal = "far"'), "field 'goal': must be [x, y] in metres"),
        (('start = [2, 8]\n', ''), "[[vehicles]] #2 field 'start': is required"),
        (('id = 2', 'id = "two"'), "field 'id': must be a whole number 1..254"),
        (('resolution_m = 0.5', 'resolution_m = -1'), "[map] field 'resolution_m': must be in [0.01, 100] m, got -1"),
        (('name = "t"', 'name = "t"\nspeed = 3'), "[mission] field 'speed': unknown field"),
        (('[mission]', '[mision]'), "unknown table 'mision'"),
        (('size_m = [20, 10]', 'size_m = [20, 10]\nfile = "x.map"'), "exactly one of file"),
    ],
)
def test_bad_fields_are_located(tmp_path, replace, expected):
    assert expected in fail_line(tmp_path, "", replace=replace)


def test_unknown_planner_and_parameters(tmp_path):
    assert "[planner] field 'name': must be one of astar, jps, jps-los" in fail_line(
        tmp_path, '\n[planner]\nname = "rrt"\n')
    assert "[dwa] field 'max_sped_m_s': unknown parameter" in fail_line(
        tmp_path, "\n[dwa]\nmax_sped_m_s = 3\n")
    assert "set the flight limits in [limits]" in fail_line(tmp_path, "\n[dwa]\nmax_speed_m_s = 3\n")


def test_unreachable_goal(tmp_path):
    walled = BASE.replace("obstacles = [ { box = [9, 0, 11, 7] } ]",
                          "obstacles = [ { box = [9, 0, 11, 10] } ]")
    p = write(tmp_path, walled)
    with pytest.raises(MissionError, match=r"vehicle 1: no route from"):
        plan_routes(load_mission(p))


def test_duplicate_ports_and_bad_urls(tmp_path):
    real = BASE.replace("id = 1\n", 'id = 1\nconnection = "udpout:127.0.0.1:14541"\n')
    ok_shared = real.replace("id = 2\n", 'id = 2\nconnection = "udpout:127.0.0.1:14541"\n')
    load_mission(write(tmp_path, ok_shared))  # one shared link, two system IDs: fine
    clash = real.replace("id = 2\n", 'id = 2\nconnection = "udpin:0.0.0.0:14541"\n')
    assert "port udp:14541 is already used by vehicle #1" in fail_line(
        tmp_path, "", replace=(BASE, clash))
    bad = real.replace("id = 2\n", 'id = 2\nconnection = "serial please"\n')
    assert "is not a connection URL" in fail_line(tmp_path, "", replace=(BASE, bad))


def test_bad_toml_and_missing_file(tmp_path):
    p = write(tmp_path, "[mission\nname = 1\n")
    with pytest.raises(MissionError, match=r"mission.toml:1: not valid TOML"):
        load_mission(p)
    with pytest.raises(MissionError, match="not found"):
        load_mission(tmp_path / "nope.toml")


@pytest.mark.parametrize("command", ["check", "run"])
def test_cli_bad_mission_one_line_exit_2_nothing_flown(tmp_path, command):
    p = write(tmp_path, BASE.replace("id = 2", "id = 1"))
    out = tmp_path / "out"
    proc = subprocess.run([SWARM, command, str(p), *(["--out", str(out)] if command == "run"
                                                     else [])],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "duplicate vehicle id 1" in lines[0]
    assert not out.exists(), "nothing may be started or written for a bad mission"


def test_cli_check_ok(tmp_path):
    proc = subprocess.run([SWARM, "check", str(REPO / "examples" / "crossing3.toml"), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert '"vehicles"' in proc.stdout


# Issue 10, item 5: each bad input is refused by load_mission (so by check and run alike)
# with one line naming file:line, table and field. Lines are BASE's (line 1 is empty).
NO_WALL = ("obstacles = [ { box = [9, 0, 11, 7] } ]", "obstacles = []")
BAD_INPUTS = {
    "nan in an obstacle box": (
        ("box = [9, 0, 11, 7]", "box = [nan, 0, 11, 7]"),
        "mission.toml:8: [map] field 'obstacles': obstacle 0: box must be"),
    "a 1e308 m map": (
        ("size_m = [20, 10]", "size_m = [1e308, 10]"),
        "mission.toml:6: [map] field 'size_m': must be [x, y] with each coordinate in "
        "(0, 100000] m"),
    "1e-300 m cells": (
        ("resolution_m = 0.5", "resolution_m = 1e-300"),
        "mission.toml:7: [map] field 'resolution_m': must be in [0.01, 100] m"),
    "a map above 16 M cells": (
        ("size_m = [20, 10]\nresolution_m = 0.5", "size_m = [50000, 50000]\nresolution_m = 1"),
        "mission.toml:6: [map] field 'size_m': 50000 x 50000 m at 1 m is 2.5e+09 cells, "
        "more than the 16777216"),
    "an obstacle at 1e155": (
        ("box = [9, 0, 11, 7]", "box = [9, 0, 1e155, 7]"),
        "mission.toml:8: [map] field 'obstacles': obstacle 0: box must be"),
    "a circle of radius 1e308": (
        ("box = [9, 0, 11, 7]", "center = [10, 5], radius_m = 1e308"),
        "mission.toml:8: [map] field 'obstacles': obstacle 0: circle needs"),
    "max speed 1e308": (
        ("[[vehicles]]\nid = 1", "[limits]\nmax_speed_m_s = 1e308\n\n[[vehicles]]\nid = 1"),
        "mission.toml:11: [limits] field 'max_speed_m_s': must be in [0.01, 50] m/s, got 1e+308"),
    "max accel 1e308": (
        ("[[vehicles]]\nid = 1", "[limits]\nmax_accel_m_s2 = 1e308\n\n[[vehicles]]\nid = 1"),
        "mission.toml:11: [limits] field 'max_accel_m_s2': must be in [0.01, 50] m/s^2"),
    "a vehicle's own max speed above the fleet's": (
        ("goal = [18, 2]", "goal = [18, 2]\nmax_speed_m_s = 2.01"),
        "mission.toml:14: [[vehicles]] #1 field 'max_speed_m_s': 2.01 is above the fleet's "
        "[limits] max_speed_m_s = 2"),
    "a vehicle's own climb rate of 0": (
        ("goal = [18, 2]", "goal = [18, 2]\nmax_climb_m_s = 0"),
        "mission.toml:14: [[vehicles]] #1 field 'max_climb_m_s': must be in [0.01, 20] m/s"),
    "altitude 1e308": (
        ("goal = [18, 2]", "goal = [18, 2]\naltitude_m = 1e308"),
        "mission.toml:14: [[vehicles]] #1 field 'altitude_m': must be in [0.5, 500] m"),
    "time limit 1e308": (
        ('name = "t"', 'name = "t"\ntime_limit_s = 1e308'),
        "mission.toml:4: [mission] field 'time_limit_s': must be in [1, 86400] s"),
    "[local_planner] value run refused": (
        ("[[vehicles]]\nid = 1", "[local_planner]\nmax_obstacles = 0\n\n[[vehicles]]\nid = 1"),
        "mission.toml:11: [local_planner] field 'max_obstacles': must be in [1, 1000]"),
    "[local_planner] nested table": (
        ("[[vehicles]]\nid = 1", "[local_planner]\ndwa = 1\n\n[[vehicles]]\nid = 1"),
        "mission.toml:11: [local_planner] field 'dwa': unknown field"),
    "[conflict] value out of range": (
        ("[[vehicles]]\nid = 1", "[conflict]\nhorizon_s = 1e308\n\n[[vehicles]]\nid = 1"),
        "mission.toml:11: [conflict] field 'horizon_s': must be in (0, 60] s"),
    "[dwa] more prediction steps than the bound": (
        ("[[vehicles]]\nid = 1", "[dwa]\nhorizon_s = 60\npredict_dt_s = 0.005\n\n"
                                 "[[vehicles]]\nid = 1"),
        "mission.toml:11: [dwa] field 'horizon_s': horizon_s / predict_dt_s is 12000"),
    "UDP port 99999": (
        ("id = 1\n", 'id = 1\nconnection = "udpout:127.0.0.1:99999"\n'),
        "mission.toml:12: [[vehicles]] #1 field 'connection': 'udpout:127.0.0.1:99999': port "
        "must be in [1, 65535]"),
    "a connection scheme run cannot open": (
        ("id = 1\n", 'id = 1\nconnection = "udpbcast:127.0.0.1:14550"\n'),
        "[[vehicles]] #1 field 'connection': 'udpbcast:127.0.0.1:14550' is not a "
        "connection URL"),
    "a serial baud rate of 0": (
        ("id = 1\n", 'id = 1\nconnection = "/dev/ttyUSB0,0"\n'),
        "[[vehicles]] #1 field 'connection': '/dev/ttyUSB0,0': baud rate must be in"),
    "fake and real vehicles mixed": (
        ("id = 2\n", 'id = 2\nconnection = "udpout:127.0.0.1:14541"\n'),
        "mission.toml:17: [[vehicles]] #2 field 'connection': mixing 'fake' and real"),
    "two vehicles at the same start": (
        ("start = [2, 8]", "start = [2, 2]"),
        "mission.toml:17: [[vehicles]] #2 field 'start': point 2,2 m is 0 m from vehicle "
        "#1's start, closer than their radii (1 m)"),
    "two starts closer than r1 + r2": (
        ("start = [2, 8]", "start = [2.9, 2]"),
        "[[vehicles]] #2 field 'start': point 2.9,2 m is 0.9 m from vehicle #1's start"),
    "two vehicles with the same goal": (
        ("goal = [18, 8]", "goal = [18, 2]"),
        "mission.toml:18: [[vehicles]] #2 field 'goal': point 18,2 m is 0 m from vehicle "
        "#1's goal"),
    "faults for a vehicle not in the mission": (
        ("[[vehicles]]\nid = 1", "[[sitl.faults]]\nvehicle = 9\nloss_in = 0.5\n\n"
                                 "[[vehicles]]\nid = 1"),
        "mission.toml:10: [sitl] field 'faults': fault 1: 'vehicle' must be the id of a "
        "vehicle of this mission (1, 2), got 9"),
    "two fault tables for one vehicle": (
        ("[[vehicles]]\nid = 1", "[[sitl.faults]]\nvehicle = 1\n\n[[sitl.faults]]\n"
                                 "vehicle = 1\n\n[[vehicles]]\nid = 1"),
        "[sitl] field 'faults': fault 2: vehicle 1 already has a fault table"),
    "a fault latency of inf": (
        ("[[vehicles]]\nid = 1", "[[sitl.faults]]\nvehicle = 1\nlatency_s = inf\n\n"
                                 "[[vehicles]]\nid = 1"),
        "[sitl] field 'faults': fault 1: latency_s must be in [0, 10] s, got inf"),
    "nan obstacle waypoints": (
        ("[[vehicles]]\nid = 1", "[[obstacles]]\nstart = [5, 5]\nwaypoints = [[5, 5], "
                                 "[nan, 5]]\nspeed_m_s = 1\n\n[[vehicles]]\nid = 1"),
        "mission.toml:12: [[obstacles]] #1 field 'waypoints': must be a list of [x, y] in "
        "[-1e+06, 1e+06] m, got [nan, 5]"),
    "a [bus] endpoint that does not parse": (
        ("[[vehicles]]\nid = 1", '[bus]\nconnect = ["garbage"]\n\n[[vehicles]]\nid = 1'),
        "mission.toml:11: [bus] field 'connect': 'garbage' is not a zenoh endpoint"),
    "a [bus] endpoint port out of range": (
        ("[[vehicles]]\nid = 1", '[bus]\nlisten = ["tcp/127.0.0.1:70000"]\n\n'
                                 "[[vehicles]]\nid = 1"),
        "[bus] field 'listen': 'tcp/127.0.0.1:70000': port 70000 is not in 0..65535"),
    "[bus] client mode without a router": (
        ("[[vehicles]]\nid = 1", '[bus]\nmode = "client"\n\n[[vehicles]]\nid = 1'),
        "mission.toml:11: [bus] field 'mode': mode 'client' needs at least one connect"),
    "[sitl] home altitude inf": (
        ("[[vehicles]]\nid = 1", "[sitl]\nhome = [47.4, 8.5, inf]\n\n[[vehicles]]\nid = 1"),
        "mission.toml:11: [sitl] field 'home': [lat_deg, lon_deg, alt_m]: alt_m must be in "
        "[-500, 9000] m, got inf"),
    "[sitl] speedup inf": (
        ("[[vehicles]]\nid = 1", "[sitl]\nspeedup = inf\n\n[[vehicles]]\nid = 1"),
        "mission.toml:11: [sitl] field 'speedup': must be in [0.01, 100], got inf"),
    "a radius larger than the map": (
        ("goal = [18, 2]", "goal = [18, 2]\nradius_m = 30"),
        "mission.toml:14: [[vehicles]] #1 field 'radius_m': a vehicle of radius 30 m does "
        "not fit in the 20 x 10 m map"),
    "a radius of many cells": (
        ("resolution_m = 0.5", "resolution_m = 0.01"),
        "[[vehicles]] #1 field 'radius_m': radius_m + [planner] margin_m = 0.6 m spans 60 "
        "cells"),
    "an integer too large for a float": (
        ("goal = [18, 2]", "goal = [18, 2]\naltitude_m = 9223372036854775807"),
        "[[vehicles]] #1 field 'altitude_m': must be in [0.5, 500] m"),
    "obstacles beside a map file": (
        ("size_m = [20, 10]", 'file = "x.map"'),
        "mission.toml:8: [map] field 'obstacles': applies only with size_m"),
    "a newline in an unknown field name": (
        ('name = "t"', 'name = "t"\n"a\\nb" = 1'),
        "[mission] field 'a\\nb': unknown field"),
}


@pytest.mark.parametrize(("replace", "expected"), BAD_INPUTS.values(), ids=BAD_INPUTS.keys())
def test_bad_input_is_refused_with_file_line_table_and_field(tmp_path, replace, expected):
    assert expected in fail_line(tmp_path, "", replace=replace)


@pytest.mark.parametrize(("replace", "expected"), BAD_INPUTS.values(), ids=BAD_INPUTS.keys())
def test_bad_input_error_is_one_line(tmp_path, replace, expected):
    assert "\n" not in fail_line(tmp_path, "", replace=replace)


def test_obstacle_coordinates_from_geojson_are_bounded(tmp_path):
    (tmp_path / "o.geojson").write_text(
        '{"type": "Polygon", "coordinates": [[[1, 1], [1e155, 1], [1, 2], [1, 1]]]}')
    text = BASE.replace("obstacles = [ { box = [9, 0, 11, 7] } ]", 'geojson = "o.geojson"')
    assert "obstacle 0 has a coordinate that is not finite or farther than 1e+06 m" in \
        fail_line(tmp_path, "", replace=(BASE, text))


def test_every_parameter_field_has_a_documented_range():
    from gcs.mission import RANGES, param_fields

    missing = [f"{t}.{k}" for t in ("local_planner", "dwa", "conflict", "safety", "passages")
               for k, f in param_fields(t).items()
               if str(f.type) not in ("str", "bool") and f"{t}.{k}" not in RANGES]
    assert missing == []


@pytest.mark.parametrize("doc", ["gcs/mission.py", "docs/missions.md"])
def test_every_range_is_written_in_the_docs(doc):
    from gcs.mission import RANGES

    text = (REPO / doc).read_text()
    undocumented = [key for key, bound in RANGES.items()
                    if not any(key in line and bound.text() in line
                               for line in text.splitlines())]
    assert undocumented == []


def _with_bus(tmp_path: Path, table: str) -> str:
    return fail_line(tmp_path, "", replace=("[[vehicles]]\nid = 1",
                                            f"[bus]\n{table}\n\n[[vehicles]]\nid = 1"))


def test_bus_credentials_file_is_checked_at_load(tmp_path):
    assert "mission.toml:11: [bus] field 'credentials_file': bus credentials file" in \
        _with_bus(tmp_path, 'credentials_file = "nope.credentials"')


def test_bus_user_needs_a_credentials_file(tmp_path):
    assert "mission.toml:11: [bus] field 'user': needs a credentials_file" in \
        _with_bus(tmp_path, 'user = "gcs"')


def test_bus_credentials_load_relative_to_the_mission(tmp_path):
    creds = tmp_path / "bus.credentials"
    creds.write_text("gcs:secret\n")
    creds.chmod(0o600)
    text = BASE.replace("[[vehicles]]\nid = 1",
                        '[bus]\ncredentials_file = "bus.credentials"\nuser = "gcs"\n\n'
                        "[[vehicles]]\nid = 1", 1)
    assert load_mission(write(tmp_path, text)).bus.credentials_file == str(creds)


def test_a_start_is_judged_by_its_own_clearance_not_its_cells():
    import numpy as np

    from gcs.mission_model import placement_problem
    from planner.types import Grid

    occ = np.zeros((10, 10), dtype=bool)
    occ[5, 5] = True  # the square [5, 6] x [5, 6] m
    grid = Grid(occ, 1.0)
    inflated = grid.inflated(1.2)
    assert inflated.is_free((3, 5))  # its centre is 1.5 m from the square
    assert placement_problem(grid, inflated, (3.75, 5.5), 1.2) is None      # 1.25 m
    assert "closer than" in placement_problem(grid, inflated, (3.85, 5.5), 1.2)  # 1.15 m


@pytest.mark.parametrize(("margin_m", "kept"), [(0.05, False), (0.6, True), (2.0, False)])
def test_routes_keep_the_shields_margin_where_the_map_leaves_room(tmp_path, margin_m, kept):
    """With ``[safety] margin_m`` past the planner margin (0.1 m) a route keeps it from
    the wall's end (0.6 m: the 3 m gap above the wall has room); at 2 m the gap has no
    room for it, and the route falls back to the planner margin instead of failing."""
    mission = load_mission(write(tmp_path, BASE + f"\n[safety]\nmargin_m = {margin_m}\n"))
    r = mission.vehicles[0].radius_m
    wp = plan_routes(mission)[1].waypoints_m
    wide = mission.grid.inflated(r + 0.6)
    keeps = all(wide.segment_clear_m(a, b) for a, b in zip(wp[:-1], wp[1:], strict=True))
    assert keeps is kept
    narrow = mission.planning_grid(r)
    assert all(narrow.segment_clear_m(a, b) for a, b in zip(wp[:-1], wp[1:], strict=True))
