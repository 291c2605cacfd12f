"""ZenohStateBus never takes the state or presence of a vehicle it publishes from the
network: spoofing peers (raw zenoh sessions on 127.0.0.1) publish in its name and
withdraw liveliness tokens in its name; the bus ignores and counts both."""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import pytest
import zenoh

from links.busconfig import BusConfig, alive_key, free_local_endpoint, state_key
from links.statebus import ZenohStateBus
from links.statecodec import encode
from planner.types import VehicleState
from tests.polling import wait_until

WAIT_S = 10.0


def raw_peer(endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", f'["{endpoint}"]')
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def st(vid: int, north_m: float) -> VehicleState:
    return VehicleState(vid, 1.0, (north_m, 3.0, -4.0), mode="OFFBOARD")


@pytest.fixture
def setup() -> Iterator[tuple[str, str, ZenohStateBus]]:
    mission = f"t{uuid.uuid4().hex[:10]}"
    endpoint = free_local_endpoint()
    bus = ZenohStateBus(BusConfig(mission, listen=(endpoint,)), [1, 2])
    try:
        yield mission, endpoint, bus
    finally:
        bus.close()


def by_id(bus: ZenohStateBus) -> dict[int, tuple[float, bool]]:
    return {n.state.vehicle_id: (n.state.position_ned_m[0], n.stale)
            for n in bus.neighbours(-1)}


def test_a_remote_state_for_a_vehicle_this_bus_publishes_is_ignored_and_counted(
        setup: tuple[str, str, ZenohStateBus]) -> None:
    mission, endpoint, bus = setup
    bus.publish(st(1, 1.0))
    bus.publish(st(2, 2.0))
    with zenoh.open(raw_peer(endpoint)) as raw:
        # a real neighbour (5) gets through, so the spoofer's samples do reach the bus
        assert wait_until(lambda: (raw.put(state_key(mission, 5), encode(st(5, 5.0))),
                                   5 in by_id(bus))[1], WAIT_S)
        for _ in range(20):
            raw.put(state_key(mission, 2), encode(st(2, 500.0)))
        raw.put(state_key(mission, 5), encode(st(5, 6.0)))  # sent last: a marker
        assert wait_until(lambda: by_id(bus).get(5, (0.0,))[0] == 6.0, WAIT_S)
    assert by_id(bus)[2] == (2.0, False)  # still what this bus published
    assert by_id(bus)[1] == (1.0, False)
    assert bus.counters["own_remote_state"] == 20


def test_a_spoofed_presence_withdrawal_does_not_end_our_vehicle(
        setup: tuple[str, str, ZenohStateBus]) -> None:
    mission, endpoint, bus = setup
    bus.publish(st(1, 1.0))
    with zenoh.open(raw_peer(endpoint)) as raw:
        token = raw.liveliness().declare_token(alive_key(mission, 1))
        other = raw.liveliness().declare_token(alive_key(mission, 7))
        assert wait_until(lambda: 7 in bus.present_ids(), WAIT_S)
        token.undeclare()
        other.undeclare()  # after the spoofed one: once 7 has left, 1's DELETE came too
        assert wait_until(lambda: 7 not in bus.present_ids(), WAIT_S)
    assert 1 in bus.present_ids()
    assert by_id(bus)[1] == (1.0, False)
    assert [e.vehicle_id for e in bus.presence_events() if e.kind == "left"] == [7]
    assert bus.counters["own_remote_presence"] >= 1


def test_our_own_leave_still_ends_the_presence(
        setup: tuple[str, str, ZenohStateBus]) -> None:
    _, _, bus = setup
    bus.publish(st(2, 2.0))
    assert 2 in bus.present_ids()
    bus.leave(2)
    assert wait_until(lambda: 2 not in bus.present_ids(), WAIT_S)
    assert bus.counters["own_remote_presence"] == 0


def test_with_accept_ids_other_vehicles_never_take_an_entry() -> None:
    mission = f"t{uuid.uuid4().hex[:10]}"
    endpoint = free_local_endpoint()
    bus = ZenohStateBus(BusConfig(mission, listen=(endpoint,)), [1], accept_ids=[1, 2])
    try:
        bus.publish(st(1, 1.0))
        with zenoh.open(raw_peer(endpoint)) as raw:
            tokens = [raw.liveliness().declare_token(alive_key(mission, v)) for v in (2, 77)]
            for vid in range(100, 300):  # a flood of made-up vehicles
                raw.put(state_key(mission, vid), encode(st(vid, 1.0)))
            assert wait_until(lambda: (raw.put(state_key(mission, 2), encode(st(2, 2.0))),
                                       2 in by_id(bus))[1], WAIT_S)
            assert wait_until(lambda: bus.counters["foreign_id"] >= 201, WAIT_S)
            for t in tokens:
                t.undeclare()
        assert set(by_id(bus)) == {1, 2}
        assert bus.present_ids() <= {1, 2}
        assert bus.counters["foreign_id"] >= 201  # 200 states and a token
    finally:
        bus.close()
