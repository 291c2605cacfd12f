"""An arrived vehicle keeps off the rest of the route of one about to land: just inside
and just outside both radii plus half the DWA's margin, and the hold just outside."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.controller_types import ControllerParams, VehicleStatus
from gcs.recovery import Landing, landing_reach_m, landing_way, make_way
from planner.types import Path

R = 0.4
PARAMS = ControllerParams()
NEED = 2 * R + 0.5 * PARAMS.dwa.safety_margin_m  # 0.95 m at the defaults


def _make_way(off_m: float, made_way: bool, goal_off_m: float = 0.0
              ) -> tuple[tuple[float, float], VehicleStatus]:
    """Vehicle 0 arrived, ``off_m`` north of the way of vehicle 1, which lands at x = 8
    flying east along y = 5 (vehicle 0's goal ``goal_off_m`` further north)."""
    route = Path(np.array([[2.0, 5.0], [8.0, 5.0]]), 0, 0.0)
    status1 = VehicleStatus(route=route, planned_length_m=6.0, remaining_m=5.0)
    way = landing_way(route.waypoints_m, status1)
    status0 = VehicleStatus(route=Path(np.array([[5.0, 9.0], [5.0, 5.0 + off_m]]), 0, 0.0),
                            planned_length_m=4.0, arrived=True, made_way=made_way)
    x, y = np.array([5.0, 3.0]), np.array([5.0 + off_m, 5.0])
    goals = [(5.0, 5.0 + off_m + goal_off_m), (8.0, 5.0)]
    v = make_way(0, goals, [], [1], x, y, np.full(2, R), np.zeros((0, 2, 2)), np.zeros(0),
                 status0, PARAMS, 0.6, None, [way])
    return v, status0


def test_the_way_of_one_landing_is_the_rest_of_its_route() -> None:
    route = Path(np.array([[2.0, 5.0], [8.0, 5.0], [8.0, 9.0]]), 0, 0.0)
    way = landing_way(route.waypoints_m, VehicleStatus(route, 10.0, remaining_m=6.0))
    np.testing.assert_allclose(way.line, [[6.0, 5.0], [8.0, 5.0], [8.0, 9.0]])
    assert way.box == (6.0, 5.0, 8.0, 9.0)


@pytest.mark.parametrize(("off_m", "moves"), [(NEED - 0.02, True), (NEED + 0.02, False)])
def test_an_arrived_vehicle_steps_off_the_way_of_one_landing(off_m: float,
                                                             moves: bool) -> None:
    (vx, vy), status = _make_way(off_m, made_way=False)
    if moves:
        assert vy > 0.1 and abs(vx) < 1e-9  # north, straight off the way
        assert status.made_way
    else:
        assert (vx, vy) == (0.0, 0.0) and not status.made_way


@pytest.mark.parametrize(("off_m", "returns"), [(NEED + 0.25, False), (NEED + 0.35, True)])
def test_having_stepped_off_it_holds_at_the_edge_then_goes_back(off_m: float,
                                                                returns: bool) -> None:
    """Its goal 0.5 m back towards the way: within 0.3 m of the way's edge it stays
    where it is, further out it returns to its goal."""
    (vx, vy), _ = _make_way(off_m, made_way=True, goal_off_m=-0.5)
    if returns:
        assert vy < -0.1 and math.hypot(vx, vy) <= 0.6 + 1e-9
    else:
        assert (vx, vy) == (0.0, 0.0)


@pytest.mark.parametrize(("point", "beyond"), [
    ((7.0, 5.0 - 1.24), False),   # just inside the reach below the line
    ((7.0, 5.0 - 1.26), True),    # just outside it
    ((8.0 + 1.26, 7.0), True),    # beside the line's end, outside
    ((8.0 + 1.24, 7.0), False),
    # off a corner of the box: over the reach as the crow flies, but within it along
    # both axes, so not skipped (the box only ever keeps a way it need not)
    ((6.0 - 1.0, 5.0 - 1.0), False),
])
def test_a_landing_way_is_skipped_only_beyond_reach(point: tuple[float, float],
                                                    beyond: bool) -> None:
    route = Path(np.array([[2.0, 5.0], [8.0, 5.0], [8.0, 9.0]]), 0, 0.0)
    way = landing_way(route.waypoints_m, VehicleStatus(route, 10.0, remaining_m=6.0))
    assert way.beyond(*point, 1.25) is beyond


@pytest.mark.parametrize(("point", "near"), [
    ((5.0, 5.0 + 2 * R + 0.6 - 0.01), True),   # just within reach of the way
    ((5.0, 5.0 + 2 * R + 0.6 + 0.01), False),  # just beyond it
    ((11.0 + 2 * R + 0.6 - 0.01, 5.0), True),  # near the goal, off the way's own box
    ((11.0 + 2 * R + 0.6 + 0.01, 5.0), False),
])
def test_landing_keeps_only_the_landing_vehicles_a_vehicle_comes_near(
        point: tuple[float, float], near: bool) -> None:
    """Vehicle 1 lands flying east along y = 5 to x = 8 (its goal put 3 m further east
    than the way's end); vehicle 0 is kept for it within both radii and ``clear_m`` (0.6 m) of the
    box about its way and goal, and left out beyond."""
    route = Path(np.array([[2.0, 5.0], [8.0, 5.0]]), 0, 0.0)
    way = landing_way(route.waypoints_m, VehicleStatus(route, 6.0, remaining_m=5.0))
    landing = Landing([1], [way], [(0.0, 0.0), (11.0, 5.0)], np.array([point[0], 3.0]),
                      np.array([point[1], 5.0]), np.full(2, R), 0.6)
    assert landing.near(0) == (([1], [way]) if near else ([], []))
    assert landing.near(1) == ([1], [way])  # itself (make_way skips it)
    assert Landing([], [], [], np.zeros(1), np.zeros(1), np.full(1, R), 0.6).near(0) == ([], [])


def test_without_ways_the_landing_goals_still_push() -> None:
    """The tick a first vehicle arrives nobody has a way yet (they are taken only once one
    has arrived): an arrived vehicle beside the goal of one landing is still pushed away
    from that goal, as make_way does with every landing vehicle it is given."""
    x, y = np.array([5.0, 2.0]), np.array([5.0, 5.0])
    goals = [(5.0, 5.0), (5.6, 5.0)]  # vehicle 1 lands 0.6 m east of vehicle 0
    landing = Landing([1], [], goals, x, y, np.full(2, R), landing_reach_m(PARAMS))
    near, ways = landing.near(0)
    assert (near, ways) == ([1], [])
    status = VehicleStatus(route=Path(np.array([[1.0, 5.0], [5.0, 5.0]]), 0, 0.0),
                           planned_length_m=4.0, arrived=True)
    vx, vy = make_way(0, goals, [], near, x, y, np.full(2, R), np.zeros((0, 2, 2)),
                      np.zeros(0), status, PARAMS, 0.6, None, ways)
    assert vx < -0.1 and abs(vy) < 1e-9 and status.made_way  # west, away from that goal


def test_landing_needs_one_way_per_landing_vehicle_or_none() -> None:
    route = Path(np.array([[2.0, 5.0], [8.0, 5.0]]), 0, 0.0)
    way = landing_way(route.waypoints_m, VehicleStatus(route, 6.0, remaining_m=5.0))
    with pytest.raises(ValueError, match="one way per landing vehicle"):
        Landing([1, 2], [way], [(0.0, 0.0)] * 3, np.zeros(3), np.zeros(3), np.full(3, R), 0.6)
