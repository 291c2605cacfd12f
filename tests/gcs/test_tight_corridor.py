"""A route through a corridor one cell wide at 1 m cells leaves the vehicle centimetres
either side: the recovery must follow the route itself, not cut its corners."""

from __future__ import annotations

import numpy as np

from gcs.sim import Scenario, SimVehicle, simulate
from gcs.stress import StressOptions, _params
from planner.types import Grid


def _staircase() -> Grid:
    """A corridor one 1 m cell wide that turns eight times, in a block of rock."""
    occ = np.ones((12, 12), dtype=bool)
    x, y = 1, 1
    occ[y, x] = False
    for step in range(8):
        for _ in range(2 if step else 1):
            if step % 2 == 0:
                x += 1
            else:
                y += 1
            occ[y, x] = False
    return Grid(occ, 1.0, name="staircase")


def test_a_vehicle_threads_a_one_cell_staircase_without_touching_it() -> None:
    grid = _staircase()
    free = np.argwhere(~grid.occupancy)
    (sy, sx), (gy, gx) = free[0], free[-1]
    sc = Scenario("staircase", grid, (SimVehicle(1, (sx + 0.5, sy + 0.5),
                                                 (gx + 0.5, gy + 0.5), 2.0, 0.4),),
                  controller=_params(StressOptions()), planner="jps-los", time_limit_s=240.0)
    res = simulate(sc)
    assert res.static_contacts == 0 and res.geofence_exits == 0
    assert res.arrived[1], f"stuck at {res.positions[-1, 0, :2]}"


def test_a_vehicle_come_to_rest_just_outside_the_margin_at_a_pillar_may_move_on() -> None:
    """A state met in ``swarm stress``'s pillars-6: a vehicle at rest at a pillar's corner,
    its disc 0.0508 m from it (just outside the 0.05 m margin, within a quarter of it).
    The shield used to refuse every move there but straight away (any other one dips
    below the margin between two samples) and the vehicle hovered for good; now it may
    move along its way round the corner, never closer than a quarter of the margin. (On
    the exact field that state is 0.073 m out: the state here is 0.0224 m closer in,
    0.0507 m by the field, 0.0511 m exact.)"""
    import dataclasses

    from gcs.stress import FAMILIES
    from planner.fields import fine_distance_field
    from planner.safety import PASSED, StaticField, shield

    sc = FAMILIES["pillars"](6, StressOptions())
    grid = sc.grid
    field_m, cell_m = fine_distance_field(grid, max_cell_m=0.04, max_cells=6_000_000)
    field = StaticField(field_m, cell_m, grid.origin_m, grid.size_m)
    dwa = sc.controller.dwa
    params = dataclasses.replace(sc.controller.safety, command_period_s=dwa.control_dt_s,
                                 brake_accel_m_s2=dwa.brake_accel_m_s2)
    xy = np.array([[9.200751899067697, 13.017787554449201]])
    out, status, clear = shield(field, params, 1.5, xy, np.zeros((1, 2)),
                                np.array([[0.0, 0.4]]), np.array([0.4]))
    assert params.margin_m < clear[0] < 1.25 * params.margin_m
    assert int(status[0]) == PASSED and out[0, 1] == 0.4


def test_a_vehicle_flies_a_long_passage_fast_on_the_straight_and_slows_for_its_turn(
        ) -> None:
    """A 1.6 m corridor (a passage for a 0.4 m radius) 14 m long that turns a right
    angle: its lane owner flies straight along it, faster than the metre-ahead aim
    alone allows (1 m/s), and no faster than the corner speed into the turn."""
    from planner.grid import grid_from_polygons

    walls = [[[4, 0], [18, 0], [18, 4.2], [4, 4.2]],
             [[4, 5.8], [16.2, 5.8], [16.2, 22], [4, 22]],
             [[17.8, 5.8], [18, 5.8], [18, 22], [17.8, 22]]]
    grid = grid_from_polygons(walls, (22.0, 22.0), 0.1)
    sc = Scenario("bend", grid, (SimVehicle(1, (1.5, 5.0), (17.0, 21.0), 2.0, 0.4),),
                  controller=_params(StressOptions()), planner="jps-los", time_limit_s=120.0)
    res = simulate(sc, record_every=1)
    assert res.static_contacts == 0 and res.geofence_exits == 0 and res.arrived[1]
    xy = res.positions[:, 0, :2]
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) / np.diff(res.times_s)
    straight = (xy[1:, 0] > 6.0) & (xy[1:, 0] < 12.0) & (np.abs(xy[1:, 1] - 5.0) < 0.4)
    assert straight.any() and speed[straight].max() > 1.3  # the fleet's v_max is 1.5
    # from the turn's lead (a metre before it) into the turn, the corner speed and a
    # little overshoot (before the lead it brakes down to it: 1.3 m/s 0.3 m before it)
    corner = (xy[1:, 0] > 16.0) & (xy[1:, 0] < 16.6) & (xy[1:, 1] < 5.5)
    assert corner.any() and speed[corner].max() < 1.2
