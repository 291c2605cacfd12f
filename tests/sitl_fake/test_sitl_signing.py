"""MAVLink 2 signing: with a key, unsigned or wrongly signed commands are rejected and counted."""

from __future__ import annotations

import math
import os
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_fake import FakeSwarm, SitlConfigError, free_udp_ports
from tests.polling import wait_until
from tests.sitl_fake.mavclient import MavClient

M = mavlink2
KEY = bytes(range(32))


def test_signing_key_must_be_32_bytes() -> None:
    with pytest.raises(SitlConfigError):
        FakeSwarm(n=1, base_port=free_udp_ports(1)[0], signing_key=b"short")


def test_signed_commands_accepted_unsigned_and_wrong_key_rejected() -> None:
    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], speedup=2.0, signing_key=KEY) as sw, \
            MavClient(sw.ports[0]) as plain, \
            MavClient(sw.ports[0], signing_key=os.urandom(32)) as wrong, \
            MavClient(sw.ports[0], signing_key=KEY) as good:
        # the wrong-key client uses the same (link, sysid, compid) stream as the good one: its
        # packets must not advance that stream's replay timestamp
        # no unsigned message is accepted, HEARTBEAT included: the plain client hears nothing
        assert plain.heartbeat_of(1, timeout_s=1.0) is None
        assert plain.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=1.0) is None
        assert plain.raw_count == 0
        assert sw.counters(0)["rejected_unsigned"] >= 1
        assert not sw.truth(0).armed
        wrong.mav.signing.timestamp += 100_000_000  # 1000 s ahead of the good client
        before = sw.counters(0)["rejected_unsigned"]
        assert wrong.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=1.0) is None
        assert sw.counters(0)["rejected_unsigned"] > before
        assert wrong.raw_count == 0
        assert not sw.truth(0).armed
        # the right key: accepted, and the vehicle's replies verify against the key
        ack = good.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert ack._signed  # checked by pymavlink with the key
        assert sw.truth(0).armed
        plain.poll(0.5)
        assert plain.raw_count == 0  # telemetry goes to the signed peer only


def test_unsigned_heartbeats_do_not_hold_off_the_lost_gcs_failsafe() -> None:
    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], speedup=4.0, signing_key=KEY) as sw, \
            MavClient(sw.ports[0]) as plain, MavClient(sw.ports[0], signing_key=KEY) as good:
        int32 = M.MAV_PARAM_TYPE_INT32
        assert good.param_set(1, "NAV_DLL_ACT", _px4_int(3), int32) is not None  # LAND
        assert good.param_set(1, "COM_DL_LOSS_T", _px4_int(5), int32) is not None
        ack = good.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        ack = good.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                           488.0 + 5.0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED

        def climbed() -> bool:
            good.heartbeat()
            return sw.truth(0).position_ned_m[2] < -4.5

        def failsafe() -> bool:
            plain.heartbeat()
            plain.poll(0.05)
            return sw.truth(0).mode == "LAND"

        assert wait_until(climbed, 20.0)
        # the signed GCS goes silent; an unsigned sender keeps sending GCS heartbeats
        assert wait_until(failsafe, 20.0)
        assert plain.raw_count == 0


def _px4_int(value: int) -> float:
    """An int32 parameter as PX4 puts it in PARAM_SET's float field (bytewise)."""
    return float(struct.unpack("<f", struct.pack("<i", value))[0])
