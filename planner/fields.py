"""Distance fields of the static map: a fine lower-bound field for the DWA and the
shield (`fine_distance_field`) and its value at a point (`lookup_clearance`), and a
cheaper one of whole cells for the DWA's inner loop (`cell_minima`, `lookup_cell`).

The field holds, at every node (corner) of a fine lattice laid over the map, the exact
distance to the nearest blocked square or the map's edge. A blocked square's corners are
nodes of that lattice, and the point of a square nearest to a node is always one of its
corners (or, on the node's row or column, another node of its edge), so the distance
between nodes is the distance to the squares themselves. Between the nodes
`lookup_clearance` gives a lower bound that is exact on them and, at a vehicle's radius
from a wall, short by under a millimetre. (A field of fine-cell centres less one
fine-cell diagonal, as before, was short by up to 0.057 m at 4 cm cells, more than the
shield's 5 cm margin: a one-metre door was open to a 0.4 m vehicle over a band of 4 cm
of its 10.)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from planner.types import Grid


@njit(cache=True)
def lookup_clearance(px: float, py: float, dfield: NDArray[np.float64], res: float,
                     ox: float, oy: float) -> float:
    """A lower bound on the distance (m) from a map point to the nearest blocked square
    or the map's edge, from a node field (`fine_distance_field`); 0 outside the map.

    The best of the bounds from the four nodes round the point: a node's value less
    the way to it (distances change no faster than one moves), and their
    bilinear interpolation less what the distance's curvature can bend below it. At
    least ``lo`` from every blocked point, a distance is a minimum of functions curved
    by at most ``1 / lo``, so it less ``|x|^2 / (2 lo)`` is concave on the fine cell, and
    the interpolation overestimates it by at most the weights' spread over ``2 lo``:
    under a millimetre at a vehicle's radius from a wall, 4 cm cells."""
    u = (px - ox) / res
    v = (py - oy) / res
    if not (0.0 <= u <= dfield.shape[1] - 1 and 0.0 <= v <= dfield.shape[0] - 1):
        return 0.0
    return node_bound(dfield, res, u, v)


@njit(cache=True, inline="always")
def node_bound(dfield: NDArray[np.float64], res: float, u: float, v: float) -> float:
    """`lookup_clearance` at lattice coordinates ``(u, v)`` known to lie on the field."""
    nx, ny = dfield.shape[1], dfield.shape[0]
    i = min(int(u), nx - 2)
    j = min(int(v), ny - 2)
    fu, fv = u - i, v - j
    d00, d10 = dfield[j, i], dfield[j, i + 1]
    d01, d11 = dfield[j + 1, i], dfield[j + 1, i + 1]
    lo = min(min(d00, d10), min(d01, d11)) - 0.7072 * res
    if lo > 0.0:
        # away from the walls the interpolation is the tight one: with the nearest
        # node's bound only (one square root, not four: the DWA and the shield call
        # this for every step of every rollout)
        bil = ((1.0 - fu) * ((1.0 - fv) * d00 + fv * d01)
               + fu * ((1.0 - fv) * d10 + fv * d11))
        best = bil - res * res * (fu * (1.0 - fu) + fv * (1.0 - fv)) / (2.0 * lo)
        cu, cv = (1 if fu > 0.5 else 0), (1 if fv > 0.5 else 0)
        near = dfield[j + cv, i + cu] - res * math.hypot(fu - cu, fv - cv)
        return max(best, near)
    best = max(max(d00 - res * math.hypot(fu, fv), d10 - res * math.hypot(1.0 - fu, fv)),
               max(d01 - res * math.hypot(fu, 1.0 - fv),
                   d11 - res * math.hypot(1.0 - fu, 1.0 - fv)))
    return best if best > 0.0 else 0.0


@njit(cache=True)
def lookup_cell(px: float, py: float, cells: NDArray[np.float64], res: float,
                ox: float, oy: float) -> float:
    """A cell field's (`cell_minima`) value at a map point: the least distance over
    the point's fine cell, so a lower bound (0 outside the map). One load, where
    `lookup_clearance` reads four nodes: the DWA calls it for every step of every
    sample of every vehicle, 100 vehicles' tick took twice as long with the nodes."""
    cx = int(math.floor((px - ox) / res))
    cy = int(math.floor((py - oy) / res))
    if px < ox or py < oy or cy >= cells.shape[0] or cx >= cells.shape[1]:
        return 0.0
    return cells[cy, cx]


def cell_minima(node_field: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per fine cell, the least distance over it to the blocked squares: the least of its
    four corners' values (the blocked squares are cells of the same lattice, so the
    point of a cell nearest to one is a corner, or on an edge whose both ends are
    as near). Short of the truth by a cell's diagonal at most, by a cell at most off
    a wall's face (a field of cell centres less a diagonal: 0.41 to 1.41 cells)."""
    f = node_field
    out = np.minimum(np.minimum(f[:-1, :-1], f[1:, :-1]), np.minimum(f[:-1, 1:], f[1:, 1:]))
    return np.ascontiguousarray(out, dtype=np.float64)


def fine_distance_field(grid: Grid, max_cell_m: float = 0.1,
                        max_cells: int = 4_000_000) -> tuple[NDArray[np.float64], float]:
    """The node field (module docstring) of a lattice refined until its cells are at most
    ``max_cell_m`` (within about ``max_cells`` nodes): (field, fine cell size). The field
    has one row and one column more than the fine grid: node (i, j) is the point
    ``origin + (j, i) * cell``."""
    from scipy.ndimage import distance_transform_edt

    factor = max(1, int(math.ceil(grid.resolution_m / max_cell_m)))
    while factor > 1 and (grid.width * factor + 1) * (grid.height * factor + 1) > max_cells:
        factor -= 1
    fine = np.kron(grid.occupancy, np.ones((factor, factor), dtype=bool)) if factor > 1 \
        else np.asarray(grid.occupancy)
    res = grid.resolution_m / factor
    # outside the map is blocked: a node is blocked when a square it is a corner of is
    padded = np.pad(fine, 1, constant_values=True)
    blocked = padded[:-1, :-1] | padded[1:, :-1] | padded[:-1, 1:] | padded[1:, 1:]
    field_m = distance_transform_edt(~blocked) * res
    return np.ascontiguousarray(field_m, dtype=np.float64), res
