"""The static and geofence shield: near misses just inside and just outside its limit,
and a property check against an independent model of the vehicle and exact geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.dwa import fine_distance_field
from planner.errors import ConfigError
from planner.grid import grid_from_polygons
from planner.safety import (
    BEST_EFFORT,
    MODIFIED,
    PASSED,
    RETURNING,
    ShieldParams,
    StaticField,
    shield,
)
from planner.types import Grid

# a 20 x 10 m map, 0.25 m cells, one wall block x in [12, 14], y in [0, 10)
WALL_X0 = 12.0
GRID = grid_from_polygons([[[WALL_X0, 0.0], [14.0, 0.0], [14.0, 10.0], [WALL_X0, 10.0]]],
                          (20.0, 10.0), 0.25)
PARAMS = ShieldParams(margin_m=0.05, response_tau_s=0.25, brake_accel_m_s2=2.0,
                      latency_s=0.1, command_period_s=0.1)
RADIUS = 0.4


def static_field(grid: Grid) -> StaticField:
    field_m, cell_m = fine_distance_field(grid)
    return StaticField(field_m, cell_m, grid.origin_m, grid.size_m)


FIELD = static_field(GRID)


def run(xy: tuple[float, float], vel: tuple[float, float], cmd: tuple[float, float],
        params: ShieldParams = PARAMS) -> tuple[np.ndarray, int]:
    out, status, _ = shield(FIELD, params, 1.5, np.array([xy]), np.array([vel]),
                            np.array([cmd]), np.array([RADIUS]))
    return out[0], int(status[0])


def fly(xy: tuple[float, float], vel: tuple[float, float], cmd: tuple[float, float],
        hold_s: float, params: ShieldParams = PARAMS, dt_s: float = 0.001,
        ) -> list[tuple[float, float]]:
    """An independent, finer model of the vehicle: the command held for ``hold_s``, then
    zero, velocity to first order with the acceleration capped; every position."""
    x, y = xy
    vx, vy = vel
    out = [(x, y)]
    assert params.brake_accel_m_s2 is not None
    for k in range(int(6.0 / dt_s)):
        cx, cy = (cmd if k * dt_s < hold_s else (0.0, 0.0))
        ax, ay = (cx - vx) / params.response_tau_s, (cy - vy) / params.response_tau_s
        a = math.hypot(ax, ay)
        if a > params.brake_accel_m_s2:
            ax, ay = ax * params.brake_accel_m_s2 / a, ay * params.brake_accel_m_s2 / a
        vx, vy = vx + ax * dt_s, vy + ay * dt_s
        x, y = x + vx * dt_s, y + vy * dt_s
        out.append((x, y))
    return out


def wall_gap(points: list[tuple[float, float]]) -> float:
    """Smallest exact distance from the points to the wall block or the map's edge."""
    best = math.inf
    for x, y in points:
        to_wall = max(WALL_X0 - x, x - 14.0, 0.0)
        to_edge = min(x, y, 20.0 - x, 10.0 - y)
        best = min(best, to_wall, to_edge)
    return best


def test_a_command_that_can_brake_in_time_is_left_alone() -> None:
    # 1.5 m/s at the wall from 4 m: the braking distance is well under 3 m
    out, status = run((8.0, 5.0), (1.5, 0.0), (1.5, 0.0))
    assert status == PASSED
    assert tuple(out) == (1.5, 0.0)


def test_a_command_into_the_wall_is_replaced_by_one_that_stops_short() -> None:
    # 1.5 m/s, the disc 0.8 m from the wall: braking now stops it clear, holding the
    # command for another period and the latency would not
    x0 = WALL_X0 - RADIUS - 0.8
    hold = PARAMS.command_period_s + PARAMS.latency_s
    assert wall_gap(fly((x0, 5.0), (1.5, 0.0), (1.5, 0.0), hold)) < RADIUS + PARAMS.margin_m
    out, status = run((x0, 5.0), (1.5, 0.0), (1.5, 0.0))
    assert status == MODIFIED
    assert out[0] < 1.5
    assert wall_gap(fly((x0, 5.0), (1.5, 0.0), tuple(out), hold)) >= RADIUS


def brake_point(speed_m_s: float) -> float:
    """How far the independent model flies holding ``speed_m_s`` for the hold time, then
    braking (the distance at which the shield must start to intervene)."""
    hold = PARAMS.command_period_s + PARAMS.latency_s
    pts = fly((0.0, 5.0), (speed_m_s, 0.0), (speed_m_s, 0.0), hold)
    return pts[-1][0]


def test_near_miss_just_outside_and_just_inside_the_limit() -> None:
    """The command is kept when the vehicle would stop a few centimetres outside the
    margin, and changed when it would stop a few centimetres inside it."""
    run_out = brake_point(1.0)
    limit = WALL_X0 - RADIUS - PARAMS.margin_m  # where the disc's centre may stop
    # the shield's field is a lower bound (at most ~1.5 fine cells short): allow for it
    slack = 1.5 * FIELD.cell_m * math.sqrt(2.0) + 0.05
    outside = limit - run_out - slack
    inside = limit - run_out + 0.05
    _, status_out = run((outside, 5.0), (1.0, 0.0), (1.0, 0.0))
    _, status_in = run((inside, 5.0), (1.0, 0.0), (1.0, 0.0))
    assert status_out == PASSED
    assert status_in == MODIFIED


def test_sliding_along_the_wall_is_kept_when_it_does_not_close_in() -> None:
    # the disc 0.3 m from the wall, flying parallel to it: nothing to change
    x0 = WALL_X0 - RADIUS - 0.3
    out, status = run((x0, 5.0), (0.0, 1.0), (0.0, 1.0))
    assert status == PASSED
    # the same, but also closing in on it at 0.6 m/s: the approach is taken out, the
    # motion along the wall is kept
    out, status = run((x0, 5.0), (0.6, 1.0), (0.6, 1.0))
    assert status == MODIFIED
    assert out[0] < 0.6
    assert out[1] > 0.3
    hold = PARAMS.command_period_s + PARAMS.latency_s
    assert wall_gap(fly((x0, 5.0), (0.6, 1.0), tuple(out), hold)) >= RADIUS


def test_the_map_edge_is_a_geofence() -> None:
    x0 = RADIUS + 0.8  # the disc 0.8 m inside the map's western edge, flying out
    out, status = run((x0, 5.0), (-1.5, 0.0), (-1.5, 0.0))
    assert status == MODIFIED
    hold = PARAMS.command_period_s + PARAMS.latency_s
    assert wall_gap(fly((x0, 5.0), (-1.5, 0.0), tuple(out), hold)) >= RADIUS


def test_a_vehicle_outside_the_map_is_sent_straight_back() -> None:
    out, status = run((-2.0, 5.0), (0.0, 0.0), (-1.0, 0.0))
    assert status == RETURNING
    assert out[0] > 0 and abs(out[1]) < 1e-9
    assert math.hypot(*out) <= PARAMS.return_speed_m_s + 1e-9


def test_a_vehicle_already_too_close_never_flies_closer() -> None:
    """Pushed to 0.02 m from the wall (inside the quarter-margin floor), the shield
    takes whatever keeps it furthest out: it does not close in."""
    x0 = WALL_X0 - RADIUS - 0.02
    out, status = run((x0, 5.0), (0.3, 0.0), (1.0, 0.0))
    assert status in (MODIFIED, BEST_EFFORT)
    hold = PARAMS.command_period_s + PARAMS.latency_s
    pts = fly((x0, 5.0), (0.3, 0.0), tuple(out), hold)
    # it may still drift by what the 0.3 m/s it has carries it, never by the command
    drift = fly((x0, 5.0), (0.3, 0.0), (0.0, 0.0), 0.0)
    assert wall_gap(pts) >= wall_gap(drift) - 1e-3


@settings(max_examples=150, deadline=None, derandomize=True)
@given(x=st.floats(1.0, 11.0), y=st.floats(1.0, 9.0),
       vx=st.floats(-1.5, 1.5), vy=st.floats(-1.5, 1.5),
       cx=st.floats(-1.5, 1.5), cy=st.floats(-1.5, 1.5))
def test_whatever_is_asked_the_vehicle_can_always_stop_clear(x: float, y: float, vx: float,
                                                             vy: float, cx: float,
                                                             cy: float) -> None:
    """Property: from any state in which braking now keeps the disc clear, the shield's
    command (held for the command period and the latency, then braking) keeps it clear
    too, in an independent finer model with exact geometry."""
    hold = PARAMS.command_period_s + PARAMS.latency_s
    if wall_gap(fly((x, y), (vx, vy), (0.0, 0.0), 0.0)) < RADIUS + PARAMS.margin_m:
        return  # already unable to stop clear: not the case this property is about
    out, _ = run((x, y), (vx, vy), (cx, cy))
    assert wall_gap(fly((x, y), (vx, vy), tuple(out), hold)) >= RADIUS


def test_many_vehicles_in_one_call_match_one_at_a_time() -> None:
    rng = np.random.default_rng(3)
    xy = np.column_stack([rng.uniform(1, 11, 50), rng.uniform(1, 9, 50)])
    vel = rng.uniform(-1.5, 1.5, (50, 2))
    cmd = rng.uniform(-1.5, 1.5, (50, 2))
    rad = np.full(50, RADIUS)
    out, status, _ = shield(FIELD, PARAMS, 1.5, xy, vel, cmd, rad)
    for k in range(50):
        one, st_one = run(tuple(xy[k]), tuple(vel[k]), tuple(cmd[k]))
        assert np.allclose(out[k], one) and status[k] == st_one


@pytest.mark.parametrize("field, value", [
    ("margin_m", -0.1), ("response_tau_s", 0.0), ("latency_s", math.nan),
    ("brake_accel_m_s2", -1.0), ("margin_m", 3.0),
])
def test_bad_parameters_are_refused(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        ShieldParams(**{field: value})


def test_a_slide_along_the_wall_never_turns_a_vehicle_into_a_neighbour() -> None:
    """Closing in on the wall while sliding north: alone, the shield keeps the slide;
    with a vehicle hovering just north of it, it takes a slower version of the command
    (or braking) rather than slide into that vehicle."""
    from planner.safety import Neighbours

    x0 = WALL_X0 - RADIUS - 0.3
    xy, vel, cmd = np.array([[x0, 5.0]]), np.array([[0.6, 1.0]]), np.array([[0.6, 1.0]])
    alone, status_alone, _ = shield(FIELD, PARAMS, 1.5, xy, vel, cmd, np.array([RADIUS]))
    assert status_alone[0] == MODIFIED and alone[0, 1] > 0.3
    neighbour = Neighbours(np.array([[x0, 6.0]]), np.zeros((1, 2)), np.array([RADIUS]),
                           np.array([0, 1]), np.array([0]))
    out, status, _ = shield(FIELD, PARAMS, 1.5, xy, vel, cmd, np.array([RADIUS]), neighbour)
    assert status[0] in (MODIFIED, BEST_EFFORT)
    # whatever it took is the command scaled down (same direction) or braking
    cross = out[0, 0] * cmd[0, 1] - out[0, 1] * cmd[0, 0]
    assert abs(cross) < 1e-9 and out[0] @ cmd[0] >= 0.0
    assert math.hypot(*out[0]) < math.hypot(*cmd[0])


def _wall_field(cell_m: float = 0.005) -> StaticField:
    """A 4 x 4 m map with a wall filling x >= 2 m, as a node field (planner.fields): at
    every node of a ``cell_m`` lattice, its exact distance to the wall and the edge."""
    n = int(round(4.0 / cell_m))
    x = np.arange(n + 1) * cell_m
    to_wall = np.clip(2.0 - x, 0.0, None)
    to_edge = np.minimum(np.minimum(x, 4.0 - x)[None, :], np.minimum(x, 4.0 - x)[:, None])
    field = np.minimum(to_wall[None, :], to_edge)
    return StaticField(field, cell_m, (0.0, 0.0), (4.0, 4.0))


@pytest.mark.parametrize("gap_m", [0.03, 0.055, 0.07])
def test_a_vehicle_resting_at_the_margin_may_still_slide_along_the_wall(gap_m: float) -> None:
    """At rest with its disc just inside the 0.05 m margin, just outside it (less than a
    quarter of it: before, every move there but straight away from the wall was
    refused, and a vehicle that had come to rest there hovered for good) and further out,
    flying along the wall is allowed, and it never comes closer than a quarter of the
    margin."""
    field = _wall_field()
    x0 = 2.0 - RADIUS - gap_m
    out, status, clear = shield(field, PARAMS, 1.5, np.array([(x0, 2.0)]), np.zeros((1, 2)),
                                np.array([(0.0, 0.4)]), np.array([RADIUS]))
    assert clear[0] == pytest.approx(gap_m, abs=0.006)
    assert int(status[0]) in (PASSED, MODIFIED)
    assert out[0, 1] > 0.1
    assert out[0, 0] <= 1e-9  # not into the wall
    hold = PARAMS.command_period_s + PARAMS.latency_s
    pts = fly((x0, 2.0), (0.0, 0.0), tuple(out[0]), hold)
    assert min(2.0 - px for px, _ in pts) >= RADIUS + 0.25 * PARAMS.margin_m - 0.006


@pytest.mark.parametrize(("gap_m", "pushed"), [(0.006, True), (0.019, False)])
def test_a_vehicle_below_a_quarter_margin_is_pushed_away_from_the_wall(
        gap_m: float, pushed: bool) -> None:
    """At rest, its disc closer to the wall than a quarter of the 0.05 m margin, asked to
    fly along the wall: the shield pushes it away (at the escape speed, still sliding).
    Just above a quarter margin it slides along without being pushed. (Keeping the distance
    was all it did before: under perception noise, each sample that put the vehicle
    further out let it close in, and it crept into a pillar.)"""
    field = _wall_field()
    x0 = 2.0 - RADIUS - gap_m
    out, status, _ = shield(field, PARAMS, 1.5, np.array([(x0, 2.0)]), np.zeros((1, 2)),
                            np.array([(0.0, 0.4)]), np.array([RADIUS]))
    assert int(status[0]) == MODIFIED if pushed else int(status[0]) in (PASSED, MODIFIED)
    if pushed:
        assert out[0, 0] == pytest.approx(-PARAMS.escape_speed_m_s, abs=0.02)
        assert out[0, 1] > 0.1
    else:
        assert abs(out[0, 0]) <= 1e-9 and out[0, 1] > 0.05


@pytest.mark.parametrize("cell_m", [0.005, 0.02])
def test_below_a_quarter_margin_nothing_heads_in_however_little(cell_m: float) -> None:
    """Below the floor with the way out taken (a vehicle hovering right behind it), a
    small command with a component into the wall is refused whatever the field's cell:
    within one cell a small move in looked free (the field is constant there), and under
    perception noise such moves crept a vehicle into a pillar (pillars-0, 0.05 m noise)."""
    from planner.safety import Neighbours

    field = _wall_field(cell_m)
    x0 = 2.0 - RADIUS - 0.008
    behind = Neighbours(np.array([[x0 - 2 * RADIUS - 0.01, 2.0]]), np.zeros((1, 2)),
                        np.array([RADIUS]), np.array([0, 1]), np.array([0]))
    for cmd in ((0.02, 0.0), (0.03, 0.03), (0.01, -0.02)):
        out, _, _ = shield(field, PARAMS, 1.5, np.array([(x0, 2.0)]), np.zeros((1, 2)),
                           np.array([cmd]), np.array([RADIUS]), behind)
        assert out[0, 0] <= 1e-12, (cmd, out[0])
