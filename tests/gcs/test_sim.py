"""Scenario tests on the in-process simulator (same controller as ``swarm run``)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gcs import sim
from gcs.cli import sim as simcmd
from gcs.controller import ControllerParams
from gcs.mission import ObstacleSpec
from gcs.plot import vehicle_colour
from gcs.sim import Scenario, SimVehicle, load_scenario, plan_routes, simulate
from links.clock import ManualClock
from links.statebus import MemoryStateBus
from planner.errors import ConfigError
from planner.types import Grid, Intent, Neighbour, VehicleState
from tests.images import assert_png_shows

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def assert_safe_and_arrived(result: sim.SimResult) -> None:
    s = result.summary()
    assert result.arrival_rate == 1.0, s
    assert result.violations == 0, s
    assert result.obstacle_contacts == 0 and result.static_contacts == 0, s
    assert result.makespan_s is not None and not result.deadlocked, s
    if result.n_vehicles > 1:
        radii = 2 * 0.4
        assert result.min_separation_m >= radii, s


@pytest.mark.parametrize("name", ["headon_2", "crossing3_19", "overtaking_2", "dynamic_38",
                                  "antipodal_8"])
def test_scenarios_arrive_without_violations(name: str) -> None:
    result = simulate(load_scenario(SCENARIOS / f"{name}.toml"))
    assert_safe_and_arrived(result)
    # the flown paths stay close to the planned lengths (no wandering)
    assert result.length_ratio < 1.3


def test_dynamic_obstacles_really_cross_the_route() -> None:
    """The dynamic scenario is not trivially safe: with the obstacles hidden from the
    controller the same flight touches one, so the DWA's predictions keep it clear."""
    sc = load_scenario(SCENARIOS / "dynamic_38.toml")
    assert_safe_and_arrived(simulate(sc))
    blind = simulate(sc, sense_obstacles=False)
    assert blind.obstacle_contacts >= 1


def test_baseline_dwa_jps_head_on_is_trapped_and_the_coop_variant_replans_out() -> None:
    """The paper says DWA without the conflict rules gets trapped head-on. The paper's
    baseline (no information exchange, no recovery) stops facing the other and stays:
    both deadlocked, nobody hit. Our cooperative variant gets out only by the stall
    recovery (held still against each other, the higher id backs away), later than with
    the rules, which pass at once; neither needs a replan. (The simulation is
    deterministic: this is the one outcome, not one of two.)"""
    base = simulate(load_scenario(SCENARIOS / "headon_2.toml", mode="dwa-jps"))
    coop = simulate(load_scenario(SCENARIOS / "headon_2.toml", mode="dwa-jps-coop"))
    rules = simulate(load_scenario(SCENARIOS / "headon_2.toml", mode="conflict"))
    assert base.violations == 0 and coop.violations == 0 and rules.violations == 0
    assert base.arrival_rate == 0.0 and sorted(base.deadlocked) == [1, 2]
    assert base.replans == 0
    assert rules.arrival_rate == 1.0 and not rules.deadlocked and rules.replans == 0
    assert coop.arrival_rate == 1.0 and not coop.deadlocked
    assert coop.makespan_s is not None and rules.makespan_s is not None
    assert coop.makespan_s > rules.makespan_s + 3.0  # the stall costs several seconds
    # every route flown counts its expansions: with no replan, only the first routes'
    first = sum(p.expanded_nodes for p in plan_routes(load_scenario(
        SCENARIOS / "headon_2.toml"))[0].values())
    assert sum(rules.expanded_nodes.values()) == first
    assert coop.replans == 0 and sum(coop.expanded_nodes.values()) == first


def test_vehicles_hidden_from_the_bus_are_not_avoided_and_ground_truth_says_so() -> None:
    """Perception goes only through the bus; the metrics come only from ground truth."""

    class DeafBus(MemoryStateBus):
        """Accepts every state but delivers none."""

        def neighbours(self, own_id: int) -> list[Neighbour]:
            return []

        def publish(self, state: VehicleState, intent: Intent | None = None) -> None:
            super().publish(state, intent)

    sc = load_scenario(SCENARIOS / "headon_2.toml")
    result = simulate(sc, bus=DeafBus(ManualClock(), lease_s=1.0))
    assert result.violations == 1  # they fly straight through each other
    assert result.min_separation_m < 0.1


def test_simulation_is_deterministic() -> None:
    sc = load_scenario(SCENARIOS / "crossing3_19.toml")
    a, b = simulate(sc), simulate(sc)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.summary()["makespan_s"] == b.summary()["makespan_s"]


def test_metrics_from_ground_truth() -> None:
    grid = Grid(np.zeros((20, 20), dtype=bool), 1.0)
    sc = Scenario("one", grid, (SimVehicle(1, (2.0, 10.0), (12.0, 10.0), radius_m=0.4),),
                  ControllerParams(), time_limit_s=40.0)
    r = simulate(sc)
    assert r.arrival_rate == 1.0 and r.makespan_s is not None
    # a straight 10 m route at <= 1.5 m/s with acceleration limits takes longer than 6.7 s
    assert r.makespan_s > 10.0 / 1.5
    assert r.path_length_m[1] == pytest.approx(10.0, abs=0.5)
    assert r.planned_length_m[1] == pytest.approx(10.0)
    assert math.isinf(r.min_separation_m)
    assert np.max(np.abs(r.tracking_error[:, 0, 1])) < 0.2  # straight: no lateral error


def test_head_on_with_the_upward_option_climbs_over_once() -> None:
    """headon_2 with ``climb_m = 1.5``: vehicle 2 climbs over vehicle 1 instead of both
    turning, holds its height until they have passed, comes back down once (no
    chatter), and both fly straight, shorter than with turns."""
    from dataclasses import replace

    base = load_scenario(SCENARIOS / "headon_2.toml")
    up = replace(base, controller=replace(
        base.controller, conflict=replace(base.controller.conflict, climb_m=1.5)))
    r, turned = simulate(up), simulate(base)
    assert_safe_and_arrived(r)
    alt = r.positions[:, :, 2]
    assert np.max(alt[:, 0]) < 5.05 and np.max(alt[:, 1]) > 6.3  # only 2 climbs
    # while they pass each other (x within 1 m) 2 is at least 1 m above 1
    passing = np.abs(r.positions[:, 0, 0] - r.positions[:, 1, 0]) < 1.0
    assert passing.any() and np.all(alt[passing, 1] - alt[passing, 0] > 1.0)
    # one climb and one descent: the height rises, then falls, never rises again
    rate = np.diff(alt[:, 1])
    moves = np.sign(rate[np.abs(rate) > 1e-3])
    assert len(moves) and np.count_nonzero(np.diff(moves) != 0) == 1
    assert alt[-1, 1] == pytest.approx(5.0, abs=0.1)
    assert np.max(np.abs(r.positions[:, :, 1] - 6.0)) < 0.3  # no turn to speak of
    assert r.sum_path_length_m < turned.sum_path_length_m


@pytest.mark.parametrize(("n", "seed"), [(16, 4), (64, 3)])
def test_antipodal_circle_with_perturbed_starts_stays_apart(n: int, seed: int) -> None:
    """n UAVs of radius 0.4 m swapping across a circle at 1.5 m/s (the benchmark's
    geometry), starts moved by 5 cm noise (the symmetry broken the way ORCA needs): all
    arrive, none touch, and the closest pair keeps a margin (V_safe for moving
    obstacles; before it, 64 left four touching pairs)."""
    from planner.dwa import DwaParams

    rng = np.random.default_rng(seed)
    radius = max(8.0, 0.4 * n)
    span = math.ceil(radius + 4.0)
    vehicles = []
    for k in range(n):
        a = 2 * math.pi * k / n
        start = np.array([span + radius * math.cos(a), span + radius * math.sin(a)])
        start += rng.normal(0.0, 0.05, 2)
        goal = (span - radius * math.cos(a), span - radius * math.sin(a))
        vehicles.append(SimVehicle(k + 1, (float(start[0]), float(start[1])), goal, 5.0, 0.4))
    params = ControllerParams(dwa=DwaParams(max_speed_m_s=1.5, goal_tolerance_m=0.3))
    grid = Grid(np.zeros((4 * span, 4 * span), dtype=bool), 0.5, name="open")
    r = simulate(Scenario(f"antipodal{n}", grid, tuple(vehicles), params, planner="jps-los",
                          time_limit_s=60.0 + 3.0 * radius))
    assert_safe_and_arrived(r)
    assert r.min_separation_m > 0.8 + 0.05


def test_arrival_is_judged_from_the_true_position(monkeypatch: pytest.MonkeyPatch) -> None:
    """A controller that believes its vehicle arrived after 1 s (and so ends the run)
    does not make the report say so: the vehicle is 8 m short of its goal."""
    from gcs.controller import SwarmController

    class Deluded(SwarmController):
        def tick(self, states, time_s, obstacles=()):
            out = super().tick(states, time_s, obstacles)
            if time_s >= 1.0:
                for st in self.status.values():
                    st.arrived, st.arrival_time_s = True, time_s
            return out

    monkeypatch.setattr(sim, "SwarmController", Deluded)
    grid = Grid(np.zeros((20, 20), dtype=bool), 1.0)
    sc = Scenario("one", grid, (SimVehicle(1, (2.0, 10.0), (12.0, 10.0), radius_m=0.4),),
                  ControllerParams(), time_limit_s=40.0)
    r = simulate(sc)
    assert r.duration_s < 2.0  # the controller's belief ended the run ...
    assert r.arrived == {1: False} and r.arrival_time_s == {1: None}  # ... not the truth
    assert r.makespan_s is None and r.arrival_rate == 0.0


def test_a_vehicle_walled_in_is_reported_deadlocked() -> None:
    """Vehicle 2 hovers on its goal in the only corridor, too narrow to pass (1.5 m: two
    0.8 m discs side by side need 1.6): it makes way as far as it may (``make_way_m``
    along the corridor), vehicle 1 finds no other route and gets no closer after that,
    and the report calls that a deadlock. (In a 2 m corridor the stall recovery now
    slides vehicle 1 past it.)"""
    occ = np.zeros((40, 60), dtype=bool)  # 0.5 m cells, 30 x 20 m
    occ[:, 20:40] = True
    occ[18:21, 20:40] = False  # one 1.5 m corridor at y = 9..10.5
    grid = Grid(occ, 0.5, name="one-corridor")
    sc = Scenario("walled", grid, (SimVehicle(1, (2.0, 9.75), (28.0, 9.75), radius_m=0.4),
                                   SimVehicle(2, (15.0, 9.75), (15.0, 9.75), radius_m=0.4)),
                  ControllerParams(mode="dwa-jps-coop"), time_limit_s=80.0)
    r = simulate(sc)
    assert r.arrived == {1: False, 2: True}
    assert r.deadlocked == [1] and r.violations == 0
    # the path sums keep the vehicle that never arrived apart
    assert r.path_length_m[1] > 5.0
    assert r.sum_path_length_m == pytest.approx(r.path_length_m[2])
    assert r.unarrived_path_length_m == pytest.approx(r.path_length_m[1])
    s = r.summary()
    assert s["unarrived_path_length_m"] == round(r.path_length_m[1], 2)
    first = plan_routes(sc)[0]  # no replan found a way: the first routes' expansions
    assert r.expanded_nodes == {v: first[v].expanded_nodes for v in (1, 2)}


def test_scripted_obstacle_follows_its_waypoints() -> None:
    grid = Grid(np.zeros((20, 20), dtype=bool), 1.0)
    ob = ObstacleSpec("o", (2.0, 2.0), (0.0, 0.0), 0.5, ((6.0, 2.0),), 1.0, False)
    sc = Scenario("ob", grid, (SimVehicle(1, (2.0, 15.0), (18.0, 15.0)),), obstacles=(ob,),
                  time_limit_s=8.0)
    r = simulate(sc)
    xs = r.obstacle_positions[:, 0, 0]
    assert np.max(xs) == pytest.approx(6.0, abs=0.11)
    assert xs[-1] < 6.0 - 1.0  # back and forth (no loop): on its way back after 4 s
    assert np.all(np.abs(r.obstacle_positions[:, 0, 1] - 2.0) < 1e-9)


def test_scenario_validation() -> None:
    grid = Grid(np.zeros((5, 5), dtype=bool), 1.0)
    with pytest.raises(ConfigError):
        Scenario("empty", grid, ())
    v = SimVehicle(1, (1.0, 1.0), (3.0, 3.0))
    with pytest.raises(ConfigError):
        Scenario("dup", grid, (v, v))
    with pytest.raises(ConfigError):
        Scenario("dt", grid, (v,), physics_dt_s=0.03)


def test_cli_writes_json_png_and_gif(tmp_path: Path) -> None:
    parser = argparse.ArgumentParser()
    simcmd.add_arguments(parser)
    args = parser.parse_args([str(SCENARIOS / "headon_2.toml"), "--out", str(tmp_path),
                              "--png", "--gif"])
    assert simcmd.run(args) == 0
    summary = json.loads((tmp_path / "headon_2-conflict.json").read_text())
    assert summary["arrival_rate"] == 1.0 and summary["violations"] == 0
    # gcs.plot's layout at 100 dpi: a 6.2 in square map, 0.8 in of axis labels, 1.9 in of
    # legend, 0.9 in of title and labels; both tracks drawn in their vehicle colours over an
    # empty map (free cells white: the centre of the plot, where both fly, is mostly white)
    colours = [vehicle_colour(0), vehicle_colour(1)]
    rgb = assert_png_shows(tmp_path / "headon_2-conflict.png", (890, 710), colours)
    centre = rgb[200:570, 200:570]
    assert float((centre.min(axis=2) > 0.95).mean()) > 0.8
    with Image.open(tmp_path / "headon_2-conflict.gif") as gif:
        assert gif.size == (740, 560) and gif.n_frames > 10
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"))
        gif.seek(gif.n_frames - 1)
        last = np.asarray(gif.convert("RGB"))
    assert np.ptp(first) > 100 and not np.array_equal(first, last)  # the vehicles moved


def test_cli_reports_a_bad_file_in_one_line(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[mission]\nname = 'x'\n")
    from gcs.cli import main

    assert main(["sim", str(bad), "--out", str(tmp_path)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("swarm sim: error:") and "bad.toml" in err[0]
    assert captured.out == ""


def test_the_simulator_runs_over_a_real_zenoh_state_bus() -> None:
    """The same simulation with the states and intents going through a zenoh session
    (loopback, encoded and decoded by the codec) instead of the in-memory bus."""
    from links.busconfig import BusConfig
    from links.statebus import ZenohStateBus

    sc = load_scenario(SCENARIOS / "headon_2.toml")
    config = BusConfig(mission="simtest")
    with ZenohStateBus(config, [v.vehicle_id for v in sc.vehicles]) as bus:
        result = simulate(sc, bus=bus)
    assert_safe_and_arrived(result)


# --------------------------------------------------------------------------- near misses
# The safety counters of simulate(), end to end: vehicles flown along exact lines (a
# controller whose setpoints are replaced by constant velocities, so neither the DWA
# nor the shield moves them off the line) past each other, a wall, a moving obstacle
# and the map's edge, just inside and just outside each limit.

NEAR_R = 0.5  # every radius here: a pair's limit is 1.0 m


def fly_scripted(monkeypatch: pytest.MonkeyPatch, scenario: Scenario,
                 velocity_xy_m_s: dict[int, tuple[float, float]]) -> sim.SimResult:
    """simulate() with each vehicle commanded a constant map-frame velocity (no yaw)."""
    from collections.abc import Mapping, Sequence

    from gcs.controller import SwarmController
    from planner.types import DynamicObstacle, Setpoint

    class Scripted(SwarmController):
        def tick(self, states: Mapping[int, VehicleState], time_s: float,
                 obstacles: Sequence[DynamicObstacle] = ()) -> dict[int, Setpoint]:
            super().tick(states, time_s, obstacles)  # status and routes stay the real ones
            return {vid: Setpoint(time_s, (vy, vx, 0.0), yaw_rate_rad_s=0.0)
                    for vid, (vx, vy) in velocity_xy_m_s.items()}

    monkeypatch.setattr(sim, "SwarmController", Scripted)
    return simulate(scenario)


def near_scenario(vehicles: tuple[SimVehicle, ...], grid: Grid | None = None,
                  obstacles: tuple[ObstacleSpec, ...] = (), time_limit_s: float = 16.0
                  ) -> Scenario:
    grid = grid if grid is not None else Grid(np.zeros((40, 40), dtype=bool), 0.5)
    return Scenario("near", grid, vehicles, ControllerParams(), obstacles=obstacles,
                    time_limit_s=time_limit_s)


def safety_counts(r: sim.SimResult) -> dict[str, int]:
    return {k: c.count for k, c in r.safety.items()}


NO_CONTACT = {"separation": 0, "static": 0, "dynamic": 0, "geofence": 0}


@pytest.mark.parametrize(("offset_m", "expected"), [(-0.02, 1), (0.02, 0)])
def test_sim_counts_a_head_on_pass_just_inside_r1_plus_r2_once(
        monkeypatch: pytest.MonkeyPatch, offset_m: float, expected: int) -> None:
    gap = 2 * NEAR_R + offset_m
    sc = near_scenario((SimVehicle(1, (2.0, 10.0), (19.0, 10.0), 5.0, NEAR_R),
                        SimVehicle(2, (18.0, 10.0 + gap), (1.0, 10.0 + gap), 5.0, NEAR_R)))
    r = fly_scripted(monkeypatch, sc, {1: (1.0, 0.0), 2: (-1.0, 0.0)})
    assert safety_counts(r) == NO_CONTACT | {"separation": expected}
    assert r.violations == expected and len(r.violation_pairs) == expected
    assert r.min_separation_m == pytest.approx(gap, abs=0.01)  # the pass was flown
    s = r.summary()
    assert s["violations"] == expected and s["safety"]["separation"]["count"] == expected
    if expected:
        assert s["safety"]["separation"]["vehicles"] == [1, 2]
        assert s["safety"]["separation"]["first_vehicles"] == [1, 2]
        assert 7.0 < s["safety"]["separation"]["first_time_s"] < 9.5  # they meet at x = 10
        assert r.violation_pairs == [(1, 2)]


def test_sim_side_by_side_exactly_at_r1_plus_r2_is_no_violation(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Two vehicles flying in formation exactly r1 + r2 apart touch but do not overlap."""
    sc = near_scenario((SimVehicle(1, (2.0, 10.0), (19.0, 10.0), 5.0, NEAR_R),
                        SimVehicle(2, (2.0, 11.0), (19.0, 11.0), 5.0, NEAR_R)), time_limit_s=8.0)
    r = fly_scripted(monkeypatch, sc, {1: (1.0, 0.0), 2: (1.0, 0.0)})
    assert r.min_separation_m == 1.0
    assert safety_counts(r) == NO_CONTACT


@pytest.mark.parametrize(("dz_m", "expected"), [(0.98, 1), (1.02, 0)])
def test_sim_counts_a_pass_right_over_another_with_the_real_controller(
        dz_m: float, expected: int) -> None:
    """No script: the controller flies both, and treats vehicles 0.5 m or more apart
    vertically as no obstacle, so two head-on on one line pass one over the other,
    their centres dz apart (r1 + r2 = 1 m): one violation just inside, none outside."""
    from planner.conflict import ConflictParams

    params = ControllerParams(conflict=ConflictParams(vertical_separation_m=0.5))
    sc = Scenario("over", Grid(np.zeros((20, 28), dtype=bool), 0.5),
                  (SimVehicle(1, (2.0, 5.0), (12.0, 5.0), 4.0, NEAR_R),
                   SimVehicle(2, (12.0, 5.0), (2.0, 5.0), 4.0 + dz_m, NEAR_R)),
                  params, time_limit_s=60.0)
    r = simulate(sc)
    assert r.arrival_rate == 1.0
    assert r.min_separation_m == pytest.approx(dz_m, abs=0.005)
    assert safety_counts(r) == NO_CONTACT | {"separation": expected}
    assert r.ok is (expected == 0)


def _wall_grid() -> Grid:
    occ = np.zeros((40, 40), dtype=bool)
    occ[20, 16:24] = True  # blocked squares at y in [10, 10.5), x in [8, 12)
    return Grid(occ, 0.5)


@pytest.mark.parametrize(("offset_m", "expected"), [(-0.02, 1), (0.0, 0), (0.02, 0)])
def test_sim_counts_a_wall_passed_just_inside_the_radius_once(
        monkeypatch: pytest.MonkeyPatch, offset_m: float, expected: int) -> None:
    y = 10.5 + NEAR_R + offset_m
    sc = near_scenario((SimVehicle(1, (2.0, y), (19.0, y), 5.0, NEAR_R),), grid=_wall_grid())
    r = fly_scripted(monkeypatch, sc, {1: (1.0, 0.0)})
    assert r.positions[-1, 0, 0] > 13.0  # the wall is behind it
    assert np.all(r.positions[:, 0, 1] == y)  # exactly along the line
    assert safety_counts(r) == NO_CONTACT | {"static": expected}
    assert r.static_contacts == expected and r.summary()["static_contacts"] == expected
    if expected:
        c = r.safety["static"]
        assert c.vehicles == (1,) and c.worst_depth_m == pytest.approx(0.02, abs=1e-9)
        assert c.first_time_s is not None and 6.0 < c.first_time_s < 8.0
        assert not r.ok


def test_sim_two_walls_passed_are_two_static_contacts(monkeypatch: pytest.MonkeyPatch) -> None:
    occ = np.zeros((40, 40), dtype=bool)
    occ[20, 12:16] = True  # x in [6, 8)
    occ[20, 24:28] = True  # x in [12, 14)
    sc = near_scenario((SimVehicle(1, (2.0, 10.98), (19.0, 10.98), 5.0, NEAR_R),),
                       grid=Grid(occ, 0.5))
    r = fly_scripted(monkeypatch, sc, {1: (1.0, 0.0)})
    assert r.static_contacts == 2


@pytest.mark.parametrize(("offset_m", "expected"), [(-0.02, 1), (0.0, 0), (0.02, 0)])
def test_sim_counts_a_moving_obstacle_passing_just_inside_once(
        monkeypatch: pytest.MonkeyPatch, offset_m: float, expected: int) -> None:
    """A vehicle hovers at (10, 10); a disc of the same radius crosses east at 1 m/s on a
    line r + r_obstacle + offset to its north."""
    ob = ObstacleSpec("ball", (2.0, 10.0 + 2 * NEAR_R + offset_m), (1.0, 0.0), NEAR_R)
    sc = near_scenario((SimVehicle(1, (10.0, 10.0), (18.0, 3.0), 5.0, NEAR_R),),
                       obstacles=(ob,))
    r = fly_scripted(monkeypatch, sc, {1: (0.0, 0.0)})
    assert r.obstacle_positions[-1, 0, 0] > 12.0  # it went by
    assert safety_counts(r) == NO_CONTACT | {"dynamic": expected}
    assert r.obstacle_contacts == expected
    if expected:
        c = r.summary()["safety"]["dynamic"]
        assert c["vehicles"] == [1] and 7.0 < c["first_time_s"] < 9.0


@pytest.mark.parametrize(("y_m", "refused"), [(0.59, True), (0.6, False), (19.45, True)])
def test_sim_refuses_a_start_closer_than_the_clearance_to_the_map_edge(
        y_m: float, refused: bool) -> None:
    """The map is the geofence: a start within radius + route margin (0.6 m) of the edge
    is refused like one that near a building, with the distance in the message."""
    from planner.errors import StartOccupied

    sc = near_scenario((SimVehicle(1, (10.0, y_m), (10.0, 10.0), 1.0, NEAR_R),),
                       time_limit_s=0.5)
    assert sc.route_margin_m + NEAR_R == pytest.approx(0.6)
    if refused:
        with pytest.raises(StartOccupied, match="to the map's edge"):
            plan_routes(sc)
    else:
        routes, _, plan_grid = plan_routes(sc)
        assert plan_grid.occupancy[0].all() and not plan_grid.occupancy[1, 2:-2].any()
        assert np.min(routes[1].waypoints_m[:, 1]) >= 0.6 - 1e-9


@pytest.mark.parametrize(("offset_m", "expected"), [(-0.02, 1), (0.0, 0), (0.02, 0)])
def test_sim_counts_flying_just_over_the_map_edge_once(
        monkeypatch: pytest.MonkeyPatch, offset_m: float, expected: int) -> None:
    """A vehicle flies east along the map's south edge (the geofence), its centre
    radius + offset from it."""
    y = NEAR_R + offset_m
    # a start this near the edge has no route (the test above): a straight one, to count
    def straight(scenario: Scenario, planner: object = None) -> tuple[dict, object, Grid]:
        from planner.types import Path

        return ({v.vehicle_id: Path(np.array([v.start_xy_m, v.goal_xy_m]), 0, 0.0)
                 for v in scenario.vehicles}, planner, scenario.grid.inflated(NEAR_R))

    monkeypatch.setattr(sim, "plan_routes", straight)
    sc = near_scenario((SimVehicle(1, (2.0, y), (19.0, y), 5.0, NEAR_R),), time_limit_s=8.0)
    r = fly_scripted(monkeypatch, sc, {1: (1.0, 0.0)})
    assert np.all(r.positions[:, 0, 1] == y) and r.positions[-1, 0, 0] > 8.0
    assert safety_counts(r) == NO_CONTACT | {"geofence": expected}
    assert r.geofence_exits == expected and r.summary()["geofence_exits"] == expected
    if expected:
        c = r.safety["geofence"]
        assert c.first_time_s == pytest.approx(0.05) and c.first_vehicles == (1,)
        assert c.worst_depth_m == pytest.approx(0.02, abs=1e-9)
        assert not r.ok


def test_the_lossy_bus_loses_a_batch_as_it_loses_single_messages() -> None:
    """Seeded alike, a batch of 200 states and 200 single publishes lose the same ones:
    about the loss's share, the rest on the bus."""
    states = [VehicleState(v, 0.0, (0.0, float(v), -5.0)) for v in range(1, 201)]
    kept = []
    for batch in (True, False):
        inner = MemoryStateBus(ManualClock())
        bus = sim.LossyBus(inner, 0.3, np.random.default_rng(7))
        if batch:
            bus.publish_many([(st, None) for st in states])
        else:
            for st in states:
                bus.publish(st)
        kept.append([n.state.vehicle_id for n in inner.neighbours(-1)])
    assert kept[0] == kept[1]
    assert 100 < len(kept[0]) < 180
