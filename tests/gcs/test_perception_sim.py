"""``swarm sim`` behind the neighbour gate: the attacks of issue 10.2 against the very
controller ``swarm run`` uses, measured from ground truth."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from gcs.sim import Scenario, load_scenario, simulate
from links.clock import ManualClock
from links.statebus import MemoryStateBus
from planner.types import Intent, VehicleState

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def _spoofed_bus(sc: Scenario) -> MemoryStateBus:
    """A bus into which an attacker has put a fake vehicle (an id not in the mission,
    a 1.5 m radius) sitting on each goal."""
    bus = MemoryStateBus(ManualClock(0.0), lease_s=1.0)
    for k, v in enumerate(sc.vehicles):
        gx, gy = v.goal_xy_m
        bus.publish(VehicleState(90 + k, 0.0, (gy, gx, -v.altitude_m), mode="FAKE"),
                    Intent(90 + k, 0.0, 0.1, np.array([[gy, gx, -v.altitude_m]] * 2),
                           radius_m=1.5, stalled=True))
    return bus


def test_fake_vehicles_on_the_goals_do_not_stop_the_mission() -> None:
    """Issue 10.2: three fake vehicles on the goals left 0/3 arriving."""
    sc = load_scenario(SCENARIOS / "headon_2.toml")
    result = simulate(sc, bus=_spoofed_bus(sc))
    assert result.arrival_rate == 1.0 and result.violations == 0
    assert result.perception["dropped"]["unknown_id"] == len(sc.vehicles)
    assert result.summary()["neighbours_dropped"] == len(sc.vehicles)


def test_remote_states_for_simulated_vehicles_are_ignored() -> None:
    """Issue 10.2: a remote state for vehicle 2 overwrote the GCS's own entry."""
    sc = load_scenario(SCENARIOS / "headon_2.toml")

    class Spoofer(MemoryStateBus):
        """After every state published, an attacker's sample for the same vehicle 10 m
        north (the controller publishes its fleet in one batch; publish is a batch of one)."""

        def publish_many(self, items: Iterable[tuple[VehicleState, Intent | None]]) -> None:
            for state, intent in items:
                super().publish_many([(state, intent)])
                n, e, d = state.position_ned_m
                super().publish_many(
                    [(VehicleState(state.vehicle_id, state.time_s, (n + 10.0, e, d)), None)])

    result = simulate(sc, bus=Spoofer(ManualClock(0.0), lease_s=1.0))
    # believing them, each would think the other 10 m aside and fly through it
    assert result.violations == 0 and result.arrival_rate == 1.0
    assert result.perception["own_ignored"]["remote_state"] >= 100
