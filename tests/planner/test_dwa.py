"""DWA: window sets, arcs, critics and vetoes against hand-computed cases."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.dwa import (
    COL_ADMISSIBLE,
    COL_APPROACH,
    COL_DS,
    COL_MINCLEAR,
    COL_SIDE,
    COL_TTC,
    COL_V,
    COL_W,
    ROTATE_FREELY_SPEED,
    STATUS_NO_ADMISSIBLE,
    STATUS_OK,
    STATUS_SKIPPED,
    DwaBatch,
    DwaInput,
    DwaParams,
    dynamic_window,
    v_safe,
)
from planner.dwa_planner import DwaPlanner
from planner.errors import ConfigError
from planner.motion import arc_poses, arc_positions_batch
from planner.tracking import route_intents, track_routes
from planner.types import DynamicObstacle, Grid, Path, VehicleState

P = DwaParams(max_speed_m_s=1.5, max_yaw_rate_rad_s=1.5, max_accel_m_s2=2.0,
              max_yaw_accel_rad_s2=4.0, brake_accel_m_s2=2.0, brake_yaw_accel_rad_s2=4.0,
              control_dt_s=0.1, horizon_s=2.0, predict_dt_s=0.1)


def open_grid(size: int = 40) -> Grid:
    return Grid(np.zeros((size, size), dtype=bool), 1.0, name="open")


def one_vehicle(x: float, y: float, th: float, v0: float, w0: float, target: tuple[float, float],
                obstacles: list[tuple[float, float, float, float, float]] | None = None,
                cap: float = math.inf, side: int = 0, radius: float = 0.5,
                params: DwaParams = P) -> DwaInput:
    """A one-vehicle input; obstacles are (x, y, vx, vy, r) at constant velocity."""
    obstacles = obstacles or []
    t = np.arange(params.steps + 1) * params.predict_dt_s
    traj = np.array([[[ox + vx * tk, oy + vy * tk] for tk in t]
                     for ox, oy, vx, vy, _ in obstacles]).reshape(len(obstacles),
                                                                  params.steps + 1, 2)
    m = len(obstacles)
    return DwaInput(
        x_m=np.array([x]), y_m=np.array([y]), theta_rad=np.array([th]),
        speed_m_s=np.array([v0]), omega_rad_s=np.array([w0]), radius_m=np.array([radius]),
        speed_cap_m_s=np.array([cap]), side=np.array([side], dtype=np.int64),
        target_x_m=np.array([target[0]]), target_y_m=np.array([target[1]]),
        obstacle_xy_m=traj, obstacle_radius_m=np.array([o[4] for o in obstacles], dtype=float),
        obstacle_ptr=np.array([0, m], dtype=np.int64), obstacle_index=np.arange(m),
    )


# --------------------------------------------------------------------------- windows

def test_dynamic_window_is_v_m_cap_v_f() -> None:
    # a dt = 0.2 m/s, alpha dt = 0.4 rad/s around (1.0, 0.2)
    assert dynamic_window(1.0, 0.2, P) == pytest.approx((0.8, 1.2, -0.2, 0.6))
    # V_m clips: no reverse, no more than v_max / omega_max
    assert dynamic_window(0.1, 0.0, P)[:2] == pytest.approx((0.0, 0.3))
    assert dynamic_window(1.45, 1.4, P) == pytest.approx((1.25, 1.5, 1.0, 1.5))


def test_speed_cap_never_asks_for_more_than_the_braking_allows() -> None:
    # cap below what one period of braking reaches: the window collapses to v0 - a dt
    assert dynamic_window(1.0, 0.0, P, speed_cap_m_s=0.3)[:2] == pytest.approx((0.8, 0.8))
    assert dynamic_window(1.0, 0.0, P, speed_cap_m_s=0.9)[:2] == pytest.approx((0.8, 0.9))


def test_side_removes_the_other_turn_direction() -> None:
    lo, hi = dynamic_window(0.5, 0.0, P, side=-1)[2:]
    assert (lo, hi) == pytest.approx((-0.4, 0.0))  # right turns (omega < 0) only
    lo, hi = dynamic_window(0.5, 0.0, P, side=1)[2:]
    assert (lo, hi) == pytest.approx((0.0, 0.4))
    # already turning hard left with right required: the least-left reachable omega
    lo, hi = dynamic_window(0.5, 1.0, P, side=-1)[2:]
    assert (lo, hi) == pytest.approx((0.6, 0.6))


def test_v_safe_is_the_braking_distance_bound() -> None:
    # v <= sqrt(2 DS b): DS = 0.25 m, b = 2 m/s^2 -> v <= 1 m/s; omega <= sqrt(2 DS beta) = sqrt(2)
    assert v_safe(1.0, 0.0, 0.25, P)
    assert not v_safe(1.01, 0.0, 0.25, P)
    assert v_safe(0.5, math.sqrt(2.0), 0.25, P)
    assert not v_safe(0.5, 1.5, 0.25, P)
    assert v_safe(5.0, 5.0, math.inf, P)


def test_the_kernel_applies_v_safe_to_every_sample() -> None:
    """Without the veto (veto_time_s = 0) the braking bound alone decides: every
    admissible sample that would collide satisfies v <= sqrt(2 DS b) and
    |omega| <= sqrt(2 DS beta), and some samples are refused by it alone."""
    from dataclasses import replace

    params = replace(P, veto_time_s=0.0)
    inp = one_vehicle(2.0, 20.0, 0.0, 1.4, 0.0, (30.0, 20.0),
                      obstacles=[(3.6, 20.0, 0.0, 0.0, 0.5)], params=params)
    table = DwaBatch(open_grid(), params).evaluate_samples(inp)
    colliding = np.isfinite(table[:, COL_TTC])
    assert colliding.any()
    ds = table[:, COL_DS]
    within = ((table[:, COL_V] <= np.sqrt(2.0 * ds * P.brake_accel_m_s2) + 1e-12)
              & (np.abs(table[:, COL_W]) <= np.sqrt(2.0 * ds * P.brake_yaw_accel_rad_s2)
                 + 1e-12))
    admissible = table[:, COL_ADMISSIBLE] > 0.5
    assert np.all(within[colliding & admissible])
    assert np.any(colliding & ~within & ~admissible)
    assert np.all(admissible[colliding & within & (table[:, COL_APPROACH] == 0.0)])


def test_params_are_validated() -> None:
    with pytest.raises(ConfigError):
        DwaParams(max_speed_m_s=0.0)
    with pytest.raises(ConfigError):
        DwaParams(v_samples=1)
    with pytest.raises(ConfigError):
        DwaParams(heading_weight=-1.0)
    with pytest.raises(ConfigError):
        DwaParams(horizon_s=0.05, predict_dt_s=0.1)


# --------------------------------------------------------------------------- arcs

@given(v=st.floats(0.0, 3.0), w=st.floats(-2.0, 2.0), th=st.floats(-math.pi, math.pi))
@settings(max_examples=200, deadline=None)
def test_arcs_match_the_closed_form_and_integration(v: float, w: float, th: float) -> None:
    times = np.linspace(0.0, 2.0, 21)
    poses = arc_poses(1.0, 2.0, th, v, w, times)
    # Eq. 9-10: constant radius |v / omega| around the centre, or a straight line
    if abs(w) > 1e-3:
        r = v / w
        cx, cy = 1.0 - r * math.sin(th), 2.0 + r * math.cos(th)
        np.testing.assert_allclose(np.hypot(poses[:, 0] - cx, poses[:, 1] - cy), abs(r),
                                   atol=1e-9)
    # agrees with a fine Euler integration of the unicycle
    x, y, h, dt = 1.0, 2.0, th, 1e-4
    for _ in range(int(round(2.0 / dt))):
        x += v * math.cos(h) * dt
        y += v * math.sin(h) * dt
        h += w * dt
    assert poses[-1, 0] == pytest.approx(x, abs=2e-3)
    assert poses[-1, 1] == pytest.approx(y, abs=2e-3)
    batch = arc_positions_batch(np.array([1.0]), np.array([2.0]), np.array([th]),
                                np.array([v]), np.array([w]), times)
    np.testing.assert_allclose(batch[0], poses[:, :2], atol=1e-9)


def test_kernel_predictions_match_numpy_arcs() -> None:
    """The compiled kernel's clearance per sample equals the numpy arc against the obstacle."""
    inp = one_vehicle(10.0, 20.0, 0.3, 1.0, 0.0, (30.0, 20.0),
                      obstacles=[(12.5, 21.0, -0.2, 0.1, 0.4)])
    table = DwaBatch(open_grid(), P).evaluate_samples(inp)
    t = np.arange(1, P.steps + 1) * P.predict_dt_s
    collided = 0
    for row in table:
        poses = arc_poses(10.0, 20.0, 0.3, row[COL_V], row[COL_W], t)
        ox, oy = 12.5 - 0.2 * t, 21.0 + 0.1 * t
        clear = np.hypot(poses[:, 0] - ox, poses[:, 1] - oy) - 0.5 - 0.4
        # the kernel stops at the first step below half the margin (the collision)
        hit = np.nonzero(clear < 0.5 * P.safety_margin_m)[0]
        upto = len(t) if len(hit) == 0 else hit[0] + 1
        collided += len(hit) > 0
        assert row[COL_MINCLEAR] == pytest.approx(float(np.min(clear[:upto])), abs=1e-9)
        expected_ttc = math.inf if len(hit) == 0 else t[hit[0]]
        assert row[COL_TTC] == pytest.approx(expected_ttc)
    assert 0 < collided < len(table)  # both kinds of sample are covered


def test_free_distance_and_time_to_collision_straight_at_a_disc() -> None:
    # vehicle r = 0.5 at x = 2 facing +x, disc r = 0.5 at x = 6, margin 0.1:
    # contact once 2 + v t > 4.9; at v = 1.5 first at t = 2.0 s, DS = 1.5 * 1.9 m
    inp = one_vehicle(2.0, 20.0, 0.0, 1.5, 0.0, (30.0, 20.0),
                      obstacles=[(6.0, 20.0, 0.0, 0.0, 0.5)])
    table = DwaBatch(open_grid(), P).evaluate_samples(inp)
    straight_fast = table[(np.abs(table[:, COL_W]) < 1e-12) & (table[:, COL_V] > 1.499)]
    assert len(straight_fast) == 1
    assert straight_fast[0, COL_TTC] == pytest.approx(2.0)
    assert straight_fast[0, COL_DS] == pytest.approx(1.5 * 1.9)
    # it is admissible: sqrt(2 * 2.85 * 2) > 1.5 and the contact is after the veto time
    assert straight_fast[0, COL_ADMISSIBLE] == 1.0


def test_veto_never_picks_an_arc_that_collides_soon() -> None:
    inp = one_vehicle(2.0, 20.0, 0.0, 1.2, 0.0, (30.0, 20.0),
                      obstacles=[(4.4, 20.0, 0.0, 0.0, 0.5)])
    batch = DwaBatch(open_grid(), P)
    table = batch.evaluate_samples(inp)
    assert np.any(table[:, COL_TTC] <= P.veto_time_s)  # some samples would hit it soon
    out = batch.choose(inp)
    assert int(out[0, 2]) == STATUS_OK
    chosen = table[(np.abs(table[:, COL_V] - out[0, 0]) < 1e-12)
                   & (np.abs(table[:, COL_W] - out[0, 1]) < 1e-12)][0]
    assert chosen[COL_TTC] > P.veto_time_s


def test_without_admissible_samples_it_takes_the_least_unsafe() -> None:
    # 1 m gap at 1.2 m/s: every reachable arc touches within the veto time
    inp = one_vehicle(2.0, 20.0, 0.0, 1.2, 0.0, (30.0, 20.0),
                      obstacles=[(4.0, 20.0, 0.0, 0.0, 0.5)])
    batch = DwaBatch(open_grid(), P)
    table = batch.evaluate_samples(inp)
    assert not np.any(table[:, COL_ADMISSIBLE] > 0.5)
    out = batch.choose(inp)
    assert int(out[0, 2]) == STATUS_NO_ADMISSIBLE
    chosen = table[(np.abs(table[:, COL_V] - out[0, 0]) < 1e-12)
                   & (np.abs(table[:, COL_W] - out[0, 1]) < 1e-12)][0]
    # the least excess closing speed first, then the latest collision among those
    assert chosen[COL_APPROACH] == pytest.approx(np.min(table[:, COL_APPROACH]), abs=1e-6)
    least = table[table[:, COL_APPROACH] <= np.min(table[:, COL_APPROACH]) + 1e-6]
    assert chosen[COL_TTC] == pytest.approx(np.max(least[:, COL_TTC]))
    assert out[0, 0] == pytest.approx(1.0)  # brakes as hard as allowed (1.2 - a dt)


def test_a_vehicle_left_out_is_skipped_and_the_others_choose_as_alone() -> None:
    """``evaluate`` leaves a vehicle out: it gets (0, 0, skipped, 0); each other one's
    choice is the one it makes alone, its obstacles included."""
    a = one_vehicle(2.0, 20.0, 0.0, 1.2, 0.0, (30.0, 20.0),
                    obstacles=[(4.4, 20.0, 0.0, 0.0, 0.5)])
    b = one_vehicle(10.0, 5.0, 1.0, 0.5, 0.2, (10.0, 30.0))
    both = DwaInput(
        x_m=np.array([2.0, 10.0]), y_m=np.array([20.0, 5.0]), theta_rad=np.array([0.0, 1.0]),
        speed_m_s=np.array([1.2, 0.5]), omega_rad_s=np.array([0.0, 0.2]),
        radius_m=np.array([0.5, 0.5]), speed_cap_m_s=np.array([math.inf, math.inf]),
        side=np.zeros(2, dtype=np.int64), target_x_m=np.array([30.0, 10.0]),
        target_y_m=np.array([20.0, 30.0]), obstacle_xy_m=a.obstacle_xy_m,
        obstacle_radius_m=a.obstacle_radius_m, obstacle_ptr=np.array([0, 1, 1]),
        obstacle_index=np.array([0]))
    batch = DwaBatch(open_grid(), P)
    alone = [batch.choose(a)[0], batch.choose(b)[0]]
    for left_out in (0, 1):
        evaluate = np.ones(2, dtype=bool)
        evaluate[left_out] = False
        out = batch.choose(dataclasses.replace(both, evaluate=evaluate))
        assert out[left_out].tolist() == [0.0, 0.0, STATUS_SKIPPED, 0.0]
        kept = 1 - left_out
        assert out[kept].tolist() == alone[kept].tolist()
        assert int(out[kept, 2]) == STATUS_OK and out[kept, 0] > 0.0
    with pytest.raises(ValueError, match="evaluate must have 2 entries"):
        batch.choose(dataclasses.replace(both, evaluate=np.ones(3, dtype=bool)))


@pytest.mark.parametrize(("cooperative", "obstacle_vx", "rhs"), [
    (False, 0.0, math.sqrt(2.0 * 2.0 * 0.525)),  # brake within the whole gap
    (True, 0.0, math.sqrt(2.0 * 0.525)),  # a cooperating vehicle: half the gap each
    (False, -0.5, math.sqrt(2.0 * 2.0 * 0.525) - 0.5),  # its own closing speed counts
])
def test_v_safe_bounds_the_closing_speed_on_a_moving_obstacle(
        cooperative: bool, obstacle_vx: float, rhs: float) -> None:
    """V_safe for an obstacle 0.6 m away (h = 0.6 - margin / 4 = 0.525 m, b = 2 m/s^2):
    every sample's closing speed v cos(omega dt) may not exceed the braking bound."""
    from dataclasses import replace

    inp = one_vehicle(10.0, 20.0, 0.0, 1.4, 0.0, (30.0, 20.0),
                      obstacles=[(11.6, 20.0, obstacle_vx, 0.0, 0.5)])
    inp = replace(inp, obstacle_cooperative=np.array([cooperative]))
    table = DwaBatch(open_grid(), P).evaluate_samples(inp)
    closing = table[:, COL_V] * np.cos(table[:, COL_W] * P.control_dt_s)
    expected = np.clip(closing - rhs, 0.0, None)
    assert table[:, COL_APPROACH] == pytest.approx(expected, abs=1e-9)
    assert np.any(expected > 1e-6)  # the bound binds inside this window (v in 1.2..1.5)
    assert not np.any(table[expected > 1e-9, COL_ADMISSIBLE] > 0.5)


def test_v_safe_lets_a_vehicle_move_away_from_a_close_neighbour() -> None:
    # 0.05 m gap (inside the margin) behind the vehicle: closing speed < 0, all allowed
    inp = one_vehicle(10.0, 20.0, 0.0, 1.0, 0.0, (30.0, 20.0),
                      obstacles=[(8.95, 20.0, 0.0, 0.0, 0.5)])
    table = DwaBatch(open_grid(), P).evaluate_samples(inp)
    assert np.all(table[:, COL_APPROACH] == 0.0)


def test_a_vehicle_inside_the_margin_may_back_away() -> None:
    # a neighbour 1.05 m away (clearance 0.05 < margin 0.1): moving away stays admissible
    inp = one_vehicle(10.0, 20.0, 0.0, 0.5, 0.0, (30.0, 20.0),
                      obstacles=[(8.95, 20.0, 0.0, 0.0, 0.5)])
    out = DwaBatch(open_grid(), P).choose(inp)
    assert int(out[0, 2]) == STATUS_OK
    assert out[0, 0] > 0.0


def test_static_obstacle_ahead_is_avoided_by_turning_or_braking() -> None:
    occ = np.zeros((40, 40), dtype=bool)
    occ[15:25, 14:16] = True  # wall across the way, 4 m ahead
    grid = Grid(occ, 1.0)
    inp = one_vehicle(10.0, 20.0, 0.0, 1.5, 0.0, (30.0, 20.0))
    batch = DwaBatch(grid, P)
    table = batch.evaluate_samples(inp)
    out = batch.choose(inp)
    chosen = table[(np.abs(table[:, COL_V] - out[0, 0]) < 1e-12)
                   & (np.abs(table[:, COL_W] - out[0, 1]) < 1e-12)][0]
    assert chosen[COL_ADMISSIBLE] == 1.0
    assert math.isinf(chosen[COL_TTC]) or chosen[COL_TTC] > P.veto_time_s


@given(
    v0=st.floats(0.0, 1.5), w0=st.floats(-1.5, 1.5), th=st.floats(-math.pi, math.pi),
    ox=st.floats(5.0, 35.0), oy=st.floats(5.0, 35.0), side=st.sampled_from([-1, 0, 1]),
    cap=st.floats(0.0, 3.0),
)
@settings(max_examples=200, deadline=None)
def test_dwa_never_commands_outside_the_limits(v0: float, w0: float, th: float, ox: float,
                                               oy: float, side: int, cap: float) -> None:
    inp = one_vehicle(20.0, 20.0, th, v0, w0, (35.0, 5.0),
                      obstacles=[(ox, oy, 0.3, -0.2, 0.5)], cap=cap, side=side)
    out = DwaBatch(open_grid(), P).choose(inp)
    v, w = out[0, 0], out[0, 1]
    assert 0.0 <= v <= P.max_speed_m_s + 1e-12
    assert abs(w) <= P.max_yaw_rate_rad_s + 1e-12
    assert abs(v - v0) <= P.max_accel_m_s2 * P.control_dt_s + 1e-9
    assert abs(w - w0) <= P.max_yaw_accel_rad_s2 * P.control_dt_s + 1e-9
    # never faster than the cap unless braking from above it as hard as allowed
    assert v <= max(cap, v0 - P.max_accel_m_s2 * P.control_dt_s) + 1e-9
    # the rules' side holds whenever the vehicle moves (but for turning back to a target
    # on the forbidden side, no faster than lines it up by the horizon's end); a (nearly)
    # stopped one may turn on the spot either way
    bearing = math.remainder(math.atan2(5.0 - 20.0, 35.0 - 20.0) - th, 2.0 * math.pi)
    back = max(0.0, -side * bearing) / P.horizon_s
    stopped = v0 < ROTATE_FREELY_SPEED * P.max_speed_m_s
    if not stopped or (v > 1e-12 and int(out[0, 2]) == STATUS_OK):
        if side == -1 and w0 <= back:
            assert w <= back + 1e-9
        if side == 1 and w0 >= -back:
            assert w >= -back - 1e-9


def test_a_stopped_vehicle_may_turn_on_the_spot_against_the_rules_side() -> None:
    # side = -1 (left turns forbidden), target ahead on the right, standing still:
    # turning left on the spot is allowed, moving while turning left is not
    inp = one_vehicle(20.0, 20.0, 0.0, 0.0, 0.0, (30.0, 15.0), side=-1)
    table = DwaBatch(open_grid(), P).evaluate_samples(inp)
    still_left = table[(table[:, COL_V] == 0.0) & (table[:, COL_W] > 0.0)]
    moving_left = table[(table[:, COL_V] > 0.0) & (table[:, COL_W] > 1e-12)]
    assert len(still_left) and np.all(still_left[:, COL_ADMISSIBLE] > 0.5)
    assert len(moving_left) and not np.any(moving_left[:, COL_ADMISSIBLE] > 0.5)
    # moving, the side holds in the window itself
    moving = DwaBatch(open_grid(), P).evaluate_samples(
        one_vehicle(20.0, 20.0, 0.0, 1.0, 0.0, (30.0, 15.0), side=-1))
    assert np.all(moving[:, COL_W] <= 1e-12)


@pytest.mark.parametrize("bearing_deg", [29.0, 31.0, -30.0])
def test_a_target_on_the_forbidden_side_may_be_turned_back_to(bearing_deg: float) -> None:
    """Right required (left turns forbidden), moving: a target 30 degrees to the left
    may be turned back to, no faster than lines the heading up with it by the horizon's
    end (30 deg / 2 s), and turning right earns no side reward then; a target on the
    right keeps left turns out and rewards the right ones."""
    b = math.radians(bearing_deg)
    inp = one_vehicle(20.0, 20.0, 0.0, 1.0, 0.0,
                      (20.0 + 10.0 * math.cos(b), 20.0 + 10.0 * math.sin(b)), side=-1)
    table = DwaBatch(open_grid(), P).evaluate_samples(inp)
    if bearing_deg > 0:
        assert np.max(table[:, COL_W]) == pytest.approx(b / P.horizon_s)
        assert np.all(table[:, COL_SIDE] == 0.0)
    else:
        assert np.max(table[:, COL_W]) <= 1e-12
        right = table[table[:, COL_W] < -1e-9]
        assert len(right) and np.all(right[:, COL_SIDE] > 0.0)


def test_turning_cap_prevents_orbiting_a_goal_beside_the_vehicle() -> None:
    # goal 1 m to the left: the arc through it has r = 0.5 m, so v <= omega_max * 0.5
    inp = one_vehicle(20.0, 20.0, 0.0, 1.5, 0.0, (20.0, 21.0))
    table = DwaBatch(open_grid(), P).evaluate_samples(inp)
    assert np.max(table[:, COL_V]) <= max(1.5 * 0.5, 1.5 - 0.2) + 1e-9
    inp = one_vehicle(20.0, 20.0, 0.0, 0.5, 0.0, (20.0, 21.0))
    table = DwaBatch(open_grid(), P).evaluate_samples(inp)
    assert np.max(table[:, COL_V]) <= 0.75 + 1e-9


# --------------------------------------------------------------------------- route

def test_track_routes_gives_lookahead_remaining_and_cross_track() -> None:
    route = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    out = track_routes([route], np.zeros(1, dtype=np.int64), np.array([4.0]), np.array([1.0]),
                       3.0)
    tx, ty, seg, remaining, xtrack = out[0]
    assert (tx, ty) == pytest.approx((7.0, 0.0))
    assert seg == 0
    assert remaining == pytest.approx(6.0 + 10.0)
    assert xtrack == pytest.approx(1.0)
    # the look-ahead wraps round the corner
    out = track_routes([route], np.zeros(1, dtype=np.int64), np.array([9.0]), np.array([0.0]),
                       3.0)
    assert (out[0, 0], out[0, 1]) == pytest.approx((10.0, 2.0))


def test_route_intents_follow_the_route_and_stop_at_the_goal() -> None:
    route = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    traj = route_intents([route], np.zeros(1, dtype=np.int64), np.array([0.0]),
                         np.array([0.0]), np.array([1.0]), 50, 0.1)[0]
    assert traj[10] == pytest.approx([1.0, 0.0])
    assert traj[30] == pytest.approx([2.0, 1.0])
    assert traj[-1] == pytest.approx([2.0, 2.0])
    steps = np.hypot(*np.diff(traj, axis=0).T)
    assert np.all(steps <= 0.1 + 1e-9)


# --------------------------------------------------------------------------- LocalPlanner

def test_dwa_planner_step_heads_for_the_route_in_ned() -> None:
    planner = DwaPlanner(open_grid(), P, radius_m=0.5, altitude_m=3.0)
    route = Path(np.array([[5.0, 5.0], [5.0, 30.0]]), 0, 0.0)  # due north in the map
    state = VehicleState(1, 0.0, (5.0, 5.0, -3.0), (1.0, 0.0, 0.0), yaw_rad=0.0)
    sp = planner.step(state, route, [], [])
    north, east, down = sp.velocity_ned_m_s
    assert north > 1.0 and abs(east) < 0.2
    assert down == pytest.approx(0.0)
    assert sp.time_s == 0.0


def test_dwa_planner_avoids_a_dynamic_obstacle_on_its_route() -> None:
    """Flying the planner on a unicycle: a disc crossing the route is never touched."""
    planner = DwaPlanner(open_grid(), P, radius_m=0.4, altitude_m=2.0)
    route = Path(np.array([[2.0, 20.0], [38.0, 20.0]]), 0, 0.0)
    x, y, th, v = 2.0, 20.0, 0.0, 0.0
    ob_start, ob_vel = np.array([20.0, 12.0]), np.array([0.0, 0.8])
    closest = math.inf
    for k in range(400):
        t = k * 0.1
        ob = ob_start + ob_vel * t
        state = VehicleState(1, t, (y, x, -2.0), (v * math.sin(th), v * math.cos(th), 0.0),
                             yaw_rad=math.pi / 2 - th)
        sp = planner.step(state, route, [],
                          [DynamicObstacle("o", t, (float(ob[0]), float(ob[1])),
                                           (0.0, 0.8), 0.5)])
        vn, ve, _ = sp.velocity_ned_m_s
        v = math.hypot(vn, ve)
        if v > 1e-9:
            th = math.atan2(vn, ve)
        x, y = x + ve * 0.1, y + vn * 0.1
        closest = min(closest, math.hypot(x - ob[0] - ob_vel[0] * 0.1,
                                          y - ob[1] - ob_vel[1] * 0.1) - 0.9)
        if math.hypot(38.0 - x, 20.0 - y) < 0.3:
            break
    assert math.hypot(38.0 - x, 20.0 - y) < 0.3
    assert closest > 0.0


def test_eq6_with_the_papers_ds_rejects_a_fast_pass_the_veto_keeps() -> None:
    """A disc whose closest approach to the straight fast arc leaves 0.2 m: the arc never
    collides (no veto, the free-arc DS is infinite, admissible), but with the paper's DS,
    the closest distance between arc and obstacle, Eq. 6 allows at most
    sqrt(2 * 0.2 * 2) = 0.89 m/s, and 1.5 m/s is rejected."""
    from dataclasses import replace

    # vehicle r = 0.5 at (2, 20) facing +x; disc r = 0.5 at (5, 21.2): 1.2 - 1.0 = 0.2 m
    inp = one_vehicle(2.0, 20.0, 0.0, 1.5, 0.0, (30.0, 20.0),
                      obstacles=[(5.0, 21.2, 0.0, 0.0, 0.5)])
    for closest, admitted in ((False, 1.0), (True, 0.0)):
        table = DwaBatch(open_grid(), replace(P, closest_ds=closest)).evaluate_samples(inp)
        (row,) = table[(np.abs(table[:, COL_W]) < 1e-12) & (table[:, COL_V] > 1.499)]
        assert math.isinf(row[COL_TTC])  # no collision: the veto keeps it
        assert row[COL_MINCLEAR] == pytest.approx(0.2, abs=1e-6)
        assert row[COL_ADMISSIBLE] == admitted
        if closest:
            assert row[COL_DS] == pytest.approx(0.2, abs=1e-6)
            # every admitted sample keeps within Eq. 6 of its own closest distance, and
            # some are admitted (turning away, the disc falls behind)
            ok = table[table[:, COL_ADMISSIBLE] > 0]
            assert len(ok) > 0
            assert np.all(ok[:, COL_V] <= np.sqrt(2 * ok[:, COL_DS] * 2.0) + 1e-9)
            assert np.all(np.abs(ok[:, COL_W]) <= np.sqrt(2 * ok[:, COL_DS] * 4.0) + 1e-9)


@pytest.mark.parametrize("v0, w0, expected", [
    (1.0, 0.0, (0.4, 1.1, -0.4, 0.4)),   # slowing by the braking limit (6 m/s^2), speeding by 1
    (1.0, 1.0, (0.4, 1.1, 0.2, 1.4)),    # turning less fast by beta (8), faster by alpha (4)
    (1.0, -1.0, (0.4, 1.1, -1.4, -0.2)),
])
def test_eq7_window_slows_by_the_braking_limits_and_speeds_up_by_the_acceleration(
        v0: float, w0: float, expected: tuple[float, ...]) -> None:
    from dataclasses import replace

    params = replace(P, max_accel_m_s2=1.0, brake_accel_m_s2=6.0, max_yaw_accel_rad_s2=4.0,
                     brake_yaw_accel_rad_s2=8.0)
    window = dynamic_window(v0, w0, params)
    assert window == pytest.approx(expected, abs=1e-12)
