"""Route repair (gcs.recovery.route_around): a replanned route keeps the clearance."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.recovery import mark_discs, route_around, way_out
from gcs.sim import make_global_planner
from planner.types import Grid

R, MARGIN = 0.4, 0.1


def corridor_map() -> Grid:
    """Two rooms joined by a corridor one 1 m cell wide (row y in [5, 6], x in [6, 14])."""
    occ = np.zeros((11, 20), dtype=bool)
    occ[4, 6:14] = True
    occ[6, 6:14] = True
    occ[:4, 6:14] = True
    occ[7:, 6:14] = True
    return Grid(occ, 1.0, name="corridor")


@pytest.mark.parametrize("off_m", [0.0, 0.03, 0.08])
def test_a_replanned_route_from_off_the_corridors_centre_line_keeps_the_clearance(
        off_m: float) -> None:
    """A vehicle off the centre line of a corridor with no room to spare (the
    configuration space leaves only the line) replans to a goal off the line in the far
    room: the exact ends replace the end cells' centres only where the moved segment
    keeps radius + margin, so apart from the way back onto the line (shorter than a
    cell), every segment keeps it (a straight segment from here to the goal cut the
    wall: the shield then held the vehicle in the corridor for good)."""
    plan_grid = corridor_map().inflated(R + MARGIN)
    here, goal = (12.7, 5.5 + off_m), (2.0, 8.0)
    route = route_around(make_global_planner("jps-los"), plan_grid, here, goal, [], 1.0)
    assert route is not None
    wp = np.asarray(route.waypoints_m)[:, :2]
    assert tuple(wp[0]) == here and tuple(wp[-1]) == goal
    segments = list(zip(wp[:-1], wp[1:], strict=True))
    first_clear = plan_grid.segment_clear_m(*segments[0])
    if not first_clear:  # here is inside the margin: the first segment goes back onto the line
        assert np.hypot(*(segments[0][1] - segments[0][0])) < 1.0
        segments = segments[1:]
    assert off_m > 0.0 or first_clear
    assert segments and all(plan_grid.segment_clear_m(a, b) for a, b in segments)


def door_map() -> Grid:
    """A wall along y in [5, 6] with a door at x in [9, 10], and a wall x in [8, 9] from
    it down to y = 1 (the room west of it opens at the bottom): the corner of rooms in
    a map of 1 m cells (gridmap-11 of swarm stress)."""
    occ = np.zeros((12, 14), dtype=bool)
    occ[5, :] = True
    occ[5, 9] = False
    occ[1:5, 8] = True
    return Grid(occ, 1.0, name="door")


def test_a_vehicle_boxed_in_by_blockers_gets_out_the_way_it_can_fly_not_through_a_wall(
        ) -> None:
    """A vehicle below the door, east of the wall, with one neighbour beside it and one
    above the door (both marked, grown by radius, margin and a cell): the nearest cell
    free of them as the crow flies is two cells west, behind the wall. The route starts
    with the way out it can fly (steps between free cells), and apart from that first
    step back onto the cell centre, every segment keeps the clearance (a straight
    segment to the cell behind the wall held the vehicle at the wall for good)."""
    plan_grid = door_map().inflated(R + MARGIN)
    here, goal = (9.5, 4.58), (3.5, 2.5)
    blockers = [(10.12, 3.54, R), (10.0, 6.6, R)]
    route = route_around(make_global_planner("jps-los"), plan_grid, here, goal, blockers,
                         R + MARGIN + 1.0)
    assert route is not None
    wp = np.asarray(route.waypoints_m)[:, :2]
    assert tuple(wp[0]) == here and tuple(wp[-1]) == goal
    # the first step, to a neighbouring cell's centre, keeps the radius; the rest the margin
    assert np.hypot(*(wp[1] - wp[0])) < 1.5
    assert door_map().inflated(R).segment_clear_m(tuple(wp[0]), tuple(wp[1]))
    assert all(plan_grid.segment_clear_m(a, b) for a, b in zip(wp[1:-1], wp[2:], strict=True))


def test_the_way_out_steps_between_free_cells_to_the_nearest_reachable_free_one() -> None:
    plain = door_map().inflated(R + MARGIN)
    marked = mark_discs(plain, [(10.12, 3.54, R), (10.0, 6.6, R)], R + MARGIN + 1.0)
    here = (9, 4)
    assert not marked.is_free(here) and marked.is_free((7, 4))  # behind the wall
    way = way_out(marked, plain, here)
    assert way[0] == here and marked.is_free(way[-1])
    assert all(plain.is_free(c) for c in way[1:])
    steps = list(zip(way[:-1], way[1:], strict=True))
    assert all(max(abs(b[0] - a[0]), abs(b[1] - a[1])) == 1 for a, b in steps)
    assert all(c[0] > 8 for c in way)  # never past the wall
    # free already: no way out needed; nothing reachable: stays
    assert way_out(plain, plain, (3, 3)) == [(3, 3)]
    assert way_out(marked, plain, here, max_steps=1) == [here]
