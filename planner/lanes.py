"""Lanes through narrow passages: the stretch of route a vehicle coming through needs free.

A vehicle given its turn at a narrow passage flies a known stretch of its route: from
just before the mouth, through the passage, and a few metres out of the far mouth, where
the vehicles waiting to go the other way gather. Measured in the bottleneck family of
``swarm stress``: when one of those waiting vehicles hovers on that stretch, the one
coming through cannot pass it (the walls on one side, the waiting crowd on the other),
the right-of-way rules turn it away, it circles at the mouth and everyone waits on it
for good. So the stretch is a *lane*: a vehicle that waits (for this passage or another
one) or has arrived keeps its disc ``clear_m`` beyond both radii off every lane, moving
sideways out of it (:func:`lane_push`) and holding outside it until it is free again.

Pure: numpy and numba.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import NDArray


def sub_polyline(route_xy_m: NDArray[np.float64], s0_m: float, s1_m: float
                 ) -> NDArray[np.float64]:
    """The stretch of a polyline between arc lengths ``s0_m`` and ``s1_m`` (clipped to
    the polyline), as its own polyline (at least one point)."""
    route = np.ascontiguousarray(np.asarray(route_xy_m, dtype=np.float64)[:, :2])
    if len(route) < 2:
        return route.copy()
    return _sub_polyline(route, float(s0_m), float(s1_m))


@njit(cache=True)
def _sub_polyline(route: NDArray[np.float64], s0_m: float, s1_m: float
                  ) -> NDArray[np.float64]:
    n = route.shape[0]
    s = np.zeros(n)  # arc length at each point
    for j in range(n - 1):
        s[j + 1] = s[j] + math.hypot(route[j + 1, 0] - route[j, 0],
                                     route[j + 1, 1] - route[j, 1])
    a, b = max(0.0, s0_m), min(s[n - 1], s1_m)
    if b <= a:
        out = np.empty((1, 2))
        out[0, 0], out[0, 1] = _at(route, s, a)
        return out
    inner = 0
    for j in range(n):
        if a < s[j] < b:
            inner += 1
    out = np.empty((inner + 2, 2))
    out[0, 0], out[0, 1] = _at(route, s, a)
    q = 1
    for j in range(n):
        if a < s[j] < b:
            out[q, 0], out[q, 1] = route[j, 0], route[j, 1]
            q += 1
    out[q, 0], out[q, 1] = _at(route, s, b)
    return out


@njit(cache=True)
def _at(route: NDArray[np.float64], s: NDArray[np.float64], s_m: float) -> tuple[float, float]:
    """The point at arc length ``s_m`` (on the polyline's first or last segment beyond
    its ends)."""
    j = min(max(int(np.searchsorted(s, s_m, side="right")) - 1, 0), route.shape[0] - 2)
    ll = s[j + 1] - s[j]
    t = 0.0 if ll < 1e-12 else min(1.0, max(0.0, (s_m - s[j]) / ll))
    return (route[j, 0] + t * (route[j + 1, 0] - route[j, 0]),
            route[j, 1] + t * (route[j + 1, 1] - route[j, 1]))


def distance_to_polyline(x_m: float, y_m: float, line: NDArray[np.float64]
                         ) -> tuple[float, float, float]:
    """Distance from a point to a polyline, and the unit vector from the polyline's
    closest point to the point (the polyline's right-hand normal when the point lies on
    it)."""
    if len(line) == 1:
        dx, dy = x_m - line[0, 0], y_m - line[0, 1]
        d = math.hypot(dx, dy)
        return (d, dx / d, dy / d) if d > 1e-9 else (0.0, 1.0, 0.0)
    a, b = line[:-1], line[1:]
    e = b - a
    ll = np.einsum("ij,ij->i", e, e)
    p = np.array([x_m, y_m])
    t = np.clip(np.einsum("ij,ij->i", p - a, e) / np.maximum(ll, 1e-12), 0.0, 1.0)
    q = a + t[:, None] * e
    d2 = np.einsum("ij,ij->i", p - q, p - q)
    j = int(np.argmin(d2))
    d = math.sqrt(float(d2[j]))
    if d > 1e-9:
        return d, float(p[0] - q[j, 0]) / d, float(p[1] - q[j, 1]) / d
    n = math.sqrt(float(ll[j])) or 1.0
    return 0.0, float(e[j, 1]) / n, float(-e[j, 0]) / n


def lane_push(x_m: float, y_m: float, radius_m: float, lanes: Sequence[NDArray[np.float64]],
              lane_radius_m: Sequence[float], clear_m: float) -> tuple[float, float, float]:
    """Which way a vehicle at ``(x_m, y_m)`` moves to get off the lanes, and how far it
    still is inside them: ``(ux, uy, depth_m)``, a unit vector (zero when it is clear) and
    the largest depth of its disc plus ``clear_m`` into a lane (<= 0 when clear; the most
    negative margin otherwise: how far it is from the nearest lane's edge)."""
    push_x = push_y = 0.0
    depth = -math.inf
    for line, r_lane in zip(lanes, lane_radius_m, strict=True):
        d, ux, uy = distance_to_polyline(x_m, y_m, line)
        need = radius_m + r_lane + clear_m
        depth = max(depth, need - d)
        if d < need:
            w = need - d
            push_x += w * ux
            push_y += w * uy
    n = math.hypot(push_x, push_y)
    if n < 1e-9:
        return 0.0, 0.0, depth
    return push_x / n, push_y / n, depth
