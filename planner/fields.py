"""Distance fields of the static map: a fine lower-bound field for the DWA and the
shield (`fine_distance_field`) and its value at a point (`lookup_clearance`)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from planner.types import Grid


@njit(cache=True)
def lookup_clearance(px: float, py: float, dfield: NDArray[np.float64], res: float,
                     ox: float, oy: float) -> float:
    """A distance field's value at a map point (0 outside the field)."""
    cx = int(math.floor((px - ox) / res))
    cy = int(math.floor((py - oy) / res))
    if cx < 0 or cy < 0 or cy >= dfield.shape[0] or cx >= dfield.shape[1]:
        return 0.0
    return dfield[cy, cx]


def fine_distance_field(grid: Grid, max_cell_m: float = 0.1,
                        max_cells: int = 4_000_000) -> tuple[NDArray[np.float64], float]:
    """A distance field (m) to the nearest blocked square or map edge on a grid refined
    until cells are at most ``max_cell_m`` (within ``max_cells``): (field, cell size).

    Each value is a lower bound for every point of its fine cell (the distance between
    fine-cell centres less one fine-cell diagonal), so the DWA never overestimates a
    clearance; the error is at most about 1.5 fine cells, far below the map's own cells.
    """
    from scipy.ndimage import distance_transform_edt

    factor = max(1, int(math.ceil(grid.resolution_m / max_cell_m)))
    while factor > 1 and grid.width * grid.height * factor * factor > max_cells:
        factor -= 1
    fine = np.kron(grid.occupancy, np.ones((factor, factor), dtype=bool)) if factor > 1 \
        else np.asarray(grid.occupancy)
    res = grid.resolution_m / factor
    padded = np.pad(fine, 1, constant_values=True)
    edt = distance_transform_edt(~padded)[1:-1, 1:-1]
    field_m = np.clip(edt - math.sqrt(2.0), 0.0, None) * res
    field_m[fine] = 0.0
    return np.ascontiguousarray(field_m, dtype=np.float64), res
