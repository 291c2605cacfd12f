"""Two-way passages: a corridor wide enough for two has a lane each way, just above the
two-way width; below it, or where the route cannot move over, it stays a single track."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.traffic import PassageTraffic
from planner.dwa import DwaParams
from planner.fields import fine_distance_field, lookup_clearance
from planner.grid import grid_from_polygons
from planner.passages import PassageParams, narrow_spans
from planner.two_way import keep_centre, keep_right
from planner.types import Path
from tests.planner.test_passages import corridor_field

R = 0.4
PP = PassageParams()


def _lanes(width_m: float, route: np.ndarray) -> tuple[np.ndarray, list, tuple]:
    field = corridor_field(width_m)
    spans = narrow_spans(route, R, PP.width_for(R), field)
    wp, done = keep_right(route, R, spans, PP.width_for(R), field)
    return wp, done, field


def _at_x(wp: np.ndarray, x: float) -> float:
    """The route's y where it crosses ``x`` (it runs along x)."""
    order = np.argsort(wp[:, 0])
    return float(np.interp(x, wp[order, 0], wp[order, 1]))


def test_each_way_keeps_to_its_right_half_with_the_spare_width_split_in_four() -> None:
    """A 2.4 m corridor (y = 3.8 .. 6.2) flown east and west: eastbound keeps to the
    south half, westbound to the north, each disc g = (w - 4 r) / 4 from its wall, so
    the two pass 2 g apart. The routes' ends stay, and they move back out after."""
    width = 2.4
    east = np.array([[2.0, 5.0], [24.0, 5.0]])
    wp_e, done_e, field = _lanes(width, east)
    wp_w, done_w, _ = _lanes(width, east[::-1].copy())
    assert len(done_e) == len(done_w) == 1
    g = (width - 4 * R) / 4
    for x in (9.0, 13.0, 17.0):
        y_e, y_w = _at_x(wp_e, x), _at_x(wp_w, x)
        # the field's traced widths are short by a fraction of its cell
        assert y_e - (5.0 - width / 2) == pytest.approx(R + g, abs=0.04)
        assert (5.0 + width / 2) - y_w == pytest.approx(R + g, abs=0.04)
        assert y_w - y_e - 2 * R == pytest.approx(2 * g, abs=0.08)
    assert wp_e[0].tolist() == [2.0, 5.0] and wp_e[-1].tolist() == [24.0, 5.0]
    assert _at_x(wp_e, 3.0) == pytest.approx(5.0) and _at_x(wp_e, 23.0) == pytest.approx(5.0)
    dfield, res, ox, oy = field
    for a, b in zip(wp_e[:-1], wp_e[1:], strict=True):
        for t in np.linspace(0.0, 1.0, 200):
            p = a + t * (b - a)
            assert lookup_clearance(p[0], p[1], dfield, res, ox, oy) >= R + 0.05


def test_a_route_across_the_corridor_gets_a_lane_along_its_walls() -> None:
    """A route entering at the corridor's north side and leaving at its south side
    still flies the south lane, parallel to the walls, inside the corridor."""
    width = 2.4
    route = np.array([[2.0, 5.6], [8.0, 5.6], [18.0, 4.4], [24.0, 4.4]])
    wp, done, _ = _lanes(width, route)
    assert len(done) == 1
    lane = [_at_x(wp, x) for x in np.linspace(9.0, 17.0, 9)]
    assert max(lane) - min(lane) < 0.05
    assert lane[0] - (5.0 - width / 2) == pytest.approx(R + (width - 4 * R) / 4, abs=0.04)


@pytest.mark.parametrize("slack_m, two_way", [(PP.two_way_slack_m + 0.1, True),
                                              (PP.two_way_slack_m - 0.1, False)])
def test_a_corridor_just_above_the_two_way_width_has_lanes_just_below_one_track(
        slack_m: float, two_way: bool) -> None:
    """Through the control loop's traffic: a corridor 0.1 m wider than 4 r plus the
    two-way slack gets the moved route and no timetable; 0.1 m narrower, the route
    stays and the corridor is a single track."""
    field = corridor_field(4 * R + slack_m)
    traffic = PassageTraffic(PP, DwaParams(), field)
    route = Path(np.array([[2.0, 5.0], [24.0, 5.0]]), 0, 0.0)
    flown = traffic.scan(1, route, R)
    assert (len(traffic.two_way[1]), len(traffic.spans[1])) == ((1, 0) if two_way else (0, 1))
    assert (flown is not route) is two_way
    if two_way:
        assert _at_x(flown.waypoints_m, 13.0) < 5.0 - 0.05
        assert flown.length_m < route.length_m + 0.2


def test_no_lane_where_the_route_cannot_move_over_and_back() -> None:
    """A route that starts inside the corridor has no room to move over before it: it
    keeps its way, and the corridor stays a single track for it."""
    field = corridor_field(2.4)
    traffic = PassageTraffic(PP, DwaParams(), field)
    route = Path(np.array([[8.3, 5.0], [24.0, 5.0]]), 0, 0.0)
    assert traffic.scan(1, route, R) is route
    assert traffic.two_way[1] == [] and len(traffic.spans[1]) == 1


def test_two_way_lanes_are_off_at_or_above_the_pass_slack() -> None:
    pp = PassageParams(two_way_slack_m=PP.pass_slack_m)
    traffic = PassageTraffic(pp, DwaParams(), corridor_field(2.6))
    route = Path(np.array([[2.0, 5.0], [24.0, 5.0]]), 0, 0.0)
    assert traffic.scan(1, route, R) is route
    assert traffic.two_way[1] == [] and len(traffic.spans[1]) == 1
    assert math.isclose(pp.two_way_for(R), pp.width_for(R))


@pytest.mark.parametrize("length_m, two_way", [(PP.two_way_length_m + 1.0, True),
                                               (PP.two_way_length_m - 1.0, False)])
def test_a_gap_shorter_than_the_two_way_length_stays_one_direction_at_a_time(
        length_m: float, two_way: bool) -> None:
    """A 2.4 m wide passage through a wall: one a metre longer than ``two_way_length_m``
    has lanes, one a metre shorter (a gap a crowd queues through) stays a single track."""
    from planner.fields import fine_distance_field
    from planner.grid import grid_from_polygons

    x0, x1 = 10.0, 10.0 + length_m
    walls = [[[x0, 0], [x1, 0], [x1, 3.8], [x0, 3.8]], [[x0, 6.2], [x1, 6.2], [x1, 10], [x0, 10]]]
    field, cell = fine_distance_field(grid_from_polygons(walls, (x1 + 10.0, 10.0), 0.05))
    traffic = PassageTraffic(PP, DwaParams(), (field, cell, 0.0, 0.0))
    route = Path(np.array([[2.0, 5.0], [x1 + 8.0, 5.0]]), 0, 0.0)
    flown = traffic.scan(1, route, R)
    assert (len(traffic.two_way[1]), len(traffic.spans[1])) == ((1, 0) if two_way else (0, 1))
    assert (flown is not route) is two_way


def test_a_vehicle_inside_a_two_way_passage_owns_its_lane_and_waits_for_nobody() -> None:
    """Inside the corridor (and only there) the vehicle is one of the tick's movers (it
    flies its lane straight along its route: steered by the DWA, corridor-38's vehicles
    edged off their lanes into the shield's margin and crept at a quarter speed), with
    no speed cap and no manoeuvre."""
    traffic = PassageTraffic(PP, DwaParams(), corridor_field(2.4))
    route = traffic.scan(1, Path(np.array([[2.0, 5.0], [24.0, 5.0]]), 0, 0.0), R)
    traffic.regroup()
    span = traffic.two_way[1][0]
    for s_m, inside in ((span.s_in_m - 1.0, False), (0.5 * (span.s_in_m + span.s_out_m), True),
                        (span.s_out_m + 1.0, False)):
        cap, waiting, within = traffic.caps([1], [route.length_m],
                                            np.array([route.length_m - s_m]), np.array([1.5]),
                                            [False], R, 10.0)
        assert bool(within[0]) is inside and (1 in traffic.movers) is inside
        assert cap[0] == math.inf and not waiting[0]


def gap_field(gap_m: float = 1.9) -> tuple[np.ndarray, float, float, float]:
    """A 1 m wall at x = 12 .. 13 across a 26 x 10 m map, with a gap of ``gap_m``
    centred on y = 5 (the bottleneck family's wall)."""
    walls = [[[12, 0], [13, 0], [13, 5 - gap_m / 2], [12, 5 - gap_m / 2]],
             [[12, 5 + gap_m / 2], [13, 5 + gap_m / 2], [13, 10], [12, 10]]]
    grid = grid_from_polygons(walls, (26.0, 10.0), 0.05)
    field, cell = fine_distance_field(grid)
    return field, cell, 0.0, 0.0


def _least(route: np.ndarray, field: tuple, x0: float = -math.inf,
           x1: float = math.inf) -> float:
    """The least clearance along the route (where x0 <= x <= x1)."""
    dfield, res, ox, oy = field
    pts = [a + t * (b - a) for a, b in zip(route[:-1], route[1:], strict=True)
           for t in np.linspace(0.0, 1.0, 400)]
    return min(lookup_clearance(p[0], p[1], dfield, res, ox, oy) for p in pts
               if x0 <= p[0] <= x1)


def test_a_single_track_gap_is_flown_down_its_middle_and_no_closer_to_a_wall() -> None:
    """A route as the configuration space plans it: up from the south-west to a corner
    just past the gap's southern jamb, then on through the gap at a slant, its disc
    close to that jamb. Moved onto the middle, it crosses the gap within a field cell
    or two of its centre line, nowhere closer to the walls than before, and its ends
    stay."""
    field = gap_field()
    route = np.array([[4.0, 1.0], [11.6, 4.4], [24.0, 7.5]])
    spans = narrow_spans(route, R, PP.width_for(R), field)
    assert len(spans) == 1
    wp, done = keep_centre(route, R, spans, PP.width_for(R), field)
    assert done == spans
    assert _at_x(route, 12.5) == pytest.approx(4.62, abs=0.02)  # 0.38 m off the middle
    assert _at_x(wp, 12.5) == pytest.approx(5.0, abs=0.1)
    assert _least(wp, field) >= _least(route, field) - 1e-6
    # by the jamb: from a disc 0.04 m clear of it to one 0.3 m clear of both jambs
    assert _least(route, field, 11.0, 14.0) == pytest.approx(R + 0.04, abs=0.02)
    assert _least(wp, field, 11.0, 14.0) > R + 0.3
    assert wp[0].tolist() == route[0].tolist() and wp[-1].tolist() == route[-1].tolist()


def test_a_route_down_the_middle_of_a_gap_is_left_as_it_is() -> None:
    field = gap_field()
    route = np.array([[4.0, 5.0], [24.0, 5.0]])
    spans = narrow_spans(route, R, PP.width_for(R), field)
    assert len(spans) == 1
    wp, done = keep_centre(route, R, spans, PP.width_for(R), field)
    assert done == [] and wp.tolist() == route.tolist()


@pytest.mark.parametrize("centre", [True, False])
def test_the_traffic_flies_a_single_track_down_its_middle_unless_told_not_to(
        centre: bool) -> None:
    field = gap_field()
    traffic = PassageTraffic(PassageParams(centre_single_track=centre), DwaParams(), field)
    route = Path(np.array([[4.0, 1.0], [11.6, 4.4], [24.0, 7.5]]), 0, 0.0)
    flown = traffic.scan(1, route, R)
    assert len(traffic.spans[1]) == 1 and traffic.two_way[1] == []  # still a single track
    if centre:
        assert _at_x(np.asarray(flown.waypoints_m), 12.5) == pytest.approx(5.0, abs=0.1)
    else:
        assert flown is route
