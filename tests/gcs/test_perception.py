"""The neighbour gate: what the controller may believe about the fleet.

Each limit is probed just inside and just outside; remote samples are injected into a
real MemoryStateBus behind the gate's back (as a zenoh peer would put them in the
bus's table), and the gate's view and counters are asserted.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.perception import DROP_REASONS, NeighbourGate, PlausibilityLimits
from links.clock import ManualClock
from links.statebus import MemoryStateBus
from planner.errors import ConfigError
from planner.types import Grid, Intent, VehicleState

# a 29 m x 10 m map, the GCS flies 1 and 2, vehicle 3 is a mission member flown elsewhere
GRID = Grid(np.zeros((20, 58), dtype=bool), 0.5)
MAX_SPEED = 2.0  # the mission's; the gate allows 3x
NOW = 100.0


def make_gate(clock: ManualClock | None = None) -> tuple[NeighbourGate, MemoryStateBus]:
    clock = clock or ManualClock(0.0)
    bus = MemoryStateBus(clock, lease_s=1.0)
    gate = NeighbourGate.for_fleet(bus, GRID, {1: (0.5, 4.0), 2: (0.5, 4.0)}, MAX_SPEED,
                                   clock, lease_s=1.0, neighbour_ids=[3])
    # our vehicles publish at tick time NOW: that is the gate's "now"
    gate.publish(own(1), own_intent(1))
    gate.publish(own(2), own_intent(2))
    return gate, bus


def own(vid: int, east_m: float = 5.0) -> VehicleState:
    return VehicleState(vid, NOW, (5.0, east_m + vid, -4.0), (0.0, 1.0, 0.0), armed=True,
                        mode="OFFBOARD", landed=False)


def own_intent(vid: int) -> Intent:
    traj = np.array([[5.0, 5.0 + vid + 0.1 * k, -4.0] for k in range(5)])
    return Intent(vid, NOW, 0.1, traj, speed_m_s=1.0, radius_m=0.5)


def remote(vid: int = 3, north_m: float = 5.0, east_m: float = 20.0, down_m: float = -4.0,
           vel: tuple[float, float, float] = (0.0, 1.0, 0.0), time_s: float = NOW) -> VehicleState:
    return VehicleState(vid, time_s, (north_m, east_m, down_m), vel, mode="OFFBOARD")


def remote_intent(vid: int = 3, radius_m: float = 0.5, dt_s: float = 0.1,
                  step_m: float = 0.1, speed_m_s: float = 1.0, time_s: float = NOW,
                  east0_m: float = 20.0) -> Intent:
    traj = np.array([[5.0, east0_m + step_m * k, -4.0] for k in range(5)])
    return Intent(vid, time_s, dt_s, traj, speed_m_s=speed_m_s, radius_m=radius_m)


def believed(gate: NeighbourGate) -> dict[int, tuple[VehicleState, bool]]:
    return {n.state.vehicle_id: (n.state, n.stale) for n in gate.neighbours(-1)}


# --------------------------------------------------------------------------- limits

EPS = 0.01


@pytest.mark.parametrize(("state", "reason"), [
    # x (east) 0..29 m, y (north) 0..10 m, margin 5 m
    (remote(east_m=29.0 + 5.0 - EPS), None),
    (remote(east_m=29.0 + 5.0 + EPS), "outside_map"),
    (remote(east_m=-5.0 + EPS), None),
    (remote(east_m=-5.0 - EPS), "outside_map"),
    (remote(north_m=10.0 + 5.0 - EPS), None),
    (remote(north_m=10.0 + 5.0 + EPS), "outside_map"),
    (remote(north_m=-5.0 - EPS), "outside_map"),
    (remote(east_m=500.0), "outside_map"),
    # speed: 3 x 2 m/s, 3-D
    (remote(vel=(0.0, 6.0 - EPS, 0.0)), None),
    (remote(vel=(0.0, 6.0 + EPS, 0.0)), "too_fast"),
    (remote(vel=(3.5, 3.5, 3.5)), "too_fast"),
    # altitude: up to 30 m above the highest cruise altitude (4 m), down to -margin
    (remote(down_m=-(34.0 - EPS)), None),
    (remote(down_m=-(34.0 + EPS)), "bad_altitude"),
    (remote(down_m=5.0 + EPS), "bad_altitude"),
    # time: at most 0.5 s ahead of the tick, at most 10 s behind it
    (remote(time_s=NOW + 0.5 - EPS), None),
    (remote(time_s=NOW + 0.5 + EPS), "future_time"),
    (remote(time_s=NOW - 10.0 + EPS), None),
    (remote(time_s=NOW - 10.0 - EPS), "too_old"),
    # ids of the mission only; finite numbers
    (remote(vid=4), "unknown_id"),
    (remote(vid=99), "unknown_id"),
    (remote(east_m=math.nan), "non_finite"),
    (remote(vel=(math.inf, 0.0, 0.0)), "non_finite"),
    (remote(time_s=math.nan), "non_finite"),
])
def test_a_remote_state_just_inside_a_limit_is_believed_just_outside_dropped(
        state: VehicleState, reason: str | None) -> None:
    gate, bus = make_gate()
    bus.publish(state)
    seen = believed(gate)
    if reason is None:
        assert state.vehicle_id in seen and seen[state.vehicle_id][0] is state
        assert gate.accepted == 1 and sum(gate.dropped.values()) == 0
    else:
        assert state.vehicle_id not in seen
        assert gate.accepted == 0
        assert {k: v for k, v in gate.dropped.items() if v} == {reason: 1}
    assert set(seen) >= {1, 2}  # our own vehicles are always there


@pytest.mark.parametrize(("intent", "reason"), [
    (remote_intent(), None),
    # radius from a tenth of the smallest (0.05 m) to twice the largest, at least 2 m
    (remote_intent(radius_m=2.0 - EPS), None),
    (remote_intent(radius_m=2.0 + EPS), "bad_radius"),
    (remote_intent(radius_m=0.05 - EPS), "bad_radius"),
    (remote_intent(radius_m=50.0), "bad_radius"),
    (remote_intent(speed_m_s=6.0 - EPS), None),
    (remote_intent(speed_m_s=6.0 + EPS), "too_fast"),
    # each intent step at most 6 m/s x dt
    (remote_intent(step_m=0.6 - EPS), None),
    (remote_intent(step_m=0.6 + EPS), "too_fast"),
    (remote_intent(dt_s=0.0), "bad_intent"),  # the predictor would divide by it
    (remote_intent(time_s=NOW + 0.5 + EPS), "future_time"),
    (remote_intent(east0_m=33.5 - EPS), None),  # its last point just inside 34 m
    (remote_intent(east0_m=33.6 + EPS), "outside_map"),  # its last point beyond
    (remote_intent(vid=4), "bad_intent"),
])
def test_a_remote_intent_is_checked_too(intent: Intent, reason: str | None) -> None:
    gate, bus = make_gate()
    st = remote()
    if intent.vehicle_id != st.vehicle_id:
        # the buses refuse a mismatched pair at publish: hand the gate one directly
        bus.publish(st, None)
        nb_bus = bus

        class Mismatched:
            def publish(self, state: VehicleState, intent: Intent | None = None) -> None:
                nb_bus.publish(state, intent)

            def neighbours(self, own_id: int) -> list:
                from planner.types import Neighbour
                return [Neighbour(n.state, intent) if n.state.vehicle_id == 3 else n
                        for n in nb_bus.neighbours(own_id)]

        gate.bus = Mismatched()
    else:
        bus.publish(st, intent)
    seen = believed(gate)
    if reason is None:
        assert 3 in seen and gate.accepted == 1
    else:
        assert 3 not in seen
        assert {k: v for k, v in gate.dropped.items() if v} == {reason: 1}


def test_each_sample_is_judged_and_counted_once() -> None:
    gate, bus = make_gate()
    bad = remote(east_m=500.0)
    bus.publish(bad)
    for _ in range(50):  # 50 control ticks read the same table entry
        assert 3 not in believed(gate)
    assert gate.dropped["outside_map"] == 1
    bus.publish(remote(east_m=600.0))  # a new sample counts again
    believed(gate)
    assert gate.dropped["outside_map"] == 2
    assert gate.counters["dropped_total"] == 2


def test_a_bad_sample_leaves_the_last_good_one_as_a_stalled_obstacle() -> None:
    gate, bus = make_gate()
    good = remote(east_m=20.0)
    bus.publish(good)
    assert believed(gate)[3] == (good, False)
    bus.publish(remote(east_m=500.0))  # someone sends garbage in vehicle 3's name
    assert believed(gate)[3] == (good, True)
    assert gate.dropped["outside_map"] == 1


# --------------------------------------------------------------------------- own vehicles


def test_a_remote_state_for_one_of_our_vehicles_is_ignored_and_counted() -> None:
    gate, bus = make_gate()
    mine = own(2)
    fake = VehicleState(2, NOW, (9.0, 28.0, -4.0), (0.0, -1.0, 0.0), mode="OFFBOARD")
    bus.publish(fake)  # overwrites the bus's entry of vehicle 2
    for _ in range(10):
        state, stale = believed(gate)[2]
        assert state == mine and not stale
    assert gate.own_ignored["remote_state"] == 1
    # our next publish repairs the bus's entry; nothing more is counted
    gate.publish(own(2))
    believed(gate)
    assert gate.own_ignored["remote_state"] == 1
    assert gate.accepted == 0 and sum(gate.dropped.values()) == 0


def test_a_withdrawn_presence_for_one_of_our_vehicles_is_ignored_and_counted() -> None:
    gate, bus = make_gate()
    bus.leave(1)  # as a fake liveliness token's withdrawal would make the bus believe
    assert any(n.state.vehicle_id == 1 and n.stale for n in bus.neighbours(-1))
    for _ in range(5):
        assert believed(gate)[1][1] is False
    assert gate.own_ignored["remote_presence"] == 1


def test_our_vehicle_not_published_for_a_lease_turns_stale() -> None:
    clock = ManualClock(0.0)
    gate, _ = make_gate(clock)
    clock.advance(0.99)
    assert believed(gate)[1][1] is False
    clock.advance(0.02)
    gate.publish(own(2))
    seen = believed(gate)
    assert seen[1][1] is True and seen[2][1] is False


def test_a_state_for_our_vehicle_before_we_published_it_is_not_believed() -> None:
    clock = ManualClock(0.0)
    bus = MemoryStateBus(clock)
    gate = NeighbourGate.for_fleet(bus, GRID, {1: (0.5, 4.0), 2: (0.5, 4.0)}, MAX_SPEED,
                                   clock)
    bus.publish(VehicleState(2, 0.0, (5.0, 5.0, -4.0)))
    assert believed(gate) == {}
    assert gate.own_ignored["not_published"] == 1


def test_a_non_finite_own_state_is_not_published_and_counted() -> None:
    gate, bus = make_gate()
    nan = VehicleState(1, NOW, (math.nan, 5.0, -4.0))
    gate.publish(nan)  # must not raise (the zenoh encoder would)
    assert gate.own_ignored["non_finite_publish"] == 1
    assert all(math.isfinite(c) for n in bus.neighbours(-1) for c in n.state.position_ned_m)


def test_publishing_a_batch_is_publishing_each() -> None:
    """The controller's batch through the gate: the non-finite one dropped and counted,
    the others on the bus and believed as ours, as one by one."""
    gate, bus = make_gate()
    gate.publish_many([(own(1, 7.0), own_intent(1)),
                       (VehicleState(2, NOW, (5.0, math.inf, -4.0)), None)])
    assert gate.own_ignored["non_finite_publish"] == 1
    seen = {n.state.vehicle_id: n.state.position_ned_m[1] for n in gate.neighbours(-1)}
    assert seen == {1: 8.0, 2: 7.0}  # 2 keeps its last finite state
    assert [n.state.position_ned_m[1] for n in bus.neighbours(-1)] == [8.0, 7.0]
    assert gate.own_ignored["remote_state"] == 0


def test_limits_refuse_nonsense() -> None:
    with pytest.raises(ConfigError):
        PlausibilityLimits(frozenset({1}), (0.0, 0.0, 0.0, 10.0), 1.0, (0.1, 1.0))
    with pytest.raises(ConfigError):
        PlausibilityLimits(frozenset({1}), (0.0, 0.0, 10.0, 10.0), math.nan, (0.1, 1.0))
    with pytest.raises(ConfigError):
        PlausibilityLimits(frozenset({1}), (0.0, 0.0, 10.0, 10.0), 1.0, (1.0, 0.5))
    assert set(DROP_REASONS) >= {"outside_map", "too_fast", "future_time", "unknown_id"}
