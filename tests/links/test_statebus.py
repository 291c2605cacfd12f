"""State bus: MemoryStateBus semantics (virtual time) and ZenohStateBus over real sessions.

The zenoh tests open real sessions on 127.0.0.1 with multicast scouting off; every wait
is a bounded poll (generous bounds, no timing assertions) because the machine is shared.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import zenoh

from links.busconfig import BusConfig, free_local_endpoint, state_key
from links.clock import ManualClock
from links.statebus import (
    MemoryStateBus,
    PresenceEvent,
    StateBus,
    StateBusError,
    ZenohStateBus,
)
from links.statecodec import encode
from planner.errors import ConfigError
from planner.types import Intent, VehicleState
from tests.polling import wait_until

WAIT_S = 10.0


def wait_for(cond: Callable[[], bool], timeout_s: float = WAIT_S) -> bool:
    return wait_until(cond, timeout_s)


def state(vid: int, north_m: float = 0.0, time_s: float = 0.0) -> VehicleState:
    return VehicleState(vid, time_s, (north_m, 2.0 * vid, -5.0), (1.0, 0.0, 0.0), mode="OFFBOARD")


def intent(vid: int, k: int = 5) -> Intent:
    traj = np.column_stack([np.arange(k) * 0.25, np.full(k, float(vid)), np.full(k, -5.0)])
    return Intent(vid, 0.0, 0.1, traj, speed_m_s=2.5, radius_m=0.4, priority=vid)


def ids(bus: StateBus, own_id: int) -> list[int]:
    return [n.state.vehicle_id for n in bus.neighbours(own_id)]


# --------------------------------------------------------------------------- memory


def test_memory_neighbours_are_the_others_sorted() -> None:
    bus = MemoryStateBus(ManualClock())
    for vid in (3, 1, 2):
        bus.publish(state(vid, north_m=vid), intent(vid))
    assert ids(bus, 2) == [1, 3]
    assert ids(bus, 99) == [1, 2, 3]
    got = bus.neighbours(1)[0]
    assert got.state == state(2, north_m=2)
    assert got.intent is not None and got.intent.priority == 2
    assert not got.stale


def test_memory_latest_state_wins_and_silence_turns_stale() -> None:
    clock = ManualClock()
    bus = MemoryStateBus(clock, lease_s=1.0)
    bus.publish(state(1, north_m=0.0))
    bus.publish(state(1, north_m=4.0))
    bus.publish(state(2))
    clock.advance(0.9)
    bus.publish(state(2))
    assert [n.state.position_ned_m[0] for n in bus.neighbours(2)] == [4.0]
    clock.advance(0.2)  # vehicle 1 silent 1.1 s, vehicle 2 only 0.2 s
    assert [(n.state.vehicle_id, n.stale) for n in bus.neighbours(0)] == [(1, True), (2, False)]
    bus.publish(state(1))
    assert not any(n.stale for n in bus.neighbours(0))
    # Silence alone ends no presence: only joins so far.
    assert {e.kind for e in bus.presence_events()} == {"joined"}


def test_memory_presence_events_are_drained_in_order() -> None:
    clock = ManualClock(10.0)
    bus = MemoryStateBus(clock)
    bus.declare([7])
    bus.publish(state(7))
    clock.advance(1.0)
    bus.publish(state(8))
    assert bus.present_ids() == {7, 8}
    bus.leave(7)
    assert bus.present_ids() == {8}
    assert bus.presence_events() == [
        PresenceEvent("joined", 7, 10.0),
        PresenceEvent("joined", 8, 11.0),
        PresenceEvent("left", 7, 11.0),
    ]
    assert bus.presence_events() == []
    # A vehicle that left stays listed, stale, at its last state: a stalled obstacle.
    (n7,) = bus.neighbours(8)
    assert n7.stale and n7.state == state(7)
    bus.publish(state(7))
    assert bus.presence_events() == [PresenceEvent("joined", 7, 11.0)]
    assert not bus.neighbours(8)[0].stale


def test_memory_intent_is_isolated_from_the_publisher() -> None:
    bus = MemoryStateBus(ManualClock())
    mine = intent(1)
    bus.publish(state(1), mine)
    mine.trajectory_ned_m[0, 0] = 99.0
    got = bus.neighbours(2)[0].intent
    assert got is not None
    assert got.trajectory_ned_m[0, 0] == 0.0
    with pytest.raises(ValueError):
        got.trajectory_ned_m[0, 0] = 1.0


def test_memory_rejects_mismatched_intent_and_use_after_close() -> None:
    with MemoryStateBus(ManualClock()) as bus:
        with pytest.raises(StateBusError):
            bus.publish(state(1), intent(2))
        bus.publish(state(1))
        bus.publish(state(2))
        bus.presence_events()
    assert sorted(e.vehicle_id for e in bus.presence_events() if e.kind == "left") == [1, 2]
    assert all(n.stale for n in bus.neighbours(0))
    with pytest.raises(StateBusError):
        bus.publish(state(1))


def test_memory_publish_many_is_all_or_none() -> None:
    """A batch with one mismatched pair publishes nothing (not its good first half); a
    good batch is each state published, counted once each, one presence event each."""
    bus = MemoryStateBus(ManualClock())
    with pytest.raises(StateBusError):
        bus.publish_many([(state(1), intent(1)), (state(2), intent(3))])
    assert bus.neighbours(-1) == [] and bus.counters["published"] == 0
    bus.publish_many([(state(1), intent(1)), (state(2), None), (state(3, 1.0), intent(3))])
    assert ids(bus, -1) == [1, 2, 3] and bus.counters["published"] == 3
    assert [e.vehicle_id for e in bus.presence_events()] == [1, 2, 3]
    bus.publish_many([(state(3, 2.0), None)])
    assert [n.state.position_ned_m[0] for n in bus.neighbours(-1)] == [0.0, 0.0, 2.0]
    assert bus.presence_events() == []


def test_memory_bad_lease_is_refused() -> None:
    with pytest.raises(StateBusError):
        MemoryStateBus(ManualClock(), lease_s=0.0)


# --------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mission": ""},
        {"mission": "a/b"},
        {"mission": "m*"},
        {"mission": "m", "mode": "router"},
        {"mission": "m", "mode": "client"},
        {"mission": "m", "connect": ("127.0.0.1:7447",)},
        {"mission": "m", "lease_s": 0.0},
        {"mission": "m", "congestion": "lossy"},
        {"mission": "m", "open_timeout_s": -1.0},
    ],
)
def test_bus_config_refuses_bad_values(kwargs: dict[str, object]) -> None:
    with pytest.raises(ConfigError):
        BusConfig(**kwargs)  # type: ignore[arg-type]


def test_bus_config_defaults_are_safe() -> None:
    cfg = BusConfig("m")
    assert cfg.listen == ("tcp/127.0.0.1:0",)
    assert not cfg.multicast_scouting
    assert cfg.congestion == "block"
    assert cfg.lease_s <= 1.0


def test_bus_config_from_mapping() -> None:
    cfg = BusConfig.from_mapping(
        "m", {"mode": "client", "connect": ["tcp/127.0.0.1:7447"], "lease_s": 2}
    )
    assert cfg == BusConfig("m", mode="client", connect=("tcp/127.0.0.1:7447",), lease_s=2.0)
    with pytest.raises(ConfigError, match="unknown key 'lease'"):
        BusConfig.from_mapping("m", {"lease": 1.0})
    with pytest.raises(ConfigError, match="lease_s has the wrong type"):
        BusConfig.from_mapping("m", {"lease_s": "1"})
    with pytest.raises(ConfigError, match="lease_s has the wrong type"):
        BusConfig.from_mapping("m", {"lease_s": True})
    with pytest.raises(ConfigError, match="connect must be a list of endpoint strings"):
        BusConfig.from_mapping("m", {"connect": [7447]})
    with pytest.raises(ConfigError, match="client"):
        BusConfig.from_mapping("m", {"mode": "client"})


def test_client_without_router_fails_clearly() -> None:
    cfg = BusConfig("m", mode="client", connect=(free_local_endpoint(),), open_timeout_s=1.0)
    with pytest.raises(StateBusError, match="cannot open"):
        ZenohStateBus(cfg)


# --------------------------------------------------------------------------- zenoh


@pytest.fixture
def mission() -> str:
    return f"t{uuid.uuid4().hex[:10]}"


@pytest.fixture
def hub_endpoint() -> str:
    return free_local_endpoint()


@pytest.fixture
def buses() -> Iterator[list[ZenohStateBus]]:
    """Buses a test opens; all closed at teardown even when the test fails."""
    opened: list[ZenohStateBus] = []
    yield opened
    for bus in opened:
        bus.close()


def test_peers_share_state_and_intent(
    mission: str, hub_endpoint: str, buses: list[ZenohStateBus]
) -> None:
    n = 4
    buses.append(ZenohStateBus(BusConfig(mission, listen=(hub_endpoint,)), [0]))
    for vid in range(1, n):
        buses.append(ZenohStateBus(BusConfig(mission, connect=(hub_endpoint,)), [vid]))

    def everyone_sees_everyone() -> bool:
        for vid, bus in enumerate(buses):
            bus.publish(state(vid, north_m=0.1 * vid), intent(vid))
        return all(
            ids(bus, vid) == [v for v in range(n) if v != vid] for vid, bus in enumerate(buses)
        )

    assert wait_for(everyone_sees_everyone)
    for vid, bus in enumerate(buses):
        for nb in bus.neighbours(vid):
            other = nb.state.vehicle_id
            assert nb.state.position_ned_m[0] == pytest.approx(0.1 * other, abs=1e-6)
            assert nb.intent is not None
            np.testing.assert_allclose(nb.intent.trajectory_ned_m, intent(other).trajectory_ned_m)
            assert not nb.stale
        assert bus.counters["malformed"] == 0


def test_one_bus_may_publish_for_many_vehicles(
    mission: str, hub_endpoint: str, buses: list[ZenohStateBus]
) -> None:
    gcs = ZenohStateBus(BusConfig(mission, listen=(hub_endpoint,)), range(10, 16))
    agent = ZenohStateBus(BusConfig(mission, connect=(hub_endpoint,)), [1])
    buses.extend([gcs, agent])

    def all_seen() -> bool:
        for vid in range(10, 16):
            gcs.publish(state(vid))
        agent.publish(state(1))
        return ids(agent, 1) == list(range(10, 16)) and ids(gcs, 10) == [1, *range(11, 16)]

    assert wait_for(all_seen)
    # Tokens were declared up front, so presence covers all seven vehicles on both sides.
    assert wait_for(lambda: agent.present_ids() == {1, *range(10, 16)})


def test_neighbours_come_only_from_the_bus(
    mission: str, hub_endpoint: str, buses: list[ZenohStateBus]
) -> None:
    a = ZenohStateBus(BusConfig(mission, listen=(hub_endpoint,)), [1])
    other_mission = ZenohStateBus(BusConfig(mission + "x", connect=(hub_endpoint,)), [2])
    isolated = ZenohStateBus(BusConfig(mission, listen=(free_local_endpoint(),)), [3])
    b = ZenohStateBus(BusConfig(mission, connect=(hub_endpoint,)), [4])
    twin = ZenohStateBus(BusConfig(mission + "x", connect=(hub_endpoint,)), [5])
    buses.extend([a, other_mission, isolated, b, twin])
    everyone = ((a, 1), (other_mission, 2), (isolated, 3), (b, 4), (twin, 5))

    def rounds_heard(k: int) -> bool:
        for bus, vid in everyone:
            bus.publish(state(vid))
        return all(bus.counters["received"] >= k for bus in (a, b, other_mission))

    # Every bus publishes in every round, through the same router: once a, b and the
    # other mission's bus have each received ten states, the others' states would have
    # been among them had they leaked. Same machine, same process, but neither a
    # different mission nor an unconnected session ever shows up: neighbours are what
    # the bus delivered, nothing else.
    assert wait_for(lambda: rounds_heard(10))
    assert ids(a, 1) == [4] and ids(b, 4) == [1]
    assert ids(other_mission, 2) == [5]
    assert ids(isolated, 3) == [] and isolated.counters["received"] == 0


def test_closed_session_is_noticed_as_left_and_stale(
    mission: str, hub_endpoint: str, buses: list[ZenohStateBus]
) -> None:
    watcher = ZenohStateBus(BusConfig(mission, listen=(hub_endpoint,)), [1])
    leaver = ZenohStateBus(BusConfig(mission, connect=(hub_endpoint,)), [2])
    buses.extend([watcher, leaver])
    leaver.publish(state(2, north_m=7.0))
    assert wait_for(lambda: ids(watcher, 1) == [2])
    joined = [e for e in watcher.presence_events() if e.vehicle_id == 2]
    assert [e.kind for e in joined] == ["joined"]

    leaver.close()
    left: list[PresenceEvent] = []

    def noticed() -> bool:
        left.extend(e for e in watcher.presence_events() if e.kind == "left")
        return bool(left)

    assert wait_for(noticed, timeout_s=5.0)
    assert [e.vehicle_id for e in left] == [2]
    (nb,) = watcher.neighbours(1)
    assert nb.stale and nb.state.position_ned_m[0] == 7.0


def test_leave_withdraws_one_vehicle_of_many(
    mission: str, hub_endpoint: str, buses: list[ZenohStateBus]
) -> None:
    gcs = ZenohStateBus(BusConfig(mission, listen=(hub_endpoint,)), [1, 2, 3])
    watcher = ZenohStateBus(BusConfig(mission, connect=(hub_endpoint,)), [9])
    buses.extend([gcs, watcher])
    assert wait_for(lambda: {1, 2, 3} <= watcher.present_ids())
    gcs.leave(2)
    assert wait_for(lambda: watcher.present_ids() == {1, 3, 9})


def test_silent_but_connected_vehicle_turns_stale_after_lease(
    mission: str, hub_endpoint: str, buses: list[ZenohStateBus]
) -> None:
    clock = ManualClock()
    watcher = ZenohStateBus(BusConfig(mission, listen=(hub_endpoint,), lease_s=1.0), [1], clock)
    talker = ZenohStateBus(BusConfig(mission, connect=(hub_endpoint,)), [2])
    buses.extend([watcher, talker])
    talker.publish(state(2))
    assert wait_for(lambda: ids(watcher, 1) == [2])
    assert not watcher.neighbours(1)[0].stale
    clock.advance(1.5)  # on the watcher's clock, nothing heard for 1.5 s
    assert watcher.neighbours(1)[0].stale
    assert 2 in watcher.present_ids()  # its token is still there: stale, not gone
    talker.publish(state(2, north_m=1.0))
    assert wait_for(lambda: watcher.neighbours(1)[0].state.position_ned_m[0] == 1.0)
    assert not watcher.neighbours(1)[0].stale


def test_malformed_messages_are_counted_and_dropped(
    mission: str, hub_endpoint: str, buses: list[ZenohStateBus]
) -> None:
    bus = ZenohStateBus(BusConfig(mission, listen=(hub_endpoint,)), [1])
    buses.append(bus)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", f'["{hub_endpoint}"]')
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    good = encode(state(5), intent(5))
    bad_version = good[:2] + bytes([good[2] + 1]) + good[3:]
    with zenoh.open(conf) as raw:
        # Wait for the raw session's routes to reach the bus before sending the batch.
        assert wait_for(
            lambda: (raw.put(state_key(mission, 4), encode(state(4))), ids(bus, 1))[1] == [4]
        )
        received_before = bus.counters["received"]
        raw.put(state_key(mission, 5), b"garbage")
        raw.put(state_key(mission, 5), good[:-3])  # truncated
        raw.put(state_key(mission, 5), bad_version)
        raw.put(state_key(mission, 6), good)  # valid bytes, but vehicle 5's on vehicle 6's key
        raw.put(f"swarm/{mission}/notanid/state", good)
        raw.put(state_key(mission, 5), good)
        assert wait_for(lambda: bus.counters["malformed"] >= 5 and ids(bus, 1) == [4, 5])
    assert bus.counters["malformed"] == 5
    assert bus.counters["received"] >= received_before + 1
    assert ids(bus, 1) == [4, 5]
    # The bus still works after all that.
    bus.publish(state(1))
    assert wait_for(lambda: 1 in ids(bus, 0))


def test_failing_receive_hook_is_counted_not_fatal(
    mission: str, hub_endpoint: str, buses: list[ZenohStateBus]
) -> None:
    seen: list[int] = []

    def hook(st: VehicleState, it: Intent | None, now_s: float) -> None:
        seen.append(st.vehicle_id)
        raise RuntimeError("boom")

    bus = ZenohStateBus(BusConfig(mission, listen=(hub_endpoint,)), [1], on_receive=hook)
    buses.append(bus)
    bus.publish(state(1))
    bus.publish(state(1))
    assert wait_for(lambda: bus.counters["hook_errors"] >= 2)
    assert seen[:2] == [1, 1]
    assert ids(bus, 0) == [1]


def test_publish_after_close_raises(mission: str, hub_endpoint: str) -> None:
    with ZenohStateBus(BusConfig(mission, listen=(hub_endpoint,)), [1]) as bus:
        bus.publish(state(1))
    with pytest.raises(StateBusError):
        bus.publish(state(1))
    bus.close()  # idempotent
