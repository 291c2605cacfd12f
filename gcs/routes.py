"""Global routes for every vehicle of a mission, planned before anything takes off."""

from __future__ import annotations

from collections.abc import Collection, Sequence

import numpy as np

from gcs.mission import Mission, MissionError
from gcs.table_store import DiskTableStore, planner_with_tables
from planner.errors import PlanningError
from planner.safety import ShieldParams
from planner.types import GlobalPlanner, Grid, Path


def exact_ends(grid: Grid, wp: np.ndarray, start_m: tuple[float, float],
                goal_m: tuple[float, float]) -> np.ndarray:
    """Swap the first and last cell centres for the exact start and goal points when the
    moved end segment still has line of sight on the planning grid; otherwise keep the
    centre as a waypoint after (before) the exact point, so no segment clips an obstacle
    (on a configuration space: no segment comes closer than its clearance to one)."""
    pts = [tuple(p) for p in wp]

    def free(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
        (x0, y0), (x1, y1) = grid.world_to_cells(np.array([a, b]))
        return grid.segment_clear_cells(x0, y0, x1, y1)

    if len(pts) >= 2 and free(start_m, pts[1]):
        pts[0] = start_m
    elif pts[0] != start_m:
        pts.insert(0, start_m)
    if len(pts) >= 2 and free(pts[-2], goal_m):
        pts[-1] = goal_m
    elif pts[-1] != goal_m:
        pts.append(goal_m)
    return np.array(pts, dtype=float)


def widest_route(planner: GlobalPlanner, grids: Sequence[Grid], start_m: tuple[float, float],
                 goal_m: tuple[float, float]) -> tuple[Path, Grid]:
    """The route on the first of ``grids`` (inflated ever less) on which one exists, and
    that grid; the last one's PlanningError when there is none. A route that keeps the
    shield's margin from the walls where the map leaves room is one the shield lets
    through: a route cutting a corner closer than the shield allows is refused there, and
    a vehicle stuck at such a corner held a passage's slot for good (``swarm stress``,
    bottleneck-5 with 0.05 m noise: 12/44 arrived)."""
    for grid in grids[:-1]:
        try:
            return planner.plan(grid, grid.world_to_cell(start_m),
                                grid.world_to_cell(goal_m)), grid
        except PlanningError:
            pass  # too narrow somewhere: the next margin
    grid = grids[-1]
    return planner.plan(grid, grid.world_to_cell(start_m), grid.world_to_cell(goal_m)), grid


def plan_routes(mission: Mission, ids: Collection[int] | None = None,
                table_store: DiskTableStore | None = None) -> dict[int, Path]:
    """One route per vehicle (of ``ids``, default all) on the map inflated by its radius
    plus the shield's margin (``[safety] margin_m``) where the map leaves room and that is
    larger, else plus the planner margin; a vehicle whose start is still ``"current"``
    gets none.

    Routes start and end at the exact start and goal points of the mission file, not at
    their cell centres. Raises MissionError naming the vehicle when a route is impossible.
    ``table_store`` keeps the planner's per-map tables across runs (`gcs.table_store`).
    """
    planner = planner_with_tables(mission.planner, table_store)
    grids: dict[float, Grid] = {}
    shield_margin = float(mission.safety.get("margin_m", ShieldParams.margin_m))
    routes: dict[int, Path] = {}
    for k, v in enumerate(mission.vehicles):
        if v.start_m is None or (ids is not None and v.vehicle_id not in ids):
            continue
        keys = [round(v.radius_m + m, 6) for m in (shield_margin, mission.planner_margin_m)
                if m >= mission.planner_margin_m]
        for key in keys:
            if key not in grids:
                grids[key] = mission.grid.inflated(key)
        try:
            path, grid = widest_route(planner, [grids[key] for key in dict.fromkeys(keys)],
                                      v.start_m, v.goal_m)
        except PlanningError as exc:
            raise MissionError(f"vehicle {v.vehicle_id}: no route from {v.start_m} to "
                               f"{v.goal_m}: {exc}", path=str(mission.path),
                               table=f"[[vehicles]] #{k + 1}") from None
        routes[v.vehicle_id] = Path(exact_ends(grid, path.waypoints_m, v.start_m, v.goal_m),
                                    path.expanded_nodes, path.planning_time_s, path.algorithm)
    return routes
