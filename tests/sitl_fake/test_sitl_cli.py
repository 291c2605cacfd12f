"""The CLI pieces: flag validation (one error line, exit 2) and a real run stopped by SIGTERM."""

from __future__ import annotations

import argparse
import signal
import socket
import subprocess
import sys
import time

import pytest

from sitl_fake import free_udp_ports
from sitl_fake.cli import add_arguments, run
from tests.sitl_fake.mavclient import MavClient


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.mark.parametrize("argv, fragment", [
    (["--vehicles", "zero"], "--vehicles"),
    (["--vehicles", "0"], "--vehicles"),
    (["--autopilot", "betaflight"], "--autopilot"),
    (["--home", "47.3,8.5"], "--home"),
    (["--speedup", "-2"], "speedup"),
    (["--out", "tcp:1.2.3.4:5"], "--out"),
    (["--signing-key", "abcd"], "--signing-key"),
    (["--loss-in", "2"], "loss_in"),
    (["--cut", "5,1"], "cut"),
    (["--vehicles", "2", "--fault-vehicles", "3", "--mute-commands"], "--fault-vehicles"),
    (["--vehicles", "2", "--fault-vehicles", "0", "--mute-commands"], "--fault-vehicles"),
    (["--port", "99999"], "--port"),
    (["--port", "0"], "--port"),
    (["--port", "-5"], "--port"),
    (["--port", "65535", "--vehicles", "2"], "past 65535"),
    (["--port", "65000", "--vehicles", "1000"], "past 65535"),
    (["--speedup", "inf"], "--speedup"),
    (["--speedup", "nan"], "--speedup"),
    (["--speedup", "0"], "--speedup"),
    (["--speedup=-1e-9"], "--speedup"),
    (["--speedup", "1e9"], "--speedup"),
])
def test_bad_flags_give_one_error_line_and_exit_2(argv: list[str], fragment: str,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert run(_args(*argv)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0] and err[0].startswith("swarm sitl: error:")


@pytest.mark.parametrize("which, expected", [("1", [0]), ("2", [1]), ("1,3", [0, 2]),
                                             ("all", [0, 1, 2])])
def test_fault_vehicles_are_system_ids_counted_from_1(which, expected):
    from sitl_fake.cli import build_swarm

    swarm = build_swarm(_args("--vehicles", "3", "--fault-vehicles", which, "--no-gps"))
    assert sorted(swarm.faults) == expected


def test_fault_vehicles_of_a_mission_layout_are_its_system_ids():
    from sitl_fake.cli import build_swarm

    swarm = build_swarm(_args("--fault-vehicles", "7", "--no-gps"), ports=[15000, 15001],
                        system_ids=[5, 7], starts_ned=[(0.0, 0.0), (0.0, 2.0)])
    assert sorted(swarm.faults) == [1]


def test_cli_serves_vehicles_pushes_to_out_and_stops_on_sigterm() -> None:
    ports = free_udp_ports(2)
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(5.0)
    out_port = listener.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl_fake", "--vehicles", "2", "--port", str(ports[0]),
         "--autopilot", "ardupilot", "--speedup", "2", "--out", f"udp:127.0.0.1:{out_port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        with MavClient(ports[1]) as c:
            hb = c.heartbeat_of(2, timeout_s=15.0)
            assert hb is not None and hb.custom_mode == 0  # STABILIZE
        data, _ = listener.recvfrom(65535)  # pushed without ever asking
        assert data[0] == 0xFD  # MAVLink 2
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=15.0)
    finally:
        listener.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5.0)
    assert proc.returncode == 0, err
    summary = [line for line in out.splitlines() if line.startswith("vehicle ")]
    assert len(summary) == 2
    assert summary[1].startswith("vehicle 1 sysid 2 port ")
    assert "rx " in summary[1] and "mode STABILIZE" in summary[1]
