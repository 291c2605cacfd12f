"""The Euclidean (any-angle) shortest-path reference, and jps-los measured against it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.anyangle import corner_quadrants, euclidean_shortest
from planner.global_planners import PLANNERS
from planner.grid import load_movingai, load_scenarios
from planner.los import path_free
from tests.planner.test_los import G, length, ref_euclidean, ref_segment_free


@st.composite
def small_grid(draw: st.DrawFn) -> tuple[np.ndarray, tuple[float, float], tuple[float, float]]:
    # wide, flat maps too: from a centre, corners half a row away can be very steep
    h = draw(st.integers(1, 6))
    w = draw(st.integers(1, 40 // h))
    p = draw(st.sampled_from([0.1, 0.25, 0.4]))
    seed = draw(st.integers(0, 2**32 - 1))
    occ = np.random.default_rng(seed).random((h, w)) < p
    s = (draw(st.integers(0, w - 1)), draw(st.integers(0, h - 1)))
    g = (draw(st.integers(0, w - 1)), draw(st.integers(0, h - 1)))
    occ[s[1], s[0]] = False
    occ[g[1], g[0]] = False
    return occ, (s[0] + 0.5, s[1] + 0.5), (g[0] + 0.5, g[1] + 0.5)


@settings(max_examples=300, deadline=None)
@given(small_grid())
def test_matches_bruteforce_visibility_graph(case: tuple) -> None:
    """Exact against Dijkstra over *all* non-pinch lattice points with brute-force LOS,
    which checks the corner-only vertex set, the sweep and the taut prunings."""
    occ, s, g = case
    got, pts = euclidean_shortest(occ, s, g)
    want = ref_euclidean(occ, s, g)
    if math.isinf(want):
        assert math.isinf(got) and len(pts) == 0
        return
    assert got == pytest.approx(want, abs=1e-9)
    assert tuple(pts[0]) == s and tuple(pts[-1]) == g
    assert length(pts) == pytest.approx(got, abs=1e-9)
    assert all(ref_segment_free(occ, tuple(pts[i]), tuple(pts[i + 1]))
               for i in range(len(pts) - 1))


def test_hand_cases() -> None:
    open_map = G(["......", "......", "......"])
    assert euclidean_shortest(open_map, (0.5, 0.5), (5.5, 2.5))[0] == pytest.approx(math.hypot(5, 2))
    # a wall with one gap at the bottom: around the corner (3, 2)
    wall = G(["...#..", "...#..", "......"])
    length_, pts = euclidean_shortest(wall, (0.5, 0.5), (5.5, 0.5))
    assert length_ == pytest.approx(math.hypot(2.5, 1.5) + 1.0 + math.hypot(1.5, 1.5))
    assert [tuple(p) for p in pts[1:-1]] == [(3.0, 2.0), (4.0, 2.0)]
    # a diagonal pinch is no gap
    pinch = G(["#.", ".#"])
    assert math.isinf(euclidean_shortest(pinch, (1.5, 0.5), (0.5, 1.5))[0])


def test_corner_table() -> None:
    cq = corner_quadrants(G(["...", ".#.", "..."]))
    corners = {(x, y): int(cq[y, x]) for y in range(4) for x in range(4) if cq[y, x] >= 0}
    # the four corners of the middle square; map-border points are never convex
    assert corners == {(2, 2): 0, (1, 2): 1, (2, 1): 2, (1, 1): 3}


# ------------------------------------------------------------ MovingAI: jps-los vs optimum

MAPS = ["den520d", "arena2", "maze512-32-0", "random512-20-0", "8room_000"]


def _sample(movingai_dir, name: str, per_map: int, seed: int):  # type: ignore[no-untyped-def]
    grid = load_movingai(movingai_dir / f"{name}.map")
    queries = load_scenarios(movingai_dir / f"{name}.map.scen")
    top = max(q.bucket for q in queries)
    rng = np.random.default_rng(seed)
    picked = []
    # every fifth bucket up to the longest, so short, medium and long queries all count
    for b in sorted({q.bucket for q in queries})[::-5]:
        qs = [q for q in queries if q.bucket == b]
        picked.extend(qs[i] for i in rng.choice(len(qs), min(per_map, len(qs)), replace=False))
    assert any(q.bucket == top for q in picked)
    return grid, picked


def test_jps_los_close_to_euclidean_optimum(movingai_dir) -> None:  # type: ignore[no-untyped-def]
    planner = PLANNERS.create("jps-los")
    ratios = []
    for name in MAPS:
        grid, queries = _sample(movingai_dir, name, 2, 7)
        for q in queries:
            path = planner.plan(grid, q.start, q.goal)
            cells = grid.world_to_cells(path.waypoints_m)
            s = (q.start[0] + 0.5, q.start[1] + 0.5)
            g = (q.goal[0] + 0.5, q.goal[1] + 0.5)
            assert tuple(cells[0]) == s and tuple(cells[-1]) == g
            assert path_free(grid.occupancy, cells)
            opt, _ = euclidean_shortest(grid.occupancy, s, g)
            # never longer than the grid optimum (printed with 6 significant digits)
            assert path.length_m <= q.optimal * (1 + 1e-5) + 1e-9
            assert opt <= path.length_m + 1e-9
            ratios.append(path.length_m / opt)
    r = np.array(ratios)
    assert len(r) >= 40
    assert np.median(r) <= 1.005, np.median(r)
    assert r.max() <= 1.02, r.max()
