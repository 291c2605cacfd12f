"""``swarm run --forward``: the swarm's telemetry reaches another ground station (a
pymavlink listener standing in for QGroundControl), and what it sends back is refused
unless ``--forward-allow-commands``."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

REPO = Path(__file__).resolve().parents[2]
SWARM = shutil.which("swarm", path=str(Path(sys.executable).parent)) or "swarm"
PARAM = b"MPC_XY_VEL_MAX"  # a PX4 parameter the GCS itself never reads


def _watch(tmp_path: Path, *extra: str) -> tuple[int, dict, dict[int, list], set[int], int]:
    """Fly crossing3 in lockstep forwarding to a listener; once it has heard all three
    vehicles it sends a COMMAND_LONG (land) to vehicle 1 and a PARAM_REQUEST_READ to
    vehicle 2, once each. Returns the exit code, the report, each system's positions, the
    systems that answered the parameter request, and how many packets it sent."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [SWARM, "run", str(REPO / "examples" / "crossing3.toml"), "--lockstep", "--quiet",
         "--out", str(out), "--forward", f"udpout:127.0.0.1:{sock.getsockname()[1]}",
         *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    qgc = M.MAVLink(None, srcSystem=250, srcComponent=190)
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    positions: dict[int, list[tuple[float, float]]] = {}
    answered: set[int] = set()
    sent = 0
    try:
        deadline = time.monotonic() + 180
        while proc.poll() is None and time.monotonic() < deadline:
            try:
                data, gcs = sock.recvfrom(65535)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "LOCAL_POSITION_NED":
                    positions.setdefault(m.get_srcSystem(), []).append((m.x, m.y))
                elif m.get_type() == "PARAM_VALUE" and m.param_id == PARAM.decode():
                    answered.add(m.get_srcSystem())
            if sent == 0 and len(positions) == 3:
                sock.sendto(qgc.command_long_encode(1, 1, M.MAV_CMD_NAV_LAND, 0,
                                                   0, 0, 0, 0, 0, 0, 0).pack(qgc), gcs)
                sock.sendto(qgc.param_request_read_encode(2, 1, PARAM, -1).pack(qgc), gcs)
                sent = 2
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        sock.close()
    report = json.loads((out / "report.json").read_text())
    return proc.returncode, report, positions, answered, sent


def test_every_vehicle_is_seen_moving_and_what_comes_back_is_refused(tmp_path: Path) -> None:
    rc, report, positions, answered, sent = _watch(tmp_path)
    assert rc == 0 and report["swarm"]["all_arrived"]  # vehicle 1 was not landed
    assert sorted(positions) == [1, 2, 3]
    for track in positions.values():  # each one crossed the intersection
        (x0, y0), (x1, y1) = track[0], track[-1]
        assert abs(x1 - x0) + abs(y1 - y0) > 15.0
    fwd = report["forward"]
    assert sent == 2
    assert fwd["inbound"] == 2 and fwd["refused"] == 2 and fwd["passed"] == 0
    assert fwd["forwarded"] > 100
    assert answered == set()  # the parameter request never reached vehicle 2
    from tests.gcs.test_report_schema import errors

    assert errors("run", report) == []  # the forward section as documented


def test_allowed_packets_reach_the_vehicle_they_target(tmp_path: Path) -> None:
    rc, report, _, answered, sent = _watch(tmp_path, "--forward-allow-commands")
    fwd = report["forward"]
    assert sent == 2 and fwd["inbound"] == 2 and fwd["refused"] == 0 and fwd["passed"] == 2
    assert answered == {2}  # vehicle 2 answered the request it was passed
    # vehicle 1 was passed the land command: it did not reach its goal
    arrived = {v["id"]: v["arrived"] for v in report["vehicles"]}
    assert arrived[1] is False and rc != 0


@pytest.mark.parametrize("args, message", [
    (["--forward", "tcp:127.0.0.1:5760"], "--forward 'tcp:127.0.0.1:5760': use udpout:"),
    (["--forward", "udpout:127.0.0.1:0"], "expected udpout:HOST:PORT with a port 1..65535"),
    (["--forward-allow-commands"], "--forward-allow-commands needs --forward"),
])
def test_a_bad_forward_option_is_one_line_and_exit_2(tmp_path: Path, args: list[str],
                                                     message: str) -> None:
    proc = subprocess.run([SWARM, "run", str(REPO / "examples" / "crossing3.toml"), "--out",
                           str(tmp_path / "out"), *args], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
