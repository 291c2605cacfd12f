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
from planner.los import path_free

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
        # every segment, the moved end segments included, clears the inflated map
        grid = mission.planning_grid(v.radius_m)
        cells = grid.world_to_cells(wp)
        assert path_free(grid.occupancy, cells)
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
