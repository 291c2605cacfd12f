"""Command-line pieces of ``swarm sitl`` (also ``python -m sitl_fake``).

``add_arguments`` declares the flags and ``run`` validates them, runs the swarm until SIGINT or
SIGTERM and prints one summary line per vehicle. Every value is parsed here, not by argparse
types, so a bad flag gives one clear error line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from collections.abc import Sequence
from types import FrameType

from sitl_fake.errors import SitlError
from sitl_fake.faults import FaultConfig
from sitl_fake.swarm import FakeSwarm

PROG = "swarm sitl"
MAX_SPEEDUP = 1000.0  # beyond this one physics tick per wall microsecond is not kept anyway


class _UsageError(Exception):
    pass


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``swarm sitl`` flags to ``parser``."""
    parser.add_argument(
        "--vehicles", default=None, metavar="N", help="number of vehicles (default: 1)"
    )
    parser.add_argument(
        "--port",
        default=None,
        metavar="P",
        help="UDP port of vehicle 0; vehicle i uses P+i (default: 14540)",
    )
    parser.add_argument(
        "--autopilot",
        default="px4",
        metavar="px4|ardupilot",
        help="firmware flavour (default: px4)",
    )
    parser.add_argument(
        "--speedup",
        default="1",
        metavar="K",
        help="simulated time runs K times the wall clock (default: 1)",
    )
    parser.add_argument(
        "--home",
        default="47.397742,8.545594,488.0",
        metavar="LAT,LON,ALT",
        help="shared LOCAL_NED origin: degrees, degrees, metres AMSL (default: %(default)s)",
    )
    parser.add_argument(
        "--spacing",
        default="2.0",
        metavar="M",
        help="vehicle i spawns at east = i*M metres (default: %(default)s)",
    )
    parser.add_argument(
        "--out",
        action="append",
        default=[],
        metavar="udp:HOST:PORT",
        help="also push telemetry to this address (repeatable)",
    )
    parser.add_argument("--seed", default="0", metavar="S", help="seed of faults and noise")
    parser.add_argument(
        "--signing-key", default=None, metavar="HEX", help="MAVLink 2 signing key, 64 hex digits"
    )
    parser.add_argument(
        "--position-noise", default="0.02", metavar="M", help="std-dev of reported position noise"
    )
    g = parser.add_argument_group("fault injection (applies to --fault-vehicles)")
    g.add_argument("--fault-vehicles", default="all", metavar="LIST",
                   help="system ids (from 1, as vehicle ids), e.g. 1,3, or all (default)")
    g.add_argument("--loss-in", default="0", metavar="P", help="inbound packet loss probability")
    g.add_argument("--loss-out", default="0", metavar="P", help="outbound packet loss probability")
    g.add_argument("--latency", default="0", metavar="S", help="added one-way latency, sim s")
    g.add_argument("--cut", default=None, metavar="T1,T2", help="link cut from T1 to T2 (sim s)")
    g.add_argument("--mute-commands", action="store_true", help="ignore commands (no ACK)")
    g.add_argument("--no-gps", action="store_true", help="GPS without fix: arming refused")


def _number(flag: str, text: str, kind: type = float) -> float:
    try:
        return float(kind(text))
    except (TypeError, ValueError):
        what = "an integer" if kind is int else "a number"
        raise _UsageError(f"{flag} must be {what}, got {text!r}") from None


def _numbers(flag: str, text: str, count: int) -> list[float]:
    parts = text.split(",")
    if len(parts) != count:
        raise _UsageError(f"{flag} needs {count} comma-separated numbers, got {text!r}")
    return [_number(flag, p.strip()) for p in parts]


def _out_address(text: str) -> tuple[str, int]:
    parts = text.split(":")
    if len(parts) != 3 or parts[0] != "udp" or not parts[1]:
        raise _UsageError(f"--out must look like udp:HOST:PORT, got {text!r}")
    port = int(_number("--out port", parts[2], int))
    if not 1 <= port <= 65535:
        raise _UsageError(f"--out port must be in 1..65535, got {port}")
    return parts[1], port


def _fault_indices(text: str, system_ids: Sequence[int]) -> list[int]:
    """The vehicle indices ``--fault-vehicles`` names: ``all``, or system ids (vehicle
    ids, counted from 1 as MAVLink counts them), comma-separated."""
    ids = list(system_ids)
    if text == "all":
        return list(range(len(ids)))
    which = [int(_number("--fault-vehicles", x, int)) for x in text.split(",")]
    bad = [w for w in which if w not in ids]
    if bad:
        known = (f"{ids[0]}..{ids[-1]}" if ids == list(range(ids[0], ids[0] + len(ids)))
                 else ", ".join(map(str, ids)))
        raise _UsageError(f"--fault-vehicles {','.join(map(str, bad))}: no such vehicle; "
                          f"give system ids ({known}) or all")
    return [ids.index(w) for w in which]


def build_swarm(
    args: argparse.Namespace,
    *,
    ports: Sequence[int] | None = None,
    system_ids: Sequence[int] | None = None,
    starts_ned: Sequence[tuple[float, float]] | None = None,
) -> FakeSwarm:
    """A configured (not yet started) ``FakeSwarm`` from parsed flags; raises on bad flags.

    ``ports``, ``system_ids`` and ``starts_ned`` (one per vehicle) replace ``--vehicles``
    and ``--port`` (given too, they are refused) and the spawn line: a caller that knows
    the layout (``swarm sitl --mission``) hands it over as plain numbers."""
    if ports is not None:
        if args.vehicles is not None or args.port is not None:
            raise _UsageError("--vehicles and --port come from the mission here; leave them out")
        n, port = len(ports), ports[0]
    else:
        n = int(_number("--vehicles", args.vehicles or "1", int))
        if n < 1:
            raise _UsageError(f"--vehicles must be >= 1, got {n}")
        port = int(_number("--port", args.port or "14540", int))
        if not 1 <= port <= 65535:
            raise _UsageError(f"--port must be a UDP port in 1..65535, got {port}")
        if port + n - 1 > 65535:
            raise _UsageError(f"--port {port} with --vehicles {n} needs ports up to "
                              f"{port + n - 1}, past 65535")
    speedup = _number("--speedup", args.speedup)
    if not (math.isfinite(speedup) and 0 < speedup <= MAX_SPEEDUP):
        raise _UsageError(f"--speedup must be a number in (0, {MAX_SPEEDUP:g}], got {args.speedup}")
    autopilot = args.autopilot.lower()
    if autopilot not in ("px4", "ardupilot"):
        raise _UsageError(f"--autopilot must be px4 or ardupilot, got {args.autopilot!r}")
    lat, lon, alt = _numbers("--home", args.home, 3)
    key = None
    if args.signing_key is not None:
        try:
            key = bytes.fromhex(args.signing_key)
        except ValueError:
            raise _UsageError("--signing-key must be hexadecimal") from None
        if len(key) != 32:
            raise _UsageError(f"--signing-key must be 32 bytes (64 hex digits), got {len(key)}")
    cut = None
    if args.cut is not None:
        t1, t2 = _numbers("--cut", args.cut, 2)
        cut = (t1, t2)
    fault = FaultConfig(
        loss_in=_number("--loss-in", args.loss_in),
        loss_out=_number("--loss-out", args.loss_out),
        latency_s=_number("--latency", args.latency),
        cut=cut,
        mute_commands=bool(args.mute_commands),
        no_gps=bool(args.no_gps),
    )
    faults: dict[int, FaultConfig] = {}
    if fault != FaultConfig():
        faults = {k: fault for k in _fault_indices(args.fault_vehicles, system_ids or
                                                   range(1, n + 1))}
    return FakeSwarm(
        n=n,
        base_port=port,
        autopilot=autopilot,
        speedup=speedup,
        home=(lat, lon, alt),
        spacing_m=_number("--spacing", args.spacing),
        seed=int(_number("--seed", args.seed, int)),
        signing_key=key,
        faults=faults,
        outs=[_out_address(o) for o in args.out],
        position_noise_m=_number("--position-noise", args.position_noise),
        ports=ports,
        system_ids=system_ids,
        starts_ned=starts_ned,
    )


def run(
    args: argparse.Namespace,
    *,
    ports: Sequence[int] | None = None,
    system_ids: Sequence[int] | None = None,
    starts_ned: Sequence[tuple[float, float]] | None = None,
) -> int:
    """Run the swarm until SIGINT/SIGTERM, print a summary line per vehicle; the exit code.
    ``ports``, ``system_ids`` and ``starts_ned``: as `build_swarm`."""
    try:
        swarm = build_swarm(args, ports=ports, system_ids=system_ids, starts_ned=starts_ned)
    except (_UsageError, SitlError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    return serve(swarm)


def serve(swarm: FakeSwarm) -> int:
    """Run a configured swarm until SIGINT/SIGTERM or until it stops; the exit code."""
    stop = threading.Event()

    def _on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, _on_signal)
    try:
        try:
            swarm.start()
        except SitlError as e:
            print(f"{PROG}: error: {e}", file=sys.stderr)
            return 1
        consecutive = swarm.ports == list(range(swarm.ports[0], swarm.ports[0] + swarm.n))
        where = (
            f"{swarm.ports[0]}..{swarm.ports[-1]} (sysid {swarm.system_ids[0]}.."
            f"{swarm.system_ids[-1]})"
            if consecutive and swarm.system_ids == list(range(1, swarm.n + 1))
            else ", ".join(
                f"{p} (sysid {i})" for p, i in zip(swarm.ports, swarm.system_ids, strict=True)
            )
        )
        print(
            f"{PROG}: {swarm.n} {swarm.flavour_name} vehicles on udp 127.0.0.1:{where}, "
            f"speedup {swarm.speedup:g}; Ctrl-C to stop",
            flush=True,
        )
        while not stop.wait(0.2):
            if not swarm.running:
                break
        swarm.close()
        for line in swarm.summary_lines():
            print(line)
        if swarm.error is not None:
            print(f"{PROG}: error: simulator stopped: {swarm.error}", file=sys.stderr)
            return 1
        return 0
    finally:
        swarm.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
