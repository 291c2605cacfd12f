"""SwarmController: bus-only perception, intents, limits, arrival and recovery."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.controller import ControllerParams, SwarmController, VehicleSpec
from gcs.recovery import count_spin, mark_discs
from links.clock import ManualClock
from links.statebus import MemoryStateBus
from planner.conflict import ConflictParams
from planner.dwa import DwaParams
from planner.errors import ConfigError
from planner.types import Grid, Intent, Neighbour, Path, VehicleState

DWA = DwaParams(max_speed_m_s=1.5)
PARAMS = ControllerParams(dwa=DWA, conflict=ConflictParams(fleet_max_speed_m_s=1.5))


def open_grid(w: int = 30, h: int = 20) -> Grid:
    return Grid(np.zeros((h, w), dtype=bool), 1.0, name="open")


def state(vid: int, t: float, x: float, y: float, vx: float = 0.0, vy: float = 0.0,
          alt: float = 2.0) -> VehicleState:
    return VehicleState(vid, t, (y, x, -alt), (vy, vx, 0.0),
                        yaw_rad=math.atan2(vx, vy) if (vx or vy) else 0.0)


class HidingBus:
    """A MemoryStateBus that never delivers some vehicles (a fault in the bus)."""

    def __init__(self, bus: MemoryStateBus, hidden: set[int]) -> None:
        self.bus, self.hidden = bus, hidden

    def publish(self, st: VehicleState, intent: Intent | None = None) -> None:
        self.bus.publish(st, intent)

    def neighbours(self, own_id: int) -> list[Neighbour]:
        return [n for n in self.bus.neighbours(own_id) if n.state.vehicle_id not in self.hidden]


def head_on(bus: object) -> tuple[SwarmController, dict[int, VehicleState]]:
    routes = {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0),
              2: Path(np.array([[28.0, 10.0], [2.0, 10.0]]), 0, 0.0)}
    specs = [VehicleSpec(1, (28.0, 10.0), 2.0, 0.5), VehicleSpec(2, (2.0, 10.0), 2.0, 0.5)]
    ctl = SwarmController(open_grid(), routes, specs, PARAMS, bus)  # type: ignore[arg-type]
    states = {1: state(1, 0.0, 12.0, 10.0, vx=1.5), 2: state(2, 0.0, 18.0, 10.0, vx=-1.5)}
    return ctl, states


def test_publishes_state_and_intent_along_the_route() -> None:
    bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    ctl, states = head_on(bus)
    ctl.tick(states, 0.0)
    seen = {n.state.vehicle_id: n for n in bus.neighbours(-1)}
    assert set(seen) == {1, 2}
    intent = seen[1].intent
    assert intent is not None and intent.time_s == 0.0 and intent.radius_m == 0.5
    traj = np.asarray(intent.trajectory_ned_m)
    assert len(traj) == ctl.intent_steps + 1
    assert traj[0] == pytest.approx([10.0, 12.0, -2.0])  # NED: north = y, east = x
    assert np.all(np.diff(traj[:, 1]) > 0)  # heading east along its route
    assert np.allclose(traj[:, 0], 10.0)


def test_vehicles_learn_each_other_only_through_the_bus() -> None:
    """The same ground truth, but vehicle 2 missing from the bus: 1 does not react to it."""
    full = MemoryStateBus(ManualClock(), lease_s=1.0)
    ctl, states = head_on(full)
    sp_seen = ctl.tick(states, 0.0)[1]
    hidden = HidingBus(MemoryStateBus(ManualClock(), lease_s=1.0), {2})
    ctl2, states2 = head_on(hidden)
    sp_blind = ctl2.tick(states2, 0.0)[1]
    # blind: straight on at speed; seeing 2 head-on 6 m ahead: it turns right and/or slows
    assert sp_blind.velocity_ned_m_s[0] == pytest.approx(0.0, abs=1e-9)
    assert sp_blind.velocity_ned_m_s[1] > 1.4
    assert ctl2.last_conflicts == 0
    assert ctl.last_conflicts == 1
    assert sp_seen.velocity_ned_m_s != pytest.approx(sp_blind.velocity_ned_m_s)
    assert sp_seen.yaw_rate_rad_s is not None and sp_seen.yaw_rate_rad_s > 0  # NED: right


def test_baseline_mode_applies_no_rules() -> None:
    from dataclasses import replace

    bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    routes = {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0),
              2: Path(np.array([[28.0, 10.0], [2.0, 10.0]]), 0, 0.0)}
    specs = [VehicleSpec(1, (28.0, 10.0)), VehicleSpec(2, (2.0, 10.0))]
    ctl = SwarmController(open_grid(), routes, specs, replace(PARAMS, mode="dwa-jps"), bus)
    ctl.tick({1: state(1, 0.0, 12.0, 10.0, vx=1.5), 2: state(2, 0.0, 18.0, 10.0, vx=-1.5)},
             0.0)
    assert ctl.last_conflicts == 0 and ctl.conflict_ticks == 0


class SpyBus:
    """Delivers the bus's neighbours wrapped so that every read of an intent is counted,
    and records what is published."""

    class Seen:
        def __init__(self, nb: Neighbour, spy: SpyBus) -> None:
            self.state, self.stale, self._nb, self._spy = nb.state, nb.stale, nb, spy

        @property
        def intent(self) -> Intent | None:
            self._spy.intent_reads += 1
            return self._nb.intent

    def __init__(self, bus: MemoryStateBus) -> None:
        self.bus, self.intent_reads = bus, 0
        self.published: list[Intent | None] = []

    def publish(self, st: VehicleState, intent: Intent | None = None) -> None:
        self.published.append(intent)
        self.bus.publish(st, intent)

    def neighbours(self, own_id: int) -> list[Neighbour]:
        return [self.Seen(n, self) for n in self.bus.neighbours(own_id)]  # type: ignore[misc]


@pytest.mark.parametrize("mode, isolated", [("dwa-jps", True), ("dwa-jps-coop", False),
                                            ("conflict", False)])
def test_the_papers_baseline_exchanges_nothing_but_measured_states(
        mode: str, isolated: bool) -> None:
    """The paper's dwa-jps publishes no intent and never reads one, although the bus
    carries another vehicle's (published by a cooperative controller); the cooperative
    modes read them."""
    from dataclasses import replace

    bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    other = SwarmController(open_grid(), {2: Path(np.array([[28.0, 10.0], [2.0, 10.0]]), 0,
                                                   0.0)},
                            [VehicleSpec(2, (2.0, 10.0), 2.0, 0.5)], PARAMS, bus)
    spy = SpyBus(bus)
    ctl = SwarmController(open_grid(), {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0,
                                                 0.0)},
                          [VehicleSpec(1, (28.0, 10.0), 2.0, 0.5)],
                          replace(PARAMS, mode=mode), spy)  # type: ignore[arg-type]
    for k in range(5):
        t = 0.1 * k
        other.tick({2: state(2, t, 18.0 - 1.5 * t, 10.0, vx=-1.5)}, t)
        ctl.tick({1: state(1, t, 12.0 + 1.5 * t, 10.0, vx=1.5)}, t)
    assert any(nb.intent is not None for nb in bus.neighbours(1))  # the bus has one
    if isolated:
        assert spy.intent_reads == 0 and spy.published == [None] * 5
    else:
        assert spy.intent_reads > 0 and all(i is not None for i in spy.published)


def test_setpoints_stay_within_the_limits() -> None:
    bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    ctl, states = head_on(bus)
    states[1] = state(1, 0.0, 12.0, 10.0, vx=1.5, alt=0.0)  # far below its altitude
    sps = ctl.tick(states, 0.0)
    for sp in sps.values():
        north, east, down = sp.velocity_ned_m_s
        assert math.hypot(north, east) <= DWA.max_speed_m_s + 1e-9
        assert abs(down) <= DWA.max_climb_rate_m_s + 1e-9
        assert sp.yaw_rate_rad_s is not None
        assert abs(sp.yaw_rate_rad_s) <= DWA.max_yaw_rate_rad_s + 1e-9
    assert sps[1].velocity_ned_m_s[2] == pytest.approx(-DWA.max_climb_rate_m_s)  # climbs


def fly(ctl: SwarmController, states: dict[int, VehicleState], seconds: float,
        moving: set[int]) -> dict[int, VehicleState]:
    """Perfect velocity tracking of the setpoints for the ``moving`` vehicles."""
    dt = ctl.params.dwa.control_dt_s
    t = next(iter(states.values())).time_s
    for _ in range(int(round(seconds / dt))):
        sps = ctl.tick(states, t)
        t += dt
        new = {}
        for vid, st in states.items():
            n, e, d = st.position_ned_m
            if vid in moving and vid in sps:
                vn, ve, vd = sps[vid].velocity_ned_m_s
                new[vid] = VehicleState(vid, t, (n + vn * dt, e + ve * dt, d + vd * dt),
                                        (vn, ve, vd))
            else:
                new[vid] = VehicleState(vid, t, st.position_ned_m)
        states = new
        if all(ctl.status[v].arrived for v in moving):
            break
    return states


def test_arrival_is_latched_and_the_vehicle_hovers() -> None:
    bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    route = {1: Path(np.array([[2.0, 10.0], [8.0, 10.0]]), 0, 0.0)}
    ctl = SwarmController(open_grid(), route, [VehicleSpec(1, (8.0, 10.0))], PARAMS, bus)
    states = fly(ctl, {1: state(1, 0.0, 2.0, 10.0)}, 30.0, {1})
    st = ctl.status[1]
    assert st.arrived and st.arrival_time_s is not None
    n, e, _ = states[1].position_ned_m
    assert math.hypot(e - 8.0, n - 10.0) <= DWA.goal_tolerance_m + 0.15
    sp = ctl.tick(states, states[1].time_s)[1]
    assert sp.velocity_ned_m_s[:2] == (0.0, 0.0)
    intent = {nb.state.vehicle_id: nb.intent for nb in bus.neighbours(-1)}[1]
    assert intent is not None and intent.stalled


def test_a_vehicle_blocked_on_its_route_replans_around_the_blocker() -> None:
    """Vehicle 2 hovers in the middle of the narrow corridor on vehicle 1's route, too
    narrow to pass it: 1 stops in front of it (no DWA arc makes progress), then gets a
    new route from where it is, with 2 marked, through the other corridor."""
    from planner.global_planners import PLANNERS

    occ = np.zeros((40, 60), dtype=bool)  # 0.5 m cells, 30 x 20 m
    occ[:, 20:40] = True  # a wall from x = 10 to 20 m ...
    occ[18:22, 20:40] = False  # ... with a 2 m corridor at y = 9..11 (on the route)
    occ[28:34, 20:40] = False  # ... and a 3 m one at y = 14..17
    grid = Grid(occ, 0.5, name="two-corridors")
    plan_grid = grid.inflated(0.6)
    routes = {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0),
              2: Path(np.array([[15.0, 10.0], [15.0, 10.0]]), 0, 0.0)}
    specs = [VehicleSpec(1, (28.0, 10.0)), VehicleSpec(2, (15.0, 10.0))]
    params = ControllerParams(dwa=DWA, stall_time_s=3.0, replan_cooldown_s=3.0,
                              conflict=ConflictParams(fleet_max_speed_m_s=1.5),
                              mode="dwa-jps-coop")  # replanning: not the paper's baseline
    bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    ctl = SwarmController(grid, routes, specs, params, bus, planner=PLANNERS.create("jps"),
                          plan_grid=plan_grid)
    stuck = fly(ctl, {1: state(1, 0.0, 2.0, 10.0), 2: state(2, 0.0, 15.0, 10.0)}, 10.0, {1})
    n, e, _ = stuck[1].position_ned_m
    assert 11.0 < e < 14.0 and 9.0 < n < 11.0  # held in front of the blocker
    assert ctl.status[1].replans == 0 and not ctl.status[1].arrived
    fly(ctl, stuck, 80.0, {1})
    assert ctl.status[1].arrived
    assert ctl.status[1].replans >= 1
    wp = np.asarray(ctl.status[1].route.waypoints_m)
    # the replanned route keeps clear of the blocker
    seg = np.linspace(0, 1, 50)
    pts = np.concatenate([a + (b - a) * seg[:, None] for a, b in zip(wp[:-1], wp[1:],
                                                                     strict=True)])
    assert np.min(np.hypot(pts[:, 0] - 15.0, pts[:, 1] - 10.0)) > 0.9
    through_wall = pts[np.abs(pts[:, 0] - 15.0) < 0.5]
    assert len(through_wall) and np.all(through_wall[:, 1] > 13.5)  # the other corridor


def test_mark_discs_blocks_around_blockers_but_keeps_given_cells() -> None:
    grid = open_grid(10, 10)
    marked = mark_discs(grid, [(5.0, 5.0, 0.5)], 0.5, keep_free=[(5.2, 5.2)])
    assert marked.occupancy[4, 4] and marked.occupancy[4, 5]
    assert not marked.occupancy[5, 5]  # the kept cell
    assert not marked.occupancy[0, 0]


def test_mark_discs_blocks_exactly_the_cells_whose_centres_are_within_reach() -> None:
    rng = np.random.default_rng(3)
    occ = rng.random((23, 31)) < 0.1
    grid = Grid(occ, 0.5, origin_m=(-3.0, 2.0), name="random")
    discs = [(float(x), float(y), float(r)) for x, y, r in zip(
        rng.uniform(-5.0, 15.0, 12), rng.uniform(0.0, 16.0, 12), rng.uniform(0.1, 1.0, 12),
        strict=True)]
    marked = mark_discs(grid, discs, 0.4).occupancy
    rows, cols = np.mgrid[0:23, 0:31]
    cx, cy = -3.0 + (cols + 0.5) * 0.5, 2.0 + (rows + 0.5) * 0.5
    expected = occ.copy()
    for x, y, r in discs:  # some discs lie partly or wholly off the map
        expected |= np.hypot(cx - x, cy - y) <= r + 0.4
    np.testing.assert_array_equal(marked, expected)
    assert expected.sum() > occ.sum()


def test_params_and_routes_are_validated() -> None:
    with pytest.raises(ConfigError):
        ControllerParams(mode="orca")
    with pytest.raises(ConfigError):
        ControllerParams(stall_time_s=0.0)
    with pytest.raises(ConfigError):
        SwarmController(open_grid(), {}, [VehicleSpec(1, (1.0, 1.0))], PARAMS,
                        MemoryStateBus(ManualClock()))


def test_the_controller_commands_what_the_local_planner_would() -> None:
    """The controller's batched DWA is the LocalPlanner ``DwaPlanner`` run for the whole
    fleet: for one vehicle with a neighbour (first tick, no feed-forward), both give the
    same setpoint."""
    from dataclasses import replace

    from planner.dwa_planner import DwaPlanner

    bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    routes = {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0),
              2: Path(np.array([[28.0, 11.0], [2.0, 11.0]]), 0, 0.0)}
    specs = [VehicleSpec(1, (28.0, 10.0)), VehicleSpec(2, (2.0, 11.0))]
    params = replace(PARAMS, mode="dwa-jps", velocity_lag_s=0.0)
    ctl = SwarmController(open_grid(), routes, specs, params, bus)
    states = {1: state(1, 0.0, 12.0, 10.0, vx=1.2), 2: state(2, 0.0, 14.5, 11.0, vx=-1.2)}
    sps = ctl.tick(states, 0.0)
    planner = DwaPlanner(open_grid(), DWA, radius_m=0.5, altitude_m=2.0)
    for vid, other in ((1, 2), (2, 1)):
        nb = [n for n in bus.neighbours(vid) if n.state.vehicle_id == other]
        sp = planner.step(states[vid], routes[vid], nb, [])
        assert sps[vid].velocity_ned_m_s == pytest.approx(sp.velocity_ned_m_s, abs=1e-9)
        assert sps[vid].yaw_rate_rad_s == pytest.approx(sp.yaw_rate_rad_s, abs=1e-9)
    # and the neighbour mattered: alone, vehicle 1 would fly on at another velocity
    alone = planner.step(states[1], routes[1], [], [])
    assert alone.velocity_ned_m_s != pytest.approx(sps[1].velocity_ned_m_s, abs=1e-3)


def test_vehicles_far_enough_above_are_no_obstacle() -> None:
    """Head-on 3 m apart in the dwa-jps mode: at the same height vehicle 1 brakes or
    turns; 2 m below vehicle 2 (vertical separation 1 m) it flies on as if alone."""
    from dataclasses import replace

    def first_setpoint(alt2: float) -> tuple[float, float, float]:
        bus = MemoryStateBus(ManualClock(), lease_s=1.0)
        routes = {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0),
                  2: Path(np.array([[28.0, 10.0], [2.0, 10.0]]), 0, 0.0)}
        specs = [VehicleSpec(1, (28.0, 10.0), 2.0), VehicleSpec(2, (2.0, 10.0), alt2)]
        ctl = SwarmController(open_grid(), routes, specs,
                              replace(PARAMS, mode="dwa-jps", velocity_lag_s=0.0), bus)
        sps = ctl.tick({1: state(1, 0.0, 12.0, 10.0, vx=1.4),
                        2: state(2, 0.0, 15.0, 10.0, vx=-1.4, alt=alt2)}, 0.0)
        return sps[1].velocity_ned_m_s

    alone_bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    alone = SwarmController(open_grid(), {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0,
                                                  0.0)},
                            [VehicleSpec(1, (28.0, 10.0), 2.0)],
                            replace(PARAMS, mode="dwa-jps", velocity_lag_s=0.0), alone_bus)
    solo = alone.tick({1: state(1, 0.0, 12.0, 10.0, vx=1.4)}, 0.0)[1].velocity_ned_m_s
    assert first_setpoint(4.0)[:2] == pytest.approx(solo[:2], abs=1e-9)
    assert first_setpoint(2.0)[:2] != pytest.approx(solo[:2], abs=1e-3)


@pytest.mark.parametrize(("dead_m_s", "sideways_m_s", "expected_m_s"),
                         [(0.0, 0.1, -0.25), (0.15, 0.1, 0.0), (0.15, 0.14, 0.0),
                          (0.15, 0.3, -0.375)])
def test_the_lag_compensation_ignores_a_velocity_error_within_its_dead_band(
        dead_m_s: float, sideways_m_s: float, expected_m_s: float) -> None:
    """Flying east, the vehicle measured drifting north: the compensation asks for
    velocity_lag_s / control_dt_s (2.5) times the drift back, less the dead band; a
    drift within the dead band (velocity noise) is not answered."""
    from dataclasses import replace

    # a window as wide as the speed range (the plan does not depend on the measured
    # speed) and room above the speed limit (no clipping of the compensation)
    params = replace(PARAMS, lag_deadband_m_s=dead_m_s, lag_headroom=1.0,
                     dwa=replace(DWA, max_accel_m_s2=50.0, brake_accel_m_s2=50.0))

    def second_tick(east_m_s: float, north_m_s: float) -> tuple[float, float, float]:
        """(north, east command, planned speed) on the second tick, measured flying at
        (``north_m_s``, ``east_m_s``)."""
        bus = MemoryStateBus(ManualClock(), lease_s=1.0)
        routes = {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0)}
        ctl = SwarmController(open_grid(), routes, [VehicleSpec(1, (28.0, 10.0))], params,
                              bus)
        ctl.tick({1: state(1, 0.0, 5.0, 10.0, vx=1.0)}, 0.0)
        sp = ctl.tick({1: state(1, 0.1, 5.1, 10.0, vx=east_m_s, vy=north_m_s)}, 0.1)
        north, east, _ = sp[1].velocity_ned_m_s
        return north, east, ctl.status[1].speed_cmd_m_s

    plan = second_tick(1.0, 0.0)[2]
    # measured flying east at the plan: nothing to compensate
    assert second_tick(plan, 0.0) == pytest.approx((0.0, plan, plan), abs=1e-12)
    north, east, plan_sideways = second_tick(plan, sideways_m_s)
    assert plan_sideways == plan and east == pytest.approx(plan, abs=1e-12)
    assert north == pytest.approx(expected_m_s, abs=1e-9)


def test_the_lag_dead_band_is_validated() -> None:
    with pytest.raises(ConfigError, match="lag_deadband_m_s"):
        ControllerParams(lag_deadband_m_s=-0.1)


def _straight_on(ctl: SwarmController, speed_m_s: float) -> None:
    """Vehicle 1's local planner asks for ``speed_m_s`` straight on, whatever it sees."""
    plan = ctl.dwa.choose

    def straight_on(inp, plan=plan):  # type: ignore[no-untyped-def]
        out = plan(inp)
        out[0, :2] = (speed_m_s, 0.0)
        return out

    ctl.dwa.choose = straight_on  # type: ignore[method-assign]


@pytest.mark.parametrize(("gap_m", "east_m_s"), [(0.04, 0.0), (0.1, 0.1), (0.29, 0.48),
                                                 (0.31, 0.5)])
def test_no_branch_closes_a_gap_faster_than_the_pairs_barrier_allows(
        gap_m: float, east_m_s: float) -> None:
    """Whatever the local planner asks (here 0.5 m/s straight at a neighbour beyond both
    radii), the command closes in no faster than 4/s times half the gap beyond the
    shield's margin (0.05 m; the neighbour cooperates): none at all within the margin,
    cut at 0.1 and 0.29 m, untouched at 0.31 m; the paper's baseline, which exchanges
    nothing, keeps its own command."""
    from dataclasses import replace

    for mode in ("conflict", "dwa-jps"):
        bus = MemoryStateBus(ManualClock(), lease_s=1.0)
        routes = {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0),
                  2: Path(np.array([[12.0, 10.0], [12.0, 18.0]]), 0, 0.0)}
        specs = [VehicleSpec(1, (28.0, 10.0), 2.0, 0.5), VehicleSpec(2, (12.0, 18.0), 2.0, 0.5)]
        ctl = SwarmController(open_grid(), routes, specs, replace(PARAMS, mode=mode), bus)
        _straight_on(ctl, 0.5)
        states = {1: VehicleState(1, 0.0, (10.0, 10.0, -2.0), (0.0, 0.5, 0.0),
                                  yaw_rad=math.pi / 2),
                  2: VehicleState(2, 0.0, (10.0, 11.0 + gap_m, -2.0), (0.0, 0.0, 0.0))}
        assert ctl.shield_params.margin_m == pytest.approx(0.05)
        north, east, _ = ctl.tick(states, 0.0)[1].velocity_ned_m_s
        assert north == pytest.approx(0.0, abs=1e-12)
        assert east == pytest.approx(east_m_s if mode == "conflict" else 0.5)


def test_a_leader_flying_off_is_room_only_beyond_what_its_braking_takes_back() -> None:
    """0.2 m behind a leader, the follower's command (0.9 m/s straight at it) is cut as if
    the leader held still while the leader flies off slower than its braking takes back
    before the follower reacts (the shield's 2 m/s^2 over the 0.1 s command period and
    the 0.25 s response: 0.7 m/s); a faster leader gives the rest of its speed as room."""
    from dataclasses import replace

    def follow(leader_m_s: float) -> float:
        bus = MemoryStateBus(ManualClock(), lease_s=1.0)
        routes = {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0),
                  2: Path(np.array([[12.0, 10.0], [28.0, 12.0]]), 0, 0.0)}
        specs = [VehicleSpec(1, (28.0, 10.0), 2.0, 0.5), VehicleSpec(2, (28.0, 12.0), 2.0, 0.5)]
        ctl = SwarmController(open_grid(), routes, specs, replace(PARAMS, velocity_lag_s=0.0),
                              bus)
        assert ctl.barrier.credit_drop_m_s == pytest.approx(0.7)
        _straight_on(ctl, 0.9)
        states = {1: VehicleState(1, 0.0, (10.0, 10.0, -2.0), (0.0, 0.9, 0.0),
                                  yaw_rad=math.pi / 2),
                  2: VehicleState(2, 0.0, (10.0, 11.2, -2.0), (0.0, leader_m_s, 0.0),
                                  yaw_rad=math.pi / 2)}
        return float(ctl.tick(states, 0.0)[1].velocity_ned_m_s[1])

    still = follow(0.0)
    assert still < 0.5  # cut: 0.2 m behind a leader holding still
    assert follow(0.6) == pytest.approx(still, abs=1e-9)
    dead = PARAMS.lag_deadband_m_s
    assert follow(1.5) == pytest.approx(min(0.9, still + 1.5 - dead - 0.7), abs=1e-9)


def _circling(mode: str) -> tuple[list[tuple[float, float, float]], SwarmController]:
    """One vehicle whose local planner always asks for a tight right turn (the orbit a
    unicycle's window can hold it in), flown for 20 s by perfect tracking of the
    setpoints: (time, east, north) of every tick, and the controller."""
    from dataclasses import replace

    bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    routes = {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0)}
    ctl = SwarmController(open_grid(), routes, [VehicleSpec(1, (28.0, 10.0), 2.0, 0.4)],
                          replace(PARAMS, mode=mode, velocity_lag_s=0.0), bus)
    plan = ctl.dwa.choose

    def round_and_round(inp, plan=plan):  # type: ignore[no-untyped-def]
        out = plan(inp)
        out[0, :2] = (1.0, -1.5)
        return out

    ctl.dwa.choose = round_and_round  # type: ignore[method-assign]
    x, y, vx, vy, track = 4.0, 10.0, 1.0, 0.0, []
    for step in range(200):
        t = 0.1 * step
        north, east, _ = ctl.tick({1: state(1, t, x, y, vx=vx, vy=vy)}, t)[1].velocity_ned_m_s
        vx, vy = east, north
        x, y = x + 0.1 * vx, y + 0.1 * vy
        track.append((t, x, y))
    return track, ctl


def test_a_vehicle_gone_round_a_full_circle_flies_straight_along_its_route() -> None:
    """Circling at 1.5 rad/s, the first full turn takes 4.2 s: until then the commands
    are the local planner's (the vehicle comes back where it was); then it flies
    straight along its route, east, until a metre closer to its goal, when the local
    planner has it again. A planner that only ever circles still gets it on its way."""
    track, ctl = _circling("conflict")
    at = {round(t, 1): (x, y) for t, x, y in track}
    assert math.dist(at[0.0], at[4.0]) < 1.0  # round once, nowhere
    straight = [(x, y) for t, x, y in track if 4.8 <= t <= 5.2]
    assert all(b[0] - a[0] > 0.05 and abs(b[1] - a[1]) < 0.02
               for a, b in zip(straight, straight[1:], strict=False))  # east along the route
    assert at[19.9][0] - at[0.0][0] > 3.0  # round again, and on again
    assert ctl.status[1].unloop_until_s > 0.0


def test_the_papers_baseline_keeps_its_dwa_round_the_circle() -> None:
    track, ctl = _circling("dwa-jps")
    xs = [x for _, x, _ in track]
    assert max(xs) - min(xs) < 2.0  # it never leaves the circle (that is the baseline)
    assert ctl.status[1].unloop_until_s == -math.inf


@pytest.mark.parametrize(("turn_deg", "goal_m", "straight"), [
    (359.0, 10.0, False), (361.0, 10.0, True),   # a full turn, at speed, no closer
    (361.0, 9.65, False),                         # closer by more than stall_progress_m
    (361.0, 9.75, True)])                         # closer, but by less
def test_a_full_turn_without_getting_closer_to_the_goal_is_a_loop(
        turn_deg: float, goal_m: float, straight: bool) -> None:
    bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    routes = {1: Path(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0)}
    ctl = SwarmController(open_grid(), routes, [VehicleSpec(1, (28.0, 10.0))], PARAMS, bus)
    s = ctl.status[1]
    n = 100
    for k in range(n + 1):
        theta = -math.radians(turn_deg) * k / n
        count_spin(s, theta, 1.0, 0.1 * k, 10.0 if k < n else goal_m, PARAMS)
    assert (s.unloop_until_s > 0.0) is straight
    # turning on the spot (below 0.3 m/s) is no loop, however far
    s2 = ctl.status[1]
    s2.spin_rad, s2.unloop_until_s, s2.last_theta_rad = 0.0, -math.inf, None
    for k in range(400):
        count_spin(s2, -0.1 * k, 0.2, 0.1 * k, 10.0, PARAMS)
    assert s2.unloop_until_s == -math.inf


def _hovering_at_the_edge(jitter_m: float) -> SwarmController:
    """A vehicle (radius 0.4 m) hovering at (15, 0.57), 0.17 m beyond its radius from the
    map's edge, its reports jittering by ``jitter_m`` per axis for 4 s."""
    rng = np.random.default_rng(3)
    bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    here = (15.0, 0.57)
    ctl = SwarmController(open_grid(), {1: Path(np.array([here, here]), 0, 0.0)},
                          [VehicleSpec(1, here, 2.0, 0.4)], PARAMS, bus)
    for k in range(40):
        ex, ey = rng.normal(0, jitter_m, 2) if jitter_m else (0.0, 0.0)
        ctl.tick({1: state(1, 0.1 * k, here[0] + ex, here[1] + ey)}, 0.1 * k)
    return ctl


def test_the_shield_keeps_a_jittery_positions_noise_clear_on_top_of_its_margin() -> None:
    """With reports jittering by 0.05 m per axis the controller flies on their mean over
    a second (10 reports: 0.05 / sqrt(10) m of error left), and the shield keeps two
    standard deviations of that error on top of its margin (none with clean reports):
    the fastest command it passes towards the map's edge is slower, the way away from
    the edge passes alike."""
    clean, noisy = _hovering_at_the_edge(0.0), _hovering_at_the_edge(0.05)
    assert clean.own.allowance_m[1] == pytest.approx(0.0, abs=1e-9)
    assert noisy.own.smoother.jitter_m(1) == pytest.approx(0.05, rel=0.35)
    assert noisy.own.smoother.sigma_m(1) == pytest.approx(0.05 / math.sqrt(10), rel=0.35)
    assert noisy.own.allowance_m[1] == pytest.approx(2.0 * noisy.own.smoother.sigma_m(1))
    speeds = np.arange(0.0, 1.0, 0.01)

    def fastest(ctl: SwarmController) -> float:
        passes = ctl._shield_check(state(1, 4.0, 15.0, 0.57), 0.4)
        return max(float(s) for s in speeds if passes(0.0, -float(s)))

    assert 0.0 <= fastest(noisy) < fastest(clean) - 0.05
    for ctl in (clean, noisy):
        assert ctl._shield_check(state(1, 4.0, 15.0, 0.57), 0.4)(0.0, 0.5)


def test_the_fleet_is_perceived_and_published_at_its_smoothed_positions() -> None:
    """What the controller publishes for a vehicle with jittering reports is the smoothed
    position: nearer the truth than the reports, by about the square root of the window;
    clean reports are published as they are."""
    for noise in (0.0, 0.05):
        rng = np.random.default_rng(5)
        bus = MemoryStateBus(ManualClock(), lease_s=1.0)
        here = (15.0, 10.0)
        ctl = SwarmController(open_grid(), {1: Path(np.array([here, here]), 0, 0.0)},
                              [VehicleSpec(1, here, 2.0, 0.4)], PARAMS, bus)
        raw_err, pub_err = [], []
        for k in range(100):
            ex, ey = rng.normal(0, noise, 2) if noise else (0.0, 0.0)
            ctl.tick({1: state(1, 0.1 * k, here[0] + ex, here[1] + ey)}, 0.1 * k)
            north, east, _ = bus.neighbours(-1)[0].state.position_ned_m
            if k >= 20:
                raw_err.append(math.hypot(ex, ey))
                pub_err.append(math.hypot(east - here[0], north - here[1]))
        if noise:
            assert float(np.mean(pub_err)) < 0.5 * float(np.mean(raw_err))
        else:
            assert max(pub_err) == 0.0
