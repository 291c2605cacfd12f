"""MAVLink vehicle links over pymavlink's codec: one connection per URL, one link per vehicle.

A :class:`MavlinkConnection` (:mod:`links.connection`) owns a transport
(:mod:`links.transport`: UDP in/out, TCP, serial), one receive thread and ONE dispatch table
for inbound messages; it routes each message by source system id to the
:class:`MavlinkVehicleLink` (:mod:`links.vehicle_link`) of that vehicle, drops messages
addressed to another ``target_system``, sends the GCS heartbeat, and records a ``.tlog``.
Several vehicles may share one connection. pymavlink is used as a codec only
(``MAVLink.pack`` / ``parse_buffer``), so no module-global dialect or environment variable is
involved. This module gathers the public names of those three.
"""

from __future__ import annotations

from links.connection import MavlinkConnection
from links.mavconst import (
    TYPE_MASK_VELOCITY,
    TYPE_MASK_VELOCITY_YAW,
    TYPE_MASK_VELOCITY_YAW_RATE,
)
from links.transport import TransportClosed, open_transport
from links.vehicle_link import DISPATCH, LinkConfig, LinkHost, MavlinkVehicleLink, OtherGcs

__all__ = [
    "DISPATCH",
    "TYPE_MASK_VELOCITY",
    "TYPE_MASK_VELOCITY_YAW",
    "TYPE_MASK_VELOCITY_YAW_RATE",
    "LinkConfig",
    "LinkHost",
    "MavlinkConnection",
    "MavlinkVehicleLink",
    "OtherGcs",
    "TransportClosed",
    "open_transport",
]
