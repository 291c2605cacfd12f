"""A vehicle takes a route around the vehicles holding still in its way ahead (arrived
ones, at their goals): the test just inside and just outside both radii plus the DWA's
margin, ahead and behind, and through the controller, with a detour short and long."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.controller import ControllerParams, SwarmController, VehicleSpec
from gcs.recovery import away_from, hovering, in_the_way
from links.clock import ManualClock
from links.statebus import MemoryStateBus
from planner.conflict import ConflictParams, FleetSnapshot
from planner.dwa import DwaParams
from planner.errors import ConfigError
from planner.global_planners import PLANNERS
from planner.types import Grid, Path
from tests.gcs.test_controller import fly, state

R, CLEAR = 0.4, 0.3
ROUTE = np.array([[2.0, 5.0], [12.0, 5.0], [12.0, 15.0]])
NEED = 2 * R + CLEAR


@pytest.mark.parametrize(("off_m", "blocks"), [(NEED - 0.01, True), (NEED + 0.01, False)])
def test_a_vehicle_beside_the_route_ahead_is_in_the_way_just_inside_both_radii_and_margin(
        off_m: float, blocks: bool) -> None:
    disc = [(8.0, 5.0 + off_m, R)]
    assert in_the_way(ROUTE, 3.0, 8.0, R, disc, CLEAR) is blocks
    # round the corner: off the second leg
    assert in_the_way(ROUTE, 3.0, 12.0, R, [(12.0 - off_m, 8.0, R)], CLEAR) is blocks


@pytest.mark.parametrize(("s_m", "blocks"), [(2.5, True), (1.5, False), (6.5, False)])
def test_only_the_stretch_ahead_counts(s_m: float, blocks: bool) -> None:
    """A vehicle on the route at x = 10 (arc length 8 m), and 5 m looked ahead: in the
    way from 2.5 m along (the stretch ends at x = 9.5, within its reach of 1.1 m), not
    from 1.5 m (it ends at x = 8.5); and one at x = 7, 1.5 m behind the stretch from
    6.5 m (x = 8.5 on), is not."""
    disc = [(10.0, 5.0, R)]
    if s_m == 6.5:
        disc = [(7.0, 5.0, R)]  # behind: 1.5 m back
    assert in_the_way(ROUTE, s_m, 5.0, R, disc, CLEAR) is blocks


@pytest.mark.parametrize(("off_m", "kept"), [(2 * R + 2.0 - 0.01, False),
                                             (2 * R + 2.0 + 0.01, True)])
def test_only_those_beyond_both_radii_and_the_clearance_count(off_m: float,
                                                              kept: bool) -> None:
    assert (away_from([(12.0 - off_m, 15.0, R)], (12.0, 15.0), R, 2.0) != []) is kept
    assert not in_the_way(ROUTE, 0.0, 20.0, R, [], CLEAR)


def _snap(stalled: list[bool], drift_m: list[float]) -> FleetSnapshot:
    n = len(stalled)
    traj = np.zeros((n, 5, 2))
    for i, d in enumerate(drift_m):
        traj[i, :, 0] = 3.0 * i + np.linspace(0.0, d, 5)
    return FleetSnapshot(np.arange(1, n + 1, dtype=np.int64), traj[:, 0].copy(), np.zeros(n),
                         np.full(n, R), np.full(n, 2.0), traj, 0.1,
                         np.array(stalled, dtype=bool))


def test_hovering_is_this_stations_arrived_and_the_others_stalled_and_still() -> None:
    """Ids 1, 2 are this station's (1 arrived, 2 not, though stalled: waiting); 3, 4, 5
    another's: 3 stalled and still, 4 stalled but drifting 0.3 m over its trajectory,
    5 moving."""
    snap = _snap([True, True, True, True, False], [0.0, 0.0, 0.05, 0.3, 0.0])
    got = hovering(snap, {1: True, 2: False})
    assert sorted(got) == [1, 3]
    assert got[3] == (6.0, 0.0, R)


DWA = DwaParams(max_speed_m_s=1.5)


def _fly_past_an_arrived_one(grid: Grid, around_m: float, detour_m: float = 4.0,
                             at_x: float = 15.0, seconds: float = 8.0, at_y: float = 10.0
                             ) -> SwarmController:
    """Vehicle 2 arrived at (at_x, at_y), by vehicle 1's route from (2, 10) to (28, 10)."""
    routes = {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0),
              2: Path(np.array([[at_x, at_y], [at_x, at_y]]), 0, 0.0)}
    specs = [VehicleSpec(1, (28.0, 10.0), radius_m=R), VehicleSpec(2, (at_x, at_y), radius_m=R)]
    params = ControllerParams(dwa=DWA, conflict=ConflictParams(fleet_max_speed_m_s=1.5),
                              around_hovering_m=around_m, around_detour_m=detour_m)
    ctl = SwarmController(grid, routes, specs, params,
                          MemoryStateBus(ManualClock(), lease_s=1.0),
                          planner=PLANNERS.create("jps"), plan_grid=grid.inflated(R + 0.1))
    fly(ctl, {1: state(1, 0.0, 2.0, 10.0), 2: state(2, 0.0, at_x, at_y)}, seconds, {1})
    return ctl


def _least_to(route: Path, x: float, y: float) -> float:
    wp = np.asarray(route.waypoints_m)[:, :2]
    t = np.linspace(0.0, 1.0, 200)[:, None]
    pts = np.concatenate([a + (b - a) * t for a, b in zip(wp[:-1], wp[1:], strict=True)])
    return float(np.min(np.hypot(pts[:, 0] - x, pts[:, 1] - y)))


def test_a_vehicle_takes_a_route_around_an_arrived_one_before_it_gets_there() -> None:
    grid = Grid(np.zeros((40, 60), dtype=bool), 0.5, name="open")
    ctl = _fly_past_an_arrived_one(grid, 8.0)
    s = ctl.status[1]
    assert s.replans == 1
    assert _least_to(s.route, 15.0, 10.0) > NEED
    assert s.route.length_m <= 26.0 + 4.0
    # without the look ahead, the route stays through it
    off = _fly_past_an_arrived_one(grid, 0.0)
    assert off.status[1].replans == 0 and _least_to(off.status[1].route, 15.0, 10.0) < 0.1


def test_no_route_around_one_when_the_detour_is_too_long() -> None:
    """The arrived vehicle in a 2 m corridor through a wall; the way round is the other
    corridor, 5 m north: some 10 m longer, over the 4 m allowed (kept at 12 m)."""
    occ = np.zeros((40, 60), dtype=bool)  # 0.5 m cells, 30 x 20 m
    occ[:, 20:40] = True  # a wall from x = 10 to 20 m ...
    occ[18:22, 20:40] = False  # ... with a 2 m corridor at y = 9..11 (on the route)
    occ[28:34, 20:40] = False  # ... and a 3 m one at y = 14..17
    grid = Grid(occ, 0.5, name="two-corridors")
    assert _fly_past_an_arrived_one(grid, 8.0).status[1].replans == 0
    ctl = _fly_past_an_arrived_one(grid, 8.0, detour_m=12.0)
    assert ctl.status[1].replans == 1
    wp = np.asarray(ctl.status[1].route.waypoints_m)
    assert np.max(wp[:, 1]) > 13.5 and math.isclose(float(wp[-1, 0]), 28.0)


@pytest.mark.parametrize("name", ["around_hovering_m", "around_detour_m"])
@pytest.mark.parametrize("value", [-0.1, math.inf, math.nan])
def test_the_look_ahead_and_the_detour_are_checked(name: str, value: float) -> None:
    with pytest.raises(ConfigError, match=name):
        ControllerParams(**{name: value})


@pytest.mark.parametrize(("at_x", "replans"), [(28.0 - 2 * R - 2.0 - 0.1, 1),
                                               (28.0 - 2 * R - 2.0 + 0.1, 0)])
def test_one_about_the_goal_is_left_to_make_way(at_x: float, replans: int) -> None:
    """Within both radii and ``landing_m`` of the goal an arrived vehicle steps aside for
    one landing (gcs.recovery.make_way): no route around it (routed around, the ring of
    arrived vehicles about a goal fenced it in)."""
    grid = Grid(np.zeros((40, 60), dtype=bool), 0.5, name="open")
    ctl = _fly_past_an_arrived_one(grid, 8.0, at_x=at_x, seconds=17.0)
    assert ctl.status[1].replans == replans


@pytest.mark.parametrize(("off_m", "replans"), [(2 * R - 0.05, 1), (2 * R + 0.05, 0)])
def test_only_one_on_the_route_is_routed_around(off_m: float, replans: int) -> None:
    """Just inside both radii of the route, vehicle 1 takes a route around it; just
    outside, it flies by it on the DWA."""
    grid = Grid(np.zeros((40, 60), dtype=bool), 0.5, name="open")
    ctl = _fly_past_an_arrived_one(grid, 8.0, at_y=10.0 + off_m)
    assert ctl.status[1].replans == replans
