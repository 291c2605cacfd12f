"""sitl_fake as MAVProxy sees it (issue 12.10): SYS_STATUS reports the GEOFENCE health bit
(no "fence breach" on connect), and MAVLink FTP is answered at once with a NAK (a client
falls back to PARAM_REQUEST_LIST instead of waiting out its FTP timeout). Real UDP."""

from __future__ import annotations

import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_fake import FakeSwarm, free_udp_ports, ftp
from tests.sitl_fake.mavclient import MavClient

M = mavlink2


def request(opcode: int, seq: int = 7, path: bytes = b"") -> list[int]:
    head = struct.pack("<HBBBBBBI", seq, 0, opcode, len(path), 0, 0, 0, 0)
    return list((head + path).ljust(251, b"\0"))


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_sys_status_reports_the_geofence_healthy(autopilot):
    with FakeSwarm(n=1, base_port=free_udp_ports(1)[0], autopilot=autopilot,
                   speedup=4.0) as sw, MavClient(sw.ports[0]) as c:
        st = c.recv_match("SYS_STATUS", 10.0)
        assert st is not None
        assert st.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE


def test_an_ftp_open_gets_a_nak_file_not_found_within_a_second():
    with FakeSwarm(n=2, base_port=free_udp_ports(2)[0], speedup=1.0) as sw, \
            MavClient(sw.ports[1]) as c:
        assert c.heartbeat_of(2, timeout_s=10.0) is not None
        t0 = time.monotonic()
        c.send(c.mav.file_transfer_protocol_encode(
            0, 2, 1, request(ftp.OPEN_FILE_RO, seq=7, path=b"@PARAM/param.pck")))
        ans = c.recv_match("FILE_TRANSFER_PROTOCOL", 5.0)
        elapsed = time.monotonic() - t0
    assert ans is not None
    seq, _, opcode, size, req_opcode, *_ = struct.unpack_from("<HBBBBBBI", bytes(ans.payload))
    assert (seq, opcode, size, req_opcode, ans.payload[12], ans.target_system) == \
        (8, ftp.NAK, 1, ftp.OPEN_FILE_RO, ftp.ERR_FILE_NOT_FOUND, 255)
    assert elapsed < 1.0  # at once (the client's FTP timeout is seconds)


def test_an_ftp_request_for_another_vehicle_is_not_answered():
    with FakeSwarm(n=1, base_port=free_udp_ports(1)[0], speedup=4.0) as sw, \
            MavClient(sw.ports[0]) as c:
        assert c.heartbeat_of(1, timeout_s=10.0) is not None
        c.send(c.mav.file_transfer_protocol_encode(0, 9, 1, request(ftp.OPEN_FILE_RO)))
        assert c.recv_match("FILE_TRANSFER_PROTOCOL", 1.0) is None


@pytest.mark.parametrize(("opcode", "answer", "error"), [
    (ftp.RESET_SESSIONS, ftp.ACK, None), (ftp.TERMINATE_SESSION, ftp.ACK, None),
    (ftp.OPEN_FILE_RO, ftp.NAK, ftp.ERR_FILE_NOT_FOUND), (5, ftp.NAK, ftp.ERR_UNKNOWN_COMMAND),
    (ftp.ACK, None, None)])
def test_ftp_replies(opcode, answer, error):
    out = ftp.reply(request(opcode))
    got = None if out is None else (out[3], out[12] if out[3] == ftp.NAK else None)
    assert got == (None if answer is None else (answer, error))
