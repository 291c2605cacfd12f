"""Exact line of sight (GPPC rules) and the improved-JPS shortening.

The reference here is deliberately independent of planner.los: it works in doubled
integer coordinates (cell centres become odd integers) and tests the segment against
every square with the separating-axis theorem, every doubly blocked unit edge and every
pinch point, exactly, with no cell walk.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.anyangle import euclidean_shortest
from planner.errors import ConfigError
from planner.los import LosShortener, greedy_pull, path_free, segment_free, shorten
from planner.types import Grid

# ---------------------------------------------------------------- brute-force reference


def _blk(occ: np.ndarray, x: int, y: int) -> bool:
    h, w = occ.shape
    return not (0 <= x < w and 0 <= y < h) or bool(occ[y, x])


def ref_segment_free(occ: np.ndarray, p0: tuple[float, float], p1: tuple[float, float]) -> bool:
    """Exact GPPC validity of a segment with half-integer (or integer) endpoints."""
    ax, ay = round(2 * p0[0]), round(2 * p0[1])
    bx, by = round(2 * p1[0]), round(2 * p1[1])
    assert (ax, ay) == (2 * p0[0], 2 * p0[1]) and (bx, by) == (2 * p1[0], 2 * p1[1])
    dx, dy = bx - ax, by - ay
    h, w = occ.shape
    lo_x, hi_x = min(ax, bx), max(ax, bx)
    lo_y, hi_y = min(ay, by), max(ay, by)
    for cy in range(-1, h + 1):
        for cx in range(-1, w + 1):
            if not _blk(occ, cx, cy):
                continue
            x0, x1, y0, y1 = 2 * cx, 2 * cx + 2, 2 * cy, 2 * cy + 2
            # open square vs closed segment: overlap on x, y and the segment normal
            if not (lo_x < x1 and hi_x > x0 and lo_y < y1 and hi_y > y0):
                continue
            k = -dy * ax + dx * ay
            proj = [-dy * px + dx * py for px in (x0, x1) for py in (y0, y1)]
            if min(proj) < k < max(proj):
                return False
    # unit edges with blocked squares on both sides, overlapped with positive length
    if dy == 0 and ay % 2 == 0:
        line = ay // 2
        for ex in range(-1, w + 1):
            if _blk(occ, ex, line - 1) and _blk(occ, ex, line):
                if min(hi_x, 2 * ex + 2) - max(lo_x, 2 * ex) > 0:
                    return False
    if dx == 0 and ax % 2 == 0:
        line = ax // 2
        for ey in range(-1, h + 1):
            if _blk(occ, line - 1, ey) and _blk(occ, line, ey):
                if min(hi_y, 2 * ey + 2) - max(lo_y, 2 * ey) > 0:
                    return False
    # pinch points strictly inside the segment
    for ly in range(0, h + 1):
        for lx in range(0, w + 1):
            a = _blk(occ, lx - 1, ly - 1)
            b = _blk(occ, lx, ly - 1)
            c = _blk(occ, lx - 1, ly)
            d = _blk(occ, lx, ly)
            if not ((a and d and not b and not c) or (b and c and not a and not d)):
                continue
            qx, qy = 2 * lx - ax, 2 * ly - ay
            if dx * qy - dy * qx == 0 and 0 < qx * dx + qy * dy < dx * dx + dy * dy:
                return False
    return True


def ref_euclidean(occ: np.ndarray, s: tuple[float, float], g: tuple[float, float]) -> float:
    """Dijkstra over the visibility graph of every lattice point except pinch points
    (plus start and goal), with edges from the brute-force segment test."""
    h, w = occ.shape
    nodes = [s, g]
    for ly in range(h + 1):
        for lx in range(w + 1):
            a = _blk(occ, lx - 1, ly - 1)
            b = _blk(occ, lx, ly - 1)
            c = _blk(occ, lx - 1, ly)
            d = _blk(occ, lx, ly)
            if a and b and c and d:
                continue
            if (a and d and not b and not c) or (b and c and not a and not d):
                continue
            nodes.append((float(lx), float(ly)))
    n = len(nodes)
    dist = [math.inf] * n
    dist[0] = 0.0
    done = [False] * n
    heap = [(0.0, 0)]
    while heap:
        dv, v = heapq.heappop(heap)
        if done[v]:
            continue
        done[v] = True
        if v == 1:
            return dv
        for u in range(n):
            if done[u]:
                continue
            nd = dv + math.dist(nodes[v], nodes[u])
            if nd < dist[u] and ref_segment_free(occ, nodes[v], nodes[u]):
                dist[u] = nd
                heapq.heappush(heap, (nd, u))
    return math.inf


def grid_path(occ: np.ndarray, s: tuple[int, int], g: tuple[int, int]) -> np.ndarray | None:
    """Octile Dijkstra without corner cutting; turning points as cell centres."""
    h, w = occ.shape
    dist = {s: 0.0}
    par: dict[tuple[int, int], tuple[int, int]] = {}
    heap = [(0.0, s)]
    seen = set()
    while heap:
        d, v = heapq.heappop(heap)
        if v in seen:
            continue
        seen.add(v)
        if v == g:
            break
        for ddx in (-1, 0, 1):
            for ddy in (-1, 0, 1):
                if ddx == ddy == 0:
                    continue
                u = (v[0] + ddx, v[1] + ddy)
                if _blk(occ, *u):
                    continue
                if ddx and ddy and (_blk(occ, v[0] + ddx, v[1]) or _blk(occ, v[0], v[1] + ddy)):
                    continue
                nd = d + (math.sqrt(2) if ddx and ddy else 1.0)
                if nd < dist.get(u, math.inf):
                    dist[u] = nd
                    par[u] = v
                    heapq.heappush(heap, (nd, u))
    if g not in seen:
        return None
    cells = [g]
    while cells[-1] != s:
        cells.append(par[cells[-1]])
    cells.reverse()
    keep = [cells[0]]
    for i in range(1, len(cells) - 1):
        d0 = (cells[i][0] - cells[i - 1][0], cells[i][1] - cells[i - 1][1])
        d1 = (cells[i + 1][0] - cells[i][0], cells[i + 1][1] - cells[i][1])
        if d0 != d1:
            keep.append(cells[i])
    if len(cells) > 1:
        keep.append(cells[-1])
    return np.array(keep, dtype=float) + 0.5


def length(pts: np.ndarray) -> float:
    return float(np.sum(np.hypot(np.diff(pts[:, 0]), np.diff(pts[:, 1]))))


def G(rows: list[str]) -> np.ndarray:
    return np.array([[ch == "#" for ch in r] for r in rows], dtype=bool)


def sf(occ: np.ndarray, a: tuple[float, float], b: tuple[float, float]) -> bool:
    return bool(segment_free(occ, float(a[0]), float(a[1]), float(b[0]), float(b[1])))


# ---------------------------------------------------------------- hand cases

OPEN = G(["....", "....", "....", "...."])
ONE = G(["....", ".#..", "....", "...."])  # blocked square [1,2] x [1,2]


def test_free_map_centre_to_centre() -> None:
    assert sf(OPEN, (0.5, 0.5), (3.5, 2.5))
    assert sf(OPEN, (0.5, 0.5), (3.5, 3.5))


def test_through_blocked_interior_refused() -> None:
    assert not sf(ONE, (0.5, 1.5), (3.5, 1.5))
    assert not sf(ONE, (0.5, 0.5), (2.5, 2.5))  # diagonal through the square's centre


def test_touching_a_corner_allowed() -> None:
    # passes exactly through the corner (2, 1) of the blocked square
    assert sf(ONE, (1.0, 0.0), (3.0, 2.0))
    assert not sf(ONE, (2.5, 0.5), (1.5, 2.5))  # crosses the interior near x = 2
    assert sf(ONE, (0.0, 0.0), (1.0, 1.0))  # ends on the corner


def test_grazing_one_blocked_edge_allowed() -> None:
    # along y = 1, the top edge of the blocked square; the row above is free
    assert sf(ONE, (0.0, 1.0), (4.0, 1.0))
    assert sf(ONE, (1.0, 0.0), (1.0, 4.0))


def test_edge_between_two_blocked_squares_refused() -> None:
    two = G(["....", ".#..", ".#..", "...."])  # (1,1) and (1,2) share y = 2, x in [1, 2]
    assert not sf(two, (1.0, 2.0), (2.0, 2.0))
    assert not sf(two, (0.0, 2.0), (3.0, 2.0))
    assert sf(two, (0.0, 2.0), (1.0, 2.0))  # the unit edge beside them is half free
    side = G(["....", ".##.", "....", "...."])  # (1,1), (2,1) share the edge x = 2
    assert not sf(side, (2.0, 0.5), (2.0, 3.5))
    assert sf(side, (0.0, 1.0), (4.0, 1.0))  # along their top: one blocked side only


def test_diagonal_pinch_refused() -> None:
    pinch = G(["....", ".#..", "..#.", "...."])  # (1,1) and (2,2) meet at (2,2)
    assert not sf(pinch, (1.5, 2.5), (2.5, 1.5))  # through the lattice point (2, 2)
    assert not sf(pinch, (0.0, 2.0), (4.0, 2.0))  # along y = 2 through the pinch
    assert not sf(pinch, (2.0, 0.0), (2.0, 4.0))
    assert not sf(pinch, (0.0, 0.0), (2.0, 2.0))  # crosses (1,1)'s interior
    assert sf(pinch, (4.0, 0.0), (2.0, 2.0))  # ending on a pinch point passes nothing
    assert sf(pinch, (1.5, 2.5), (2.5, 3.5))  # a diagonal beside the pinch is fine


def test_map_border() -> None:
    walled = G(["#...", "#...", "#...", "...."])
    # along x = 0 next to blocked cells: outside and inside both blocked -> refused
    assert not sf(walled, (0.0, 0.0), (0.0, 2.0))
    # along the top border over free cells: one blocked side (the outside) -> allowed
    assert sf(walled, (1.0, 0.0), (4.0, 0.0))
    # leaving the map is refused
    assert not sf(OPEN, (3.5, 3.5), (4.5, 3.5))
    assert not sf(OPEN, (0.5, 0.5), (-0.5, 1.5))


def test_degenerate_point() -> None:
    assert sf(ONE, (0.5, 0.5), (0.5, 0.5))
    assert not sf(ONE, (1.5, 1.5), (1.5, 1.5))


# ---------------------------------------------------------------- properties

coords = st.integers(0, 16).map(lambda v: v / 2)  # lattice points and centres


@st.composite
def grid_and_segment(
    draw: st.DrawFn,
) -> tuple[np.ndarray, tuple[float, float], tuple[float, float]]:
    h = draw(st.integers(1, 8))
    w = draw(st.integers(1, 8))
    p = draw(st.sampled_from([0.0, 0.15, 0.3, 0.5]))
    seed = draw(st.integers(0, 2**32 - 1))
    occ = np.random.default_rng(seed).random((h, w)) < p
    a = (draw(coords) % (w + 0.5), draw(coords) % (h + 0.5))
    b = (draw(coords) % (w + 0.5), draw(coords) % (h + 0.5))
    # some cases run along a grid line, where edges and pinches matter most, and some
    # cross an inner lattice point with a diagonal pair of blocked squares around it
    # (the pinch), which random segments on random maps almost never hit
    mode = draw(st.sampled_from(["any", "any", "row", "col", "through"]))
    if mode == "row":
        y = float(draw(st.integers(0, h)))
        a, b = (a[0], y), (b[0], y)
    elif mode == "col":
        x = float(draw(st.integers(0, w)))
        a, b = (x, a[1]), (x, b[1])
    elif mode == "through" and w >= 2 and h >= 2:
        px, py = draw(st.integers(1, w - 1)), draw(st.integers(1, h - 1))
        sx, sy = draw(st.sampled_from([1, -1])), draw(st.sampled_from([1, -1]))
        # the two squares beside the diagonal step through (px, py), or (rarely) the two
        # it passes through; the squares it passes through are free in the pinch case
        beside = ((px - (sx < 0), py - (sy > 0)), (px - (sx > 0), py - (sy < 0)))
        across = ((px - (sx > 0), py - (sy > 0)), (px - (sx < 0), py - (sy < 0)))
        pinch = draw(st.booleans())
        for cx, cy in beside if pinch else across:
            occ[cy, cx] = True
        if pinch:
            for cx, cy in across:
                occ[cy, cx] = False
        k0, k1 = draw(st.integers(1, 2)) / 2, draw(st.integers(1, 2)) / 2
        a = (px - k0 * sx, py - k0 * sy)
        b = (px + k1 * sx, py + k1 * sy)
    return occ, a, b


@settings(max_examples=400, deadline=None)
@given(grid_and_segment())
def test_segment_free_matches_bruteforce(case: tuple) -> None:
    occ, a, b = case
    if a == b:
        return
    got = sf(occ, a, b)
    assert got == ref_segment_free(occ, a, b)
    assert got == sf(occ, b, a)


@st.composite
def grid_and_endpoints(draw: st.DrawFn) -> tuple[np.ndarray, tuple[int, int], tuple[int, int]]:
    h = draw(st.integers(2, 7))
    w = draw(st.integers(2, 7))
    p = draw(st.sampled_from([0.1, 0.25, 0.4]))
    seed = draw(st.integers(0, 2**32 - 1))
    occ = np.random.default_rng(seed).random((h, w)) < p
    s = (draw(st.integers(0, w - 1)), draw(st.integers(0, h - 1)))
    g = (draw(st.integers(0, w - 1)), draw(st.integers(0, h - 1)))
    occ[s[1], s[0]] = False
    occ[g[1], g[0]] = False
    return occ, s, g


@settings(max_examples=300, deadline=None)
@given(grid_and_endpoints())
def test_shorten_properties(case: tuple) -> None:
    occ, s, g = case
    path = grid_path(occ, s, g)
    if path is None:
        return
    assert path_free(occ, path)  # the reference grid path is valid any-angle too
    variants = [dict(taut=False), dict(weight=1.0), dict(weight=1.2),
                dict(weight=1.0, corridor_cells=2)]
    for kw in variants:
        out = shorten(occ, path, **kw)  # type: ignore[arg-type]
        assert np.array_equal(out[0], path[0]) and np.array_equal(out[-1], path[-1])
        assert all(ref_segment_free(occ, tuple(out[i]), tuple(out[i + 1]))
                   for i in range(len(out) - 1))
        assert length(out) <= length(path) + 1e-9
        opt, _ = euclidean_shortest(occ, tuple(path[0]), tuple(path[-1]))
        assert length(out) >= opt - 1e-9
        if kw.get("weight") == 1.0 and "corridor_cells" not in kw:
            assert length(out) == pytest.approx(opt, abs=1e-9)  # exact search
        if "weight" in kw:
            assert length(out) <= kw["weight"] * opt + 1e-9  # weighted A* bound


def test_greedy_alone_can_be_beaten() -> None:
    # A staircase the grid path must zig around: the taut path wraps the corners,
    # which greedy pulling over cell centres cannot reach.
    occ = G([
        "..........",
        "..#.......",
        "..........",
        ".....#....",
        "..........",
        "........#.",
        "..........",
    ])
    path = grid_path(occ, (0, 6), (9, 0))
    assert path is not None
    greedy = greedy_pull(occ, path, np.zeros((1, 1), dtype=bool), 0.0)
    taut = shorten(occ, path, weight=1.0)
    opt, _ = euclidean_shortest(occ, (0.5, 6.5), (9.5, 0.5))
    assert length(taut) <= length(greedy) + 1e-12
    assert length(taut) == pytest.approx(opt, abs=1e-9)


def test_shortener_parameters_validated() -> None:
    with pytest.raises(ConfigError):
        LosShortener(corridor_cells=-1)
    with pytest.raises(ConfigError):
        LosShortener(weight=0.5)
    occ = G(["....", "..#.", "...."])
    grid = Grid(occ)
    path = grid_path(occ, (0, 2), (3, 0))
    assert path is not None
    out = LosShortener().shorten_cells(grid, path)
    assert path_free(occ, out) and length(out) <= length(path) + 1e-12


def test_workspace_reuse_matches_fresh_search() -> None:
    """One LosShortener keeps stamped scratch arrays per grid shape; a query must not
    see another query's leftovers."""
    rng = np.random.default_rng(5)
    shortener = LosShortener()
    done = 0
    for _ in range(40):
        occ = rng.random((12, 14)) < 0.25
        occ[0, 0] = occ[11, 13] = False
        path = grid_path(occ, (0, 0), (13, 11))
        if path is None:
            continue
        reused = shortener.shorten_cells(Grid(occ), path)
        fresh = shorten(occ, path)
        assert np.array_equal(reused, fresh)
        done += 1
    assert done >= 10


def test_shorten_refuses_invalid_input() -> None:
    occ = G(["....", ".#..", "...."])
    with pytest.raises(ValueError):
        shorten(occ, np.array([[0.5, 1.5], [3.5, 1.5]]))  # through the blocked cell
    with pytest.raises(ValueError):
        shorten(occ, np.array([[0.0, 0.0], [3.5, 0.5]]))  # not a cell centre
    one = shorten(occ, np.array([[2.5, 2.5]]))
    assert one.tolist() == [[2.5, 2.5]]
