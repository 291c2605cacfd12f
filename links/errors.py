"""Typed errors of the MAVLink vehicle links, all under :class:`planner.errors.SwarmError`.

The CLI turns any of these into one clear line; callers that care about a particular
failure (a refused arm, a silent vehicle) catch the specific class.
"""

from __future__ import annotations

from planner.errors import SwarmError

# MAV_RESULT values (common.xml), named here so messages read well without a dialect import.
MAV_RESULT_NAMES: dict[int, str] = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
    7: "COMMAND_LONG_ONLY",
    8: "COMMAND_INT_ONLY",
    9: "UNSUPPORTED_MAV_FRAME",
}


class LinkError(SwarmError):
    """Base of every failure of a vehicle link (transport, protocol, vehicle refusal)."""


class LinkConnectError(LinkError):
    """The connection URL cannot be opened (bad URL, port in use, no such device)."""


class CommandError(LinkError):
    """Base of COMMAND_LONG failures; names the vehicle and the MAV_CMD."""

    def __init__(self, message: str, *, sysid: int, command: int) -> None:
        super().__init__(message)
        self.sysid = sysid
        self.command = command


class CommandTimeout(CommandError):
    """No COMMAND_ACK arrived after every retry."""


class CommandRejected(CommandError):
    """The vehicle answered with a MAV_RESULT other than ACCEPTED (``result``)."""

    def __init__(self, message: str, *, sysid: int, command: int, result: int) -> None:
        super().__init__(message, sysid=sysid, command=command)
        self.result = result

    @property
    def result_name(self) -> str:
        return MAV_RESULT_NAMES.get(self.result, str(self.result))


class CommandUnsupported(CommandRejected):
    """The vehicle does not implement the command (MAV_RESULT_UNSUPPORTED)."""


class LinkLost(LinkError):
    """The vehicle's heartbeats stopped (no heartbeat within the presence timeout)."""


class LinkNotReady(LinkError):
    """``wait_ready`` timed out; the message says which readiness condition was missing."""


class SigningError(LinkNotReady):
    """Packets arrive from the vehicle but none pass MAVLink 2 signature checks (wrong key)."""


class GcsConflict(LinkError):
    """Another ground station is commanding the vehicle; the message names it."""


class StateTimeout(LinkError):
    """A commanded change (mode, armed state, altitude) was acknowledged but never observed."""


class ClockStalled(LinkError):
    """A lockstep clock stopped advancing: the simulation sharing it is gone or stuck."""
