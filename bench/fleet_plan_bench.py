"""Many routes at once and replans, on a 512 x 512 map (issue 13, items 3 and 4).

* ``fleet``: 100 jps-los routes (random start and goal pairs in the largest free
  region, fixed seed) planned one after another in this process, then split over a
  process pool of ``--workers`` processes (each loads the map, warms the kernels from
  numba's disk cache and builds its own per-map tables, all inside the timed total).
  The line gives the total wall time, the CPU seconds spent (this process plus the
  workers) and their ratio: above 1 means more than one core was busy.
* ``replan``: the controller's route repair (`gcs.recovery.route_around`): blockers
  (other vehicles, discs of 1 m plus 0.5 m) marked on the planning grid and a one-off
  jps-los route (no per-map tables: the grid is new each time) from a vehicle's
  position to its goal. Per replan: median and worst wall time, with 4 and 16 blockers.

Both run on the configuration space of a 0.5 m vehicle at 1 m cells. Prints a table
and a JSON line. Run: ``python bench/fleet_plan_bench.py [--map random512-20-0]
[--routes 100] [--workers 2] [--replans 30] [--seed 1]``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path as FsPath

import numpy as np

REPO = FsPath(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gcs.recovery import route_around  # noqa: E402
from planner.global_planners import PLANNERS  # noqa: E402
from planner.grid import load_movingai  # noqa: E402
from planner.types import Grid  # noqa: E402

DATA = REPO / "tests" / "data" / "movingai"
RADIUS_M = 0.5


def planning_grid(map_name: str) -> Grid:
    return load_movingai(DATA / f"{map_name}.map").inflated(RADIUS_M)


def largest_region(grid: Grid) -> np.ndarray:
    from scipy.ndimage import label

    labels, n = label(~grid.occupancy, structure=np.ones((3, 3)))
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    return np.argwhere(labels == int(np.argmax(sizes)))  # (row, col)


def queries(grid: Grid, count: int, seed: int) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    cells = largest_region(grid)
    rng = np.random.default_rng(seed)
    pick = cells[rng.integers(len(cells), size=(count, 2))]
    return [((int(a[1]), int(a[0])), (int(b[1]), int(b[0]))) for a, b in pick]


def _plan_chunk(args: tuple[str, list[tuple[tuple[int, int], tuple[int, int]]]]) -> float:
    map_name, chunk = args
    grid = planning_grid(map_name)
    planner = PLANNERS.create("jps-los")
    length = 0.0
    for start, goal in chunk:
        length += planner.plan(grid, start, goal).length_m
    return length


def cpu_s() -> float:
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def fleet(map_name: str, count: int, workers: int, seed: int) -> list[dict[str, object]]:
    grid = planning_grid(map_name)
    qs = queries(grid, count, seed)
    _plan_chunk((map_name, qs[:1]))  # compile or load the kernels before timing
    rows = []
    c0, t0 = cpu_s(), time.perf_counter()
    total = _plan_chunk((map_name, qs))
    wall, cpu = time.perf_counter() - t0, cpu_s() - c0
    rows.append({"what": f"fleet {count} routes, 1 process", "wall_s": wall, "cpu_s": cpu,
                 "cores_busy": cpu / wall, "length_m": total})
    chunks = [(map_name, qs[k::workers]) for k in range(workers)]
    c0, t0 = cpu_s(), time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        total = sum(pool.map(_plan_chunk, chunks))
    wall, cpu = time.perf_counter() - t0, cpu_s() - c0
    rows.append({"what": f"fleet {count} routes, {workers} processes", "wall_s": wall,
                 "cpu_s": cpu, "cores_busy": cpu / wall, "length_m": total})
    return rows


def replans(map_name: str, count: int, blockers: int, seed: int) -> dict[str, object]:
    grid = planning_grid(map_name)
    one_off = PLANNERS.create("jps-los").for_one_off_grids()
    rng = np.random.default_rng(seed + blockers)
    times, failed = [], 0
    for start, goal in queries(grid, count, seed + 100 + blockers):
        here = grid.cell_to_world(start)
        goal_m = grid.cell_to_world(goal)
        # blockers scattered round the vehicle's way (within 40 m of it)
        discs = [(here[0] + float(dx), here[1] + float(dy), 1.0)
                 for dx, dy in rng.uniform(-40, 40, size=(blockers, 2))
                 if abs(dx) > 3 or abs(dy) > 3]
        t0 = time.perf_counter()
        path = route_around(one_off, grid, here, goal_m, discs, 0.5)
        times.append(time.perf_counter() - t0)
        failed += path is None
    arr = np.array(times)
    return {"what": f"replan, {blockers} blockers", "median_ms": 1e3 * float(np.median(arr)),
            "max_ms": 1e3 * float(arr.max()), "count": count, "no_route": failed}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="random512-20-0")
    ap.add_argument("--routes", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--replans", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rows = fleet(args.map, args.routes, args.workers, args.seed)
    reps = [replans(args.map, args.replans, b, args.seed) for b in (4, 16)]
    print(f"map {args.map} (512 x 512), vehicle radius {RADIUS_M} m, "
          f"{os.cpu_count()} CPUs on this machine")
    print(f"{'what':<32} {'wall s':>8} {'cpu s':>8} {'cores busy':>11}")
    for r in rows:
        print(f"{r['what']:<32} {r['wall_s']:8.3f} {r['cpu_s']:8.3f} {r['cores_busy']:11.2f}")
    print(f"{'what':<32} {'median ms':>10} {'max ms':>8} {'no route':>9}")
    for r in reps:
        print(f"{r['what']:<32} {r['median_ms']:10.2f} {r['max_ms']:8.2f} {r['no_route']:9d}")
    print(json.dumps({"map": args.map, "fleet": rows, "replan": reps}))


if __name__ == "__main__":
    main()
