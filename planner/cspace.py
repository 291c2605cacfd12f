"""The configuration space of a disc vehicle on a grid: exact clearances, not square gaps.

A vehicle of radius r (in cell units here) may stand on a cell when the cell's *centre*
is at least r from every blocked square (:func:`cspace_occupancy`) and, in the product's
configuration spaces (``planner.types.Grid.inflated``), from the map's edge: the map is
the geofence, and the edge behaves as a ring of blocked squares just outside it. Moving between such
cells under the MovingAI rules (8-connected, a diagonal move only with both cells beside
it free) keeps the disc clear of every blocked square along the whole move:

* a straight move from centre to centre: the distance to an axis-aligned square is
  smallest at one of the two centres (the squares' edges lie on integer coordinates, the
  centres on half-integers), so both ends being clear is enough;
* a diagonal move passes the corner shared by four cells. Along it the distance to a
  square is smallest at an end or at that corner (the squared distance is piecewise
  quadratic with breaks and minima only at t = 0, 1/2, 1), and the corner is at least as
  far from every square outside the four cells as the nearest of their centres; with all
  four cells free (the rule), the corner is clear too.

So the searches run unchanged on the configuration-space occupancy and every grid route
they return keeps the disc clear. Line-of-sight segments that leave the grid moves
(jps-los shortening, the exact start and goal points of a route) are checked against
the true clearance along the whole segment by :func:`segment_clear` (every blocked
square near the segment, segment-to-square distance, no sampling). jps-los on a
configuration space (`planner.los.LosShortener`) takes the shorter of two clear
candidates: its greedy pass over the grid route's centres with those exact checks, and
its corner search run unchanged on the coarser square-gap copy
(:func:`square_gap_occupancy`), where every free square keeps the clearance so every
bend does too.

Compared with the square-gap inflation this replaces (a cell blocked when any point of
its square came within r of a blocked square, so any r > 0 blocked all eight
neighbours of every obstacle), a passage of free width W (metres) whose centre line runs
through cell centres (an odd number of free cells across) is open exactly when W >= 2 r;
any passage of width W >= 2 r + one cell is open whatever its alignment.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

CLEAR_EPS = 1e-9
"""Squared distances (cell units^2) within this of r^2 count as clear: a centre exactly
r from a wall is allowed, and rounding cannot make the segment check refuse a move the
grid search took."""


def _too_close_offsets(r_cells: float) -> NDArray[np.bool_]:
    """Offsets (dy, dx) of the blocked squares whose distance to a cell centre is < r."""
    k = int(math.ceil(r_cells + 0.5))
    d = np.arange(-k, k + 1)
    dx, dy = np.meshgrid(d, d)
    gx = np.maximum(np.abs(dx) - 0.5, 0.0)
    gy = np.maximum(np.abs(dy) - 0.5, 0.0)
    return gx * gx + gy * gy < r_cells * r_cells - CLEAR_EPS


def _dilate(occ: NDArray[np.bool_], structure: NDArray[np.bool_],
            edge: bool) -> NDArray[np.bool_]:
    """``occ`` dilated by ``structure``; with ``edge`` the squares just outside the map
    count as blocked too (the map is the geofence: a disc may not cross its edge)."""
    from scipy.ndimage import binary_dilation

    if not edge:
        return binary_dilation(occ, structure=structure) | occ
    k = structure.shape[0] // 2
    padded = np.pad(occ, k + 1, constant_values=True)
    return (binary_dilation(padded, structure=structure) | padded)[k + 1:-k - 1, k + 1:-k - 1]


def cspace_occupancy(occ: NDArray[np.bool_], r_cells: float, *,
                     edge: bool = False) -> NDArray[np.bool_]:
    """Blocked where a cell's centre is closer than ``r_cells`` to a blocked square (the
    blocked cells themselves included) or, with ``edge``, to the map's edge."""
    if r_cells <= 0:
        return np.array(occ, dtype=bool)
    return _dilate(occ, _too_close_offsets(r_cells), edge)


def square_gap_occupancy(occ: NDArray[np.bool_], r_cells: float, *,
                         edge: bool = False) -> NDArray[np.bool_]:
    """Blocked where any point of a cell's square is closer than ``r_cells`` to a blocked
    square (or, with ``edge``, to the map's edge): coarser than :func:`cspace_occupancy`,
    but a segment through free squares only (the any-angle rules of `planner.los`) keeps
    r from the map, so the corner search of jps-los may run on it unchanged (its bends
    are then r clear)."""
    if r_cells <= 0:
        return np.array(occ, dtype=bool)
    k = int(math.ceil(r_cells)) + 1
    d = np.arange(-k, k + 1)
    dx, dy = np.meshgrid(d, d)
    gx = np.maximum(np.abs(dx) - 1, 0)
    gy = np.maximum(np.abs(dy) - 1, 0)
    return _dilate(occ, gx * gx + gy * gy < r_cells * r_cells, edge)


def centre_clearance_cells(occ: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Per cell, the exact distance (cell units) from its centre to the nearest blocked
    square (0 on blocked cells, inf when nothing is blocked), for diagnostics and tests."""
    from scipy.ndimage import distance_transform_edt

    if not occ.any():
        return np.full(occ.shape, np.inf)
    # The nearest square is among the few whose centres are nearest; an EDT on a twice
    # finer lattice of square *boundaries* gives the distance to the squares exactly at
    # the centres: blocked squares become 3 x 3 blocks of fine points (edges included).
    h, w = occ.shape
    fine = np.zeros((2 * h + 1, 2 * w + 1), dtype=bool)
    ys, xs = np.nonzero(occ)
    for oy in range(3):
        for ox in range(3):
            fine[2 * ys + oy, 2 * xs + ox] = True
    edt = distance_transform_edt(~fine) / 2.0
    return np.asarray(edt[1::2, 1::2], dtype=np.float64)


@njit(cache=True, inline="always")
def _point_box_d2(px, py, bx, by):
    """Squared distance from (px, py) to the unit square [bx, bx+1] x [by, by+1]."""
    ex = max(bx - px, 0.0, px - bx - 1.0)
    ey = max(by - py, 0.0, py - by - 1.0)
    return ex * ex + ey * ey


@njit(cache=True, inline="always")
def _point_segment_d2(px, py, x0, y0, dx, dy, len2):
    t = 0.0
    if len2 > 0.0:
        t = min(max(((px - x0) * dx + (py - y0) * dy) / len2, 0.0), 1.0)
    ex = x0 + t * dx - px
    ey = y0 + t * dy - py
    return ex * ex + ey * ey


@njit(cache=True)
def _segment_box_d2(x0, y0, x1, y1, bx, by):
    """Squared distance between the segment and the unit square at (bx, by): 0 when they
    meet, else the least vertex-to-other-shape distance (exact for two disjoint convex
    shapes in the plane)."""
    dx = x1 - x0
    dy = y1 - y0
    # Liang-Barsky: does the segment meet the closed square?
    t0 = 0.0
    t1 = 1.0
    meets = True
    for p, q in ((-dx, x0 - bx), (dx, bx + 1.0 - x0), (-dy, y0 - by), (dy, by + 1.0 - y0)):
        if p == 0.0:
            if q < 0.0:
                meets = False
                break
        else:
            t = q / p
            if p < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
            if t0 > t1:
                meets = False
                break
    if meets:
        return 0.0
    len2 = dx * dx + dy * dy
    best = min(_point_box_d2(x0, y0, bx, by), _point_box_d2(x1, y1, bx, by))
    for cx in (bx, bx + 1.0):
        for cy in (by, by + 1.0):
            best = min(best, _point_segment_d2(cx, cy, x0, y0, dx, dy, len2))
    return best


@njit(cache=True)
def segment_clear(obst, r, x0, y0, x1, y1, edge=False):
    """True when every point of the segment (cell units) is at least ``r`` cells from
    every blocked square of ``obst`` (``obst[row, col]``) and, with ``edge``, from the
    map's edge (else outside the map is not an obstacle). Visits only the squares within
    r of the segment, row by row."""
    if r <= 0.0:
        return True
    h, w = obst.shape
    if edge:
        # the distance to a half-plane's boundary is least at an end of the segment
        eps = CLEAR_EPS / (2.0 * r)
        if (min(x0, x1) < r - eps or min(y0, y1) < r - eps
                or max(x0, x1) > w - r + eps or max(y0, y1) > h - r + eps):
            return False
    lim = r * r - CLEAR_EPS
    dx = x1 - x0
    dy = y1 - y0
    row_lo = max(int(math.floor(min(y0, y1) - r)), 0)
    row_hi = min(int(math.floor(max(y0, y1) + r)), h - 1)
    for cy in range(row_lo, row_hi + 1):
        # the part of the segment within r of this row's band [cy, cy + 1]
        lo = cy - r
        hi = cy + 1.0 + r
        if dy == 0.0:
            if y0 < lo or y0 > hi:
                continue
            ta = 0.0
            tb = 1.0
        else:
            ta = (lo - y0) / dy
            tb = (hi - y0) / dy
            if ta > tb:
                ta, tb = tb, ta
            ta = max(ta, 0.0)
            tb = min(tb, 1.0)
            if ta > tb:
                continue
        xa = x0 + ta * dx
        xb = x0 + tb * dx
        col_lo = max(int(math.floor(min(xa, xb) - r)), 0)
        col_hi = min(int(math.floor(max(xa, xb) + r)), w - 1)
        for cx in range(col_lo, col_hi + 1):
            if obst[cy, cx] and _segment_box_d2(x0, y0, x1, y1, float(cx), float(cy)) < lim:
                return False
    return True


@njit(cache=True)
def path_clear(obst, r, pts, edge=False):
    """True when every segment of the polyline ``pts`` (N x 2, cell units) is clear."""
    for i in range(pts.shape[0] - 1):
        if not segment_clear(obst, r, pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1],
                             edge):
            return False
    return True
