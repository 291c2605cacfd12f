"""Jump Point Search (Harabor & Grastien, 2011) under the MovingAI movement rules.

JPS returns the same optimal lengths as A* but expands only jump points: cells where an
optimal path may have to turn because an obstacle forces it. Without corner cutting a
diagonal move needs both side cells free, so forced neighbours occur on straight moves
only (a side cell that opens up after being blocked behind us); a diagonal jump stops
where either of its straight sub-jumps finds a jump point.

Two cores compute the same search: `jps_kernel` scans each jump online (the textbook
algorithm), and `jps_plus_kernel` reads every jump from a per-map table built once
(JPS+, Rabin 2015), which is what makes a query cheaper than a compiled A*. The table
(8 int32 per cell) is kept for the last grid planned on and rebuilt when the grid
changes; the first query on a new grid pays for it inside its `planning_time_s`. With a
`TableStore` (e.g. `gcs.table_store.DiskTableStore`) the tables are kept across
processes, keyed by the map's content (:func:`table_key`: sha256 of the occupancy, and
the landmark count), so a map's first query in a new process loads them instead.
"""

from __future__ import annotations

import hashlib
import weakref
from typing import Protocol

import numpy as np

from planner._gridrun import GridSearchPlanner
from planner._search import (
    SearchWorkspace,
    active_landmarks,
    build_jump_table,
    build_landmarks,
    jps_kernel,
    jps_plus_kernel,
)
from planner.errors import ConfigError
from planner.types import Cell, Grid

TABLE_FORMAT = 1
"""Bumped whenever the jump table's or the landmarks' layout changes (old keys miss)."""


class TableStore(Protocol):
    """Where per-map tables outlive the process (the planner itself does no I/O)."""

    def load(self, key: str) -> dict[str, np.ndarray] | None: ...

    def save(self, key: str, arrays: dict[str, np.ndarray]) -> None: ...


def table_key(occupancy: np.ndarray, landmarks: int) -> str:
    """The tables' key: their format, the landmark count and the map's content."""
    occ = np.ascontiguousarray(occupancy, dtype=np.bool_)
    digest = hashlib.sha256(f"{occ.shape[0]}x{occ.shape[1]}:".encode() + occ.tobytes())
    return f"jps{TABLE_FORMAT}-lm{landmarks}-{digest.hexdigest()}"


class JpsPlanner(GridSearchPlanner):
    """Optimal grid paths with far fewer expansions than A*; waypoints are jump points."""

    name = "jps"
    _kernel = staticmethod(jps_kernel)

    def __init__(self, precompute: bool = True, landmarks: int = 0,
                 active_landmarks: int = 4, table_store: TableStore | None = None) -> None:
        super().__init__()
        if landmarks < 0:
            raise ConfigError(f"landmarks must be >= 0, got {landmarks}")
        if landmarks and not precompute:
            raise ConfigError("landmarks need the precomputed (JPS+) search")
        self.precompute = precompute
        self.landmarks = landmarks
        self.active_landmarks = active_landmarks
        self.table_store = table_store
        self._table_grid: weakref.ref[Grid] | None = None
        self._table: np.ndarray | None = None
        self._lm: np.ndarray | None = None

    def for_one_off_grids(self) -> JpsPlanner:
        """The same search without per-map tables (JPS+ jump tables and landmarks cost
        more to build than one query on a grid planned on once saves)."""
        return JpsPlanner(precompute=False)

    def jump_table(self, grid: Grid) -> np.ndarray:
        """The JPS+ jump table of ``grid`` (built on first use, then reused)."""
        self._tables(grid)
        assert self._table is not None
        return self._table

    def _tables(self, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
        if self._table is None or self._table_grid is None or self._table_grid() is not grid:
            self._table, self._lm = self._load_or_build(grid.occupancy)
            self._table_grid = weakref.ref(grid)
        assert self._lm is not None
        return self._table, self._lm

    def _load_or_build(self, occ: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = table_key(occ, self.landmarks) if self.table_store is not None else ""
        if self.table_store is not None:
            got = self.table_store.load(key)
            n = occ.shape[0] * occ.shape[1]
            # a stored entry of the wrong shape or type is rebuilt, never trusted
            if (got is not None and "table" in got and "lm" in got
                    and got["table"].shape == (n, 8) and got["table"].dtype.kind == "i"
                    and got["lm"].shape[0] == n and got["lm"].dtype == np.uint16):
                return np.ascontiguousarray(got["table"]), np.ascontiguousarray(got["lm"])
        table = build_jump_table(occ)
        lm = build_landmarks(occ, self.landmarks)
        if self.table_store is not None:
            self.table_store.save(key, {"table": table, "lm": lm})
        return table, lm

    def _run(self, grid: Grid, start: Cell, goal: Cell, gen: int,
             ws: SearchWorkspace) -> tuple[float, int]:
        if not self.precompute:
            return super()._run(grid, start, goal, gen, ws)
        table, lm = self._tables(grid)
        w = grid.width
        active = active_landmarks(lm, start[1] * w + start[0], goal[1] * w + goal[0],
                                  self.active_landmarks)
        cost, expanded = jps_plus_kernel(
            grid.occupancy, table, lm, active, start[0], start[1], goal[0], goal[1], gen,
            ws.rec, ws.heap,
        )
        return float(cost), int(expanded)
