"""Per-vehicle flight limits for a mixed fleet (issue 12.5): a [[vehicles]] table may
tighten [limits] for its vehicle; the vehicle then never flies faster or climbs faster
than its own limit in `swarm sim`, while the conflict rules keep the fleet's speed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.mission import controller_params, load_mission
from gcs.sim import load_scenario, simulate

REPO = Path(__file__).resolve().parents[2]
CROSSING = (REPO / "scenarios" / "crossing3_19.toml").read_text()
SLOW_M_S = 0.6  # vehicle 2's own limit; the fleet's [limits] is 1.5 m/s


def mission_with(tmp_path: Path, extra: str, vehicle: int = 2) -> Path:
    marker = f"[[vehicles]]\nid = {vehicle}\n"
    assert marker in CROSSING
    p = tmp_path / "mixed.toml"
    p.write_text(CROSSING.replace(marker, marker + extra))
    return p


def speeds(result, k: int) -> np.ndarray:
    xy = result.positions[:, k, :2]
    return np.linalg.norm(np.diff(xy, axis=0), axis=1) / np.diff(result.times_s)


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    path = mission_with(tmp_path_factory.mktemp("m"), f"max_speed_m_s = {SLOW_M_S}\n"
                        "max_accel_m_s2 = 0.5\n")
    scenario = load_scenario(path)
    return scenario, simulate(scenario)


def test_the_slow_vehicle_never_exceeds_its_own_limit(mixed):
    _, result = mixed
    k = result.vehicle_ids.index(2)
    assert (result.arrived[2], float(speeds(result, k).max()) <= SLOW_M_S * 1.01) == (True, True)


def test_the_others_still_fly_at_the_fleet_speed(mixed):
    """Its neighbours are not slowed to its limit: they fly above it (near 1.5 m/s)."""
    _, result = mixed
    fastest = [float(speeds(result, result.vehicle_ids.index(v)).max()) for v in (1, 3)]
    assert all(v > SLOW_M_S * 1.5 for v in fastest), fastest


def test_the_slow_vehicle_arrives_later_than_at_the_fleet_speed(mixed, tmp_path):
    """The limit is what slowed it: the same mission without it arrives sooner."""
    _, result = mixed
    fast = simulate(load_scenario(REPO / "scenarios" / "crossing3_19.toml"))
    assert result.arrival_time_s[2] > fast.arrival_time_s[2] + 5.0


def test_the_collision_field_keeps_the_fleet_maximum(tmp_path):
    mission = load_mission(mission_with(tmp_path, f"max_speed_m_s = {SLOW_M_S}\n"))
    params = controller_params(mission)
    own = {v.vehicle_id: v.max_speed_m_s for v in mission.vehicles}
    assert (params.dwa.max_speed_m_s, own) == (1.5, {1: None, 2: SLOW_M_S, 3: None})


@pytest.mark.parametrize(("own_climb", "expected"), [(None, 1.0), (0.4, 0.4)])
def test_an_own_climb_rate_caps_the_climb_command(own_climb, expected):
    """A vehicle 3 m below its cruise altitude is commanded up at its own climb limit,
    or at the fleet's without one (the controller, on a memory bus)."""
    from gcs.controller import SwarmController, VehicleSpec
    from links.clock import ManualClock
    from links.statebus import MemoryStateBus
    from planner.types import Path as Route
    from tests.gcs.test_controller import PARAMS, open_grid, state

    bus = MemoryStateBus(ManualClock(), lease_s=1.0)
    route = {1: Route(np.array([[2.0, 10.0], [28.0, 10.0]]), 0, 0.0)}
    ctl = SwarmController(open_grid(), route, [VehicleSpec(1, (28.0, 10.0), 5.0, 0.5,
                                                           max_climb_m_s=own_climb)],
                          PARAMS, bus)  # type: ignore[arg-type]
    sp = ctl.tick({1: state(1, 0.0, 2.0, 10.0, alt=2.0)}, 0.0)[1]
    assert -sp.velocity_ned_m_s[2] == pytest.approx(expected)


@pytest.mark.parametrize(("value", "ok"), [(1.5, True), (1.51, False)])
def test_an_own_limit_just_at_or_above_the_fleet_is_taken_or_refused(tmp_path, value, ok):
    from gcs.mission import MissionError

    path = mission_with(tmp_path, f"max_speed_m_s = {value}\n")
    if ok:
        assert load_mission(path).vehicles[1].max_speed_m_s == value
    else:
        with pytest.raises(MissionError, match="above the fleet's"):
            load_mission(path)


def test_the_sim_report_states_each_vehicles_limits(mixed):
    from gcs.sim import sim_report

    scenario, result = mixed
    rows = {v["id"]: (v["speed_limit_m_s"], v["accel_limit_m_s2"])
            for v in sim_report(result, scenario)["per_vehicle"]}
    assert rows == {1: (1.5, 2.0), 2: (SLOW_M_S, 0.5), 3: (1.5, 2.0)}
