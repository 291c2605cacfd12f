"""FakeSwarm: N emulated vehicles on UDP 127.0.0.1, driven by one thread on a scaled clock.

Frame convention: every vehicle shares ONE local origin, the EKF origin at ``home``
(lat_deg, lon_deg, alt_m AMSL). Vehicle i spawns at its start point ``(north_m, east_m)`` in
that shared LOCAL_NED frame (default: ``east = i * spacing_m``), on flat ground at the origin's
altitude (down = 0). So LOCAL_POSITION_NED of every vehicle is in the same frame;
GLOBAL_POSITION_INT is home + local NED (flat-earth conversion); HOME_POSITION is the vehicle's
own spawn point (its lat/lon, and x/y = the spawn point in the shared frame), which is also
where RTL returns.

Vehicle i has system ID i+1, component 1, listens on 127.0.0.1:base_port+i (or the
``system_ids`` and ``ports`` given, one per vehicle), and sends its
telemetry (and any answer) only to peers: at most ``max_peers`` addresses that sent it a valid
HEARTBEAT (signed, with a signing key) and were heard within ``client_timeout_s`` wall seconds
(5 by default), plus every ``outs`` address (see ``sitl_fake.peers``). One thread
runs everything: a fixed-rate physics tick (50 Hz simulated by default) on a clock that runs
``speedup`` times faster than the wall clock, and non-blocking sockets polled with a selector
between ticks. Time-based behaviour (timeouts, faults, ``time_boot_ms``) follows simulated time.

With ``lockstep=True`` there is no wall-clock pacing at all: ``swarm.clock`` (a
:class:`sitl_fake.lockstep.LockstepClock`) is the simulated time, shared with the GCS in the
same process, and the loop steps only when the GCS waits on it (see ``sitl_fake.lockstep``);
``speedup`` is then ignored and peer expiry (``client_timeout_s``) counts simulated seconds.
"""

from __future__ import annotations

import logging
import math
import random
import selectors
import socket
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from sitl_fake.errors import SitlConfigError, SitlRuntimeError
from sitl_fake.faults import Address, FaultConfig, FaultLink
from sitl_fake.flavours import make_flavour
from sitl_fake.lockstep import LockstepClock, LockstepError
from sitl_fake.physics import Fleet
from sitl_fake.telemetry import Snapshot
from sitl_fake.vehicle import DEFAULT_STREAM_HZ, STREAM_IDS, Vehicle

log = logging.getLogger(__name__)

_STREAM_COL = {mid: k for k, mid in enumerate(STREAM_IDS)}
MAX_BACKLOG_WALL_S = 0.5  # further behind than this, the clock skips ahead instead of racing


@dataclass(frozen=True)
class VehicleTruth:
    """Ground truth of one vehicle (not the noisy telemetry), in the shared LOCAL_NED frame."""

    time_s: float
    position_ned_m: tuple[float, float, float]
    velocity_ned_m_s: tuple[float, float, float]
    yaw_rad: float
    armed: bool
    mode: str
    landed: bool
    battery_remaining: float
    system_id: int


def free_udp_ports(n: int, host: str = "127.0.0.1", attempts: int = 200) -> list[int]:
    """``n`` consecutive UDP ports that are free on ``host`` right now (checked by binding).

    Candidates are drawn below Linux's ephemeral range so that client sockets opened later are
    unlikely to take them before the caller binds.
    """
    if n < 1:
        raise SitlConfigError(f"free_udp_ports needs n >= 1, got {n}")
    rng = random.SystemRandom()
    for _ in range(attempts):
        base = rng.randrange(20000, 32000 - n)
        socks: list[socket.socket] = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, base + k))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        return list(range(base, base + n))
    raise SitlRuntimeError(f"no {n} consecutive free UDP ports found on {host}")


class FakeSwarm:
    """N emulated MAVLink vehicles; use as a context manager (``with FakeSwarm(...) as swarm``)."""

    def __init__(
        self,
        n: int = 1,
        base_port: int = 14540,
        autopilot: str = "px4",
        speedup: float = 1.0,
        home: tuple[float, float, float] = (47.397742, 8.545594, 488.0),
        spacing_m: float = 2.0,
        starts_ned: Iterable[tuple[float, float]] | None = None,
        seed: int = 0,
        signing_key: bytes | None = None,
        faults: Mapping[int, FaultConfig] | None = None,
        outs: Iterable[Address] = (),
        position_noise_m: float = 0.02,
        physics_hz: float = 50.0,
        host: str = "127.0.0.1",
        client_timeout_s: float = 5.0,
        max_peers: int = 8,
        ports: Iterable[int] | None = None,
        system_ids: Iterable[int] | None = None,
        lockstep: bool = False,
    ) -> None:
        if not isinstance(n, int) or n < 1:
            raise SitlConfigError(f"n must be a positive integer, got {n!r}")
        if ports is None and not (
            isinstance(base_port, int) and 1 <= base_port and base_port + n - 1 <= 65535
        ):
            raise SitlConfigError(f"ports {base_port}..{base_port + n - 1} are not valid UDP ports")
        if not (math.isfinite(speedup) and speedup > 0):
            raise SitlConfigError(f"speedup must be a finite number > 0, got {speedup!r}")
        if len(home) != 3 or not all(math.isfinite(x) for x in home):
            raise SitlConfigError(f"home must be (lat_deg, lon_deg, alt_m), got {home!r}")
        if not (-90.0 < home[0] < 90.0 and -180.0 <= home[1] <= 180.0):
            raise SitlConfigError(f"home latitude/longitude out of range: {home!r}")
        if not math.isfinite(spacing_m):
            raise SitlConfigError(f"spacing_m must be finite, got {spacing_m!r}")
        if not (math.isfinite(position_noise_m) and position_noise_m >= 0):
            raise SitlConfigError(f"position_noise_m must be >= 0, got {position_noise_m!r}")
        if not (math.isfinite(physics_hz) and 1.0 <= physics_hz <= 1000.0):
            raise SitlConfigError(f"physics_hz must be in [1, 1000], got {physics_hz!r}")
        if not (math.isfinite(client_timeout_s) and client_timeout_s > 0):
            raise SitlConfigError(f"client_timeout_s must be > 0, got {client_timeout_s!r}")
        if not (isinstance(max_peers, int) and 1 <= max_peers <= 255):
            raise SitlConfigError(f"max_peers must be 1..255, got {max_peers!r}")
        if signing_key is not None and (
            not isinstance(signing_key, bytes) or len(signing_key) != 32
        ):
            raise SitlConfigError("signing_key must be 32 bytes")
        self.flavour_name = make_flavour(autopilot).name
        if starts_ned is None:
            starts = [(0.0, i * float(spacing_m)) for i in range(n)]
        else:
            starts = [(float(a), float(b)) for a, b in starts_ned]
            if len(starts) != n:
                raise SitlConfigError(f"starts_ned has {len(starts)} points for {n} vehicles")
            if not all(math.isfinite(a) and math.isfinite(b) for a, b in starts):
                raise SitlConfigError("starts_ned points must be finite")
        port_list = list(ports) if ports is not None else [base_port + i for i in range(n)]
        sysids = list(system_ids) if system_ids is not None else [i + 1 for i in range(n)]
        for what, values, lo, hi in (("ports", port_list, 1, 65535),
                                     ("system_ids", sysids, 1, 254)):
            if len(values) != n or len(set(values)) != n or not all(
                    isinstance(x, int) and lo <= x <= hi for x in values):
                raise SitlConfigError(f"{what} must be {n} distinct whole numbers in "
                                      f"{lo}..{hi}, got {values!r}")
        fault_map = dict(faults or {})
        for k, fc in fault_map.items():
            if not (isinstance(k, int) and 0 <= k < n):
                raise SitlConfigError(f"faults key {k!r} is not a vehicle index in 0..{n - 1}")
            if not isinstance(fc, FaultConfig):
                raise SitlConfigError(f"faults[{k}] must be a FaultConfig")
        self.n = n
        self.base_port = base_port
        self.autopilot = autopilot
        self.speedup = float(speedup)
        self.home = (float(home[0]), float(home[1]), float(home[2]))
        self.starts_ne_m = starts
        self.seed = seed
        self.signing_key = signing_key
        self.faults = fault_map
        self.outs = tuple((str(h), int(p)) for h, p in outs)
        self.position_noise_m = float(position_noise_m)
        self.dt_s = 1.0 / physics_hz
        self.host = host
        self.client_timeout_s = float(client_timeout_s)
        self.max_peers = max_peers
        self.ports = port_list
        self.system_ids = sysids
        self.ticks = 0
        self.clock_skips = 0
        self.error: BaseException | None = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._socks: list[socket.socket] = []
        self.vehicles: list[Vehicle] = []
        self.fleet = Fleet(n)
        self._noise_rng = np.random.default_rng(seed)
        self._snap = Snapshot()
        self._snap_tick = -1
        hz = np.array([DEFAULT_STREAM_HZ[m] for m in STREAM_IDS])
        with np.errstate(divide="ignore"):
            iv = np.where(hz > 0, 1.0 / np.where(hz > 0, hz, 1.0), np.inf)
        self._interval = np.tile(iv, (n, 1))
        phase = np.random.default_rng(seed + 1).uniform(0.0, 1.0, size=self._interval.shape)
        self._next_due = np.where(
            np.isfinite(self._interval),
            phase * np.where(np.isfinite(self._interval), self._interval, 0.0),
            np.inf,
        )
        self._sim_time_s = 0.0
        self.lockstep = bool(lockstep)
        self.clock: LockstepClock | None = LockstepClock(self.dt_s) if lockstep else None

    # ------------------------------------------------------------ lifecycle
    def __enter__(self) -> FakeSwarm:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        """Bind every vehicle's socket and start the simulation thread."""
        if self._thread is not None:
            return
        if self.vehicles:
            raise SitlRuntimeError("a FakeSwarm cannot be restarted after close(); make a new one")
        try:
            for i in range(self.n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._socks.append(s)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                s.bind((self.host, self.ports[i]))
                s.setblocking(False)
        except OSError as e:
            port = self.ports[len(self._socks) - 1]
            self._close_sockets()
            raise SitlRuntimeError(f"cannot bind UDP {self.host}:{port}: {e}") from e
        fleet = self.fleet
        for i in range(self.n):
            fleet.pos[i] = (self.starts_ne_m[i][0], self.starts_ne_m[i][1], 0.0)
            fault = FaultLink(self.faults.get(i, FaultConfig()), self.seed, i)
            self.vehicles.append(
                Vehicle(
                    index=i,
                    sysid=self.system_ids[i],
                    flavour=make_flavour(self.autopilot),
                    fleet=fleet,
                    sock=self._socks[i],
                    home=self.home,
                    spawn_ne_m=self.starts_ne_m[i],
                    fault=fault,
                    outs=self.outs,
                    signing_key=self.signing_key,
                    snapshot=self._snapshot,
                    set_interval=self._set_interval,
                    get_interval=self._get_interval,
                    client_timeout_s=self.client_timeout_s,
                    max_peers=self.max_peers,
                    wall_clock=self.clock.now if self.clock is not None else time.monotonic,
                    on_sent=self.clock.note_sim_sent if self.clock is not None else None,
                )
            )
        self._stop.clear()
        run = self._run_lockstep if self.clock is not None else self._run
        self._thread = threading.Thread(target=run, name="sitl_fake", daemon=True)
        self._thread.start()
        log.info(
            "sitl_fake: %d %s vehicles on UDP %s:%d..%d, %s",
            self.n,
            self.flavour_name,
            self.host,
            self.ports[0],
            self.ports[-1],
            "lockstep" if self.lockstep else f"speedup {self.speedup:.1f}",
        )

    def close(self) -> None:
        """Stop the thread and close every socket (idempotent)."""
        self._stop.set()
        if self.clock is not None:
            self.clock.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._close_sockets()

    def _close_sockets(self) -> None:
        for s in self._socks:
            s.close()
        self._socks = []

    # ------------------------------------------------------------ queries
    @property
    def sim_time_s(self) -> float:
        """Simulated seconds since start."""
        return self._sim_time_s

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def truth(self, i: int) -> VehicleTruth:
        """Ground truth of vehicle ``i`` (0-based), consistent with one physics tick."""
        with self._lock:
            v = self.vehicles[i]
            f = self.fleet
            p = f.pos[i]
            vel = f.vel[i]
            return VehicleTruth(
                time_s=self._sim_time_s,
                position_ned_m=(float(p[0]), float(p[1]), float(p[2])),
                velocity_ned_m_s=(float(vel[0]), float(vel[1]), float(vel[2])),
                yaw_rad=float(f.yaw[i]),
                armed=v.armed,
                mode=v.mode.name,
                landed=v.landed,
                battery_remaining=v.battery,
                system_id=v.sysid,
            )

    def counters(self, i: int) -> dict[str, int]:
        """A copy of vehicle ``i``'s packet and fault counters."""
        with self._lock:
            return dict(self.vehicles[i].counters)

    def param(self, i: int, name: str) -> float | int:
        """Vehicle ``i``'s current value of parameter ``name``."""
        with self._lock:
            return self.vehicles[i].params[name]

    def wait_sim_time(self, t_s: float, timeout_s: float = 60.0) -> bool:
        """Block until simulated time reaches ``t_s``; False on wall-clock timeout."""
        deadline = time.monotonic() + timeout_s
        while self._sim_time_s < t_s:
            if time.monotonic() > deadline or not self.running:
                return False
            time.sleep(0.005)
        return True

    def summary_lines(self) -> list[str]:
        """One line per vehicle, for the CLI's exit summary."""
        lines = []
        for i in range(self.n):
            t = self.truth(i)
            c = self.counters(i)
            n, e, d = t.position_ned_m
            lines.append(
                f"vehicle {i} sysid {t.system_id} port {self.ports[i]}: mode {t.mode} "
                f"{'armed' if t.armed else 'disarmed'} {'landed' if t.landed else 'flying'} "
                f"ned=({n:.1f},{e:.1f},{d:.1f}) m  rx {c['rx_packets']} tx {c['tx_packets']} "
                f"bad {c['bad_packets']} rejected_unsigned {c['rejected_unsigned']} "
                f"dropped_in {c['dropped_in']} dropped_out {c['dropped_out']}"
            )
        return lines

    # ------------------------------------------------------------ streams
    def _set_interval(self, i: int, msg_id: int, interval_s: float) -> bool:
        col = _STREAM_COL.get(msg_id)
        if col is None:
            return False
        # at most one message per physics tick
        iv = max(interval_s, self.dt_s) if math.isfinite(interval_s) else math.inf
        self._interval[i, col] = iv
        # a newly set stream starts at the next tick
        self._next_due[i, col] = self._sim_time_s if math.isfinite(iv) else math.inf
        return True

    def _get_interval(self, i: int, msg_id: int) -> float:
        return float(self._interval[i, _STREAM_COL[msg_id]])

    def _snapshot(self) -> Snapshot:
        if self._snap_tick != self.ticks:
            f = self.fleet
            pos = f.pos
            if self.position_noise_m > 0:
                pos = pos + self._noise_rng.normal(0.0, self.position_noise_m, size=pos.shape)
                pos[:, 2] = np.minimum(pos[:, 2], 0.0)
            self._snap = Snapshot(
                pos=pos.tolist(),
                vel=f.vel.tolist(),
                yaw=f.yaw.tolist(),
                yaw_rate=f.yaw_rate.tolist(),
                roll=f.roll.tolist(),
                pitch=f.pitch.tolist(),
            )
            self._snap_tick = self.ticks
        return self._snap

    # ------------------------------------------------------------ the loop
    def _tick(self) -> None:
        dt = self.dt_s
        t = (self.ticks + 1) * dt
        vehicles = self.vehicles
        for v in vehicles:
            v.now_s = t
            if v.fault.config.active:
                v.flush_delayed()
        f = self.fleet
        pos_l = f.pos.tolist()
        vel_l = f.vel.tolist()
        ground_l = f.on_ground().tolist()
        for i, v in enumerate(vehicles):
            v.update(pos_l[i], vel_l[i], ground_l[i], dt)
        f.step(dt)
        self.ticks += 1
        self._sim_time_s = t
        due = self._next_due <= t
        if due.any():
            iv = self._interval
            nd = self._next_due
            nd[due] += iv[due]
            late = nd <= t
            if late.any():
                nd[late] = t + iv[late]
            rows, cols = np.nonzero(due)
            for i, c in zip(rows.tolist(), cols.tolist(), strict=False):
                v = vehicles[i]
                if v.has_destinations():
                    v.emit(v.build(STREAM_IDS[c]))

    def _drain(self, sock: socket.socket, v: Vehicle) -> None:
        clock = self.clock
        wall = time.monotonic() if clock is None else clock.now()
        for _ in range(1000):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:  # ICMP errors surface here on Linux; ignore them
                log.debug("vehicle %d: recv error %s", v.sysid, e)
                continue
            if clock is not None:
                clock.note_sim_received((addr[0], addr[1]))
            v.receive(data, (addr[0], addr[1]), wall)

    def _poll(self, sel: selectors.BaseSelector, timeout_s: float) -> None:
        events = sel.select(timeout_s)
        if events:
            with self._lock:
                for key, _mask in events:
                    self._drain(key.fileobj, key.data)  # type: ignore[arg-type]

    def _run_lockstep(self) -> None:
        """The lockstep cycle of ``sitl_fake.lockstep`` (steps 1-6 of its docstring)."""
        clock = self.clock
        assert clock is not None
        sel = selectors.DefaultSelector()
        for s, v in zip(self._socks, self.vehicles, strict=False):
            sel.register(s, selectors.EVENT_READ, v)
        reason = "closed"
        try:
            while not self._stop.is_set():
                if not clock.sim_wait_turn(0.05):
                    continue  # hold (and look at the stop flag now and then)
                clock.sim_fire_timers()
                clock.sim_wait_counts(0, lambda w: self._poll(sel, w), "GCS datagrams unread")
                self._poll(sel, 0.0)
                # the answers (ACKs) read by the GCS before the time they carry moves on
                clock.sim_wait_counts(2, None, "datagrams the GCS did not read")
                with self._lock:
                    clock.sim_advance((self.ticks + 1) * self.dt_s)
                    self._tick()
                clock.sim_wait_counts(2, None, "datagrams the GCS did not read")
                clock.sim_wake()
        except LockstepError as e:
            log.error("sitl_fake: %s", e)
            self.error = e
            reason = str(e)
        except BaseException as e:  # keep the error for the owner; the thread must not die silently
            log.exception("sitl_fake loop stopped")
            self.error = e
            reason = f"error: {e}"
        finally:
            clock.sim_stopped(reason)
            sel.close()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        for s, v in zip(self._socks, self.vehicles, strict=False):
            sel.register(s, selectors.EVENT_READ, v)
        wall_per_tick = self.dt_s / self.speedup
        wall0 = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                due_wall = wall0 + (self.ticks + 1) * wall_per_tick
                if now >= due_wall:
                    with self._lock:
                        self._tick()
                    if now - due_wall > MAX_BACKLOG_WALL_S:
                        wall0 = now - self.ticks * wall_per_tick
                        self.clock_skips += 1
                    timeout = 0.0
                else:
                    timeout = due_wall - now
                self._poll(sel, timeout)
        except BaseException as e:  # keep the error for the owner; the thread must not die silently
            log.exception("sitl_fake loop stopped")
            self.error = e
        finally:
            sel.close()
