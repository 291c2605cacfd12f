"""Two OS processes share state through a zenoh router opened from Python on 127.0.0.1.

This process runs the router and one client bus; ``statebus_peer.py`` runs the other
client bus in a child process that echoes our position back (+1 m north). Freezing the
child (SIGSTOP) leaves its TCP connection open, so only the lease can notice it: the
liveliness token must then disappear and the echo vehicle turn stale; thawing it
(SIGCONT) must bring it back once its session has reconnected.
"""

from __future__ import annotations

import logging
import os
import select
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from links.busconfig import BusConfig, free_local_endpoint
from links.statebus import PresenceEvent, ZenohRouter, ZenohStateBus
from planner.types import Neighbour, VehicleState
from tests.polling import wait_until

logger = logging.getLogger(__name__)
PEER = Path(__file__).with_name("statebus_peer.py")
REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGSTOP"), reason="needs POSIX signals")


wait_for = wait_until


@pytest.fixture
def router_endpoint() -> Iterator[str]:
    endpoint = free_local_endpoint()
    with ZenohRouter(listen=(endpoint,), lease_s=1.0):
        yield endpoint


@pytest.fixture
def spawn() -> Iterator[Callable[[list[str]], subprocess.Popen[str]]]:
    """Start child processes; each is killed by its PID and reaped at teardown."""
    children: list[subprocess.Popen[str]] = []

    def start(args: list[str]) -> subprocess.Popen[str]:
        env = dict(os.environ, PYTHONPATH=str(REPO))
        proc = subprocess.Popen(
            [sys.executable, str(PEER), *args],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        children.append(proc)
        return proc

    yield start
    for proc in children:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)  # also ends a SIGSTOPped child
        proc.communicate(timeout=10)


def _read_ready(proc: subprocess.Popen[str], timeout_s: float) -> None:
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    line = proc.stdout.readline() if ready else ""
    if line.strip() != "ready":
        proc.kill()
        _, err = proc.communicate(timeout=10)
        pytest.fail(f"peer process did not start (got {line!r}); stderr:\n{err[-2000:]}")


def _echo(bus: ZenohStateBus, own_id: int, echo_id: int) -> Neighbour | None:
    for n in bus.neighbours(own_id):
        if n.state.vehicle_id == echo_id:
            return n
    return None


def test_two_processes_share_state_through_a_router(
    router_endpoint: str, spawn: Callable[[list[str]], subprocess.Popen[str]]
) -> None:
    mission = f"r{uuid.uuid4().hex[:10]}"
    config = BusConfig(mission, mode="client", connect=(router_endpoint,), lease_s=1.0)
    with ZenohStateBus(config, [1]) as bus:
        child = spawn(
            ["--mission", mission, "--connect", router_endpoint, "--vehicle-id", "2",
             "--echo-of", "1", "--max-s", "40"]
        )  # fmt: skip
        _read_ready(child, timeout_s=20.0)

        def echoes(north_m: float) -> Callable[[], bool]:
            def check() -> bool:
                bus.publish(VehicleState(1, time.monotonic(), (north_m, 4.0, -10.0), mode="X"))
                nb = _echo(bus, 1, 2)
                return (
                    nb is not None
                    and nb.state.mode == "ECHO"
                    and nb.state.position_ned_m == (north_m + 1.0, 4.0, -10.0)
                )

            return check

        # The child can only know our position from what the router delivered to it,
        # and we only know its echo the same way: both directions are exercised.
        assert wait_for(echoes(3.25), timeout_s=20.0), _echo(bus, 1, 2)
        assert wait_for(echoes(-7.5), timeout_s=20.0), _echo(bus, 1, 2)
        assert 2 in bus.present_ids()
        bus.presence_events()

        os.kill(child.pid, signal.SIGSTOP)  # silent, socket still open: only the lease tells
        stopped_at = time.monotonic()
        left: list[PresenceEvent] = []

        def noticed() -> bool:
            left.extend(e for e in bus.presence_events() if e.kind == "left")
            return bool(left)

        # The lease is 1 s; the bound is generous because the machine is shared.
        assert wait_for(noticed, timeout_s=10.0)
        noticed_after_s = time.monotonic() - stopped_at
        assert [e.vehicle_id for e in left] == [2]
        nb = _echo(bus, 1, 2)
        assert nb is not None and nb.stale
        logger.info("frozen peer noticed after %.2f s", noticed_after_s)

        # Thawed, the child's session reconnects to the router: present and echoing again.
        os.kill(child.pid, signal.SIGCONT)
        assert wait_for(lambda: 2 in bus.present_ids(), timeout_s=20.0)
        assert wait_for(echoes(11.0), timeout_s=20.0), _echo(bus, 1, 2)
        assert not bus.neighbours(1)[0].stale
