"""MAVLink FTP (FILE_TRANSFER_PROTOCOL), answered at once: sitl_fake has no file system, so
every request gets a NAK (an open: FileNotFound; a session reset or end: ACK), and a
client (MAVProxy, QGroundControl, MAVSDK) that tries to download the parameters by FTP
falls back to PARAM_REQUEST_LIST straight away instead of waiting for its FTP timeout.

Payload layout (https://mavlink.io/en/services/ftp.html): seq_number u16, session u8,
opcode u8, size u8, req_opcode u8, burst_complete u8, padding u8, offset u32, data.
"""

from __future__ import annotations

import struct

HEADER = struct.Struct("<HBBBBBBI")
PAYLOAD_LEN = 251

TERMINATE_SESSION, RESET_SESSIONS, OPEN_FILE_RO, OPEN_FILE_WO, CREATE_FILE = 1, 2, 4, 11, 6
ACK, NAK = 128, 129
ERR_FAIL, ERR_UNKNOWN_COMMAND, ERR_FILE_NOT_FOUND = 1, 7, 10
OPENS = (OPEN_FILE_RO, OPEN_FILE_WO, CREATE_FILE, 3)  # 3: ListDirectory


def reply(payload: bytes | list[int]) -> bytes | None:
    """The answer to one FTP request payload (251 bytes), or None for a payload too short
    to be a request or that is itself a reply."""
    data = bytes(payload)
    if len(data) < HEADER.size:
        return None
    seq, session, opcode, _, _, _, _, offset = HEADER.unpack_from(data)
    if opcode in (ACK, NAK):
        return None
    if opcode in (TERMINATE_SESSION, RESET_SESSIONS):
        head = HEADER.pack((seq + 1) & 0xFFFF, session, ACK, 0, opcode, 0, 0, offset)
        body = b""
    else:
        error = ERR_FILE_NOT_FOUND if opcode in OPENS else ERR_UNKNOWN_COMMAND
        head = HEADER.pack((seq + 1) & 0xFFFF, session, NAK, 1, opcode, 0, 0, offset)
        body = bytes([error])
    return (head + body).ljust(PAYLOAD_LEN, b"\0")
