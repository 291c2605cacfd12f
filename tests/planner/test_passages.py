"""Narrow passages: detection just below and just above the pass width, grouping, and
the one-direction timetable."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.fields import fine_distance_field
from planner.grid import grid_from_polygons
from planner.passages import (
    PassageParams,
    PassageView,
    Schedule,
    approach_cap,
    clamp_offsets,
    group_passages,
    lane_speed,
    narrow_spans,
    schedule,
)

R = 0.4
PP = PassageParams()


def corridor_field(width_m: float) -> tuple[np.ndarray, float, float, float]:
    """Two 8 m rooms joined by a 10 m corridor of ``width_m`` along y = 5."""
    walls = [[[8, 0], [18, 0], [18, 5 - width_m / 2], [8, 5 - width_m / 2]],
             [[8, 5 + width_m / 2], [18, 5 + width_m / 2], [18, 10], [8, 10]]]
    grid = grid_from_polygons(walls, (26.0, 10.0), 0.05)
    field, cell = fine_distance_field(grid)
    return field, cell, 0.0, 0.0


ROUTE = np.array([[2.0, 5.0], [24.0, 5.0]])


def test_a_corridor_narrower_than_the_pass_width_is_one_span() -> None:
    width = PP.width_for(R) - 0.2
    spans = narrow_spans(ROUTE, R, PP.width_for(R), corridor_field(width))
    assert len(spans) == 1
    # the corridor runs x = 8 .. 18, the route starts at x = 2; the disc's radius is added
    assert spans[0].s_in_m == pytest.approx(6.0 - R, abs=0.25)
    assert spans[0].s_out_m == pytest.approx(16.0 + R, abs=0.25)
    assert spans[0].direction == pytest.approx((1.0, 0.0))


def test_a_corridor_wider_than_the_pass_width_is_no_span() -> None:
    width = PP.width_for(R) + 0.3  # the field is a lower bound: leave it room
    assert narrow_spans(ROUTE, R, PP.width_for(R), corridor_field(width)) == []


def test_the_same_corridor_flown_both_ways_is_one_passage() -> None:
    field = corridor_field(2.0)
    ab = narrow_spans(ROUTE, R, PP.width_for(R), field)
    ba = narrow_spans(ROUTE[::-1].copy(), R, PP.width_for(R), field)
    elsewhere = narrow_spans(np.array([[2.0, 1.0], [2.0, 9.0]]), R, PP.width_for(R), field)
    labels = group_passages([ab, ba, elsewhere])
    assert labels[0] == labels[1] == [0]
    assert elsewhere == [] or labels[2][0] != 0
    assert ba[0].direction == pytest.approx((-1.0, 0.0))


def views(field: tuple[np.ndarray, float, float, float],
          at: dict[int, tuple[bool, float]]) -> list[PassageView]:
    """Vehicle id -> (eastbound?, distance flown along its route)."""
    ab = narrow_spans(ROUTE, R, PP.width_for(R), field)[0]
    ba = narrow_spans(ROUTE[::-1].copy(), R, PP.width_for(R), field)[0]
    return [PassageView(vid, 0, ab if east else ba, s) for vid, (east, s) in at.items()]


def test_head_on_one_waits_until_the_other_is_out() -> None:
    field = corridor_field(2.0)
    vs = views(field, {1: (True, 4.0), 2: (False, 3.0)})
    entry, inside, facing = schedule(vs, Schedule(), 0.0, PP, R)
    first, second = sorted(entry, key=lambda v: entry[v][1])
    span_first, t_first = entry[first]
    span_second, t_second = entry[second]
    crossing = (span_first.s_out_m - span_first.s_in_m) / PP.approach_speed_m_s
    assert t_second >= t_first + crossing + PP.turn_s - 1e-9
    assert inside == set() and facing == set()


def test_a_vehicle_inside_holds_the_passage_against_the_other_way() -> None:
    field = corridor_field(2.0)
    vs = views(field, {1: (True, 9.0), 2: (False, 3.0)})  # 1 is inside
    entry, inside, facing = schedule(vs, Schedule(), 0.0, PP, R)
    assert inside == {1} and facing == {2}
    span1 = vs[0].span
    left_s = (span1.s_out_m - 9.0) / PP.approach_speed_m_s
    assert entry[2][1] >= left_s + PP.turn_s - 1e-9


def test_following_vehicles_keep_a_headway() -> None:
    field = corridor_field(2.0)
    vs = views(field, {1: (True, 4.0), 2: (True, 3.9), 3: (True, 3.8)})
    entry, _, _ = schedule(vs, Schedule(), 0.0, PP, R)
    times = sorted(t for _, t in entry.values())
    headway = (2 * R + PP.slot_spacing_m) / PP.approach_speed_m_s
    assert np.all(np.diff(times) >= headway - 1e-9)
    # and nobody is made to wait for the other way: all three go before any turn
    assert times[-1] - times[0] == pytest.approx(2 * headway)


def test_a_starved_direction_gets_the_passage_next() -> None:
    field = corridor_field(2.0)
    # a stream eastbound, one westbound vehicle far from its entry
    state = Schedule()
    at = {1: (True, 5.0), 2: (True, 4.0), 3: (True, 3.0), 9: (False, 0.5)}
    entry, _, _ = schedule(views(field, at), state, 0.0, PP, R)
    order = sorted(entry, key=lambda v: entry[v][1])
    assert order.index(9) > 0  # not starving yet: it waits for the stream
    entry, _, _ = schedule(views(field, at), state, PP.max_wait_s + 1.0, PP, R)
    order = sorted(entry, key=lambda v: entry[v][1])
    assert order.index(9) <= 1  # after max_wait_s it goes next


def test_approach_cap_arrives_on_time_and_never_early() -> None:
    b = 2.0
    # far out with time to spare: fly on
    assert approach_cap(10.0, 2.0, PP, b, 1.4) > PP.approach_speed_m_s
    # exactly on the moving point: the approach speed
    on = approach_cap(PP.approach_speed_m_s * 3.0 + 1.4, 3.0, PP, b, 1.4)
    assert on == pytest.approx(PP.approach_speed_m_s)
    # a metre past it, or at the entry before time: stopped
    assert approach_cap(PP.approach_speed_m_s * 3.0 + 0.4, 3.0, PP, b, 1.4) == 0.0
    assert approach_cap(0.0, 3.0, PP, b, 1.4) == 0.0
    # its time has come
    assert math.isinf(approach_cap(0.5, 0.0, PP, b, 1.4))


def test_a_manoeuvre_never_aims_at_a_wall() -> None:
    field = corridor_field(2.0)
    # inside the corridor, heading east, a 60 degree turn would aim into the south wall
    out = clamp_offsets(np.array([12.0, 3.0]), np.array([5.0, 5.0]), np.array([15.0, 6.0]),
                        np.array([5.0, 5.0]), np.array([-math.pi / 3, -math.pi / 3]),
                        np.array([R, R]), field)
    assert out[0] == 0.0 or abs(out[0]) < math.pi / 3 * 0.3
    # in the open room the same turn is kept
    assert out[1] == pytest.approx(-math.pi / 3)


L_ROUTE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])  # a right angle at x = 10


@pytest.mark.parametrize("s_m, expected", [
    (0.0, 2.0),  # the turn is beyond braking distance plus the lead: full speed
    (9.0, 1.0),  # the lead before the turn: the corner speed
    (9.5, 1.0),  # inside the lead: the corner speed still
    (10.5, 2.0),  # past the turn: free again
])
def test_a_lane_is_flown_fast_on_the_straight_and_at_the_corner_speed_into_a_turn(
        s_m: float, expected: float) -> None:
    assert lane_speed(L_ROUTE, s_m, 2.0, 1.0, 1.0) == pytest.approx(expected)


def test_the_lane_speed_brakes_for_a_turn_just_inside_its_braking_distance() -> None:
    # 2 m/s brakes to 1 m/s over 1.5 m at 1 m/s^2: just inside that (plus the 1 m lead)
    # before the turn it is slower than free, just outside it is free
    inside = lane_speed(L_ROUTE, 10.0 - 1.0 - 1.45, 2.0, 1.0, 1.0)
    assert inside == pytest.approx(math.sqrt(1.0 + 2.0 * 1.45)) and inside < 2.0
    assert lane_speed(L_ROUTE, 10.0 - 1.0 - 1.55, 2.0, 1.0, 1.0) == 2.0


def test_a_gentle_bend_does_not_slow_a_lane_and_a_slow_cap_is_kept() -> None:
    bend = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, math.tan(math.radians(10)) * 10]])
    assert lane_speed(bend, 9.0, 2.0, 1.0, 1.0) == 2.0
    assert lane_speed(L_ROUTE, 0.0, 0.7, 1.0, 1.0) == 0.7
