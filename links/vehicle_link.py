"""One vehicle over MAVLink: telemetry, presence, commands with ACK and retry, mode switching
and setpoint streaming, for the autopilot classes in :mod:`links.autopilot` to drive.

A :class:`MavlinkVehicleLink` is created by its connection (``MavlinkConnection.vehicle``),
which hands it the vehicle's inbound messages through :data:`DISPATCH`; it needs of the
connection only what :class:`LinkHost` names, so this module does not import it.
"""

from __future__ import annotations

import logging
import math
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from links.autopilot import Autopilot, autopilot_for
from links.clock import Clock, MonotonicClock
from links.errors import (
    MAV_RESULT_NAMES,
    CommandRejected,
    CommandTimeout,
    CommandUnsupported,
    GcsConflict,
    LinkLost,
    LinkNotReady,
    SigningError,
    StateTimeout,
)
from links.lifetime import Closing
from links.mavconst import (
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_FRAME_LOCAL_NED,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_UNDEFINED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_UNSUPPORTED,
    MAV_SYS_STATUS_PREARM_CHECK,
    MSG_ATTITUDE,
    MSG_EXTENDED_SYS_STATE,
    MSG_GLOBAL_POSITION_INT,
    MSG_HEARTBEAT,
    MSG_LOCAL_POSITION_NED,
    MSG_SYS_STATUS,
    TYPE_MASK_VELOCITY,
    TYPE_MASK_VELOCITY_YAW,
    TYPE_MASK_VELOCITY_YAW_RATE,
    MAVMessage,
    command_name,
)
from links.streamer import ClockScheduler, SetpointStreamer, StreamScheduler
from links.tlog import TlogWriter
from planner.errors import ConfigError
from planner.types import Setpoint, VehicleState

log = logging.getLogger(__name__)

_POLL_S = 0.05
# sitl_fake's STATUSTEXT when a second GCS commands it (MAVLink has no message for this)
_GCS_CONFLICT_TEXT = re.compile(r"GCS conflict: (?P<sysid>\d+)/(?P<compid>\d+) at "
                                r"(?P<address>\S+)")


@dataclass(frozen=True)
class OtherGcs:
    """Another ground station seen commanding a vehicle (``address`` as far as known)."""

    system_id: int
    component_id: int
    address: str

    def __str__(self) -> str:
        return f"system {self.system_id}, component {self.component_id}, address {self.address}"


@dataclass(frozen=True)
class GeoSample:
    """A geographic point the vehicle reported (degrees, metres AMSL) with its LOCAL_NED
    coordinates (m): HOME_POSITION's home with its x/y/z, GPS_GLOBAL_ORIGIN's origin (local
    0, 0, 0), or a GLOBAL_POSITION_INT with the LOCAL_POSITION_NED latest at its arrival.
    From any of them the vehicle's LOCAL_NED origin follows (see gcs.preflight)."""

    source: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    north_m: float
    east_m: float
    down_m: float


@dataclass(frozen=True)
class LinkConfig:
    """Per-vehicle link parameters (rates in Hz, times in seconds)."""

    setpoint_rate_hz: float = 20.0
    presence_timeout_s: float = 3.0
    command_timeout_s: float = 1.0
    command_retries: int = 3
    telemetry_rate_hz: float = 20.0
    """Requested rate of LOCAL_POSITION_NED and ATTITUDE (what the controller consumes)."""
    status_rate_hz: float = 2.0
    """Requested rate of SYS_STATUS, EXTENDED_SYS_STATE and GLOBAL_POSITION_INT."""
    heartbeat_rate_hz: float = 4.0
    """Requested HEARTBEAT rate: mode and arming changes are confirmed from heartbeats, so
    this bounds how long a confirmed command takes (the firmware default is 1 Hz)."""
    mode_timeout_s: float = 3.0
    arm_timeout_s: float = 3.0
    takeoff_timeout_s: float = 30.0
    takeoff_tolerance_m: float = 0.3
    offboard_warmup_s: float = 0.5
    setpoint_stale_s: float | None = 1.0
    """A setpoint not renewed for this long (wall clock) is streamed as zero velocity."""
    target_component: int = 1
    require_prearm_healthy: bool = True

    def __post_init__(self) -> None:
        positive = (
            "setpoint_rate_hz", "presence_timeout_s", "command_timeout_s", "telemetry_rate_hz",
            "status_rate_hz", "heartbeat_rate_hz", "mode_timeout_s", "arm_timeout_s",
            "takeoff_timeout_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"LinkConfig.{name} must be a finite number > 0, got {value!r}")
        for name in ("takeoff_tolerance_m", "offboard_warmup_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"LinkConfig.{name} must be a finite number >= 0, got {value!r}")
        if not (isinstance(self.command_retries, int) and 0 <= self.command_retries <= 20):
            raise ConfigError(
                f"LinkConfig.command_retries must be 0..20, got {self.command_retries!r}"
            )
        if not (isinstance(self.target_component, int) and 0 <= self.target_component <= 255):
            raise ConfigError(
                f"LinkConfig.target_component must be 0..255, got {self.target_component!r}"
            )


class LinkHost(Protocol):
    """What a vehicle link needs of the connection it lives on (``MavlinkConnection``)."""

    url: str
    clock: Clock
    scheduler: StreamScheduler | ClockScheduler | None
    counters: dict[str, int]

    @property
    def signed(self) -> bool: ...

    def send(self, msg: MAVMessage, *, sysid: int | None = None) -> None: ...

    def time_boot_ms(self) -> int: ...

    def note_other_gcs(self, other: OtherGcs, *, vehicle: int | None, commanding: bool,
                       how: str) -> None: ...


class _PendingCommand:
    """A COMMAND_ACK matcher, registered before the COMMAND_LONG goes out."""

    def __init__(self, command: int) -> None:
        self.command = command
        self.result: int | None = None
        self.progress = 0


class MavlinkVehicleLink(Closing):
    """Commands, telemetry and setpoint streaming for one vehicle (``sysid``)."""

    def __init__(self, conn: LinkHost, sysid: int, config: LinkConfig, *,
                 tlog_path: str | Path | None = None) -> None:
        self.conn = conn
        self.sysid = sysid
        self.config = config
        self.tlog = TlogWriter(tlog_path) if tlog_path is not None else None
        self._clock = conn.clock
        self._cond = threading.Condition()
        self._command_lock = threading.Lock()
        self._pending: dict[int, _PendingCommand] = {}
        self._autopilot: Autopilot | None = None
        self._heartbeat_s: float | None = None
        self._was_present = False
        self._base_mode = 0
        self._custom_mode = 0
        self._system_status = 0
        self._position_ned_m: tuple[float, float, float] | None = None
        self._velocity_ned_m_s = (0.0, 0.0, 0.0)
        self._position_s = 0.0
        self._yaw_rad: float | None = None
        self._yaw_rate_rad_s = 0.0
        self._landed_state = MAV_LANDED_STATE_UNDEFINED
        self._sys_status: tuple[int, int, int] | None = None  # present, enabled, health
        self._battery_remaining: float | None = None
        self._home_amsl_m: float | None = None
        self._geo: dict[str, GeoSample] = {}
        self._presence_listeners: list[Callable[[MavlinkVehicleLink, bool], None]] = []
        self.presence_lost_count = 0
        self.peer_signs = False  # the vehicle's packets carry MAVLink 2 signatures
        self.unsupported_autopilot: int | None = None
        self.status_texts: list[str] = []
        self.other_gcs: OtherGcs | None = None
        """Set when another GCS is seen commanding this vehicle; commands then raise."""
        self.non_finite_samples = 0
        """Telemetry samples dropped because a value was NaN or infinite."""
        self.streamer = SetpointStreamer(self._send_setpoint, config.setpoint_rate_hz,
                                         name=f"vehicle-{sysid}",
                                         stale_after_s=config.setpoint_stale_s)

    # -- inbound (called on the receive thread through DISPATCH) ---------------------------
    def _on_heartbeat(self, msg: MAVMessage) -> None:
        if msg.autopilot == MAV_AUTOPILOT_INVALID:
            return  # another GCS or a peripheral speaking for this sysid
        with self._cond:
            if self._autopilot is None and msg.autopilot != self.unsupported_autopilot:
                self._autopilot = autopilot_for(msg.autopilot)
                if self._autopilot is None:
                    self.unsupported_autopilot = msg.autopilot
                    log.error("vehicle %d: unsupported autopilot %d", self.sysid, msg.autopilot)
            self._heartbeat_s = self._clock.now()
            self._base_mode = msg.base_mode
            self._custom_mode = msg.custom_mode
            self._system_status = msg.system_status
            self._cond.notify_all()
        if not self._was_present:
            self._set_presence(True)

    def _finite(self, mtype: str, values: tuple[float, ...]) -> bool:
        """False (and the sample counted, never stored) when a value is NaN or infinite."""
        if all(math.isfinite(v) for v in values):
            return True
        self.non_finite_samples += 1
        self.conn.counters["non_finite_telemetry"] += 1
        if self.non_finite_samples == 1:
            log.warning("vehicle %d: %s with a non-finite value dropped (further ones are "
                        "counted only)", self.sysid, mtype)
        return False

    def _on_local_position(self, msg: MAVMessage) -> None:
        values = tuple(float(v) for v in (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))
        if not self._finite("LOCAL_POSITION_NED", values):
            return
        with self._cond:
            self._position_ned_m = (values[0], values[1], values[2])
            self._velocity_ned_m_s = (values[3], values[4], values[5])
            self._position_s = self._clock.now()
            self._cond.notify_all()

    def _on_attitude(self, msg: MAVMessage) -> None:
        yaw_rad, yaw_rate_rad_s = float(msg.yaw), float(msg.yawspeed)
        if not self._finite("ATTITUDE", (yaw_rad, yaw_rate_rad_s)):
            return
        with self._cond:
            self._yaw_rad = yaw_rad
            self._yaw_rate_rad_s = yaw_rate_rad_s
            self._cond.notify_all()

    def _on_sys_status(self, msg: MAVMessage) -> None:
        with self._cond:
            self._sys_status = (msg.onboard_control_sensors_present,
                                msg.onboard_control_sensors_enabled,
                                msg.onboard_control_sensors_health)
            if msg.battery_remaining >= 0:
                self._battery_remaining = msg.battery_remaining / 100.0
            self._cond.notify_all()

    def _on_extended_sys_state(self, msg: MAVMessage) -> None:
        with self._cond:
            self._landed_state = msg.landed_state
            self._cond.notify_all()

    def _on_global_position(self, msg: MAVMessage) -> None:
        with self._cond:
            self._home_amsl_m = (msg.alt - msg.relative_alt) / 1000.0
            if self._position_ned_m is not None and (msg.lat, msg.lon) != (0, 0):
                self._geo_sample("GLOBAL_POSITION_INT", msg.lat, msg.lon, msg.alt,
                                 self._position_ned_m)
            self._cond.notify_all()

    def _on_home_position(self, msg: MAVMessage) -> None:
        with self._cond:
            self._geo_sample("HOME_POSITION", msg.latitude, msg.longitude, msg.altitude,
                             (float(msg.x), float(msg.y), float(msg.z)))
            self._cond.notify_all()

    def _on_gps_global_origin(self, msg: MAVMessage) -> None:
        with self._cond:
            self._geo_sample("GPS_GLOBAL_ORIGIN", msg.latitude, msg.longitude, msg.altitude,
                             (0.0, 0.0, 0.0))
            self._cond.notify_all()

    def _geo_sample(self, source: str, lat_e7: int, lon_e7: int, alt_mm: int,
                    ned_m: tuple[float, float, float]) -> None:
        values = (lat_e7 / 1e7, lon_e7 / 1e7, alt_mm / 1000.0, *ned_m)
        if self._finite(source, values) and abs(values[0]) <= 90 and abs(values[1]) <= 180:
            self._geo[source] = GeoSample(source, *values)

    def _on_command_ack(self, msg: MAVMessage) -> None:
        with self._cond:
            pending = self._pending.get(msg.command)
            if pending is not None:
                pending.result = msg.result
                pending.progress = getattr(msg, "progress", 0)
                self._cond.notify_all()

    def _on_statustext(self, msg: MAVMessage) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
        text = text.rstrip("\x00")
        log.info("vehicle %d says: %s", self.sysid, text)
        self.status_texts = (self.status_texts + [text])[-50:]
        conflict = _GCS_CONFLICT_TEXT.match(text)
        if conflict is not None:
            other = OtherGcs(int(conflict["sysid"]), int(conflict["compid"]), conflict["address"])
            self.conn.note_other_gcs(other, vehicle=self.sysid, commanding=True,
                                     how="the vehicle reports it")

    # -- presence -----------------------------------------------------------------------------
    @property
    def present(self) -> bool:
        """True while heartbeats arrive within ``presence_timeout_s`` of each other."""
        hb = self._heartbeat_s
        return hb is not None and self._clock.now() - hb < self.config.presence_timeout_s

    def add_presence_listener(self, listener: Callable[[MavlinkVehicleLink, bool], None]) -> None:
        """Call ``listener(link, present)`` on the receive thread at each lost/found change."""
        self._presence_listeners.append(listener)

    def _check_presence(self) -> None:
        if self._was_present and not self.present:
            self._set_presence(False)

    def _set_presence(self, present: bool) -> None:
        self._was_present = present
        if present:
            log.info("vehicle %d present on %s", self.sysid, self.conn.url)
        else:
            self.presence_lost_count += 1
            log.warning("vehicle %d lost: no heartbeat for %.1f s", self.sysid,
                        self.config.presence_timeout_s)
        for listener in list(self._presence_listeners):
            try:
                listener(self, present)
            except Exception:
                log.exception("presence listener failed")

    # -- state ----------------------------------------------------------------------------------
    @property
    def flavour(self) -> str:
        """``"px4"`` or ``"ardupilot"``; raises LinkNotReady before the first heartbeat."""
        return self.autopilot.flavour

    @property
    def autopilot(self) -> Autopilot:
        if self._autopilot is None:
            raise LinkNotReady(f"vehicle {self.sysid}: no autopilot heartbeat yet")
        return self._autopilot

    @property
    def armed(self) -> bool:
        return bool(self._base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        if self._autopilot is None:
            return ""
        return self._autopilot.mode_name(self._base_mode, self._custom_mode)

    @property
    def home_amsl_m(self) -> float | None:
        return self._home_amsl_m

    def geo_samples(self) -> dict[str, GeoSample]:
        """The latest geographic sample of each kind received (see GeoSample), by source."""
        with self._cond:
            return dict(self._geo)

    @property
    def landed(self) -> bool:
        if self._landed_state != MAV_LANDED_STATE_UNDEFINED:
            return self._landed_state == MAV_LANDED_STATE_ON_GROUND
        return not self.armed

    @property
    def prearm_healthy(self) -> bool:
        status = self._sys_status
        if status is None:
            return False
        present, enabled, health = status
        if present & MAV_SYS_STATUS_PREARM_CHECK:
            return bool(health & MAV_SYS_STATUS_PREARM_CHECK)
        return (enabled & ~health) == 0

    def telemetry(self) -> VehicleState:
        """The latest LOCAL_NED state; ``time_s`` is the clock time it was received."""
        with self._cond:
            if self._position_ned_m is None:
                raise LinkNotReady(f"vehicle {self.sysid}: no LOCAL_POSITION_NED received yet")
            return VehicleState(
                vehicle_id=self.sysid,
                time_s=self._position_s,
                position_ned_m=self._position_ned_m,
                velocity_ned_m_s=self._velocity_ned_m_s,
                yaw_rad=self._yaw_rad if self._yaw_rad is not None else 0.0,
                yaw_rate_rad_s=self._yaw_rate_rad_s,
                armed=self.armed,
                mode=self.mode,
                landed=self.landed,
                battery_remaining=self._battery_remaining,
            )

    # -- waiting ---------------------------------------------------------------------------------
    def _wait(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Wait until ``predicate()`` holds or ``timeout_s`` of clock time have passed.

        On the monotonic clock the wait wakes on every state change; any other (virtual)
        clock is polled through its own ``sleep``, so a ManualClock times out at once in
        real terms. Either way the wait ends after ``max(60, 10 * timeout_s)`` real seconds."""
        deadline = self._clock.now() + timeout_s
        real_deadline = time.monotonic() + max(60.0, 10.0 * timeout_s)
        virtual = not isinstance(self._clock, MonotonicClock)
        while True:
            with self._cond:
                if predicate():
                    return True
                remaining = deadline - self._clock.now()
                if remaining <= 0 or time.monotonic() >= real_deadline:
                    return False
                if not virtual:
                    self._cond.wait(min(remaining, _POLL_S))
                    continue
            self._clock.sleep(min(remaining, _POLL_S))

    def wait_ready(self, timeout_s: float = 15.0) -> None:
        """Return once a heartbeat was seen, the firmware is known, message intervals are
        requested, position and attitude flow and pre-arm checks pass; else LinkNotReady."""
        deadline = self._clock.now() + timeout_s
        if not self._wait(lambda: self._heartbeat_s is not None, timeout_s):
            if self.conn.counters["bad_signature"] > 0:
                raise SigningError(
                    f"vehicle {self.sysid} on {self.conn.url}: packets arrive but fail the "
                    f"MAVLink 2 signature check ({self.conn.counters['bad_signature']} rejected): "
                    "wrong signing key, or the vehicle does not sign"
                )
            hint = ("with the signing key of this link" if self.conn.signed else
                    "unsigned (a vehicle with a signing key answers only signed peers)")
            raise LinkNotReady(
                f"vehicle {self.sysid}: no heartbeat on {self.conn.url} within {timeout_s:g} s, "
                f"{hint}"
            )
        if self._autopilot is None:
            raise LinkNotReady(f"vehicle {self.sysid}: autopilot type "
                               f"{self.unsupported_autopilot} not supported (PX4 or ArduPilot "
                               "only)")
        if self.peer_signs and not self.conn.signed:
            raise SigningError(f"vehicle {self.sysid} signs its packets (MAVLink 2 signing) but "
                               "this connection has no signing key; it would refuse our commands")
        self.request_message_intervals()

        def missing() -> list[str]:
            what = []
            if self._position_ned_m is None:
                what.append("LOCAL_POSITION_NED")
            if self._yaw_rad is None:
                what.append("ATTITUDE")
            if self.config.require_prearm_healthy and not self.prearm_healthy:
                what.append("pre-arm checks (SYS_STATUS)")
            return what

        remaining = max(0.0, deadline - self._clock.now())
        if not self._wait(lambda: not missing(), remaining):
            raise LinkNotReady(f"vehicle {self.sysid}: not ready within {timeout_s:g} s, "
                               f"missing: {', '.join(missing())}")
        log.info("vehicle %d ready (%s, mode %s)", self.sysid, self.flavour, self.mode)

    def request_message_intervals(self) -> None:
        """Ask for the telemetry the controller needs at the configured rates; a vehicle
        that refuses keeps its default rates (logged, not fatal)."""
        rates = {
            MSG_HEARTBEAT: self.config.heartbeat_rate_hz,
            MSG_LOCAL_POSITION_NED: self.config.telemetry_rate_hz,
            MSG_ATTITUDE: self.config.telemetry_rate_hz,
            MSG_SYS_STATUS: self.config.status_rate_hz,
            MSG_EXTENDED_SYS_STATE: self.config.status_rate_hz,
            MSG_GLOBAL_POSITION_INT: self.config.status_rate_hz,
        }
        for msg_id, rate_hz in rates.items():
            try:
                self.command(MAV_CMD_SET_MESSAGE_INTERVAL, param1=msg_id, param2=1e6 / rate_hz)
            except (CommandRejected, CommandTimeout) as exc:
                log.warning("vehicle %d: message interval for %d not set: %s", self.sysid,
                            msg_id, exc)

    def wait_altitude(self, alt_m: float, timeout_s: float) -> None:
        """Wait until the vehicle is within the takeoff tolerance of ``alt_m`` (up)."""
        target = alt_m - self.config.takeoff_tolerance_m

        def high_enough() -> bool:
            pos = self._position_ned_m
            return pos is not None and -pos[2] >= target

        if not self._wait(high_enough, timeout_s):
            pos = self._position_ned_m
            now_alt = -pos[2] if pos is not None else float("nan")
            raise StateTimeout(f"vehicle {self.sysid}: altitude {now_alt:.2f} m, did not reach "
                               f"{alt_m:g} m within {timeout_s:g} s")

    def wait_landed(self, timeout_s: float = 60.0) -> None:
        if not self._wait(lambda: self.landed, timeout_s):
            raise StateTimeout(f"vehicle {self.sysid}: not landed within {timeout_s:g} s")

    def wait_setpoints_sent(self, duration_s: float) -> None:
        """Let the streamer run ``duration_s`` and at least a few ticks (PX4 OFFBOARD entry)."""
        start_sent = self.streamer.sent
        needed = max(3, int(duration_s * self.streamer.rate_hz))
        limit_s = max(2.0, 4 * duration_s)
        self._clock.sleep(duration_s)
        if not self._wait(lambda: self.streamer.sent - start_sent >= needed, limit_s):
            raise StateTimeout(f"vehicle {self.sysid}: setpoint stream did not start "
                               f"({self.streamer.sent - start_sent} sent)")

    # -- commands -------------------------------------------------------------------------------
    def command(self, command: int, *, param1: float = 0.0, param2: float = 0.0,
                param3: float = 0.0, param4: float = 0.0, param5: float = 0.0,
                param6: float = 0.0, param7: float = 0.0, timeout_s: float | None = None,
                retries: int | None = None) -> None:
        """Send COMMAND_LONG and wait for its COMMAND_ACK; the matcher is registered before
        the first send, each retry increments ``confirmation``. Raises CommandTimeout,
        CommandRejected(result), CommandUnsupported or LinkLost."""
        timeout_s = self.config.command_timeout_s if timeout_s is None else timeout_s
        retries = self.config.command_retries if retries is None else retries
        name = command_name(command)
        if self.other_gcs is not None:
            raise GcsConflict(f"vehicle {self.sysid}: another GCS ({self.other_gcs}) is "
                              f"commanding this vehicle; {name} not sent")
        if not self.present:
            raise LinkLost(f"vehicle {self.sysid}: not present, {name} not sent")
        with self._command_lock:
            pending = _PendingCommand(command)
            with self._cond:
                self._pending[command] = pending
            try:
                self._command_attempts(pending, name, (param1, param2, param3, param4, param5,
                                                       param6, param7), timeout_s, retries)
            finally:
                with self._cond:
                    self._pending.pop(command, None)

    def _command_attempts(self, pending: _PendingCommand, name: str,
                          params: tuple[float, ...], timeout_s: float, retries: int) -> None:
        for attempt in range(retries + 1):
            with self._cond:
                pending.result = None
            msg = mavlink2.MAVLink_command_long_message(
                self.sysid, self.config.target_component, pending.command, min(attempt, 255),
                *params)
            self.conn.send(msg, sysid=self.sysid)
            wait_s = timeout_s
            while self._wait(lambda: pending.result is not None, wait_s):
                with self._cond:
                    result = pending.result
                    pending.result = None
                if result == MAV_RESULT_ACCEPTED:
                    return
                if result == MAV_RESULT_IN_PROGRESS:
                    wait_s = 3 * timeout_s  # still working: keep listening, do not resend
                    continue
                result_name = MAV_RESULT_NAMES.get(int(result or 0), str(result))
                text = f"vehicle {self.sysid}: {name} refused ({result_name})"
                if result == MAV_RESULT_UNSUPPORTED:
                    raise CommandUnsupported(text, sysid=self.sysid, command=pending.command,
                                             result=int(result))
                raise CommandRejected(text, sysid=self.sysid, command=pending.command,
                                      result=int(result or 0))
            log.debug("vehicle %d: no ACK for %s (attempt %d)", self.sysid, name, attempt + 1)
        if not self.present:
            raise LinkLost(f"vehicle {self.sysid}: lost while waiting for the ACK of {name}")
        raise CommandTimeout(f"vehicle {self.sysid}: no COMMAND_ACK for {name} after "
                             f"{retries + 1} attempts of {timeout_s:g} s",
                             sysid=self.sysid, command=pending.command)

    def set_mode(self, name: str) -> None:
        """Switch to mode ``name`` (firmware naming) and wait until heartbeats show it."""
        autopilot = self.autopilot
        p1, p2, p3 = autopilot.set_mode_params(name)
        self.command(MAV_CMD_DO_SET_MODE, param1=p1, param2=p2, param3=p3)
        if not self._wait(lambda: self.mode == name, self.config.mode_timeout_s):
            raise StateTimeout(f"vehicle {self.sysid}: mode {name} acknowledged but the vehicle "
                               f"reports {self.mode} after {self.config.mode_timeout_s:g} s")

    def set_armed(self, armed: bool, *, force: bool = False) -> None:
        """Arm or disarm (MAV_CMD_COMPONENT_ARM_DISARM) and wait for the heartbeat to agree."""
        self.command(MAV_CMD_COMPONENT_ARM_DISARM, param1=1.0 if armed else 0.0,
                     param2=21196.0 if force else 0.0)
        if not self._wait(lambda: self.armed == armed, self.config.arm_timeout_s):
            what = "arm" if armed else "disarm"
            raise StateTimeout(f"vehicle {self.sysid}: {what} acknowledged but not reported "
                               f"within {self.config.arm_timeout_s:g} s")

    def arm(self) -> None:
        self.autopilot.arm(self)

    def disarm(self, *, force: bool = False) -> None:
        self.stop_streaming()
        self.set_armed(False, force=force)

    def takeoff(self, alt_m: float, *, timeout_s: float | None = None) -> None:
        """Climb to ``alt_m`` above home and return once there (within the tolerance)."""
        if not (math.isfinite(alt_m) and alt_m > 0):
            raise ConfigError(f"takeoff altitude must be > 0 m, got {alt_m!r}")
        self.autopilot.takeoff(self, alt_m, timeout_s or self.config.takeoff_timeout_s)

    def start_offboard(self) -> None:
        """Hand control to the setpoint stream: PX4 OFFBOARD (after streaming), ArduPilot
        GUIDED. With no setpoint yet, a zero velocity is streamed (hover)."""
        self.autopilot.start_offboard(self)

    def hold(self) -> None:
        """Stop and hold position (PX4 HOLD = AUTO.LOITER; ArduPilot zero velocity in GUIDED,
        else BRAKE)."""
        self.autopilot.hold(self)

    def land(self) -> None:
        self.autopilot.land(self)

    def rtl(self) -> None:
        self.autopilot.rtl(self)

    # -- setpoints -------------------------------------------------------------------------------
    def stream(self, setpoint: Setpoint) -> None:
        """Make ``setpoint`` the one the streamer sends from its next tick on."""
        self.streamer.set(setpoint)
        if not self.streamer.running:
            self.streamer.start(self.conn.scheduler)

    def stream_zero_velocity(self) -> None:
        self.stream(Setpoint(time_s=self._clock.now(), velocity_ned_m_s=(0.0, 0.0, 0.0)))

    def ensure_streaming(self) -> None:
        """Stream the latest setpoint, or a zero velocity when there is none."""
        if self.streamer.latest is None:
            self.stream_zero_velocity()
        elif not self.streamer.running:
            self.streamer.start(self.conn.scheduler)

    def stop_streaming(self) -> None:
        self.streamer.stop()

    def stream_stats(self) -> dict[str, float | int]:
        """The streamer's rate and jitter, plus ``non_finite_telemetry`` (dropped samples)."""
        return {**self.streamer.stats(), "non_finite_telemetry": self.non_finite_samples}

    def _send_setpoint(self, sp: Setpoint) -> None:
        vn, ve, vd = sp.velocity_ned_m_s
        yaw = yaw_rate = 0.0
        if sp.yaw_rate_rad_s is not None:
            mask, yaw_rate = TYPE_MASK_VELOCITY_YAW_RATE, sp.yaw_rate_rad_s
        elif sp.yaw_rad is not None:
            mask, yaw = TYPE_MASK_VELOCITY_YAW, sp.yaw_rad
        else:
            mask = TYPE_MASK_VELOCITY
        msg = mavlink2.MAVLink_set_position_target_local_ned_message(
            self.conn.time_boot_ms(), self.sysid, self.config.target_component,
            MAV_FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, yaw, yaw_rate)
        self.conn.send(msg, sysid=self.sysid)

    def close(self) -> None:
        """Stop streaming and close this link's own tlog (the connection stays open)."""
        self.streamer.stop()
        if self.tlog is not None:
            self.tlog.close()


DISPATCH: dict[str, Callable[[MavlinkVehicleLink, MAVMessage], None]] = {
    "HEARTBEAT": MavlinkVehicleLink._on_heartbeat,
    "LOCAL_POSITION_NED": MavlinkVehicleLink._on_local_position,
    "ATTITUDE": MavlinkVehicleLink._on_attitude,
    "SYS_STATUS": MavlinkVehicleLink._on_sys_status,
    "EXTENDED_SYS_STATE": MavlinkVehicleLink._on_extended_sys_state,
    "GLOBAL_POSITION_INT": MavlinkVehicleLink._on_global_position,
    "HOME_POSITION": MavlinkVehicleLink._on_home_position,
    "GPS_GLOBAL_ORIGIN": MavlinkVehicleLink._on_gps_global_origin,
    "COMMAND_ACK": MavlinkVehicleLink._on_command_ack,
    "STATUSTEXT": MavlinkVehicleLink._on_statustext,
}
"""The one inbound dispatch table: message type -> handler of the source vehicle's link."""
