"""Conflict rules: collision field, azimuth sectors, the rule table and the side convention."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.conflict import (
    FRONT_HALF_ANGLE_RAD,
    SIDE_LIMIT_RAD,
    TURN_LEFT,
    TURN_RIGHT,
    ConflictParams,
    FleetSnapshot,
    Role,
    Sector,
    avoid_side,
    azimuth_rad,
    classify,
    close_pairs,
    detect,
    detection_radius_m,
    joint_sides,
    resolve,
)
from planner.errors import ConfigError

CP = ConflictParams(horizon_s=4.0, fleet_max_speed_m_s=1.5, safety_margin_m=0.3)


def snapshot(vehicles: list[tuple[int, float, float, float, float]], steps: int = 40,
             dt: float = 0.1, radius: float = 0.5, altitudes: list[float] | None = None,
             stalled: list[bool] | None = None) -> FleetSnapshot:
    """Vehicles (id, x, y, heading, speed) flying straight at constant speed."""
    n = len(vehicles)
    t = np.arange(steps + 1) * dt
    traj = np.zeros((n, steps + 1, 2))
    for k, (_, x, y, th, v) in enumerate(vehicles):
        traj[k, :, 0] = x + v * math.cos(th) * t
        traj[k, :, 1] = y + v * math.sin(th) * t
    return FleetSnapshot(
        ids=np.array([v[0] for v in vehicles], dtype=np.int64),
        xy_m=np.array([[v[1], v[2]] for v in vehicles], dtype=float),
        theta_rad=np.array([v[3] for v in vehicles], dtype=float),
        radius_m=np.full(n, radius), altitude_m=np.array(altitudes or [2.0] * n, dtype=float),
        trajectory_xy_m=traj, dt_s=dt,
        stalled=np.array(stalled or [False] * n, dtype=bool))


def test_detection_radius_is_r1_r2_plus_closing_distance() -> None:
    assert detection_radius_m(0.5, 0.4, 1.5, 1.0, 4.0) == pytest.approx(0.9 + 2.5 * 4.0)


def test_close_pairs_are_exactly_those_inside_r_rule_at_the_fleet_speed() -> None:
    rng = np.random.default_rng(7)
    n = 60
    xy = rng.uniform(0.0, 60.0, (n, 2))
    radius = rng.uniform(0.2, 0.6, n)
    snap = FleetSnapshot(np.arange(1, n + 1), xy, np.zeros(n), radius, np.full(n, 2.0),
                         np.repeat(xy[:, None, :], 41, axis=1), 0.1, np.zeros(n, dtype=bool))
    iu, ju = close_pairs(snap, CP)
    got = set(zip(iu.tolist(), ju.tolist(), strict=True))
    expected = {(i, j) for i in range(n) for j in range(i + 1, n)
                if math.dist(xy[i], xy[j]) < detection_radius_m(
                    radius[i], radius[j], 1.5, 1.5, CP.horizon_s)}
    assert got == expected and 0 < len(expected) < n * (n - 1) // 2


def test_close_pairs_at_r_rule_itself_are_decided_by_the_distance() -> None:
    # pairs a rounding away from r_rule (exactly on it, an ulp inside or outside, or on a
    # diagonal): the squared pre-test leaves them to the distance, the same np.hypot
    r_rule = detection_radius_m(0.5, 0.5, 1.5, 1.5, CP.horizon_s)
    gaps = [r_rule, math.nextafter(r_rule, 0.0), math.nextafter(r_rule, math.inf),
            r_rule * (1 + 1e-10), r_rule * (1 - 1e-10)]
    xy = [[0.0, 100.0 * k] for k in range(len(gaps))]
    xy += [[g, 100.0 * k] for k, g in enumerate(gaps)]
    xy += [[500.0, 0.0], [500.0 + r_rule / math.sqrt(2.0), r_rule / math.sqrt(2.0)]]
    xy_a = np.array(xy)
    n = len(xy_a)
    snap = FleetSnapshot(np.arange(1, n + 1), xy_a, np.zeros(n), np.full(n, 0.5),
                         np.full(n, 2.0), np.repeat(xy_a[:, None, :], 41, axis=1), 0.1,
                         np.zeros(n, dtype=bool))
    iu, ju = close_pairs(snap, CP)
    d = xy_a[:, None, :] - xy_a[None, :, :]
    inside = np.triu(np.hypot(d[..., 0], d[..., 1]) < r_rule, k=1)
    assert (iu.tolist(), ju.tolist()) == tuple(a.tolist() for a in np.nonzero(inside))
    assert 0 < len(iu) < len(gaps) + 1


def test_sector_boundaries_follow_the_paper_with_one_class_per_angle() -> None:
    eps = 1e-9
    f, s = FRONT_HALF_ANGLE_RAD, SIDE_LIMIT_RAD
    assert f == pytest.approx(math.pi / 36) and s == pytest.approx(5 * math.pi / 8)
    assert classify(0.0) == Sector.FRONT
    assert classify(f - eps) == Sector.FRONT
    assert classify(-f + eps) == Sector.FRONT
    assert classify(f) == Sector.LEFT
    assert classify(-f) == Sector.RIGHT
    assert classify(s - eps) == Sector.LEFT
    assert classify(s) == Sector.REAR
    assert classify(-s) == Sector.RIGHT
    assert classify(-s - eps) == Sector.REAR
    assert classify(math.pi) == Sector.REAR
    assert classify(-math.pi / 2) == Sector.RIGHT
    assert classify(math.pi / 2) == Sector.LEFT


def test_azimuth_is_in_the_body_frame_left_positive() -> None:
    # heading north (pi/2): a vehicle to the east is on the right (-pi/2)
    a = float(azimuth_rad(np.array([0.0, 0.0]), math.pi / 2, np.array([5.0, 0.0])))
    assert a == pytest.approx(-math.pi / 2)
    a = float(azimuth_rad(np.array([0.0, 0.0]), 0.0, np.array([-1.0, 1e-9])))
    assert classify(a) == Sector.REAR


def test_rule_table_entries() -> None:
    from planner.conflict import rule

    F, R, L, B = Sector.FRONT, Sector.RIGHT, Sector.LEFT, Sector.REAR
    assert rule(F, F, 1, 2) == Role.AVOID and rule(F, F, 2, 1) == Role.AVOID  # head-on
    assert rule(F, B, 1, 2) == Role.AVOID and rule(B, F, 2, 1) == Role.KEEP  # overtaking
    assert rule(R, L, 1, 2) == Role.GIVE_WAY and rule(L, R, 2, 1) == Role.KEEP  # crossing
    assert rule(L, L, 1, 2) == Role.KEEP and rule(L, L, 2, 1) == Role.GIVE_WAY  # tie: id
    assert rule(R, R, 1, 2) == Role.GIVE_WAY and rule(R, R, 2, 1) == Role.GIVE_WAY
    assert rule(B, B, 1, 2) == Role.KEEP and rule(B, B, 2, 1) == Role.AVOID


def test_every_sector_combination_leaves_someone_manoeuvring() -> None:
    from planner.conflict import rule

    for a, b in itertools.product(list(Sector), repeat=2):
        roles = (rule(a, b, 1, 2), rule(b, a, 2, 1))
        assert any(r != Role.KEEP for r in roles), (a, b, roles)


def test_head_on_both_avoid_to_starboard_and_the_upward_option() -> None:
    snap = snapshot([(1, 0.0, 0.0, 0.0, 1.5), (2, 8.0, 0.0, math.pi, 1.5)])
    conflicts = detect(snap, CP)
    assert {(c.own_id, c.role, c.side) for c in conflicts} == {
        (1, Role.AVOID, TURN_RIGHT), (2, Role.AVOID, TURN_RIGHT)}
    assert all(c.sector == Sector.FRONT for c in conflicts)
    assert not any(c.climb for c in conflicts)
    cons, _ = resolve(snap, CP, 1.5)
    assert list(cons.side) == [TURN_RIGHT, TURN_RIGHT]
    assert np.all(cons.heading_offset_rad < 0)  # targets rotated to the right


def test_the_upward_option_climbs_over_until_the_pair_has_passed() -> None:
    """Head-on with ``climb_m``: the higher id climbs, neither turns; the agreement holds
    once the climb has separated them vertically, and ends when they have passed."""
    up = ConflictParams(climb_m=1.5)
    snap = snapshot([(1, 0.0, 0.0, 0.0, 1.5), (2, 8.0, 0.0, math.pi, 1.5)])
    cons, memory = resolve(snap, up, 1.5)
    assert list(cons.climb_m) == [0.0, 1.5]  # only the higher id climbs
    assert {(c.own_id, c.role) for c in cons.conflicts} == {(1, Role.KEEP), (2, Role.AVOID)}
    assert list(cons.side) == [0, 0] and list(cons.heading_offset_rad) == [0.0, 0.0]
    # 2 has climbed 1.5 m: vertically apart, but their paths still meet: still climbing
    above = snapshot([(1, 3.0, 0.0, 0.0, 1.5), (2, 5.0, 0.0, math.pi, 1.5)],
                     altitudes=[2.0, 3.5])
    assert detect(above, up) == []  # afresh, vertically apart pairs are no conflict
    cons, memory = resolve(above, up, 1.5, memory)
    assert list(cons.climb_m) == [0.0, 1.5] and (1, 2) in memory
    # right above each other (closest approach now): not down yet
    over = snapshot([(1, 4.0, 0.0, 0.0, 1.5), (2, 4.2, 0.0, math.pi, 1.5)],
                    altitudes=[2.0, 3.5])
    cons, memory = resolve(over, up, 1.5, memory)
    assert list(cons.climb_m) == [0.0, 1.5]
    # passed and apart: forgotten, 2 goes back down
    passed = snapshot([(1, 6.0, 0.0, 0.0, 1.5), (2, 2.0, 0.0, math.pi, 1.5)],
                      altitudes=[2.0, 3.5])
    cons, memory = resolve(passed, up, 1.5, memory)
    assert list(cons.climb_m) == [0.0, 0.0] and memory == {}


def test_crossing_the_vehicle_with_the_other_on_its_right_gives_way() -> None:
    # 1 flies north; 2 comes from the east flying west: 2 is on 1's right
    snap = snapshot([(1, 0.0, -4.0, math.pi / 2, 1.0), (2, 4.0, 0.0, math.pi, 1.0)])
    cons, _ = resolve(snap, CP, 1.5)
    by_id = {c.own_id: c for c in cons.conflicts}
    assert by_id[1].sector == Sector.RIGHT and by_id[1].role == Role.GIVE_WAY
    assert by_id[2].sector == Sector.LEFT and by_id[2].role == Role.KEEP
    assert cons.speed_cap_m_s[0] == pytest.approx(CP.give_way_speed_factor * 1.5)
    assert math.isinf(cons.speed_cap_m_s[1]) and cons.side[1] == 0


def test_no_conflict_outside_r_rule_when_diverging_or_vertically_apart() -> None:
    far = snapshot([(1, 0.0, 0.0, 0.0, 1.5), (2, 30.0, 0.0, math.pi, 1.5)])
    assert detect(far, CP) == []  # 30 m > r_rule = 1 + 3 * 4
    apart = snapshot([(1, 0.0, 0.0, math.pi, 1.5), (2, 2.0, 0.0, 0.0, 1.5)])
    assert detect(apart, CP) == []  # closest approach is now: diverging
    stacked = snapshot([(1, 0.0, 0.0, 0.0, 1.5), (2, 8.0, 0.0, math.pi, 1.5)],
                       altitudes=[2.0, 4.0])
    assert detect(stacked, CP) == []
    offset = snapshot([(1, 0.0, 0.0, 0.0, 1.5), (2, 8.0, 3.0, math.pi, 1.5)])
    assert detect(offset, CP) == []  # they pass 3 m apart > r1 + r2 + margin


def test_a_stalled_vehicle_keeps_and_the_other_avoids() -> None:
    snap = snapshot([(1, 0.0, 0.0, 0.0, 1.5), (2, 5.0, 0.0, math.pi / 2, 0.0)],
                    stalled=[False, True])
    roles = {c.own_id: c.role for c in detect(snap, CP)}
    assert roles == {1: Role.AVOID, 2: Role.KEEP}


def test_agreed_roles_are_kept_while_the_conflict_lasts() -> None:
    snap = snapshot([(1, 0.0, -4.0, math.pi / 2, 1.0), (2, 4.0, 0.0, math.pi, 1.0)])
    _, memory = resolve(snap, CP, 1.5)
    # 1 has turned (sectors change: afresh, 2 would now be the one to give way), but the
    # agreement holds while they are still in conflict
    turned = snapshot([(1, 0.5, -2.0, 0.8, 1.0), (2, 2.0, 0.0, math.pi, 1.0)])
    fresh = {c.own_id: c.role for c in detect(turned, CP)}
    assert fresh == {1: Role.KEEP, 2: Role.GIVE_WAY}
    cons, memory2 = resolve(turned, CP, 1.5, memory)
    assert {c.own_id: c.role for c in cons.conflicts} == {1: Role.GIVE_WAY, 2: Role.KEEP}
    assert (1, 2) in memory2
    # but a vehicle that has stalled since cannot keep its agreed manoeuvre
    stalled = snapshot([(1, 0.5, -2.0, 0.8, 1.0), (2, 2.0, 0.0, math.pi, 1.0)],
                       stalled=[True, False])
    cons, _ = resolve(stalled, CP, 1.5, memory)
    assert {c.own_id: c.role for c in cons.conflicts} == {1: Role.KEEP, 2: Role.AVOID}
    # once the conflict is gone the pair is forgotten
    gone = snapshot([(1, 0.0, 10.0, math.pi / 2, 1.0), (2, -10.0, 0.0, math.pi, 1.0)])
    _, memory3 = resolve(gone, CP, 1.5, memory)
    assert memory3 == {}


def _velocity_change(theta: float, side: int) -> np.ndarray:
    """Direction in which a turn to ``side`` moves a vehicle heading ``theta``."""
    left = np.array([-math.sin(theta), math.cos(theta)])
    return left if side == TURN_LEFT else -left


@given(th_lo=st.floats(-math.pi, math.pi), th_hi=st.floats(-math.pi, math.pi),
       mx=st.floats(-3.0, 3.0), my=st.floats(-3.0, 3.0),
       policy=st.sampled_from(["starboard", "widen"]))
@settings(max_examples=300, deadline=None)
def test_joint_sides_never_mirror(th_lo: float, th_hi: float, mx: float, my: float,
                                  policy: str) -> None:
    """Both turns push the pair apart along one direction: the relative motion of the
    higher id with respect to the lower id never opposes the chosen separation."""
    miss = np.array([mx, my])
    s_lo, s_hi = joint_sides(th_lo, th_hi, miss, 0.05, policy, 0.5)
    d_lo, d_hi = _velocity_change(th_lo, s_lo), _velocity_change(th_hi, s_hi)
    n = -d_lo  # the lower id moves along -n
    assert float((d_hi - d_lo) @ n) >= 1.0 - 1e-9  # -d_lo alone contributes 1
    lateral = float(miss @ np.array([-math.sin(th_lo), math.cos(th_lo)]))
    if policy == "starboard":
        # starboard, unless the other already passes well to starboard: away from it
        assert s_lo == (TURN_LEFT if lateral < -0.5 else TURN_RIGHT)
    # with "widen" the lower id turns away from the side the other passes on
    elif lateral > 0.05:
        assert s_lo == TURN_RIGHT
    elif lateral < -0.05:
        assert s_lo == TURN_LEFT
    else:
        assert s_lo == TURN_RIGHT  # starboard on a tie


@given(th=st.floats(-math.pi, math.pi), mx=st.floats(-3.0, 3.0), my=st.floats(-3.0, 3.0))
@settings(max_examples=200, deadline=None)
def test_a_lone_avoider_widens_the_miss(th: float, mx: float, my: float) -> None:
    miss = np.array([mx, my])
    lateral = float(miss @ np.array([-math.sin(th), math.cos(th)]))
    for policy, band in (("widen", 0.05), ("starboard", 0.5)):
        side = avoid_side(th, miss, 0.05, policy, 0.5)
        if abs(lateral) > band:
            # moving along d changes the miss by -d: it must not shrink it
            assert float(-_velocity_change(th, side) @ miss) > 0.0
        elif policy == "starboard":
            assert side == TURN_RIGHT


def test_offset_head_on_pair_passing_starboard_to_starboard_does_not_swap_sides() -> None:
    """1 m apart laterally, each passing on the other's right: both give way (each sees
    the other on its RIGHT) and both turn left, so the lateral miss grows instead of the
    pair crossing over in front of each other; nearly centred, both turn starboard."""
    snap = snapshot([(1, 0.0, 0.0, 0.0, 1.5), (2, 6.0, -1.0, math.pi, 1.5)])
    by_id = {c.own_id: c for c in detect(snap, CP)}
    assert by_id[1].sector == Sector.RIGHT and by_id[2].sector == Sector.RIGHT
    assert by_id[1].side == TURN_LEFT and by_id[2].side == TURN_LEFT
    # what the resolved headings do to the lateral miss: fly each vehicle along its own
    # heading plus the offset resolve() chose, and 2 moves further to 1's right (-y)
    cons, _ = resolve(snap, CP, 1.5)
    assert cons.heading_offset_rad[0] != 0.0 and cons.heading_offset_rad[1] != 0.0
    heading = snap.theta_rad + cons.heading_offset_rad
    vel = 1.5 * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    lateral_rate = float((vel[1] - vel[0]) @ np.array([0.0, -1.0]))
    assert lateral_rate > 0.1  # the 1 m miss widens; it would shrink if either swapped
    centred = snapshot([(1, 0.0, 0.0, 0.0, 1.5), (2, 6.0, -0.2, math.pi, 1.5)])
    assert {c.side for c in detect(centred, CP)} == {TURN_RIGHT}


def test_params_are_validated() -> None:
    with pytest.raises(ConfigError):
        ConflictParams(horizon_s=0.0)
    with pytest.raises(ConfigError):
        ConflictParams(give_way_speed_factor=0.0)
    with pytest.raises(ConfigError):
        ConflictParams(avoid_angle_rad=2.0)
    with pytest.raises(ConfigError):
        ConflictParams(side_policy="port")


@given(a=st.floats(-10.0, 10.0))
@settings(max_examples=200, deadline=None)
def test_vectorised_classification_matches_the_scalar_one(a: float) -> None:
    from planner.conflict import classify_array

    f, s = FRONT_HALF_ANGLE_RAD, SIDE_LIMIT_RAD
    angles = np.array([a, f, -f, s, -s, 0.0, math.pi, -math.pi])
    assert classify_array(angles).tolist() == [int(classify(x)) for x in angles]
