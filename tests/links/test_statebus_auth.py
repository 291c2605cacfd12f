"""A secured state bus: zenoh user/password authentication and access control, with
real sessions on 127.0.0.1; the credentials file and endpoint checks.

Refusals are shown against a positive control in the same test: an authenticated
member's state arrives (a bounded poll), and by then the refused peer's states, sent
all along, have not."""

from __future__ import annotations

import logging
import os
import threading
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from links.busconfig import BusConfig, endpoint_problem, free_local_endpoint, load_credentials
from links.statebus import StateBusError, ZenohRouter, ZenohStateBus
from planner.errors import ConfigError
from planner.types import VehicleState
from tests.polling import wait_until

WAIT_S = 10.0


def write_credentials(path: Path, text: str, mode: int = 0o600) -> Path:
    path.write_text(text)
    os.chmod(path, mode)
    return path


@pytest.fixture
def creds(tmp_path: Path) -> Path:
    return write_credentials(tmp_path / "bus.credentials",
                             "gcs:gcs-secret\nagent:agent-secret\n")


def st(vid: int) -> VehicleState:
    return VehicleState(vid, 1.0, (float(vid), 3.0, -4.0), mode="OFFBOARD")


class Publisher:
    """Publishes one vehicle through ``bus`` every 50 ms until stopped (bounded)."""

    def __init__(self, bus: ZenohStateBus, vid: int) -> None:
        self.bus, self.vid = bus, vid
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            self.bus.publish(st(self.vid))
            self.sent += 1

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


@pytest.fixture
def secured(creds: Path) -> Iterator[tuple[str, str, ZenohStateBus]]:
    mission = f"t{uuid.uuid4().hex[:10]}"
    endpoint = free_local_endpoint()
    gcs = ZenohStateBus(BusConfig(mission, listen=(endpoint,), credentials_file=str(creds),
                                  user="gcs"), [1, 2])
    try:
        yield mission, endpoint, gcs
    finally:
        gcs.close()


def heard(bus: ZenohStateBus) -> set[int]:
    return {n.state.vehicle_id for n in bus.neighbours(-1)}


def publish_then(bus: ZenohStateBus, state: VehicleState, cond: Callable[[], bool]
                 ) -> Callable[[], bool]:
    """A poll step: publish ``state`` through ``bus``, then test ``cond``."""

    def step() -> bool:
        bus.publish(state)
        return cond()

    return step


def test_an_unauthenticated_peer_is_refused(
        secured: tuple[str, str, ZenohStateBus], creds: Path, tmp_path: Path) -> None:
    mission, endpoint, gcs = secured
    wrong = write_credentials(tmp_path / "wrong.credentials", "agent:not-the-password\n")
    intruder = ZenohStateBus(BusConfig(mission, connect=(endpoint,)), [5])
    impostor = ZenohStateBus(BusConfig(mission, connect=(endpoint,),
                                       credentials_file=str(wrong)), [7])
    member = ZenohStateBus(BusConfig(mission, connect=(endpoint,),
                                     credentials_file=str(creds), user="agent"), [6])
    pubs = [Publisher(intruder, 5), Publisher(impostor, 7)]
    try:
        gcs.publish(st(1))
        assert wait_until(lambda: pubs[0].sent > 5 and pubs[1].sent > 5, WAIT_S)
        # the positive control: a member's state arrives, and ours reaches the member
        assert wait_until(publish_then(member, st(6), lambda: 6 in heard(gcs)), WAIT_S)
        assert wait_until(publish_then(gcs, st(1), lambda: 1 in heard(member)), WAIT_S)
        for p in pubs:
            p.stop()
        sent = sum(p.sent for p in pubs)
        assert sent > 10
        # by now the refused ones have been publishing for a while: nothing of theirs
        assert heard(gcs) == {1, 6}
        assert {5, 7}.isdisjoint(gcs.present_ids())
        assert heard(intruder) == {5} and heard(impostor) == {7}  # they hear nothing either
        assert gcs.counters["received"] >= 1 and gcs.counters["malformed"] == 0
    finally:
        for p in pubs:
            p.stop()
        for bus in (intruder, impostor, member):
            bus.close()


def test_access_control_denies_a_member_our_vehicles_keys(
        secured: tuple[str, str, ZenohStateBus], creds: Path) -> None:
    """Even an authenticated member cannot put a state or a token on the keys of the
    vehicles the GCS publishes for: zenoh drops it before the bus sees it."""
    mission, endpoint, gcs = secured
    gcs.publish(st(2))
    member = ZenohStateBus(BusConfig(mission, connect=(endpoint,),
                                     credentials_file=str(creds), user="agent"), [2, 6])
    try:
        for _ in range(20):
            member.publish(VehicleState(2, 1.0, (500.0, 3.0, -4.0)))
        assert wait_until(publish_then(member, st(6), lambda: 6 in heard(gcs)), WAIT_S)
        for _ in range(20):
            member.publish(VehicleState(2, 1.0, (500.0, 3.0, -4.0)))
        member.publish(VehicleState(6, 2.0, (6.5, 3.0, -4.0)))  # after them: a marker
        assert wait_until(lambda: any(n.state.time_s == 2.0 for n in gcs.neighbours(-1)),
                          WAIT_S)
        mine = {n.state.vehicle_id: n.state for n in gcs.neighbours(-1)}
        assert mine[2].position_ned_m[0] == 2.0
        # refused by zenoh's access control, so not even the bus's own check saw them
        assert gcs.counters["own_remote_state"] == 0
    finally:
        member.close()


def test_without_access_control_the_bus_still_refuses_our_vehicles(
        creds: Path) -> None:
    mission = f"t{uuid.uuid4().hex[:10]}"
    endpoint = free_local_endpoint()
    gcs = ZenohStateBus(BusConfig(mission, listen=(endpoint,), user="gcs",
                                  credentials_file=str(creds), access_control=False), [2])
    member = ZenohStateBus(BusConfig(mission, connect=(endpoint,), user="agent",
                                     credentials_file=str(creds), access_control=False), [2])
    try:
        gcs.publish(st(2))
        assert wait_until(publish_then(member, VehicleState(2, 1.0, (500.0, 3.0, -4.0)),
                                       lambda: gcs.counters["own_remote_state"] > 0), WAIT_S)
        assert gcs.neighbours(-1)[0].state.position_ned_m[0] == 2.0
    finally:
        member.close()
        gcs.close()


# --------------------------------------------------------------------------- the file


SECRET = "Zq8-s3cr3t"


def test_credentials_file_checks(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    good = write_credentials(tmp_path / "c", f"a:{SECRET}\nb:{SECRET}2\n")
    loaded = load_credentials(good)
    assert (loaded.user, loaded.password, loaded.users) == ("a", SECRET, ("a", "b"))
    assert load_credentials(good, "b").password == SECRET + "2"
    assert SECRET not in repr(loaded)
    with pytest.raises(ConfigError, match="readable or writable by every user"):
        load_credentials(write_credentials(tmp_path / "w", "a:x\n", 0o644))
    with pytest.raises(ConfigError, match="readable or writable by every user"):
        load_credentials(write_credentials(tmp_path / "w2", "a:x\n", 0o602))
    with caplog.at_level(logging.WARNING, logger="links.statebus"):
        load_credentials(write_credentials(tmp_path / "g", "a:x\n", 0o640))
    assert any("accessible to its group" in r.message for r in caplog.records)
    bad = {"empty": "", "blank line": f"a:{SECRET}\n\nb:y\n", "no colon": f"a{SECRET}\n",
           "no password": "a:\n", "no user": f":{SECRET}\n", "twice": f"a:{SECRET}\na:y\n",
           "two colons": f"a:{SECRET}:more\n", "padded user": f"a :{SECRET}\n"}
    for name, text in bad.items():
        with pytest.raises(ConfigError) as err:
            load_credentials(write_credentials(tmp_path / name.replace(" ", "_"), text))
        assert SECRET not in str(err.value), name  # never a secret in a message
    with pytest.raises(ConfigError, match="no entry for user 'c'"):
        load_credentials(good, "c")
    with pytest.raises(ConfigError, match="cannot be read"):
        load_credentials(tmp_path / "missing")
    with pytest.raises(ConfigError, match="not a regular file"):
        load_credentials(tmp_path)


def test_bus_table_takes_a_credentials_file_relative_to_the_mission(
        tmp_path: Path) -> None:
    write_credentials(tmp_path / "bus.credentials", "gcs:s\n")
    cfg = BusConfig.from_mapping("m", {"credentials_file": "bus.credentials"},
                                 base_dir=tmp_path)
    assert cfg.credentials_file == str(tmp_path / "bus.credentials")
    with pytest.raises(ConfigError, match="secrets do not go in the mission file"):
        BusConfig.from_mapping("m", {"password": "s"})
    with pytest.raises(ConfigError, match="cannot be read"):
        BusConfig.from_mapping("m", {"credentials_file": "nope"}, base_dir=tmp_path)
    with pytest.raises(ConfigError, match="readable or writable by every user"):
        write_credentials(tmp_path / "open", "gcs:s\n", 0o666)
        BusConfig.from_mapping("m", {"credentials_file": "open"}, base_dir=tmp_path)
    with pytest.raises(ConfigError, match="needs a credentials_file"):
        BusConfig("m", user="gcs")


@pytest.mark.parametrize(("endpoint", "listen", "ok"), [
    ("tcp/127.0.0.1:7447", False, True),
    ("udp/localhost:7447", False, True),
    ("tls/gcs.example.org:7447", False, True),
    ("tcp/[::1]:7447", False, True),
    ("tcp/127.0.0.1:0", True, True),
    ("tcp/127.0.0.1:0", False, False),  # connect needs a real port
    ("tcp/127.0.0.1:65536", True, False),
    ("tcp/127.0.0.1", False, False),
    ("127.0.0.1:7447", False, False),
    ("tcp//127.0.0.1:7447", False, False),
    ("serial/dev/ttyUSB0", False, False),
    ("tcp/127.0.0.1:7447 ", False, False),
    ("tcp/-bad-:7447", False, False),
    ("", False, False),
])
def test_endpoint_problem(endpoint: str, listen: bool, ok: bool) -> None:
    problem = endpoint_problem(endpoint, listen=listen)
    assert (problem is None) == ok, problem
    if not ok:
        with pytest.raises(ConfigError):
            BusConfig("m", listen=(endpoint,)) if listen else BusConfig("m", connect=(endpoint,))


def test_a_router_with_credentials_admits_members_only(creds: Path) -> None:
    """Client mode through a router: the router authenticates every client; a client
    without credentials is refused (client mode then fails to open at all)."""
    mission = f"t{uuid.uuid4().hex[:10]}"
    endpoint = free_local_endpoint()
    with ZenohRouter(listen=(endpoint,), credentials_file=str(creds), user="gcs"):
        a = ZenohStateBus(BusConfig(mission, mode="client", connect=(endpoint,),
                                    credentials_file=str(creds), user="agent"), [1])
        b = ZenohStateBus(BusConfig(mission, mode="client", connect=(endpoint,),
                                    credentials_file=str(creds), user="gcs"), [2])
        try:
            assert wait_until(publish_then(a, st(1), lambda: 1 in heard(b)), WAIT_S)
            with pytest.raises(StateBusError, match="cannot open a zenoh client session"):
                ZenohStateBus(BusConfig(mission, mode="client", connect=(endpoint,),
                                        open_timeout_s=2.0), [3])
        finally:
            a.close()
            b.close()
