"""Route repair (gcs.recovery.route_around): a replanned route keeps the clearance."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.recovery import route_around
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
