"""Exact line of sight on a grid, and the "improved JPS" path shortening built on it.

Line of sight (:func:`segment_free`)
    Follows the any-angle validity rules of the Grid-based Path Planning Competition
    (GPPC). Cell ``(x, y)`` is the closed square ``[x, x+1] x [y, y+1]`` and the outside
    of the map counts as blocked. A segment may touch blocked squares' edges and corners,
    but it may not pass through a blocked square's interior, run along an edge shared by
    two blocked squares (a map edge counts: its outside square is blocked), or pass
    through a lattice point where two diagonally opposite blocked squares meet. The test
    never samples points: it walks the cells the segment crosses (Amanatides-Woo), and
    decides which boundary is crossed next by comparing cross products, which is exact
    for the coordinates that occur here (cell centres ``k + 0.5`` and lattice points are
    dyadic rationals, so the products are exact in float64). A segment through a lattice
    point moves diagonally into the opposite cell and is refused when the two side cells
    are both blocked (the pinch); a segment on a grid line checks, per unit edge, that at
    least one side is free, and refuses any lattice point it passes whose two diagonal
    squares are both blocked. A segment that merely *ends* at a lattice point is judged
    by the squares it actually passes, so ending on a pinch point is allowed; the
    shortener never bends at such points (they are not convex corners).

Shortening (:func:`shorten`, :class:`LosShortener`)
    One greedy string-pulling pass gets about 0.7 % above the Euclidean optimum in the
    median and 4 % in the worst case on the MovingAI maps, because it can only bend at
    cell centres that lie on the grid path. The true shortest path bends only at convex
    obstacle corners (lattice points with exactly one blocked square around them), so the
    path is then pulled taut around corners: the any-angle search of
    :mod:`planner.anyangle` (A* over the corner visibility graph with taut-edge pruning
    and exact line of sight) runs from start to goal, bounded by the greedy path's length
    (nothing at least that long is pursued) and with its heuristic weighted by
    ``weight`` (1.01 by default), which cuts the expansions on maps dense with corners
    while staying within about 1 % of the optimum (measured over ~5,000 MovingAI
    queries: median 1.0000, worst 1.0047). The grid path gives the bound and the
    fallback; the greedy pass is what is returned when the search finds nothing shorter,
    so the output is never longer than the input, and every segment passes
    :func:`segment_free`. Optionally (``corridor_cells``) the bends can be confined to
    corners near the greedy path; that is cheaper on some maps but misses routes round
    the other side of an obstacle, which the Euclidean optimum sometimes takes (up to
    5 % longer on 8room_000 with a 12-cell corridor), so it is off by default.

On a configuration space (`Grid.inflated`, `planner.cspace`) every segment must also keep
the disc's clearance from the map: the greedy pass checks it exactly, and the corner
search runs on the grid's square-gap copy, whose free squares all keep it.
"""

from __future__ import annotations

import logging
import math
import weakref
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from numpy.typing import NDArray

from planner.cspace import path_clear, segment_clear
from planner.errors import ConfigError
from planner.types import Grid

if TYPE_CHECKING:
    from planner.anyangle import CornerTables, VisibilityWorkspace

log = logging.getLogger(__name__)


@njit(cache=True, inline="always")
def _blocked(occ, x, y):
    """True outside the map or on a blocked cell (``occ[y, x]``)."""
    if x < 0 or y < 0 or y >= occ.shape[0] or x >= occ.shape[1]:
        return True
    return bool(occ[y, x])


@njit(cache=True)
def _start_cell(p, step):
    """Index of the cell the segment occupies just after leaving coordinate ``p``."""
    f = math.floor(p)
    if f == p and step < 0:
        return int(f) - 1
    return int(f)


@njit(cache=True)
def _along_line(occ, line, a0, a1, horizontal):
    """A segment lying on grid line ``line`` (y = line if horizontal, else x = line)
    from coordinate ``a0`` to ``a1`` along it: every unit edge it covers needs one free
    side, and every lattice point strictly inside it must not be a diagonal pinch."""
    lo = min(a0, a1)
    hi = max(a0, a1)
    k0 = int(math.floor(lo))
    k1 = int(math.ceil(hi))
    for k in range(k0, k1):
        # unit edge [k, k+1] on the line overlaps (lo, hi) with positive length
        if horizontal:
            if _blocked(occ, k, line - 1) and _blocked(occ, k, line):
                return False
        else:
            if _blocked(occ, line - 1, k) and _blocked(occ, line, k):
                return False
    for k in range(k0, k1 + 1):
        if lo < k < hi:
            if horizontal:
                a = _blocked(occ, k - 1, line - 1)
                b = _blocked(occ, k, line - 1)
                c = _blocked(occ, k - 1, line)
                d = _blocked(occ, k, line)
            else:
                a = _blocked(occ, line - 1, k - 1)
                b = _blocked(occ, line, k - 1)
                c = _blocked(occ, line - 1, k)
                d = _blocked(occ, line, k)
            if (a and d) or (b and c):
                return False
    return True


@njit(cache=True)
def segment_free(occ, x0, y0, x1, y1):
    """Exact GPPC any-angle line of sight from (x0, y0) to (x1, y1) in cell units.

    ``occ[row, col]`` is True (non-zero) where the cell is blocked; see the module
    docstring for the rules. Symmetric in its endpoints.
    """
    dx = x1 - x0
    dy = y1 - y0
    if dx == 0.0 and dy == 0.0:
        # A point: valid when it lies in (the closure of) some free square.
        fx = math.floor(x0)
        fy = math.floor(y0)
        ix = int(fx)
        iy = int(fy)
        xs0 = ix - 1 if fx == x0 else ix
        ys0 = iy - 1 if fy == y0 else iy
        for cy in range(ys0, iy + 1):
            for cx in range(xs0, ix + 1):
                if not _blocked(occ, cx, cy):
                    return True
        return False
    if dy == 0.0:
        if math.floor(y0) == y0:
            return _along_line(occ, int(y0), x0, x1, True)
        row = int(math.floor(y0))
        sx = 1 if dx > 0 else -1
        cx = _start_cell(x0, sx)
        ex = _start_cell(x1, -sx)  # last cell touched with positive length
        while True:
            if _blocked(occ, cx, row):
                return False
            if cx == ex:
                return True
            cx += sx
    if dx == 0.0:
        if math.floor(x0) == x0:
            return _along_line(occ, int(x0), y0, y1, False)
        col = int(math.floor(x0))
        sy = 1 if dy > 0 else -1
        cy = _start_cell(y0, sy)
        ey = _start_cell(y1, -sy)
        while True:
            if _blocked(occ, col, cy):
                return False
            if cy == ey:
                return True
            cy += sy
    # General direction: Amanatides-Woo walk; boundary order decided by cross products.
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    adx = abs(dx)
    ady = abs(dy)
    cx = _start_cell(x0, sx)
    cy = _start_cell(y0, sy)
    bx = cx + 1 if sx > 0 else cx  # next vertical grid line crossed
    by = cy + 1 if sy > 0 else cy  # next horizontal grid line crossed
    while True:
        if _blocked(occ, cx, cy):
            return False
        ax = (bx - x0) * sx  # distance (along x) to the next vertical line
        ay = (by - y0) * sy
        # t_x = ax / adx, t_y = ay / ady; the walk ends when both are >= 1.
        if ax >= adx and ay >= ady:
            return True
        lhs = ax * ady
        rhs = ay * adx
        if lhs < rhs:
            cx += sx
            bx += sx
        elif rhs < lhs:
            cy += sy
            by += sy
        else:
            # Through the lattice point (bx, by), strictly before the end.
            if _blocked(occ, cx + sx, cy) and _blocked(occ, cx, cy + sy):
                return False
            cx += sx
            cy += sy
            bx += sx
            by += sy


@njit(cache=True)
def path_free(occ, pts):
    """True when every segment of the polyline ``pts`` (N x 2, cell units) is free."""
    for i in range(pts.shape[0] - 1):
        if not segment_free(occ, pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1]):
            return False
    return True


@njit(cache=True)
def _rasterise(pts):
    """Cells (x, y) visited by a grid path given by its turning points (cell centres),
    stepping diagonally then straight between consecutive points."""
    n = 1
    for i in range(pts.shape[0] - 1):
        ddx = abs(int(math.floor(pts[i + 1, 0])) - int(math.floor(pts[i, 0])))
        ddy = abs(int(math.floor(pts[i + 1, 1])) - int(math.floor(pts[i, 1])))
        n += max(ddx, ddy)
    out = np.empty((n, 2), dtype=np.int64)
    x = int(math.floor(pts[0, 0]))
    y = int(math.floor(pts[0, 1]))
    out[0, 0] = x
    out[0, 1] = y
    k = 1
    for i in range(pts.shape[0] - 1):
        tx = int(math.floor(pts[i + 1, 0]))
        ty = int(math.floor(pts[i + 1, 1]))
        while x != tx or y != ty:
            if x < tx:
                x += 1
            elif x > tx:
                x -= 1
            if y < ty:
                y += 1
            elif y > ty:
                y -= 1
            out[k, 0] = x
            out[k, 1] = y
            k += 1
    return out


@njit(cache=True)
def _polyline_cells(pts):
    """Cells near a polyline, for building a search corridor (not a collision test):
    points every half cell along each segment, floored to cells."""
    n = 1
    for i in range(pts.shape[0] - 1):
        d = max(abs(pts[i + 1, 0] - pts[i, 0]), abs(pts[i + 1, 1] - pts[i, 1]))
        n += int(math.ceil(2.0 * d)) + 1
    out = np.empty((n, 2), dtype=np.int64)
    k = 0
    for i in range(pts.shape[0] - 1):
        d = max(abs(pts[i + 1, 0] - pts[i, 0]), abs(pts[i + 1, 1] - pts[i, 1]))
        steps = int(math.ceil(2.0 * d))
        for j in range(steps + 1):
            t = j / steps if steps > 0 else 0.0
            out[k, 0] = int(math.floor(pts[i, 0] + t * (pts[i + 1, 0] - pts[i, 0])))
            out[k, 1] = int(math.floor(pts[i, 1] + t * (pts[i + 1, 1] - pts[i, 1])))
            k += 1
    out[k, 0] = int(math.floor(pts[pts.shape[0] - 1, 0]))
    out[k, 1] = int(math.floor(pts[pts.shape[0] - 1, 1]))
    k += 1
    return out[:k].copy()


@njit(cache=True)
def _mark_corridor(allow, gen, h, w, cells, radius):
    """Stamp ``gen`` into ``allow`` (flat lattice ids, (H+1) x (W+1)) for the corners of
    every cell within about ``radius`` (Chebyshev) of ``cells``. Cells are taken with a
    stride of radius // 4 (they are adjacent along a path), so the marked band is at
    least radius - radius // 8 wide everywhere."""
    w1 = w + 1
    stride = max(1, radius // 4)
    for i in range(0, cells.shape[0], stride):
        x = cells[i, 0]
        y = cells[i, 1]
        x0 = max(x - radius, 0)
        x1 = min(x + radius + 1, w)
        for yy in range(max(y - radius, 0), min(y + radius + 1, h) + 1):
            base = yy * w1
            for xx in range(x0, x1 + 1):
                allow[base + xx] = gen


@njit(cache=True, inline="always")
def _sight(occ, obst, r, x0, y0, x1, y1):
    """Line of sight on ``occ`` that also keeps ``r`` cells from ``obst`` and from the
    map's edge (r = 0: none)."""
    return segment_free(occ, x0, y0, x1, y1) and segment_clear(obst, r, x0, y0, x1, y1, True)


@njit(cache=True)
def greedy_pull(occ, pts, obst, r):
    """Greedy string pulling over the cell centres of a grid path (turning points
    ``pts``): from each anchor, walk the turning points while they are in line of sight,
    then bisect the next straight run for the farthest visible centre. With ``r`` > 0,
    a segment must also keep ``r`` cells from every blocked square of ``obst`` (a
    configuration space's own map; see `planner.cspace`)."""
    cells = _rasterise(pts)
    n = cells.shape[0]
    # index in ``cells`` of every turning point
    tp_idx = np.empty(pts.shape[0], dtype=np.int64)
    tp_idx[0] = 0
    k = 0
    for i in range(n):
        if k + 1 < pts.shape[0] and cells[i, 0] == int(math.floor(pts[k + 1, 0])) and \
                cells[i, 1] == int(math.floor(pts[k + 1, 1])) and i > tp_idx[k]:
            k += 1
            tp_idx[k] = i
    ntp = k + 1
    out = np.empty((n, 2), dtype=np.float64)
    out[0, 0] = cells[0, 0] + 0.5
    out[0, 1] = cells[0, 1] + 0.5
    m = 1
    i = 0
    t = 1  # first turning point after the anchor
    while i < n - 1:
        ax = out[m - 1, 0]
        ay = out[m - 1, 1]
        lo = i
        hi = -1
        while t < ntp:
            j = tp_idx[t]
            if j > i:
                if _sight(occ, obst, r, ax, ay, cells[j, 0] + 0.5, cells[j, 1] + 0.5):
                    lo = j
                else:
                    hi = j
                    break
            t += 1
        if hi < 0:
            lo = n - 1
        else:
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if _sight(occ, obst, r, ax, ay, cells[mid, 0] + 0.5, cells[mid, 1] + 0.5):
                    lo = mid
                else:
                    hi = mid
        if lo <= i:
            lo = i + 1  # the next cell of a valid grid path is always in sight
        out[m, 0] = cells[lo, 0] + 0.5
        out[m, 1] = cells[lo, 1] + 0.5
        m += 1
        i = lo
    return out[:m].copy()


def _length(points: NDArray[np.float64]) -> float:
    if len(points) < 2:
        return 0.0
    return float(np.sum(np.hypot(np.diff(points[:, 0]), np.diff(points[:, 1]))))


def shorten(occ: NDArray[np.bool_], points: NDArray[np.float64], *, taut: bool = True,
            weight: float = 1.01, corridor_cells: int = 0,
            corners: CornerTables | None = None,
            workspace: VisibilityWorkspace | None = None,
            obstacles: NDArray[np.bool_] | None = None,
            radius_cells: float = 0.0) -> NDArray[np.float64]:
    """Shorten a grid path (N x 2 cell-unit points, start and goal centres included)
    to a collision-free polyline that is never longer; see the module docstring.
    ``taut=False`` keeps only the greedy pass; ``weight`` and ``corridor_cells`` tune the
    corner search. ``corners`` and ``workspace`` may pass cached ``corner_tables(occ)``
    and a :class:`planner.anyangle.VisibilityWorkspace` of the grid's shape. On a
    configuration space (``occ`` inflated from ``obstacles`` by ``radius_cells``), every
    segment also keeps that clearance from ``obstacles`` (`planner.cspace`)."""
    return shorten_counted(occ, points, taut=taut, weight=weight,
                           corridor_cells=corridor_cells, corners=corners,
                           workspace=workspace, obstacles=obstacles,
                           radius_cells=radius_cells)[0]


def taut_path(occ: NDArray[np.bool_], start: NDArray[np.float64], goal: NDArray[np.float64],
              bound: NDArray[np.float64], *, weight: float = 1.01, corridor_cells: int = 0,
              corners: CornerTables | None = None,
              workspace: VisibilityWorkspace | None = None,
              ) -> tuple[NDArray[np.float64] | None, int]:
    """The corner search of :func:`shorten` from ``start`` to ``goal`` (cell units) on
    ``occ``: a path shorter than the polyline ``bound`` (whose cells also centre the
    optional corridor), or None; and the vertices it expanded."""
    from planner.anyangle import VisibilityWorkspace, _visibility_astar, corner_tables

    h, w = occ.shape
    tables = corner_tables(occ) if corners is None else corners
    ws = workspace if workspace is not None else VisibilityWorkspace(h, w)
    if ws.shape != (h, w):
        raise ValueError("workspace shape does not match the grid")
    gen = ws.next_generation()
    if corridor_cells > 0:
        _mark_corridor(ws.allow, gen, h, w, _polyline_cells(bound), corridor_cells)
    bound_len = _length(bound)
    length, path, expanded = _visibility_astar(
        occ, tables.quadrant, tables.next_blocked, tables.next_corner,
        float(start[0]), float(start[1]), float(goal[0]), float(goal[1]), gen,
        ws.g, ws.parent, ws.seen, ws.closed, ws.allow, corridor_cells > 0, ws.buf,
        float(weight), bound_len,
    )
    if 0 <= length < bound_len:
        return path, int(expanded)
    return None, int(expanded)


def shorten_counted(occ: NDArray[np.bool_], points: NDArray[np.float64], *,
                    taut: bool = True, weight: float = 1.01, corridor_cells: int = 0,
                    corners: CornerTables | None = None,
                    workspace: VisibilityWorkspace | None = None,
                    obstacles: NDArray[np.bool_] | None = None,
                    radius_cells: float = 0.0,
                    ) -> tuple[NDArray[np.float64], int]:
    """:func:`shorten`, and how many vertices its corner search expanded (0 when it did
    not run): the shortening's share of a route's expanded nodes."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
        raise ValueError("points must be an N x 2 array with N >= 1")
    if not np.all(pts - np.floor(pts) == 0.5):
        raise ValueError("grid path points must be cell centres (x + 0.5, y + 0.5)")
    if not path_free(occ, pts):
        # every later step keeps validity only relative to a valid input
        raise ValueError("the grid path crosses a blocked cell or squeezes between two")
    r = float(radius_cells) if obstacles is not None else 0.0
    obst = np.ascontiguousarray(obstacles if r > 0 else np.zeros((1, 1)), dtype=np.bool_)
    obst.setflags(write=False)  # one compiled signature (grids are read-only)
    if len(pts) <= 2:
        return pts.copy(), 0
    input_len = _length(pts)
    best = greedy_pull(occ, pts, obst, r)
    best_len = _length(best)
    expanded = 0
    if taut and len(best) > 2:
        path, expanded = taut_path(occ, pts[0], pts[-1], best, weight=weight,
                                   corridor_cells=corridor_cells, corners=corners,
                                   workspace=workspace)
        # with a clearance, a bent path is kept only when it checks clear
        if path is not None and (r <= 0 or path_clear(obst, r, path, True)):
            best, best_len = path, _length(path)
    if best_len > input_len:  # cannot happen when the input is a valid grid path
        log.warning("shortening gave %.6f > input %.6f; keeping the input", best_len, input_len)
        return pts.copy(), int(expanded)
    return best, int(expanded)


@dataclass(frozen=True)
class LosShortener:
    """The improved-JPS post-process: exact line-of-sight shortening taut around corners.

    ``taut`` enables the corner search (False: one greedy string-pulling pass only).
    ``weight`` (>= 1) is the corner search's heuristic weight: 1 gives the exact
    Euclidean optimum, 1.01 stays within about 1 % of it (measured: within 0.2 %) with
    far fewer expansions on maps dense with corners. ``corridor_cells`` > 0 confines the
    bends to corners within that many cells (Chebyshev) of the greedy path: cheaper on
    some maps, but then a shorter route around an obstacle's other side can be missed
    (up to 5 % on 8room_000 with 12 cells), so the default is 0, no corridor.
    The corner tables of each grid are computed once and cached (weakly, per Grid
    object), since every vehicle on a map shares them, and the search's scratch arrays
    are kept per grid shape: one instance must not shorten on two threads at once (like
    the grid planners' workspaces).
    """

    taut: bool = True
    weight: float = 1.01
    corridor_cells: int = 0
    _corners: weakref.WeakKeyDictionary[Grid, CornerTables] = field(
        default_factory=weakref.WeakKeyDictionary, init=False, repr=False, compare=False
    )
    _workspaces: dict[tuple[int, int], VisibilityWorkspace] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        if not (isinstance(self.corridor_cells, int) and 0 <= self.corridor_cells <= 256):
            raise ConfigError("LosShortener.corridor_cells must be an int in [0, 256]")
        if not (1.0 <= self.weight <= 2.0):
            raise ConfigError("LosShortener.weight must be in [1, 2]")

    def corners(self, grid: Grid) -> CornerTables:
        """The cached corner and skip tables of ``grid`` (see planner.anyangle)."""
        from planner.anyangle import corner_tables

        tables = self._corners.get(grid)
        if tables is None:
            tables = corner_tables(grid.occupancy)
            self._corners[grid] = tables
        return tables

    def shorten_cells(self, grid: Grid, points_cells: NDArray[np.float64]) -> NDArray[np.float64]:
        """Shorten a path given in cell units (centres at +0.5) on ``grid``."""
        return self.shorten_cells_counted(grid, points_cells)[0]

    def shorten_cells_counted(self, grid: Grid, points_cells: NDArray[np.float64]
                              ) -> tuple[NDArray[np.float64], int]:
        """:meth:`shorten_cells`, and the corner search's expanded vertices."""
        obst, r = grid.clearance_obstacles, grid.clearance_radius_cells
        if obst is not None and r > 0:
            return self._shorten_with_clearance(grid, obst, r, points_cells)
        if not self.taut:
            return shorten_counted(grid.occupancy, points_cells, taut=False)
        return shorten_counted(grid.occupancy, points_cells, weight=self.weight,
                               corridor_cells=self.corridor_cells, corners=self.corners(grid),
                               workspace=self._workspace(grid))

    def _workspace(self, grid: Grid) -> VisibilityWorkspace:
        from planner.anyangle import VisibilityWorkspace

        ws = self._workspaces.get(grid.occupancy.shape)
        if ws is None:
            if len(self._workspaces) >= 4:  # a few map shapes at most; drop the oldest
                self._workspaces.pop(next(iter(self._workspaces)))
            ws = VisibilityWorkspace(grid.height, grid.width)
            self._workspaces[grid.occupancy.shape] = ws
        return ws

    def _shorten_with_clearance(self, grid: Grid, obst: NDArray[np.bool_], r: float,
                                points_cells: NDArray[np.float64]
                                ) -> tuple[NDArray[np.float64], int]:
        """On a configuration space: the greedy pass with exact clearance checks, then
        the corner search on the grid's square-gap copy (whose bends keep the clearance)
        when start and goal are free there; the shorter of the two that checks clear."""
        best, _ = shorten_counted(grid.sight_occupancy, points_cells, taut=False,
                                  obstacles=obst, radius_cells=r)
        sq = grid.square_gap_grid
        if not self.taut or sq is None or len(best) <= 2:
            return best, 0
        a, b = best[0], best[-1]
        if not (sq.is_free((int(a[0]), int(a[1]))) and sq.is_free((int(b[0]), int(b[1])))):
            return best, 0
        path, expanded = taut_path(sq.occupancy, a, b, best, weight=self.weight,
                                   corridor_cells=self.corridor_cells,
                                   corners=self.corners(sq), workspace=self._workspace(sq))
        if path is not None and path_clear(obst, r, path, True):
            return path, expanded
        return best, expanded
