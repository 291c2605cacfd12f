"""Lanes through passages, and the recovery moves that keep off them: geometry at the
edge of the clearance, and the escapes that must not step into a neighbour."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.lanes import distance_to_polyline, lane_push, sub_polyline
from planner.recovery import Response, dodge, escape_fan, pair_blocker, straight_escape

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


def _coming(x0: float, y0: float, vx: float, vy: float, steps: int = 16,
            dt: float = 0.2) -> np.ndarray:
    t = np.arange(steps) * dt
    return np.stack([x0 + vx * t, y0 + vy * t], axis=1)[None, :, :]


@pytest.mark.parametrize("offset_m, threatened", [(0.95, True), (1.05, False)])
def test_a_vehicle_dodges_an_intruder_whose_track_passes_just_inside_its_reach(
        offset_m: float, threatened: bool) -> None:
    """An intruder coming up from below at 1 m/s, its track ``offset_m`` to the left of
    the vehicle held at the origin; both radii and the margin make 0.4 + 0.5 + 0.1 = 1.0
    m: just inside, the vehicle moves off to the right (away from the track's side),
    just outside it holds still."""
    obs = _coming(-offset_m, -3.0, 0.0, 1.0)
    ex, ey = dodge(0.0, 0.0, 1.5, 0.4, obs, np.array([0.5]), np.array([True]), 0.2, 0.1,
                   3.0)
    if not threatened:
        assert (ex, ey) == (0.0, 0.0)
        return
    assert math.hypot(ex, ey) == pytest.approx(1.5)
    assert ex > 0.0  # across the track, on the vehicle's side of its line


def _min_gap(px: np.ndarray, py: np.ndarray, obs: np.ndarray) -> float:
    return float(np.hypot(obs[0, :len(px), 0] - px, obs[0, :len(px), 1] - py).min())


@pytest.mark.parametrize("crossing_m_s", [1.4, 0.0])
def test_a_vehicle_crossing_an_intruders_track_at_speed_carries_on_across(
        crossing_m_s: float) -> None:
    """intruders-73, simplified: an intruder comes up from below at 1.1 m/s, 2 m off;
    the vehicle, 0.3 m left of its track, crosses it eastwards at 1.4 m/s. Turning back
    west (the side it is on now) takes the vehicle 0.7 s of braking east first and it
    meets the intruder; braking now leaves it east of the track, so it carries on east
    and keeps clear along the course it can fly. A vehicle hovering at the same spot
    still steps back west."""
    obs = _coming(0.0, -2.0, 0.0, 1.1)
    rad = np.array([0.5])
    response = Response((crossing_m_s, 0.0), 2.0, 0.25)
    ex, ey = dodge(-0.3, 0.0, 1.5, 0.4, obs, rad, np.array([True]), 0.2, 0.1, 3.0,
                   response=response)
    assert math.hypot(ex, ey) > 0.0
    if crossing_m_s == 0.0:
        assert ex < 0.0
        return
    assert ex > 0.0
    speed = math.hypot(ex, ey)
    px, py = response.course(-0.3, 0.0, ex / speed, ey / speed, speed, 4.5, 16, 0.2)
    assert _min_gap(px, py, obs) >= 0.4 + 0.5
    # the way back west (what a dodge that ignores the velocity picks) does not
    wx, wy = dodge(-0.3, 0.0, 1.5, 0.4, obs, rad, np.array([True]), 0.2, 0.1, 3.0)
    assert wx < 0.0
    speed = math.hypot(wx, wy)
    px, py = response.course(-0.3, 0.0, wx / speed, wy / speed, speed, 4.5, 16, 0.2)
    assert _min_gap(px, py, obs) < 0.4 + 0.5


def test_a_course_follows_the_command_to_first_order_with_the_acceleration_capped() -> None:
    """From 1 m/s east, told 1 m/s north: the speed change is capped at 2 m/s^2, the
    velocity settles on the command, and the vehicle brakes to a stop at ``stop_m``."""
    r = Response((1.0, 0.0), 2.0, 0.25)
    px, py = r.course(0.0, 0.0, 0.0, 1.0, 1.0, 100.0, 31, 0.1)
    assert px[0] == py[0] == 0.0
    step = np.hypot(np.diff(px), np.diff(py)) / 0.1
    assert np.all(np.abs(np.diff(step)) <= 2.0 * 0.1 + 1e-9)
    assert np.diff(px)[-1] / 0.1 == pytest.approx(0.0, abs=0.02)
    assert np.diff(py)[-1] / 0.1 == pytest.approx(1.0, abs=0.02)
    px, py = Response((0.0, 0.0), 2.0, 0.25).course(0.0, 0.0, 1.0, 0.0, 1.0, 2.0, 60, 0.1)
    assert 2.0 <= px[-1] < 2.0 + 1.0 * 0.25 + 0.25 and abs(px[-1] - px[-2]) < 1e-3


def test_a_dodge_ignores_cooperating_vehicles_and_obstacles_standing_still() -> None:
    obs = np.concatenate([_coming(0.0, -3.0, 0.0, 1.0), _still((0.0, 1.5), steps=16)])
    assert dodge(0.0, 0.0, 1.5, 0.4, obs, np.array([0.5, 0.4]), np.array([False, True]),
                 0.2, 0.1, 3.0) == (0.0, 0.0)
    # an intruder dead on course: it goes across the track (left first), but not into
    # a vehicle standing 1.2 m to its left (0.9 m needed)
    obs = np.concatenate([_coming(0.0, -3.0, 0.0, 1.0), _still((-1.2, 0.0), steps=16)])
    ex, ey = dodge(0.0, 0.0, 1.5, 0.4, obs, np.array([0.5, 0.4]), np.array([True, False]),
                   0.2, 0.1, 3.0)
    assert math.hypot(ex, ey) > 0.0
    run = np.minimum(np.arange(16) * 0.2 * 1.5, 4.5)[:, None] * np.array([ex, ey]) / 1.5
    assert np.hypot(run[:, 0] + 1.2, run[:, 1]).min() >= 0.9
    assert np.hypot(run[:, 0] - obs[0, :, 0], run[:, 1] - obs[0, :, 1]).min() >= 1.0


def test_a_dodge_boxed_in_takes_the_most_room_from_the_intruder() -> None:
    """Walls (the shield refuses) everywhere but straight down the intruder's track, away
    from it: with no clear way, it still backs off along it rather than hold still."""
    obs = _coming(0.0, -3.0, 0.0, 1.0)
    ex, ey = dodge(0.0, 0.0, 1.5, 0.4, obs, np.array([0.5]), np.array([True]), 0.2, 0.1,
                   3.0, accept=lambda e, n: n > 0.0 and abs(e) < 1e-6)
    assert ex == pytest.approx(0.0, abs=1e-9) and ey == pytest.approx(1.5)


@pytest.mark.parametrize("speed_m_s, threatened", [(0.25, False), (0.35, True)])
def test_a_dodge_takes_only_obstacles_moving_at_its_minimum_speed_and_closing_in(
        speed_m_s: float, threatened: bool) -> None:
    obs = _coming(0.0, -1.5, 0.0, speed_m_s)  # 1.5 m off, reached within 3 s either way
    got = dodge(0.0, 0.0, 1.5, 0.4, obs, np.array([0.5]), np.array([True]), 0.2, 0.1,
                3.0, min_speed_m_s=0.3)
    assert (got != (0.0, 0.0)) is threatened
    # already within the reach: closing in, it dodges; going away, it holds
    near = _coming(0.0, -0.95, 0.0, 1.0)
    assert dodge(0.0, 0.0, 1.5, 0.4, near, np.array([0.5]), np.array([True]), 0.2, 0.1,
                 3.0) != (0.0, 0.0)
    away = _coming(0.0, -0.95, 0.0, -1.0)
    assert dodge(0.0, 0.0, 1.5, 0.4, away, np.array([0.5]), np.array([True]), 0.2, 0.1,
                 3.0) == (0.0, 0.0)
