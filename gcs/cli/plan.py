"""`swarm plan`: one query or a whole MovingAI scenario file, printed or as JSON lines."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path as FsPath

import numpy as np

from gcs.table_store import add_table_cache_argument, planner_with_tables, store_for
from planner.errors import MapError, SwarmError
from planner.global_planners import PLANNERS
from planner.grid import load_map, load_scenarios
from planner.jps import DEFAULT_LANDMARKS
from planner.types import Cell, Grid, Path


def _cell(text: str) -> Cell:
    try:
        x, y = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a cell; write X,Y as whole numbers (column,row), e.g. 10,42"
        ) from None
    return (x, y)


MAX_LANDMARKS = 32
"""Most ALT landmarks (each is a uint16 distance per map cell)."""
MAX_RADIUS_CELLS = 50
"""Largest --radius-m in cells (the inflation kernel's half-width; as for missions)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("map", help="MovingAI .map or ASCII .txt map")
    p.add_argument("--start", type=_cell, metavar="X,Y", help="start cell (column,row)")
    p.add_argument("--goal", type=_cell, metavar="X,Y", help="goal cell (column,row)")
    p.add_argument("--scen", metavar="SCEN", help="run every query of a MovingAI .scen file")
    p.add_argument("--limit", type=int, metavar="N", help="with --scen: only the first N queries")
    p.add_argument("--algo", default="jps-los", choices=PLANNERS.names(),
                   help="global planner (default: jps-los)")
    p.add_argument("--landmarks", type=int, default=None, metavar="K",
                   help="jps/jps-los: ALT landmark heuristic with K landmarks (0.."
                   f"{MAX_LANDMARKS}), built once per map and kept in --table-cache "
                   f"(default {DEFAULT_LANDMARKS}; 0: octile distance only)")
    p.add_argument("--radius-m", type=float, default=0.0,
                   help="vehicle radius: plan on the map inflated by it (default 0; at most "
                   f"{MAX_RADIUS_CELLS} cells)")
    add_table_cache_argument(p)
    p.add_argument("--png", metavar="OUT.png", help="draw map, expanded cells and path")
    p.add_argument("--json", action="store_true", help="one JSON object per query")


def plan_title(map_path: str, algo: str, path: Path) -> str:
    """The plan figure's title: the map's file name, the planner and the route length."""
    return f"{FsPath(map_path).name}: {algo}, {path.length_m:.2f} m"


def _record(grid: Grid, path: Path, algo: str, start: Cell, goal: Cell) -> dict[str, object]:
    cells = grid.world_to_cells(path.waypoints_m[:, :2])
    return {
        "map": grid.name,
        "algo": algo,
        "start": list(start),
        "goal": list(goal),
        "length": round(path.length_m / grid.resolution_m, 9),
        "length_m": path.length_m,
        "expanded": path.expanded_nodes,
        "time_s": path.planning_time_s,
        "waypoints": [[round(float(x), 6), round(float(y), 6)] for x, y in cells],
    }


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.radius_m) and args.radius_m >= 0):
        raise SwarmError(f"--radius-m must be a finite number >= 0, got {args.radius_m}")
    if args.landmarks is not None and not 0 <= args.landmarks <= MAX_LANDMARKS:
        raise SwarmError(f"--landmarks must be in 0..{MAX_LANDMARKS}, got {args.landmarks}")
    grid = load_map(args.map)
    if args.radius_m / grid.resolution_m > MAX_RADIUS_CELLS:
        raise SwarmError(f"--radius-m {args.radius_m:g} is more than {MAX_RADIUS_CELLS} cells "
                         f"of {grid.name} ({grid.width} x {grid.height} cells of "
                         f"{grid.resolution_m:g} m)")
    plan_grid = grid.inflated(args.radius_m) if args.radius_m > 0 else grid
    if args.landmarks is not None and args.algo == "astar":
        raise SwarmError("--landmarks applies to jps and jps-los, not astar")
    store = store_for(args.table_cache)
    planner = (PLANNERS.create(args.algo, landmarks=args.landmarks, table_store=store)
               if args.landmarks is not None else planner_with_tables(args.algo, store))
    if args.scen:
        if args.start or args.goal:
            raise SwarmError("give either --scen or --start/--goal, not both")
        if args.limit is not None and args.limit < 1:
            raise SwarmError(f"--limit must be >= 1, got {args.limit}")
        queries = load_scenarios(args.scen)
        for q in queries:
            if (q.width, q.height) != (grid.width, grid.height):
                raise MapError(
                    f"query is for a {q.width} x {q.height} map but {args.map} is "
                    f"{grid.width} x {grid.height}", path=args.scen, line=q.line)
        for q in queries[: args.limit]:
            try:
                path = planner.plan(plan_grid, q.start, q.goal)
            except SwarmError as exc:
                raise MapError(str(exc), path=args.scen, line=q.line) from None
            rec = _record(grid, path, args.algo, q.start, q.goal)
            rec["optimal"] = q.optimal
            rec["bucket"] = q.bucket
            if args.json:
                print(json.dumps(rec), flush=True)
            else:
                print(f"{q.line:5d} {args.algo}: length {rec['length']:.4f} (optimal "
                      f"{q.optimal:g}), {path.expanded_nodes} expanded, "
                      f"{path.planning_time_s * 1e3:.3f} ms")
        return 0
    if args.start is None or args.goal is None:
        raise SwarmError("give --start X,Y and --goal X,Y, or --scen FILE")
    path = planner.plan(plan_grid, args.start, args.goal)
    rec = _record(grid, path, args.algo, args.start, args.goal)
    if args.json:
        print(json.dumps(rec))
    else:
        print(f"{args.algo} on {grid.name} ({grid.width} x {grid.height}): "
              f"length {path.length_m:.3f} m, {len(path.waypoints_m)} waypoints, "
              f"{path.expanded_nodes} expanded nodes, {path.planning_time_s * 1e3:.3f} ms")
    if args.png:
        from gcs.plot import plot_plan

        expanded = getattr(planner, "last_expanded_cells", lambda: np.zeros((0, 2)))()
        out = FsPath(args.png)
        plot_plan(grid, path, expanded, out, title=plan_title(args.map, args.algo, path))
        print(f"wrote {out}", file=sys.stderr)
    return 0
