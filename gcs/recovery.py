"""Route repair for a vehicle that cannot go on: blockers marked on the map, a new
route around them from where the vehicle is (``SwarmController`` decides when).

Pure functions over a grid and a global planner; the controller owns the state.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from planner.conflict import FleetSnapshot
from planner.errors import PlanningError
from planner.types import Cell, DynamicObstacle, GlobalPlanner, Grid, Path


def blockers_near(snap: FleetSnapshot, obstacles: Sequence[DynamicObstacle], vid: int,
                  x_m: float, y_m: float, reach_m: float, time_s: float,
                  ) -> list[tuple[float, float, float]]:
    """The other vehicles and the moving obstacles within ``reach_m`` (plus their
    radius) of a point, as discs (x, y, radius)."""
    out: list[tuple[float, float, float]] = []
    for k in range(len(snap.ids)):
        if int(snap.ids[k]) == vid:
            continue
        ox, oy = snap.xy_m[k]
        if math.hypot(ox - x_m, oy - y_m) <= reach_m + snap.radius_m[k]:
            out.append((float(ox), float(oy), float(snap.radius_m[k])))
    for ob in obstacles:
        ox, oy = ob.position_at(time_s)
        if math.hypot(ox - x_m, oy - y_m) <= reach_m + ob.radius_m:
            out.append((ox, oy, ob.radius_m))
    return out


def route_around(planner: GlobalPlanner, plan_grid: Grid, here_m: tuple[float, float],
                 goal_m: tuple[float, float], blockers: Sequence[tuple[float, float, float]],
                 extra_m: float) -> Path | None:
    """A route from ``here_m`` to ``goal_m`` with every blocker disc (grown by
    ``extra_m``) marked blocked; None when there is none."""
    x, y = here_m
    grid = mark_discs(plan_grid, blockers, extra_m, keep_free=[goal_m])
    # a vehicle inside a blocker's marked disc starts from the nearest free cell
    # (a short straight move out of the disc, prepended below)
    start = nearest_free_cell(grid, grid.world_to_cell((x, y)),
                              max_radius=int(math.ceil(2.0 * extra_m / grid.resolution_m)) + 2)
    try:
        path = planner.plan(grid, start, grid.world_to_cell(goal_m))
    except PlanningError:
        return None
    wp = np.asarray(path.waypoints_m)[:, :2]
    # from here to the first cell centre: when the start cell was moved out of a
    # marked disc, that centre is the way out and must stay a waypoint
    moved = start != grid.world_to_cell((x, y))
    body = wp[:-1] if moved else wp[1:-1]
    wp = np.vstack([[x, y], body, goal_m]) if len(wp) >= 2 else \
        np.array([[x, y], goal_m], dtype=float)
    return Path(wp, path.expanded_nodes, path.planning_time_s, path.algorithm)


def mark_discs(grid: Grid, discs: Sequence[tuple[float, float, float]], extra_m: float,
               keep_free: Sequence[tuple[float, float]] = ()) -> Grid:
    """A copy of ``grid`` with every cell within ``r + extra_m`` of a disc centre blocked;
    the cells containing ``keep_free`` points stay as they were."""
    if not discs:
        return grid
    occ = np.array(grid.occupancy, dtype=bool)
    res, (x0, y0) = grid.resolution_m, grid.origin_m
    keep = [(c, grid.world_to_cell(pt)) for pt in keep_free
            for c in [grid.world_to_cell(pt)] if grid.in_bounds(c)]
    saved = {cell: bool(occ[cell[1], cell[0]]) for _, cell in keep}
    for ox, oy, r in discs:
        reach = r + extra_m
        # only the cells whose centres can lie within reach (the disc's bounding box)
        c_lo = max(0, int(math.floor((ox - reach - x0) / res)))
        c_hi = min(grid.width, int(math.ceil((ox + reach - x0) / res)) + 1)
        r_lo = max(0, int(math.floor((oy - reach - y0) / res)))
        r_hi = min(grid.height, int(math.ceil((oy + reach - y0) / res)) + 1)
        if c_lo >= c_hi or r_lo >= r_hi:
            continue
        cx = x0 + (np.arange(c_lo, c_hi) + 0.5) * res
        cy = y0 + (np.arange(r_lo, r_hi) + 0.5) * res
        occ[r_lo:r_hi, c_lo:c_hi] |= np.hypot(cx[None, :] - ox, cy[:, None] - oy) <= reach
    for cell, value in saved.items():
        occ[cell[1], cell[0]] = value
    # replace() keeps a configuration space's map and clearance for the segment checks
    return dataclasses.replace(grid, occupancy=occ, name=f"{grid.name}+blockers")


def nearest_free_cell(grid: Grid, cell: Cell, max_radius: int = 6) -> Cell:
    """``cell`` if free, else the nearest free cell within ``max_radius`` rings."""
    if grid.is_free(cell):
        return cell
    best: Cell | None = None
    best_d = math.inf
    for r in range(1, max_radius + 1):
        for dx in range(-r, r + 1):
            for dy in range(-r, r + 1):
                c = (cell[0] + dx, cell[1] + dy)
                if grid.is_free(c) and math.hypot(dx, dy) < best_d:
                    best, best_d = c, math.hypot(dx, dy)
        if best is not None:
            return best
    return cell
