"""The static distance field (planner.fields): a lower bound on the clearance, and a
tight one, checked against an exact, independent distance to the blocked squares."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.fields import cell_minima, fine_distance_field, lookup_cell, lookup_clearance
from planner.types import Grid


def exact_clearance(grid: Grid, x: float, y: float) -> float:
    """Distance from (x, y) to the nearest blocked square or the map's edge, by brute
    force over every blocked square."""
    res = grid.resolution_m
    rows, cols = np.nonzero(grid.occupancy)
    dx = np.maximum(np.maximum(cols * res - x, x - (cols + 1) * res), 0.0)
    dy = np.maximum(np.maximum(rows * res - y, y - (rows + 1) * res), 0.0)
    to_edge = min(x, y, grid.width * res - x, grid.height * res - y)
    return float(min(np.min(np.hypot(dx, dy), initial=np.inf), to_edge))


def field_at(field: tuple[np.ndarray, float], x: float, y: float) -> float:
    return lookup_clearance(x, y, field[0], field[1], 0.0, 0.0)


@pytest.mark.parametrize("seed", range(4))
def test_the_field_never_overestimates_and_is_close_away_from_the_walls(seed: int) -> None:
    """Random blocks on a 1 m grid, a field of 0.1 m cells, 4000 random points: never
    above the exact clearance; where that is 0.3 m or more, short by half a cell at most
    (on a ridge between two walls, between two nodes) and by under 5 mm in the median (a
    field of cell centres less one cell's diagonal is short by 0.041 to 0.141 m)."""
    rng = np.random.default_rng(seed)
    occ = rng.random((12, 16)) < 0.2
    grid = Grid(occ, 1.0, name="blocks")
    field = fine_distance_field(grid, max_cell_m=0.1)
    pts = rng.uniform((0.0, 0.0), (16.0, 12.0), size=(4000, 2))
    exact = np.array([exact_clearance(grid, x, y) for x, y in pts])
    short = exact - np.array([field_at(field, x, y) for x, y in pts])
    assert short.min() >= -1e-9
    away = short[exact >= 0.3]
    assert away.max() <= 0.05 + 1e-9
    assert np.median(away) < 0.005


def test_a_one_metre_door_is_open_to_a_0_4_m_disc_over_most_of_its_slack() -> None:
    """A wall across a 1 m grid with a one-cell door, the shield's 4 cm field: along the
    door, every point within 4.5 cm of its middle line keeps 0.45 m (the radius and the
    shield's margin; the exact band is 5 cm either side); one 6 cm off it does not."""
    occ = np.zeros((9, 9), dtype=bool)
    occ[4, :] = True
    occ[4, 4] = False  # the door: x in [4, 5], y in [4, 5]
    grid = Grid(occ, 1.0, name="door")
    field = fine_distance_field(grid, max_cell_m=0.04)
    for y in np.linspace(4.0, 5.0, 41):
        for off in np.linspace(-0.045, 0.045, 19):
            assert field_at(field, 4.5 + off, float(y)) >= 0.45
        assert field_at(field, 4.56, float(y)) < 0.45
        assert field_at(field, 4.44, float(y)) < 0.45


def test_outside_the_map_the_field_reads_zero() -> None:
    grid = Grid(np.zeros((4, 4), dtype=bool), 0.5, name="open")
    field = fine_distance_field(grid)
    assert field_at(field, 1.0, 1.0) == pytest.approx(1.0, abs=1e-3)
    for x, y in ((-0.01, 1.0), (1.0, 2.01), (2.5, 0.5)):
        assert field_at(field, x, y) == 0.0


@pytest.mark.parametrize("seed", range(2))
def test_the_dwas_cell_field_is_a_lower_bound_within_one_cell_diagonal(seed: int) -> None:
    """The least of each cell's corners: never above the exact clearance, never short of
    it by more than the cell's diagonal, and exact at the cell's corner nearest the
    obstacle (so, off a wall's face, within one cell)."""
    rng = np.random.default_rng(10 + seed)
    grid = Grid(rng.random((12, 16)) < 0.2, 1.0, name="blocks")
    nodes, res = fine_distance_field(grid, max_cell_m=0.1)
    cells = cell_minima(nodes)
    assert cells.shape == (nodes.shape[0] - 1, nodes.shape[1] - 1)
    for x, y in rng.uniform((0.0, 0.0), (16.0, 12.0), size=(3000, 2)):
        exact, bound = exact_clearance(grid, x, y), lookup_cell(x, y, cells, res, 0.0, 0.0)
        assert bound <= exact + 1e-9
        assert exact - bound <= res * math.sqrt(2.0) + 1e-9
    assert lookup_cell(-0.01, 1.0, cells, res, 0.0, 0.0) == 0.0
