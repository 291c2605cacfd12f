"""planner.cspace: the disc's configuration space from exact clearances, and segment checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point

from planner.cspace import centre_clearance_cells, cspace_occupancy, segment_clear
from planner.errors import NoPathFound
from planner.global_planners import PLANNERS
from planner.los import LosShortener
from planner.types import Grid

RESOLUTIONS_M = (0.25, 0.5, 1.0, 2.0)


def blocked_union(occ: np.ndarray) -> shapely.Geometry:
    ys, xs = np.nonzero(occ)
    return shapely.union_all(shapely.box(xs, ys, xs + 1.0, ys + 1.0))


def route_clearance_m(grid: Grid, waypoints_m: np.ndarray) -> float:
    """Least distance (m) from the route's polyline to the map's blocked squares and to
    the map's edge (brute force with shapely, independent of planner.cspace)."""
    obst = grid.clearance_obstacles if grid.clearance_obstacles is not None else grid.occupancy
    cells = grid.world_to_cells(waypoints_m[:, :2])
    geom = LineString(cells) if len(cells) > 1 else Point(cells[0])
    edge = shapely.box(0.0, 0.0, grid.width, grid.height).exterior
    return min(float(geom.distance(blocked_union(obst))),
               float(geom.distance(edge))) * grid.resolution_m


@pytest.mark.parametrize("r_cells", [0.3, 0.5, 0.71, 1.2, 2.5])
def test_cspace_blocks_exactly_the_centres_closer_than_r(r_cells):
    occ = np.random.default_rng(7).random((40, 50)) < 0.12
    cs = cspace_occupancy(occ, r_cells)
    clearance = centre_clearance_cells(occ)
    assert np.array_equal(cs, clearance < r_cells)
    # the clearance itself, against shapely, on a sample of cells
    union = blocked_union(occ)
    for y, x in np.argwhere(~occ)[::37]:
        assert clearance[y, x] == pytest.approx(Point(x + 0.5, y + 0.5).distance(union), abs=1e-12)


@pytest.mark.parametrize("r_cells", [0.3, 0.71, 2.5])
def test_cspace_with_the_edge_blocks_the_centres_closer_than_r_to_it(r_cells):
    """The map is the geofence: a centre closer than r to the edge is blocked, one
    exactly r from it (or farther) is free, and the obstacles count as without it."""
    occ = np.random.default_rng(5).random((30, 40)) < 0.1
    cs = cspace_occupancy(occ, r_cells, edge=True)
    ys, xs = np.mgrid[0:30, 0:40] + 0.5
    to_edge = np.minimum.reduce([xs, ys, 40 - xs, 30 - ys])
    assert np.array_equal(cs, cspace_occupancy(occ, r_cells) | (to_edge < r_cells))
    # the ring of cells at the edge: open in the plain C-space, blocked with the edge
    assert not cspace_occupancy(np.zeros((9, 9), bool), 0.5).any()
    ring = cspace_occupancy(np.zeros((9, 9), bool), 0.51, edge=True)
    assert ring[0].all() and ring[:, -1].all() and not ring[1:-1, 1:-1].any()


def test_segment_check_with_the_edge_keeps_r_from_it():
    occ = np.zeros((10, 20), dtype=bool)
    assert segment_clear(occ, 1.0, 1.0, 1.0, 19.0, 9.0, True)
    assert not segment_clear(occ, 1.0, 0.99, 1.0, 19.0, 9.0, True)
    assert not segment_clear(occ, 1.0, 1.0, 1.0, 19.01, 9.0, True)
    assert not segment_clear(occ, 1.0, 5.0, 9.02, 6.0, 5.0, True)
    assert segment_clear(occ, 1.0, 0.2, 0.2, 0.3, 0.3)  # without the edge: no obstacle


def test_segment_check_agrees_with_the_true_distance():
    rng = np.random.default_rng(11)
    occ = rng.random((30, 30)) < 0.08
    union = blocked_union(occ)
    decided = 0
    for _ in range(400):
        x0, y0, x1, y1 = rng.uniform(0, 30, 4)
        r = float(rng.uniform(0.05, 2.0))
        d = LineString([(x0, y0), (x1, y1)]).distance(union)
        if abs(d - r) < 1e-7:
            continue  # on the limit: either verdict is right
        assert segment_clear(occ, r, x0, y0, x1, y1) == (d >= r)
        decided += 1
    assert decided > 350


def test_segment_check_just_inside_and_just_outside_the_radius():
    occ = np.zeros((10, 10), dtype=bool)
    occ[5, 5] = True  # the square [5, 6] x [5, 6]
    # a horizontal segment 0.8 cells below the square's lower edge
    assert segment_clear(occ, 0.8, 0.5, 4.2, 9.5, 4.2)
    assert not segment_clear(occ, 0.8 + 1e-6, 0.5, 4.2, 9.5, 4.2)
    # past the corner (6, 5) diagonally: distance sqrt(0.5) from the segment's nearest point
    assert segment_clear(occ, math.sqrt(0.5) - 1e-6, 5.0, 3.0, 8.0, 6.0)
    assert not segment_clear(occ, math.sqrt(0.5) + 1e-6, 5.0, 3.0, 8.0, 6.0)


def wall_with_gap(gap_cells: int, resolution_m: float) -> Grid:
    """A 21 x 15-cell map with a wall across column 10 and one opening of ``gap_cells``
    cells (odd, so a row of cell centres runs down its middle)."""
    occ = np.zeros((15, 21), dtype=bool)
    occ[:, 10] = True
    top = (15 - gap_cells) // 2
    occ[top:top + gap_cells, 10] = False
    return Grid(occ, resolution_m, (0.0, 0.0), f"gap{gap_cells}")


@pytest.mark.parametrize("resolution_m", RESOLUTIONS_M)
@pytest.mark.parametrize("algo", ["astar", "jps", "jps-los"])
def test_a_passage_just_wider_than_the_vehicle_is_open(resolution_m, algo):
    grid = wall_with_gap(3, resolution_m)
    width_m = 3 * resolution_m
    radius_m = width_m / 2 - 0.01 * resolution_m
    plan_grid = grid.inflated(radius_m)
    path = PLANNERS.create(algo).plan(plan_grid, (2, 2), (18, 12))
    assert route_clearance_m(plan_grid, path.waypoints_m) >= radius_m - 1e-9
    # the square-gap inflation this replaces closed it: every cell of the opening
    # touches the wall's squares beside it
    assert plan_grid.is_free((10, 7))


@pytest.mark.parametrize("resolution_m", RESOLUTIONS_M)
def test_a_passage_just_narrower_than_the_vehicle_is_closed(resolution_m):
    grid = wall_with_gap(3, resolution_m)
    radius_m = 3 * resolution_m / 2 + 0.01 * resolution_m
    with pytest.raises(NoPathFound):
        PLANNERS.create("jps").plan(grid.inflated(radius_m), (2, 2), (18, 12))


def test_coarse_random_map_stays_open_for_a_small_vehicle():
    """The issue's case: 2 m cells, 0.7 m clearance, 10 % random obstacles."""
    occ = np.random.default_rng(13).random((64, 64)) < 0.10
    grid = Grid(occ, 2.0)
    plan_grid = grid.inflated(0.7)
    # every free centre is at least one half cell (1 m) from every blocked square
    assert np.array_equal(plan_grid.occupancy, occ)
    free = np.argwhere(~occ)
    start, goal = tuple(free[0][::-1]), tuple(free[-1][::-1])
    for algo in ("jps", "jps-los"):
        path = PLANNERS.create(algo).plan(plan_grid, start, goal)
        assert route_clearance_m(plan_grid, path.waypoints_m) >= 0.7 - 1e-9


@pytest.mark.parametrize("radius_m", [0.3, 0.6, 1.1])
def test_jps_los_routes_keep_the_clearance_and_are_never_longer(radius_m):
    rng = np.random.default_rng(int(radius_m * 10))
    occ = rng.random((48, 48)) < 0.05
    grid = Grid(occ, 0.5).inflated(radius_m)
    free = np.argwhere(~grid.occupancy)
    jps, los = PLANNERS.create("jps"), PLANNERS.create("jps-los")
    planned = 0
    for _ in range(24):
        (ay, ax), (by, bx) = free[rng.integers(len(free), size=2)]
        try:
            base = jps.plan(grid, (int(ax), int(ay)), (int(bx), int(by)))
        except NoPathFound:
            continue
        short = los.plan(grid, (int(ax), int(ay)), (int(bx), int(by)))
        assert route_clearance_m(grid, short.waypoints_m) >= radius_m - 1e-9
        assert short.length_m <= base.length_m + 1e-9
        planned += 1
    assert planned >= 5


def test_segment_clear_m_on_a_configuration_space():
    occ = np.zeros((10, 10), dtype=bool)
    occ[5, 5] = True
    grid = Grid(occ, 0.5).inflated(0.4)  # 0.8 cells
    assert grid.segment_clear_m((0.4, 2.1), (4.6, 2.1))      # 0.4 m below the square
    assert not grid.segment_clear_m((0.4, 2.15), (4.6, 2.15))  # 0.35 m
    assert Grid(occ, 0.5).segment_clear_m((0.25, 2.15), (4.75, 2.15))  # no clearance asked
    # the map's edge is the geofence: 0.4 m from it is clear, 0.35 m is not
    assert not grid.segment_clear_m((0.35, 2.1), (4.6, 2.1))
    assert not grid.segment_clear_m((0.4, 2.1), (4.65, 2.1))


def test_blockers_marked_on_a_configuration_space_keep_its_clearance():
    from gcs.recovery import mark_discs

    grid = wall_with_gap(3, 0.5).inflated(0.3)
    marked = mark_discs(grid, [(2.0, 1.0, 0.3)], 0.1)
    assert marked.clearance_radius_m == 0.3
    assert marked.clearance_obstacles is grid.clearance_obstacles
    # the disc's cells stop a segment, the wall's clearance still counts
    assert not marked.segment_clear_m((0.25, 1.0), (4.0, 1.0))
    assert marked.segment_clear_m((0.3, 6.0), (4.0, 6.0))
    assert not marked.segment_clear_m((0.25, 6.0), (4.0, 6.0))  # 0.25 m from the edge
    assert not marked.segment_clear_m((4.25, 2.25), (4.95, 2.25))  # 0.05 m from the wall
    assert marked.segment_clear_m((4.25, 2.25), (4.7, 2.25))  # 0.3 m from it


def test_jps_los_on_a_configuration_space_pulls_the_route_taut():
    occ = np.zeros((60, 60), dtype=bool)
    occ[36:52, 20:26] = True  # two buildings
    occ[10:20, 35:40] = True
    grid = Grid(occ, 0.5).inflated(0.7)
    los = PLANNERS.create("jps-los")
    greedy = PLANNERS.create("jps-los", shortener=LosShortener(taut=False))
    # the straight segment keeps 2.1 m from the buildings: one segment, start to goal
    assert len(los.plan(grid, (2, 2), (57, 57)).waypoints_m) == 2
    # round a building: the corner search (on the square-gap copy) beats the greedy pass
    # here, and whichever wins is clear and never longer than the other
    for (start, goal), shorter in ((((12, 37), (57, 31)), True), (((22, 57), (22, 2)), False)):
        taut = los.plan(grid, start, goal)
        base = greedy.plan(grid, start, goal)
        assert route_clearance_m(grid, taut.waypoints_m) >= 0.7 - 1e-9
        if shorter:
            assert taut.length_m < base.length_m - 0.05
        else:
            assert taut.length_m == pytest.approx(base.length_m, abs=1e-9)
