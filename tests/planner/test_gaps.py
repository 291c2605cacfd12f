"""planner.gaps: the vehicles' gaps to the moving obstacles, as the numpy formula gives them."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planner.gaps import obstacle_gaps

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
