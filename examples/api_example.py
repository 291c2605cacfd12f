"""The Python API in one page: load a mission, plan its routes, fly it, read the report.

Run it from the repository root (after ``pip install -e .``)::

    python examples/api_example.py [MISSION.toml] [OUT_DIR]

It flies ``examples/crossing3.toml``'s three simulated quadrotors (sitl_fake, over real
UDP MAVLink on 127.0.0.1) in lockstep, so the figures are the same every run, and writes
``report.json``, ``trajectories.png`` and the ``.tlog`` files into OUT_DIR (default: a
temporary folder). tests/test_examples.py runs this file.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from gcs.mission import load_mission
from gcs.routes import plan_routes
from gcs.runner import MissionRunner, RunOptions
from planner.global_planners import PLANNERS
from planner.grid import load_map

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    mission = load_mission(argv[0] if argv else HERE / "crossing3.toml")  # MissionError if bad
    out = Path(argv[1]) if len(argv) > 1 else Path(tempfile.mkdtemp(prefix="swarm-api-"))

    # 1. the global routes alone (what `swarm check` does): one per vehicle
    for vid, route in plan_routes(mission).items():
        print(f"vehicle {vid}: route of {route.length_m:.1f} m, "
              f"{len(route.waypoints_m)} waypoints")

    # 2. a planner on its own, on a MovingAI map: cells (column, row) in, metres out
    grid = load_map(HERE.parent / "tests" / "data" / "movingai" / "arena.map")
    path = PLANNERS.create("jps-los").plan(grid, (2, 2), (40, 40))
    print(f"arena.map, jps-los: {path.length_m:.2f} m, {path.expanded_nodes} nodes expanded")

    # 3. fly the mission: progress events as they come, then the report (a dict, as
    #    report.json; see docs/report.md)
    def progress(event: dict) -> None:
        if event["event"] == "ready":
            print(f"{len(event['vehicles'])} vehicles ready")

    runner = MissionRunner(mission, RunOptions(out_dir=out, lockstep=True), progress=progress)
    report = runner.run()
    swarm = report["swarm"]
    print(f"{swarm['arrived']}/{swarm['vehicles']} arrived, makespan {swarm['makespan_s']} s, "
          f"min separation {swarm['min_separation_m']} m; report in {out / 'report.json'}")
    return 0 if swarm["ok"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
