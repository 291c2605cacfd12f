"""`swarm plan` through the real console script: output, JSON lines, exit codes."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SWARM = shutil.which("swarm", path=str(Path(sys.executable).parent)) or "swarm"


def swarm(*args, check_rc=None):
    proc = subprocess.run([SWARM, *map(str, args)], capture_output=True, text=True, timeout=120)
    if check_rc is not None:
        assert proc.returncode == check_rc, proc.stderr
    return proc


def test_help_lists_subcommands():
    out = swarm("--help", check_rc=0).stdout
    for cmd in ("plan", "sitl", "run", "check"):
        assert cmd in out


def test_single_query_json(movingai_dir):
    proc = swarm("plan", movingai_dir / "den520d.map", "--start", "10,139", "--goal", "200,200",
                 "--algo", "jps", "--json", check_rc=0)
    rec = json.loads(proc.stdout)
    assert rec["start"] == [10, 139] and rec["goal"] == [200, 200]
    assert rec["waypoints"][0] == [10.5, 139.5] and rec["waypoints"][-1] == [200.5, 200.5]
    # the optimal 8-connected length, from an independent planner (A*) in this process:
    # 223.47, well above the 215.3 octile bound a detour-free route would need
    from planner.astar import AStarPlanner
    from planner.grid import load_movingai

    oracle = AStarPlanner().plan(load_movingai(movingai_dir / "den520d.map"), (10, 139), (200, 200))
    assert rec["length"] == pytest.approx(oracle.length_m, abs=1e-6)
    # the length reported is the length of the waypoints printed
    wp = rec["waypoints"]
    flown = sum(math.dist(p, q) for p, q in zip(wp, wp[1:], strict=False))
    assert flown == pytest.approx(rec["length"], abs=1e-6)
    assert 0 < rec["expanded"] < oracle.expanded_nodes  # JPS prunes what A* expands
    assert isinstance(rec["time_s"], float) and math.isfinite(rec["time_s"])


def test_scenario_json_lines(movingai_dir):
    proc = swarm("plan", movingai_dir / "arena.map", "--scen", movingai_dir / "arena.map.scen",
                 "--limit", "25", "--algo", "jps-los", "--json", check_rc=0)
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(lines) == 25
    for rec in lines:
        assert {"start", "goal", "length", "optimal", "expanded", "time_s", "waypoints"} <= set(rec)
        assert rec["length"] <= rec["optimal"] + 1e-4


def test_png_written(tmp_path, movingai_dir):
    out = tmp_path / "plan.png"
    swarm("plan", movingai_dir / "arena.map", "--start", "1,11", "--goal", "40,40",
          "--png", out, check_rc=0)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["plan", "{d}/missing.map", "--start", "1,1", "--goal", "2,2"], "not found"),
        (["plan", "{d}/arena.map", "--start", "1;1", "--goal", "2,2"], "is not a cell"),
        (["plan", "{d}/arena.map", "--start", "0,0", "--goal", "2,2"], "blocked"),
        (["plan", "{d}/arena.map", "--start", "1,11", "--goal", "99,2"], "outside"),
        (["plan", "{d}/arena.map", "--scen", "{d}/den520d.map.scen"], "256 x 257 map"),
        (["plan", "{d}/arena.map"], "give --start"),
        (["plan", "{d}/arena.map", "--start", "1,11", "--goal", "2,2", "--algo", "x"], "invalid"),
    ],
)
def test_bad_input_gives_one_line_and_exit_2(movingai_dir, args, message):
    proc = swarm(*[a.format(d=movingai_dir) for a in args])
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--radius-m", "nan"], "--radius-m must be a finite number >= 0, got nan"),
        (["--radius-m", "inf"], "--radius-m must be a finite number >= 0, got inf"),
        (["--radius-m", "1e308"], "--radius-m 1e+308 is more than 50 cells of arena.map"),
        (["--landmarks", "100000"], "--landmarks must be in 0..32, got 100000"),
    ],
    ids=["radius nan", "radius inf", "radius 1e308", "landmarks 1e5"],
)
def test_out_of_range_option_gives_one_line_and_exit_2(movingai_dir, args, message):
    proc = swarm("plan", movingai_dir / "arena.map", "--start", "1,11", "--goal", "40,40", *args)
    lines = proc.stderr.strip().splitlines()
    assert (proc.returncode, len(lines), message in lines[-1]) == (2, 1, True), proc.stderr


def test_a_map_above_the_cell_bound_is_refused_before_allocating(tmp_path):
    big = tmp_path / "big.map"
    big.write_text("type octile\nheight 100000\nwidth 100000\nmap\n")
    proc = swarm("plan", big, "--start", "1,1", "--goal", "2,2")
    assert (proc.returncode, "more than the 16777216 cells a map may have" in proc.stderr) == \
        (2, True), proc.stderr
