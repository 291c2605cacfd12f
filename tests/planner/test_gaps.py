"""planner.gaps: the vehicles' gaps to the moving obstacles, as the numpy formula gives them."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planner.gaps import nearest_lists, obstacle_gaps

F = NDArray[np.float64]


def numpy_gaps(x: F, y: F, radius: F, alt: F, ids: list[int], oxy: F, o_r: F,
               o_ids: NDArray[np.int64], veh_alt: F, vsep: float, reach: float) -> F:
    """What gcs.controller computed with numpy before the compiled pass."""
    dist = np.hypot(oxy[None, :, 0] - x[:, None], oxy[None, :, 1] - y[:, None])
    dist = dist - o_r[None, :] - radius[:, None]
    dist[np.asarray(ids)[:, None] == o_ids[None, :]] = np.inf
    dist[:, :len(veh_alt)][np.abs(alt[:, None] - veh_alt[None, :]) >= vsep] = np.inf
    dist[dist > reach] = np.inf
    return dist


def test_gaps_are_the_numpy_formula_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    n, extra = 40, 5
    x, y = rng.uniform(0.0, 30.0, n), rng.uniform(0.0, 30.0, n)
    radius = rng.uniform(0.2, 0.6, n)
    alt = rng.choice([2.0, 2.5, 4.0], n)
    ids = list(range(1, n + 1))
    oxy = np.concatenate([np.column_stack([x, y]), rng.uniform(0.0, 30.0, (extra, 2))])
    o_r = np.concatenate([radius, rng.uniform(0.2, 1.0, extra)])
    o_ids = np.array(ids + [-1] * extra, dtype=np.int64)
    reach = 7.0
    # obstacles right at the reach, an ulp either side of it, of vehicle 1
    for k, gap in enumerate((reach, math.nextafter(reach, 0.0), math.nextafter(reach, 9.0))):
        oxy[n + k] = (x[0] + gap + o_r[n + k] + radius[0], y[0])
    got = obstacle_gaps(x, y, radius, alt, ids, oxy, o_r, o_ids, alt, 1.0, reach)
    want = numpy_gaps(x, y, radius, alt, ids, oxy, o_r, o_ids, alt, 1.0, reach)
    assert got.tobytes() == want.tobytes()
    assert 0 < np.isfinite(got).sum() < got.size


def numpy_nearest(dist: F, cap: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """What gcs.fleet_view computed with numpy before the compiled pass."""
    n, m = dist.shape
    dist = dist.copy()
    if m > cap:
        crowded = np.nonzero(np.isfinite(dist).sum(axis=1) > cap)[0]
        if len(crowded):
            sub = dist[crowded]
            part = np.argpartition(sub, cap - 1, axis=1)[:, :cap]
            keep = np.zeros_like(sub, dtype=bool)
            np.put_along_axis(keep, part, True, axis=1)
            sub[~keep] = np.inf
            dist[crowded] = sub
    rows, cols = np.nonzero(np.isfinite(dist))
    ptr = np.zeros(n + 1, dtype=np.int64)
    ptr[1:] = np.cumsum(np.bincount(rows, minlength=n))
    return ptr, cols.astype(np.int64)


def test_the_nearest_lists_are_the_numpy_selection() -> None:
    """Random gap tables (no two gaps equal), some rows crowded past the cap, some not,
    some empty: the same lists as numpy's partition gave."""
    rng = np.random.default_rng(5)
    crowded = 0
    for _ in range(300):
        n, m, cap = int(rng.integers(1, 40)), int(rng.integers(1, 60)), int(rng.integers(1, 20))
        dist = rng.uniform(-0.5, 10.0, (n, m))
        dist[rng.random((n, m)) < rng.uniform(0.0, 1.0)] = np.inf
        ptr, cols = nearest_lists(dist, cap)
        want_ptr, want_cols = numpy_nearest(dist, cap)
        assert ptr.tolist() == want_ptr.tolist() and cols.tolist() == want_cols.tolist()
        crowded += int(np.sum(np.isfinite(dist).sum(axis=1) > cap))
    assert crowded > 100


def test_equal_gaps_at_the_cap_go_to_the_lower_columns() -> None:
    """Gaps 1, 2, 2, 2, NaN, inf and cap 2: the 1 and the first 2; cap 6: every finite one."""
    dist = np.array([[2.0, 2.0, np.nan, 1.0, np.inf, 2.0]])
    assert [x.tolist() for x in nearest_lists(dist, 2)] == [[0, 2], [0, 3]]
    assert [x.tolist() for x in nearest_lists(dist, 6)] == [[0, 4], [0, 1, 3, 5]]
