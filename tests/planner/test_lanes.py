"""Lanes through passages, and the recovery moves that keep off them: geometry at the
edge of the clearance, and the escapes that must not step into a neighbour."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.lanes import distance_to_polyline, lane_push, sub_polyline
from planner.recovery import escape_fan, pair_blocker, straight_escape

LINE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])


def test_a_stretch_of_a_route_starts_and_ends_at_its_arc_lengths() -> None:
    part = sub_polyline(LINE, 8.0, 13.0)
    assert part[0].tolist() == [8.0, 0.0]
    assert part[-1].tolist() == [10.0, 3.0]
    assert [10.0, 0.0] in part.tolist()  # the corner between them is kept
    assert float(np.hypot(*np.diff(part, axis=0).T).sum()) == pytest.approx(5.0)
    # clipped to the route; an empty stretch is one point
    assert sub_polyline(LINE, -5.0, 50.0).tolist() == LINE.tolist()
    assert sub_polyline(LINE, 4.0, 4.0).tolist() == [[4.0, 0.0]]


def test_distance_to_a_lane_and_the_way_off_it() -> None:
    d, ux, uy = distance_to_polyline(5.0, -2.0, LINE)
    assert (d, ux, uy) == pytest.approx((2.0, 0.0, -1.0))
    d, ux, uy = distance_to_polyline(12.0, 5.0, LINE)
    assert (d, ux, uy) == pytest.approx((2.0, 1.0, 0.0))
    # on the lane: the lane's right-hand side
    d, ux, uy = distance_to_polyline(5.0, 0.0, LINE)
    assert (d, ux, uy) == pytest.approx((0.0, 0.0, -1.0))


@pytest.mark.parametrize("offset_m, inside", [(1.29, True), (1.31, False)])
def test_keeping_off_a_lane_just_inside_and_just_outside_its_clearance(offset_m: float,
                                                                       inside: bool) -> None:
    # two 0.4 m discs and 0.5 m clear: 1.3 m from the lane's centre line
    ux, uy, depth = lane_push(5.0, offset_m, 0.4, [LINE], [0.4], 0.5)
    assert (depth > 0.0) is inside
    assert depth == pytest.approx(1.3 - offset_m)
    if inside:
        assert (ux, uy) == pytest.approx((0.0, 1.0))  # straight away from the lane
    else:
        assert (ux, uy) == (0.0, 0.0)


def test_no_lane_means_nothing_to_keep_off() -> None:
    ux, uy, depth = lane_push(0.0, 0.0, 0.4, [], [], 0.5)
    assert (ux, uy) == (0.0, 0.0) and depth == -math.inf


def _still(*xy: tuple[float, float], steps: int = 11) -> np.ndarray:
    return np.array([[p] * steps for p in xy], dtype=float)


def test_an_escape_turns_aside_when_a_neighbour_stands_in_its_way() -> None:
    obs = _still((1.0, 0.0))  # right in front, along +x
    assert straight_escape(0.0, 0.0, 1.0, 0.0, 0.5, 0.4, obs, np.array([0.4]), 0.2,
                           0.1) == (0.0, 0.0)
    ex, ey = escape_fan(0.0, 0.0, 1.0, 0.0, 0.5, 0.4, obs, np.array([0.4]), 0.2, 0.1)
    assert math.hypot(ex, ey) == pytest.approx(0.5)
    # the nearest free turn: 45 degrees passes the neighbour 0.71 m off (0.9 needed),
    # 67.5 degrees 0.92 m off; the left first
    assert math.degrees(math.atan2(ey, ex)) == pytest.approx(67.5)
    # what ``accept`` refuses (here: the left) is not taken either
    ex, ey = escape_fan(0.0, 0.0, 1.0, 0.0, 0.5, 0.4, obs, np.array([0.4]), 0.2, 0.1,
                        accept=lambda e, n: n < 0.0)
    assert math.degrees(math.atan2(ey, ex)) == pytest.approx(-67.5)
    # boxed in on every side it may turn to: it stays
    box = _still((1.0, 0.0), (0.7, 0.7), (0.7, -0.7), (0.0, 1.0), (0.0, -1.0))
    assert escape_fan(0.0, 0.0, 1.0, 0.0, 0.5, 0.4, box, np.full(5, 0.4), 0.2,
                      0.1) == (0.0, 0.0)


def test_the_one_behind_does_not_stop_the_one_in_front() -> None:
    # a neighbour behind, predicted to close in faster than this one moves off
    behind = np.array([[(-1.0 + 0.3 * k, 0.0) for k in range(11)]])
    args = (0.0, 0.0, 2.0, 0.0, 0.5, 0.4, behind, np.array([0.4]), 0.2, 0.1)
    assert straight_escape(*args) == (0.0, 0.0)
    assert straight_escape(*args, ignore_behind=True) == pytest.approx((0.5, 0.0))
    ahead = _still((1.0, 0.0))
    assert straight_escape(0.0, 0.0, 2.0, 0.0, 0.5, 0.4, ahead, np.array([0.4]), 0.2, 0.1,
                           ignore_behind=True) == (0.0, 0.0)


@pytest.mark.parametrize("gap_m, found", [(1.79, True), (1.81, False)])
def test_of_two_held_still_against_each_other_the_higher_id_backs_away(gap_m: float,
                                                                      found: bool) -> None:
    x = np.array([0.0, gap_m])
    y = np.zeros(2)
    r = np.full(2, 0.4)
    ids = [3, 7]
    assert (pair_blocker(1, [0, 1], ids, x, y, r) == 0) is found
    assert pair_blocker(0, [0, 1], ids, x, y, r) is None  # the lower id has no blocker
    assert pair_blocker(1, [1], ids, x, y, r) is None  # the other is not held still
