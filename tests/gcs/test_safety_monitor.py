"""The ground-truth safety counters on scripted trajectories: near misses either side of
every limit, exact touches, and events (entering counts, staying does not)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.safety_monitor import KINDS, SafetyMonitor, edge_distance_m, static_clearance_m
from planner.errors import ConfigError
from planner.types import Grid

R = 0.5  # every vehicle's and obstacle's radius: a pair's limit is 1.0 m
DT_S = 0.05


def open_grid() -> Grid:
    return Grid(np.zeros((40, 40), dtype=bool), 0.5)  # 20 x 20 m


def wall_grid() -> Grid:
    """A wall of blocked squares at y in [10, 10.5), x in [8, 12)."""
    occ = np.zeros((40, 40), dtype=bool)
    occ[20, 16:24] = True
    return Grid(occ, 0.5)


def line(start_xy: tuple[float, float], velocity_xy: tuple[float, float], steps: int,
         altitude_m: float = 5.0) -> np.ndarray:
    """T x 3 positions flown at constant velocity from ``start_xy``."""
    t = DT_S * np.arange(steps)[:, None]
    xy = np.asarray(start_xy) + t * np.asarray(velocity_xy)
    return np.column_stack([xy, np.full(steps, altitude_m)])


def feed(mon: SafetyMonitor, tracks: list[np.ndarray],
         obstacles: list[np.ndarray] | None = None) -> SafetyMonitor:
    for k in range(len(tracks[0])):
        xyz = np.array([tr[k] for tr in tracks])
        ob = None if obstacles is None else np.array([o[k, :2] for o in obstacles])
        mon.step(k * DT_S, xyz, ob)
    return mon


def counts(mon: SafetyMonitor) -> dict[str, int]:
    return {k: mon.count(k) for k in KINDS}


NONE = dict.fromkeys(KINDS, 0)


# --------------------------------------------------------------------------- separation

@pytest.mark.parametrize(("offset_m", "expected"), [(-0.02, 1), (0.0, 0), (0.02, 0)])
def test_head_on_pass_either_side_of_r1_plus_r2(offset_m: float, expected: int) -> None:
    """Two vehicles pass head-on at a lateral centre distance of r1 + r2 + offset."""
    gap = 2 * R + offset_m
    a = line((2.0, 10.0), (1.0, 0.0), 320)
    b = line((18.0, 10.0 + gap), (-1.0, 0.0), 320)
    mon = feed(SafetyMonitor(open_grid(), [1, 2], [R, R]), [a, b])
    assert counts(mon) == NONE | {"separation": expected}
    assert mon.min_separation_m == pytest.approx(gap, abs=1e-9)
    c = mon.counter("separation")
    if expected:
        assert c.first_vehicles == (1, 2) and c.vehicles == (1, 2)
        assert c.first_time_s == pytest.approx(8.0, abs=0.15)  # they meet at x = 10
        assert c.worst_depth_m == pytest.approx(-offset_m, abs=1e-9)
        assert mon.separation_pairs == {(1, 2)}
    else:
        assert c.first_time_s is None and c.vehicles == () and c.worst_depth_m == 0.0


def test_separation_is_three_dimensional() -> None:
    """Right above one another, 0.98 m apart vertically, is a violation; 1.02 m is not."""
    a = line((10.0, 10.0), (0.0, 0.0), 3, altitude_m=5.0)
    for dz, expected in ((0.98, 1), (1.02, 0)):
        b = line((10.0, 10.0), (0.0, 0.0), 3, altitude_m=5.0 + dz)
        mon = feed(SafetyMonitor(open_grid(), [1, 2], [R, R]), [a, b])
        assert mon.count("separation") == expected


def test_separation_limit_is_the_sum_of_two_different_radii() -> None:
    """r1 = 0.3, r2 = 0.7: 0.98 m apart touch (not max(r1, r2) = 0.7)."""
    for gap, expected in ((0.98, 1), (1.02, 0)):
        a = line((10.0, 10.0), (0.0, 0.0), 3)
        b = line((10.0 + gap, 10.0), (0.0, 0.0), 3)
        mon = feed(SafetyMonitor(open_grid(), [1, 2], [0.3, 0.7]), [a, b])
        assert mon.count("separation") == expected


def test_staying_in_contact_counts_once_and_coming_back_counts_again() -> None:
    mon = SafetyMonitor(open_grid(), [7, 9], [R, R])
    gaps = [1.5, 0.9, 0.9, 0.8, 0.9, 1.2, 1.5, 0.95, 0.95, 1.5]
    for k, g in enumerate(gaps):
        mon.step(k * DT_S, np.array([[5.0, 5.0, 3.0], [5.0 + g, 5.0, 3.0]]))
    c = mon.counter("separation")
    assert c.count == 2 and c.first_time_s == pytest.approx(DT_S)
    assert c.worst_depth_m == pytest.approx(0.2)
    assert [e.time_s for e in mon.events] == pytest.approx([DT_S, 7 * DT_S])
    assert mon.separation_pairs == {(7, 9)}


def test_pairs_are_counted_apart() -> None:
    """Three vehicles in a row 0.9 m apart: pairs (1, 2) and (2, 3) touch, (1, 3) not."""
    mon = SafetyMonitor(open_grid(), [1, 2, 3], [R, R, R])
    for k in range(4):
        mon.step(k * DT_S, np.array([[5.0, 5.0, 3.0], [5.9, 5.0, 3.0], [6.8, 5.0, 3.0]]))
    c = mon.counter("separation")
    assert c.count == 2 and c.vehicles == (1, 2, 3)
    assert mon.separation_pairs == {(1, 2), (2, 3)}


def test_inactive_vehicles_neither_start_nor_end_a_contact() -> None:
    """A vehicle on the ground (not active) is left out; one that stops being active
    while in contact is not counted again when it comes back still in contact."""
    mon = SafetyMonitor(open_grid(), [1, 2], [R, R])
    close = np.array([[5.0, 5.0, 3.0], [5.5, 5.0, 3.0]])
    mon.step(0.0, close, active=np.array([True, False]))
    assert mon.count("separation") == 0
    mon.step(0.1, close)
    mon.step(0.2, close, active=np.array([False, True]))
    mon.step(0.3, close)
    assert mon.count("separation") == 1


# --------------------------------------------------------------------------- static

@pytest.mark.parametrize(("offset_m", "expected"), [(-0.02, 1), (0.0, 0), (0.02, 0)])
def test_passing_a_wall_either_side_of_the_radius(offset_m: float, expected: int) -> None:
    """A vehicle flies along a wall (top edge at y = 10.5) at clearance radius + offset."""
    y = 10.5 + R + offset_m
    track = line((2.0, y), (1.0, 0.0), 320)
    mon = feed(SafetyMonitor(wall_grid(), [4], [R]), [track])
    assert counts(mon) == NONE | {"static": expected}
    if expected:
        c = mon.counter("static")
        assert c.first_vehicles == (4,) and c.worst_depth_m == pytest.approx(0.02, abs=1e-9)
        # the disc touches the wall's corner (8, 10.5) once x > 8 - sqrt(0.5² - 0.48²)
        assert c.first_time_s == pytest.approx(5.9, abs=DT_S / 2)


def test_two_walls_passed_are_two_static_events() -> None:
    occ = np.zeros((40, 40), dtype=bool)
    occ[20, 8:12] = True   # x in [4, 6)
    occ[20, 24:28] = True  # x in [12, 14)
    mon = feed(SafetyMonitor(Grid(occ, 0.5), [1], [R]), [line((1.0, 10.98), (1.0, 0.0), 340)])
    assert mon.count("static") == 2


def test_static_clearance_is_exact() -> None:
    grid = wall_grid()
    pts = np.array([[10.0, 11.0], [7.0, 10.25], [12.3, 11.1], [10.0, 10.2]])
    np.testing.assert_allclose(static_clearance_m(grid, pts, 1.0),
                               [0.5, 1.0, np.hypot(0.3, 0.6), 0.0])


# --------------------------------------------------------------------------- dynamic

@pytest.mark.parametrize(("offset_m", "expected"), [(-0.02, 1), (0.0, 0), (0.02, 0)])
def test_a_moving_obstacle_passing_either_side_of_r_plus_r_obstacle(offset_m: float,
                                                                    expected: int) -> None:
    hover = line((10.0, 10.0), (0.0, 0.0), 320)
    obstacle = line((2.0, 10.0 + 2 * R + offset_m), (1.0, 0.0), 320)
    mon = SafetyMonitor(open_grid(), [3], [R], [R], ["ball"])
    feed(mon, [hover], [obstacle])
    assert counts(mon) == NONE | {"dynamic": expected}
    if expected:
        c = mon.counter("dynamic")
        assert c.first_vehicles == (3,) and c.first_time_s == pytest.approx(8.0, abs=0.15)
        assert c.worst_depth_m == pytest.approx(0.02, abs=1e-3)
        assert mon.events[0].other == "obstacle ball"


def test_obstacle_contact_is_horizontal_and_uses_both_radii() -> None:
    """An obstacle disc (r = 0.8) 1.28 m from a vehicle (r = 0.5), however high the
    vehicle flies, touches; 1.32 m does not."""
    for gap, expected in ((1.28, 1), (1.32, 0)):
        mon = SafetyMonitor(open_grid(), [1], [R], [0.8])
        for k in range(3):
            mon.step(k * DT_S, np.array([[10.0, 10.0, 30.0]]), np.array([[10.0 + gap, 10.0]]))
        assert mon.count("dynamic") == expected


# --------------------------------------------------------------------------- geofence

@pytest.mark.parametrize(("offset_m", "expected"), [(-0.02, 1), (0.0, 0), (0.02, 0)])
def test_flying_along_the_map_edge_either_side_of_the_radius(offset_m: float,
                                                            expected: int) -> None:
    track = line((2.0, R + offset_m), (1.0, 0.0), 200)
    mon = feed(SafetyMonitor(open_grid(), [5], [R]), [track])
    assert counts(mon) == NONE | {"geofence": expected}
    if expected:
        c = mon.counter("geofence")
        assert c.first_time_s == 0.0 and c.first_vehicles == (5,)
        assert c.worst_depth_m == pytest.approx(0.02, abs=1e-9)


def test_out_and_back_in_twice_is_two_geofence_exits() -> None:
    mon = SafetyMonitor(open_grid(), [1], [R])
    for k, x in enumerate([1.0, 0.4, -0.3, 0.6, 1.0, 0.45, 1.0]):
        mon.step(k * DT_S, np.array([[x, 10.0, 2.0]]))
    c = mon.counter("geofence")
    assert c.count == 2 and c.worst_depth_m == pytest.approx(0.8)


def test_edge_distance_is_signed() -> None:
    np.testing.assert_allclose(edge_distance_m(open_grid(), np.array(
        [[10.0, 10.0], [0.2, 5.0], [5.0, 19.9], [-1.0, 5.0]])), [10.0, 0.2, 0.1, -1.0])


# --------------------------------------------------------------------------- the rest

def test_far_apart_and_clear_counts_nothing_and_reports_json() -> None:
    a = line((3.0, 3.0), (1.0, 1.0), 100)
    b = line((16.0, 3.0), (-1.0, 1.0), 100)
    mon = feed(SafetyMonitor(wall_grid(), [1, 2], [R, R], [R]), [a, b],
               [line((2.0, 18.0), (0.5, 0.0), 100)])
    assert counts(mon) == NONE and mon.events == []
    js = mon.to_json()
    assert list(js) == list(KINDS)
    assert js["separation"] == {"count": 0, "first_time_s": None, "first_vehicles": [],
                                "vehicles": [], "worst_depth_m": 0.0}


def test_bad_construction_is_refused() -> None:
    with pytest.raises(ConfigError):
        SafetyMonitor(open_grid(), [1, 2], [R])
    with pytest.raises(ConfigError):
        SafetyMonitor(open_grid(), [1, 1], [R, R])
    with pytest.raises(ConfigError):
        SafetyMonitor(open_grid(), [1], [R], tolerance_m=-1.0)
