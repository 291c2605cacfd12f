"""Gaps between vehicles and moving obstacles, for the DWA's obstacle lists
(``gcs.fleet_view.obstacle_lists``): one compiled pass over the pairs."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import NDArray


def obstacle_gaps(x_m: NDArray[np.float64], y_m: NDArray[np.float64],
                  radius_m: NDArray[np.float64], altitude_m: NDArray[np.float64],
                  ids: Sequence[int] | NDArray[np.int64], obstacle_xy_m: NDArray[np.float64],
                  obstacle_radius_m: NDArray[np.float64], obstacle_ids: NDArray[np.int64],
                  vehicle_altitude_m: NDArray[np.float64], vertical_separation_m: float,
                  reach_m: float) -> NDArray[np.float64]:
    """N vehicles' gaps (m) to M obstacles (N x M): the distance between the centres
    (``obstacle_xy_m``, M x 2) less both radii, exactly as ``np.hypot`` gives it;
    infinite to a vehicle itself (the same id), to the vehicles among the obstacles (the
    first ``len(vehicle_altitude_m)``, with those altitudes) at least
    ``vertical_separation_m`` above or below, and beyond ``reach_m``."""
    return _gaps(_f(x_m), _f(y_m), _f(radius_m), _f(altitude_m),
                 np.ascontiguousarray(ids, dtype=np.int64), _f(obstacle_xy_m[:, 0]),
                 _f(obstacle_xy_m[:, 1]), _f(obstacle_radius_m),
                 np.ascontiguousarray(obstacle_ids, dtype=np.int64), _f(vehicle_altitude_m),
                 float(vertical_separation_m), float(reach_m))


def _f(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.ascontiguousarray(a, dtype=np.float64)


@njit(cache=True)
def _gaps(x: NDArray[np.float64], y: NDArray[np.float64], radius: NDArray[np.float64],
          alt: NDArray[np.float64], own_ids: NDArray[np.int64], ox: NDArray[np.float64],
          oy: NDArray[np.float64], o_r: NDArray[np.float64], o_ids: NDArray[np.int64],
          veh_alt: NDArray[np.float64], vertical_separation_m: float, reach_m: float
          ) -> NDArray[np.float64]:
    """:func:`obstacle_gaps`. The distance (numba's math.hypot is the C library's, as
    np.hypot is) is taken only where the square says the gap may be within reach:
    elsewhere it is surely beyond, by far more than rounding."""
    n, m = x.shape[0], ox.shape[0]
    out = np.full((n, m), np.inf)
    for i in range(n):
        for j in range(m):
            if own_ids[i] == o_ids[j]:
                continue
            if j < veh_alt.shape[0] and abs(alt[i] - veh_alt[j]) >= vertical_separation_m:
                continue
            dx = ox[j] - x[i]
            dy = oy[j] - y[i]
            bound = (reach_m + o_r[j] + radius[i]) * (1.0 + 1e-9)
            if bound > 0.0 and dx * dx + dy * dy > bound * bound:
                continue
            d = math.hypot(dx, dy) - o_r[j] - radius[i]
            if not d > reach_m:
                out[i, j] = d
    return out


def nearest_lists(gaps_m: NDArray[np.float64], cap: int
                  ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Each row's finite gaps, at most the ``cap`` smallest of them (equal gaps by the
    lower column), as CSR lists: ``cols[ptr[i]:ptr[i + 1]]`` are row ``i``'s columns,
    ascending."""
    return _nearest(np.ascontiguousarray(gaps_m, dtype=np.float64).reshape(len(gaps_m), -1),
                    int(cap))


@njit(cache=True)
def _nearest(gaps: NDArray[np.float64], cap: int
             ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    n, m = gaps.shape
    ptr = np.zeros(n + 1, dtype=np.int64)
    cols = np.empty(n * m, dtype=np.int64)
    row_d = np.empty(m)
    row_j = np.empty(m, dtype=np.int64)
    c = 0
    for i in range(n):
        k = 0
        for j in range(m):
            if math.isfinite(gaps[i, j]):
                row_d[k] = gaps[i, j]
                row_j[k] = j
                k += 1
        if k > cap:
            keep = np.zeros(k, dtype=np.bool_)
            keep[np.argsort(row_d[:k], kind="mergesort")[:max(cap, 0)]] = True
            for q in range(k):
                if keep[q]:
                    cols[c] = row_j[q]
                    c += 1
        else:
            cols[c:c + k] = row_j[:k]
            c += k
        ptr[i + 1] = c
    return ptr, cols[:c].copy()
