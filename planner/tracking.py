"""Route tracking: where each vehicle is along its route and the look-ahead point it
steers at, and the route-following intent (predicted positions) it publishes.

A vehicle's progress is its projection on the route, searched forward from its last
segment; the look-ahead point lies ``lookahead_m`` further along, pulled back until the
straight line to it keeps the vehicle's disc clear of the static map (a distance field,
:mod:`planner.fields`), so the DWA never steers at a point behind a wall. Intents follow
the route at the vehicle's speed. Compiled with numba, one call for the whole fleet.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import NDArray

from planner.fields import lookup_clearance


def _f(a: NDArray[np.float64] | Sequence[float]) -> NDArray[np.float64]:
    return np.ascontiguousarray(a, dtype=np.float64)


@njit(cache=True)
def _along(route_xy: NDArray[np.float64], a: int, n: int, j0: int, px: float, py: float,
           dist: float) -> tuple[float, float]:
    """The point ``dist`` metres along the route from ``(px, py)`` on segment ``j0``."""
    left = dist
    cx = px
    cy = py
    j = j0
    while j < n - 1:
        nx = route_xy[a + j + 1, 0]
        ny = route_xy[a + j + 1, 1]
        d = math.hypot(nx - cx, ny - cy)
        if d >= left:
            if d < 1e-12:
                return nx, ny
            return cx + (nx - cx) * left / d, cy + (ny - cy) * left / d
        left -= d
        cx = nx
        cy = ny
        j += 1
    return route_xy[a + n - 1, 0], route_xy[a + n - 1, 1]


@njit(cache=True)
def _need(x: float, y: float, radius: float, dfield: NDArray[np.float64], res: float,
          ox: float, oy: float) -> float:
    """The clearance a straight flight from (x, y) keeps to be in sight: the radius, or
    for a disc already closer, the clearance it has now less the field's ripple (its
    lower bound, exact on its nodes, dips by up to a fifth of a cell between them along
    a wall: a disc sliding along one would see nothing ahead)."""
    return min(radius, lookup_clearance(x, y, dfield, res, ox, oy) - 0.25 * res - 1e-3)


@njit(cache=True)
def segment_least_clearance(x0: float, y0: float, x1: float, y1: float,
                            dfield: NDArray[np.float64], res: float, ox: float, oy: float,
                            step: float, stop_below: float = -np.inf) -> float:
    """The least distance to the static map over the segment, sampled every ``step``
    metres at most; it stops at the first sample closer than ``stop_below``."""
    n = int(math.hypot(x1 - x0, y1 - y0) / step) + 1
    least = np.inf
    for k in range(n + 1):
        t = k / n
        c = lookup_clearance(x0 + t * (x1 - x0), y0 + t * (y1 - y0), dfield, res, ox, oy)
        least = min(least, c)
        if c < stop_below:
            break
    return least


@njit(cache=True)
def segment_clear(x0: float, y0: float, x1: float, y1: float, need: float,
                  dfield: NDArray[np.float64], res: float, ox: float, oy: float,
                  step: float) -> bool:
    """Whether every point of the segment, sampled every ``step`` metres at most, keeps
    ``need`` metres from the static map."""
    return segment_least_clearance(x0, y0, x1, y1, dfield, res, ox, oy, step, need) >= need


class PackedRoutes:
    """N routes' waypoints (x, y) in one array, as the tracking kernels read them: route
    ``i`` is ``flat[ptr[i]:ptr[i + 1]]``. ``routes`` are the arrays packed: a caller that
    flies the same routes tick after tick packs them once (:meth:`of`)."""

    __slots__ = ("flat", "ptr", "routes")

    def __init__(self, routes_xy: Sequence[NDArray[np.float64]]) -> None:
        self.routes = tuple(routes_xy)
        self.ptr = np.zeros(len(self.routes) + 1, dtype=np.int64)
        self.ptr[1:] = np.cumsum([len(r) for r in self.routes])
        self.flat = np.ascontiguousarray(np.concatenate(
            [np.asarray(r, dtype=float)[:, :2] for r in self.routes]))

    def of(self, routes_xy: Sequence[NDArray[np.float64]]) -> PackedRoutes:
        """These routes packed: ``self`` when they are the very arrays packed here (the
        arrays are taken to be left unchanged), else a new packing."""
        same = len(routes_xy) == len(self.routes) and all(
            a is b for a, b in zip(routes_xy, self.routes, strict=True))
        return self if same else PackedRoutes(routes_xy)


def _packed(routes_xy: Sequence[NDArray[np.float64]] | PackedRoutes
            ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    packed = routes_xy if isinstance(routes_xy, PackedRoutes) else PackedRoutes(routes_xy)
    return packed.flat, packed.ptr


@njit(cache=True)
def _track_routes(route_xy: NDArray[np.float64], route_ptr: NDArray[np.int64],
                  seg_idx: NDArray[np.int64], x: NDArray[np.float64],
                  y: NDArray[np.float64], lookahead: float, radius: NDArray[np.float64],
                  dfield: NDArray[np.float64], res: float, ox: float, oy: float,
                  out: NDArray[np.float64]) -> None:
    """Per vehicle: look-ahead point, progressed segment, distance to goal, cross-track.

    ``out`` (N x 5): target x, target y, segment index, remaining distance (the larger
    of the route remainder and the straight distance to the goal), cross-track error.
    Segments before ``seg_idx`` are never revisited, so progress is monotone.
    """
    for i in range(x.shape[0]):
        a = route_ptr[i]
        n = route_ptr[i + 1] - a
        gx = route_xy[a + n - 1, 0]
        gy = route_xy[a + n - 1, 1]
        if n == 1:
            out[i, 0] = gx
            out[i, 1] = gy
            out[i, 2] = 0
            out[i, 3] = math.hypot(gx - x[i], gy - y[i])
            out[i, 4] = out[i, 3]
            continue
        best_j = seg_idx[i]
        best_t = 0.0
        best_d = np.inf
        for j in range(max(0, seg_idx[i]), n - 1):
            ax = route_xy[a + j, 0]
            ay = route_xy[a + j, 1]
            bx = route_xy[a + j + 1, 0]
            by = route_xy[a + j + 1, 1]
            ex = bx - ax
            ey = by - ay
            ll = ex * ex + ey * ey
            t = 0.0
            if ll > 1e-12:
                t = ((x[i] - ax) * ex + (y[i] - ay) * ey) / ll
                t = min(1.0, max(0.0, t))
            d = math.hypot(ax + t * ex - x[i], ay + t * ey - y[i])
            if d < best_d - 1e-9:
                best_d = d
                best_j = j
                best_t = t
        # remaining length from the projection, and the look-ahead point
        ax = route_xy[a + best_j, 0]
        ay = route_xy[a + best_j, 1]
        bx = route_xy[a + best_j + 1, 0]
        by = route_xy[a + best_j + 1, 1]
        seg_len = math.hypot(bx - ax, by - ay)
        px = ax + best_t * (bx - ax)
        py = ay + best_t * (by - ay)
        remaining = (1.0 - best_t) * seg_len
        for j in range(best_j + 1, n - 1):
            remaining += math.hypot(route_xy[a + j + 1, 0] - route_xy[a + j, 0],
                                    route_xy[a + j + 1, 1] - route_xy[a + j, 1])
        # the look-ahead point, pulled back along the route until the vehicle sees it
        # (a straight line to it clears the static map): never aim across a corner. A
        # vehicle closer to the map than its radius (pushed there, or squeezed past a
        # corner) needs no more clearance on the way than it has now, or it would see
        # nothing at all and stop
        need = _need(x[i], y[i], radius[i], dfield, res, ox, oy)
        tx, ty = _along(route_xy, a, n, best_j, px, py, lookahead)
        for q in range(1, 5):
            if segment_clear(x[i], y[i], tx, ty, need, dfield, res, ox, oy, max(res, 0.05)):
                break
            # the last resort is a point just ahead, never the vehicle's own projection
            # (a target on top of the vehicle stalls it)
            tx, ty = _along(route_xy, a, n, best_j, px, py,
                            max(lookahead * (1.0 - 0.25 * q), min(0.3, lookahead)))
        out[i, 0] = tx
        out[i, 1] = ty
        out[i, 2] = best_j
        out[i, 3] = max(remaining, math.hypot(gx - x[i], gy - y[i]))
        out[i, 4] = best_d


def in_sight(x_m: float, y_m: float, target_x_m: float, target_y_m: float, radius_m: float,
             field: tuple[NDArray[np.float64], float, float, float]) -> bool:
    """Whether a disc flying straight from (x, y) to the target keeps clear of the static
    map, as the tracker judges its look-ahead point: ``radius_m``, or no less clearance on
    the way than the disc has now when it is already closer."""
    dfield, res, ox, oy = field
    need = _need(x_m, y_m, radius_m, dfield, res, ox, oy)
    return bool(segment_clear(x_m, y_m, target_x_m, target_y_m, need, dfield, res, ox, oy,
                              max(res, 0.05)))


def track_routes(routes_xy: Sequence[NDArray[np.float64]] | PackedRoutes,
                 segment_index: NDArray[np.int64], x_m: NDArray[np.float64],
                 y_m: NDArray[np.float64], lookahead_m: float,
                 radius_m: NDArray[np.float64] | None = None,
                 field: tuple[NDArray[np.float64], float, float, float] | None = None,
                 ) -> NDArray[np.float64]:
    """Route tracking for N vehicles (see ``_track_routes``): N x 5 array.

    With ``field = (distance field, cell size, origin x, origin y)`` and ``radius_m`` the
    look-ahead point is pulled back until the vehicle has line of sight to it."""
    flat, ptr = _packed(routes_xy)
    out = np.zeros((len(ptr) - 1, 5))
    radius = np.zeros(len(ptr) - 1) if radius_m is None else _f(radius_m)
    if field is None:
        field = (np.full((1, 1), np.inf), 1e9, -5e8, -5e8)
    _track_routes(flat, ptr, np.ascontiguousarray(segment_index, dtype=np.int64),
                  _f(x_m), _f(y_m), float(lookahead_m), radius, field[0], float(field[1]),
                  float(field[2]), float(field[3]), out)
    return out


@njit(cache=True)
def _route_intents(route_xy: NDArray[np.float64], route_ptr: NDArray[np.int64],
                   seg_idx: NDArray[np.int64], x: NDArray[np.float64], y: NDArray[np.float64],
                   speed: NDArray[np.float64], dt: float, out: NDArray[np.float64]) -> None:
    steps = out.shape[1] - 1
    for i in range(x.shape[0]):
        a = route_ptr[i]
        n = route_ptr[i + 1] - a
        cx = x[i]
        cy = y[i]
        j = seg_idx[i] + 1  # next waypoint to head for
        if j > n - 1:
            j = n - 1
        out[i, 0, 0] = cx
        out[i, 0, 1] = cy
        step_len = speed[i] * dt
        for k in range(1, steps + 1):
            left = step_len
            while left > 1e-12 and j < n:
                nx = route_xy[a + j, 0]
                ny = route_xy[a + j, 1]
                d = math.hypot(nx - cx, ny - cy)
                if d > left:
                    cx += (nx - cx) * left / d
                    cy += (ny - cy) * left / d
                    left = 0.0
                else:
                    cx = nx
                    cy = ny
                    left -= d
                    j += 1
            out[i, k, 0] = cx
            out[i, k, 1] = cy


def route_intents(routes_xy: Sequence[NDArray[np.float64]] | PackedRoutes,
                  segment_index: NDArray[np.int64],
                  x_m: NDArray[np.float64], y_m: NDArray[np.float64],
                  speed_m_s: NDArray[np.float64], steps: int, dt_s: float) -> NDArray[np.float64]:
    """Intended trajectories (N x (steps + 1) x 2): from the current position to the end of
    the current route segment, then along the route, at ``speed_m_s``, stopping at the
    goal. This is what a vehicle *intends* (its flight plan over the horizon), shared
    for conflict detection so that two vehicles blocking each other stay in conflict
    even after both have slowed down."""
    flat, ptr = _packed(routes_xy)
    out = np.zeros((len(ptr) - 1, steps + 1, 2))
    _route_intents(flat, ptr, np.ascontiguousarray(segment_index, dtype=np.int64), _f(x_m),
                   _f(y_m), _f(speed_m_s), float(dt_s), out)
    return out
