"""Route repair for a vehicle that cannot go on: blockers marked on the map, a new
route around them from where the vehicle is; and the room an arrived vehicle makes for
the others (``SwarmController`` decides when).

Pure functions over a grid and a global planner; the controller owns the state.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from gcs.controller_types import ControllerParams, VehicleStatus
from gcs.routes import exact_ends
from planner.conflict import FleetSnapshot
from planner.errors import PlanningError
from planner.lanes import lane_push, sub_polyline
from planner.motion import theta_to_yaw_ned, wrap_angle
from planner.recovery import escape_fan, straight_escape
from planner.types import Cell, DynamicObstacle, GlobalPlanner, Grid, Path, Setpoint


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


def hovering(snap: FleetSnapshot, own_arrived: Mapping[int, bool], still_m: float = 0.1
             ) -> dict[int, tuple[float, float, float]]:
    """The vehicles that hold still where they are, as discs (x, y, radius) by id: this
    station's arrived ones, and the others' stalled ones whose shared trajectory stays
    within ``still_m`` (arrived or waiting, as far as the bus tells)."""
    ids = snap.ids.tolist()
    if not ids:
        return {}
    own = [v in own_arrived for v in ids]
    # the others' stalled ones: how far their shared trajectories drift (ours are known)
    check = np.nonzero(snap.stalled & ~np.array(own, dtype=bool))[0]
    theirs = np.zeros(len(ids), dtype=bool)
    if len(check):
        traj = snap.trajectory_xy_m[check]
        drift = np.max(np.hypot(*np.moveaxis(traj - traj[:, :1], -1, 0)), axis=1)
        theirs[check] = drift <= still_m
    keep = [own_arrived[v] if own[k] else bool(theirs[k]) for k, v in enumerate(ids)]
    xy, r = snap.xy_m.tolist(), snap.radius_m.tolist()
    return {v: (xy[k][0], xy[k][1], r[k]) for k, v in enumerate(ids) if keep[k]}


def away_from(discs: Sequence[tuple[float, float, float]], point_m: tuple[float, float],
              radius_m: float, clear_m: float) -> list[tuple[float, float, float]]:
    """The discs (x, y, radius) further than both radii and ``clear_m`` from a point."""
    return [d for d in discs
            if math.hypot(d[0] - point_m[0], d[1] - point_m[1]) > radius_m + d[2] + clear_m]


def in_the_way(route_xy_m: NDArray[np.float64], s_m: float, ahead_m: float, radius_m: float,
               discs: Sequence[tuple[float, float, float]], clear_m: float) -> bool:
    """Whether a disc (x, y, radius) comes within both radii and ``clear_m`` of the next
    ``ahead_m`` of the route from arc length ``s_m``."""
    if not discs:
        return False
    d = np.asarray(discs, dtype=float).reshape(-1, 3)
    reach = radius_m + d[:, 2] + clear_m
    line = sub_polyline(route_xy_m, s_m, s_m + ahead_m)
    if len(line) == 1:
        return bool(np.any(np.hypot(d[:, 0] - line[0, 0], d[:, 1] - line[0, 1]) < reach))
    a, e = line[:-1], np.diff(line, axis=0)  # segments, discs: (S, 2) against (M, 2)
    ll = np.maximum(np.einsum("ij,ij->i", e, e), 1e-12)
    rel = d[:, None, :2] - a[None, :, :]
    t = np.clip(np.einsum("msj,sj->ms", rel, e) / ll, 0.0, 1.0)
    gap = rel - t[:, :, None] * e[None, :, :]
    dist = np.sqrt(np.einsum("msj,msj->ms", gap, gap)).min(axis=1)
    return bool(np.any(dist < reach))


def route_around(planner: GlobalPlanner, plan_grid: Grid, here_m: tuple[float, float],
                 goal_m: tuple[float, float], blockers: Sequence[tuple[float, float, float]],
                 extra_m: float) -> Path | None:
    """A route from ``here_m`` to ``goal_m`` with every blocker disc (grown by
    ``extra_m``) marked blocked; None when there is none."""
    x, y = here_m
    grid = mark_discs(plan_grid, blockers, extra_m, keep_free=[goal_m])
    # a vehicle inside a blocker's marked disc starts from the nearest free cell it can
    # get to (the way out, prepended below)
    here = grid.world_to_cell((x, y))
    way = way_out(grid, plan_grid, here,
                  max_steps=int(math.ceil(2.0 * extra_m / grid.resolution_m)) + 2)
    try:
        path = planner.plan(grid, way[-1], grid.world_to_cell(goal_m))
    except PlanningError:
        return None
    wp = np.asarray(path.waypoints_m, dtype=float)[:, :2]
    # from here to the first cell centre: when the start cell was moved out of a
    # marked disc, the way out's cell centres must stay waypoints; otherwise the
    # exact ends replace the end cells' centres only where the moved segment keeps the
    # clearance (in a corridor one cell wide, a segment from a point off its centre
    # line to the goal cut the wall, the shield held the vehicle there, and the
    # passage it held stayed closed to everyone: gridmap-11 of swarm stress)
    if len(way) > 1:
        wp = np.vstack([np.array([[x, y]] + [grid.cell_to_world(c) for c in way[1:-1]]), wp])
    wp = exact_ends(grid, wp, (x, y), goal_m)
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


def way_out(marked: Grid, plain: Grid, cell: Cell, max_steps: int = 6) -> list[Cell]:
    """The cells from ``cell`` to the nearest cell free on ``marked`` (the map with the
    blockers marked) that the vehicle can fly to: each step to one of the 8 neighbours
    free on ``plain`` (the map without them), a diagonal one only past two free sides,
    at most ``max_steps`` steps, the shortest in length; ``[cell]`` when it is free or
    there is no such cell. (The nearest free cell as the crow flies lay behind a wall
    in a map of 1 m cells; the route from it went through the wall, the shield held
    the vehicle at it for good, and the passage it was in stayed closed to the three
    vehicles queued for it: gridmap-11 of swarm stress.)"""
    if marked.is_free(cell) or not plain.in_bounds(cell):
        return [cell]
    best = {cell: 0.0}
    came: dict[Cell, Cell] = {}
    frontier = [cell]
    found: Cell | None = None
    for _ in range(max_steps):
        nxt: list[Cell] = []
        for c in frontier:
            for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1),
                           (1, 1), (1, -1), (-1, 1), (-1, -1)):
                n = (c[0] + dx, c[1] + dy)
                if not plain.is_free(n):
                    continue
                if dx and dy and not (plain.is_free((c[0] + dx, c[1]))
                                      and plain.is_free((c[0], c[1] + dy))):
                    continue
                d = best[c] + math.hypot(dx, dy)
                if d < best.get(n, math.inf) - 1e-9:
                    best[n], came[n] = d, c
                    nxt.append(n)
        free = [n for n in nxt if marked.is_free(n)]
        if free:
            found = min(free, key=lambda n: best[n])
            break
        frontier = nxt
    if found is None:
        return [cell]
    way = [found]
    while way[-1] != cell:
        way.append(came[way[-1]])
    return way[::-1]


LANDING_HOLD_M = 0.3
"""How far outside a landing vehicle's way an arrived one holds (:func:`make_way`), and
how far beyond both radii and the DWA's margin that vehicle's goal pushes it."""


def landing_reach_m(params: ControllerParams) -> float:
    """Beyond both radii, the farthest a landing vehicle moves or holds an arrived one in
    :func:`make_way` (its goal's push): :class:`Landing`'s ``clear_m``."""
    return params.dwa.safety_margin_m + LANDING_HOLD_M


class LandingWay(NamedTuple):
    """The rest of a vehicle's route, from where it is along it to its goal, and that
    line's bounding box (x_min, y_min, x_max, y_max)."""

    line: NDArray[np.float64]
    box: tuple[float, float, float, float]

    def beyond(self, x_m: float, y_m: float, reach_m: float) -> bool:
        """Whether the point is further than ``reach_m`` from the line (by its box: each
        arrived vehicle is tested against each landing one, every tick)."""
        x0, y0, x1, y1 = self.box
        return max(x0 - x_m, x_m - x1, y0 - y_m, y_m - y1) >= reach_m


def landing_way(route_xy_m: NDArray[np.float64], status: VehicleStatus) -> LandingWay:
    """The rest of a vehicle's route, from where it is along it to its goal."""
    length = status.route.length_m
    line = sub_polyline(route_xy_m, length - status.remaining_m, length)
    lo, hi = line.min(axis=0).tolist(), line.max(axis=0).tolist()
    return LandingWay(line, (lo[0], lo[1], hi[0], hi[1]))


class Landing:
    """The vehicles about to land (``index``: the fleet's indices), the rest of each
    one's way (none at all: ``ways`` empty), and which of them each vehicle of the fleet
    comes near: within both radii and ``clear_m`` of the box about its goal and its way.
    Only those can move an arrived vehicle in :func:`make_way` or hold it (``clear_m``:
    the larger of that function's two reaches); the others are left out of its loop (in
    a fleet's last minute, fifty arrived vehicles against thirty landing ones made it the
    tick's largest part)."""

    def __init__(self, index: Sequence[int], ways: Sequence[LandingWay],
                 goals: Sequence[tuple[float, float]], x: NDArray[np.float64],
                 y: NDArray[np.float64], radius: NDArray[np.float64], clear_m: float) -> None:
        self.index, self.ways = list(index), list(ways)
        if self.ways and len(self.ways) != len(self.index):
            raise ValueError("Landing: one way per landing vehicle, or none")
        box = np.array([(*goals[j], *goals[j]) for j in self.index], dtype=float).reshape(-1, 4)
        if self.ways:
            way = np.array([w.box for w in self.ways], dtype=float).reshape(-1, 4)
            box[:, :2] = np.minimum(box[:, :2], way[:, :2])
            box[:, 2:] = np.maximum(box[:, 2:], way[:, 2:])
        px, py = np.asarray(x, dtype=float)[:, None], np.asarray(y, dtype=float)[:, None]
        off = np.maximum(np.maximum(box[:, 0] - px, px - box[:, 2]),
                         np.maximum(box[:, 1] - py, py - box[:, 3]))
        reach = (np.asarray(radius, dtype=float)[:, None]
                 + np.asarray(radius, dtype=float)[self.index][None, :] + clear_m)
        self._near = off < reach

    def near(self, k: int) -> tuple[list[int], list[LandingWay]]:
        """The landing vehicles vehicle ``k`` comes near, and their ways (none when the
        landing vehicles have none)."""
        q = np.flatnonzero(self._near[k]).tolist()
        return [self.index[i] for i in q], [self.ways[i] for i in q] if self.ways else []


def make_way(k: int, goals: Sequence[tuple[float, float]], stuck: Sequence[int],
             landing: Sequence[int], x: NDArray[np.float64], y: NDArray[np.float64],
             radius: NDArray[np.float64], obs_xy: NDArray[np.float64],
             obs_r: NDArray[np.float64], status: VehicleStatus, params: ControllerParams,
             speed_m_s: float, lane: tuple[float, float, float, bool] | None = None,
             landing_ways: Sequence[LandingWay] = (),
             ) -> tuple[float, float]:
    """An arrived vehicle (index ``k``) hovers on its goal, unless a vehicle still on its
    way is held still beside it, or is about to reach a goal that leaves no room beside
    this one: then it makes way (away from that one or that goal, at most ``make_way_m``
    from its own goal), and it returns to its goal once nobody needs the room. In the
    lane of one coming through a passage (``lane``, from
    :meth:`gcs.traffic.PassageTraffic.off_lanes`) it steps out of it, however far, and
    stays out while its goal is in a lane. It also keeps off ``landing_ways`` (``landing``
    order: the rest of each one's route), by both radii and half the DWA's margin: one
    that cannot pass it there wanders to and fro and is never held still (measured with
    perception noise, where the margin grows, in a gridmap instance); within 0.3 m
    outside that it holds. ``status.made_way`` remembers that it left its goal. The
    velocity (map frame), zero to hover."""
    p = params.dwa
    gx, gy = goals[k]
    xk, yk = float(x[k]), float(y[k])
    off = math.hypot(xk - gx, yk - gy)
    push_x = push_y = 0.0
    for j in stuck:
        if j == k:
            continue
        dx, dy = x[k] - x[j], y[k] - y[j]
        d = math.hypot(dx, dy)
        if 1e-6 < d < radius[k] + radius[j] + 1.5:
            push_x += dx / d
            push_y += dy / d
    hold = False
    for q, j in enumerate(landing):
        if j == k:
            continue  # itself, arrived this very tick
        ox, oy = goals[j]
        dx, dy = x[k] - ox, y[k] - oy
        d = math.hypot(dx, dy)
        if 1e-6 < d < radius[k] + radius[j] + p.safety_margin_m + LANDING_HOLD_M:
            push_x += dx / d
            push_y += dy / d
        # (a way further than the hold's reach off changes nothing)
        if q < len(landing_ways) and not landing_ways[q].beyond(
                xk, yk, radius[k] + radius[j] + 0.5 * p.safety_margin_m + LANDING_HOLD_M):
            ux, uy, depth = lane_push(xk, yk, float(radius[k]), (landing_ways[q].line,),
                                      (float(radius[j]),), 0.5 * p.safety_margin_m)
            if depth > 0.0:
                push_x += ux
                push_y += uy
            hold = hold or depth > -LANDING_HOLD_M
    speed = speed_m_s
    if lane is not None and lane[2] > 0.0:
        status.made_way = True
        return escape_fan(float(x[k]), float(y[k]), lane[0], lane[1], speed,
                          float(radius[k]), obs_xy, obs_r, p.predict_dt_s,
                          0.5 * p.safety_margin_m)
    n = math.hypot(push_x, push_y)
    if n <= 1e-9 and lane is not None and lane[3]:
        return 0.0, 0.0  # its goal is in a lane: it returns once the lane is gone
    if n > 1e-9 and off < params.make_way_m:
        tx, ty = x[k] + push_x / n, y[k] + push_y / n
        status.made_way = True
    elif n <= 1e-9 and status.made_way and hold:
        return 0.0, 0.0  # just off the way of one landing: it stays there
    elif n <= 1e-9 and status.made_way and off > 0.5 * p.goal_tolerance_m:
        tx, ty = gx, gy  # back to the goal it left to make way
        speed = min(speed, off)
    else:
        status.made_way = False
        return 0.0, 0.0
    return straight_escape(float(x[k]), float(y[k]), tx, ty, speed, float(radius[k]),
                           obs_xy, obs_r, p.predict_dt_s, 0.5 * p.safety_margin_m)


def count_spin(s: VehicleStatus, theta_rad: float, speed_m_s: float, time_s: float,
               to_goal_m: float, params: ControllerParams) -> bool:
    """Add the heading change flown since the last tick; a full turn (at speed) without
    getting closer to the goal sends the vehicle straight along its route for
    ``params.unloop_s`` (whether it just did). (Closer, in a straight line: the progress
    along the route starts afresh with every new route, and round a circle it comes and
    goes by the circle's width.)"""
    if to_goal_m < s.spin_goal_m - params.stall_progress_m:
        s.spin_rad, s.spin_goal_m = 0.0, to_goal_m
    elif s.last_theta_rad is not None and speed_m_s >= 0.3:
        s.spin_rad += wrap_angle(theta_rad - s.last_theta_rad)
    s.last_theta_rad = theta_rad
    if abs(s.spin_rad) < 2.0 * math.pi:
        return False
    s.spin_rad = 0.0
    s.unloop_until_s = time_s + params.unloop_s
    s.unloop_goal_m = to_goal_m
    return True


def holonomic(s: VehicleStatus, time_s: float, east_m_s: float, north_m_s: float,
              vz_m_s: float, face: bool = True) -> Setpoint:
    """A straight (holonomic) velocity setpoint, the nose turned the way it goes (or
    held, ``face=False``); the unicycle's command memory is cleared, and the spin count
    skips the heading's jump to the new way (no turn flown)."""
    s.speed_cmd_m_s, s.omega_cmd_rad_s, s.theta_cmd_rad = 0.0, 0.0, None
    s.last_theta_rad = None
    if not face:
        return Setpoint(time_s, (north_m_s, east_m_s, -vz_m_s), yaw_rate_rad_s=0.0)
    return Setpoint(time_s, (north_m_s, east_m_s, -vz_m_s), None,
                    theta_to_yaw_ned(math.atan2(north_m_s, east_m_s)))
