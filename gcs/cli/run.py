"""`swarm run mission.toml`: plan and fly a mission, show progress, write the report.

Exit status: 0 when every vehicle arrived with no separation violation, contact (with a
building or a moving obstacle) or geofence exit (counted by `gcs.safety_monitor`); 1
otherwise, or when the mission stopped; 130 on Ctrl-C; 2 when refused before anything
flew.

Everything is checked before anything flies, and a refusal is one line and exit 2: the
mission (`gcs.mission.load_mission`, the validation ``swarm check`` uses), the options
(``--speedup``, ``--lockstep`` — fake vehicles only, not with ``--speedup`` —, ``--bus``,
``--bus-mode``) and the output folder. One run owns its folder: it holds an exclusive
lock on ``DIR/.lock`` for the whole run, a folder that already holds files is refused
unless ``--overwrite`` is given, and without ``--out`` (and no ``output_dir`` in the
mission) every run gets a new folder under ``runs/``.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Mapping
from pathlib import Path as FsPath
from typing import Any

from gcs.fleetsplit import parse_vehicle_list
from gcs.mission import RANGES, Mission, MissionError, bus_config, load_mission
from gcs.progress import progress_line, summary_line
from gcs.report import unsafe
from gcs.runner import MissionRunner, RunOptions
from gcs.table_store import add_table_cache_argument
from links.busconfig import endpoint_problem
from links.forward import forward_problem
from planner.errors import SwarmError

logger = logging.getLogger(__name__)
LOCK_NAME = ".lock"


class UsageError(SwarmError):
    """A command-line option is invalid: one line, exit 2, nothing flown."""


class OutDirError(SwarmError):
    """The output folder cannot be used for this run (a file, in use, or not empty)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", help="mission file (TOML)")
    add_table_cache_argument(p)
    p.add_argument("--out", metavar="DIR", help="output directory (default: the mission's "
                   "output_dir, else a new folder under runs/); refused when it already "
                   "holds files, unless --overwrite")
    p.add_argument("--overwrite", action="store_true", help="write into an output directory "
                   "that already holds files (files of the same name are replaced)")
    p.add_argument("--speedup", type=float, help="with fake vehicles: simulated time runs K "
                   "times faster than the wall clock (overrides [sitl] speedup)")
    p.add_argument("--lockstep", action="store_true", help="with fake vehicles: simulated "
                   "time advances only when the GCS has answered, as fast as the CPU allows, "
                   "so the same mission gives the same report (the default is real time)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"),
                   help="with fake vehicles: the firmware they emulate (overrides [sitl])")
    p.add_argument("--bus", metavar="ENDPOINT", action="append", default=[],
                   help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--bus-mode", choices=("peer", "client"),
                   help="zenoh session mode (client: through a zenoh router)")
    p.add_argument("--forward", metavar="URL", help="also send every vehicle's telemetry to "
                   "udpout:HOST:PORT, as mavlink-router does (QGroundControl: "
                   "udpout:127.0.0.1:14550); what comes back from there is refused")
    p.add_argument("--forward-allow-commands", action="store_true", help="pass what the "
                   "--forward address sends on to the vehicles (it may then command them)")
    p.add_argument("--vehicles", metavar="IDS", help="fly only these vehicles of the mission "
                   "(e.g. 1-12,20); the others are flown by other ground stations and seen "
                   "only on the state bus (--bus: their zenoh router; default --bus-mode "
                   "client then)")
    p.add_argument("--join-timeout", type=float, default=60.0, metavar="S",
                   help="with --vehicles: wait at most S seconds before arming to hear every "
                   "vehicle flown elsewhere on the bus (default 60)")
    p.add_argument("--from-current", action="store_true", help="every vehicle starts where "
                   "it reports itself after connecting, as with start = \"current\" (with "
                   "fake vehicles: where swarm sitl spawns vehicle k, east = 2 k m)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--quiet", action="store_true", help="print only the final line")
    out.add_argument("--json", action="store_true", help="progress and report as JSON lines")


def _out_dir(args: argparse.Namespace, mission_dir: FsPath | None, name: str) -> FsPath:
    """The run's folder: ``--out``, else the mission's output_dir, else a new folder
    ``runs/NAME-STAMP[-K]`` (created here, so two runs never pick the same one)."""
    if args.out:
        return FsPath(args.out)
    if mission_dir is not None:
        return mission_dir
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = FsPath("runs") / f"{name}-{stamp}"
    out, k = base, 1
    while True:
        try:
            out.mkdir(parents=True)
            return out
        except FileExistsError:
            k += 1
            out = base.with_name(f"{base.name}-{k}")
        except OSError as exc:
            raise OutDirError(f"cannot create the output folder {out}: {exc}") from None


def _refuse_if_used(out: FsPath, overwrite: bool) -> None:
    others = sorted(e.name for e in out.iterdir() if e.name != LOCK_NAME)
    if others and not overwrite:
        raise OutDirError(f"{out} already holds a run ({len(others)} files, e.g. "
                          f"{others[0]}); give a new --out, or --overwrite to replace it")


@contextlib.contextmanager
def claim_out_dir(out: FsPath, *, overwrite: bool = False) -> Iterator[FsPath]:
    """Hold ``out`` for one run: create it, lock ``out/.lock`` (fcntl.flock, exclusive,
    released when the run ends or the process dies) and refuse a folder that already
    holds files unless ``overwrite``. Raises OutDirError; a refused folder that holds
    files is left as it was."""
    if out.exists() and not out.is_dir():
        raise OutDirError(f"--out {out}: is an existing file, not a folder")
    try:
        if out.is_dir():
            _refuse_if_used(out, overwrite)  # before the lock file is made in it
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OutDirError(f"cannot use the output folder {out}: {exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            raise OutDirError(f"{out} is in use by another swarm run"
                              + (f" (pid {holder})" if holder.isdigit() else "")
                              + "; give another --out") from None
        _refuse_if_used(out, overwrite)  # again: a run may have finished in it meanwhile
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        logger.info("holding %s for this run", out / LOCK_NAME)
        yield out
    finally:
        os.close(fd)  # releases the lock


def check_options(args: argparse.Namespace, mission: Mission) -> None:
    """The command-line overrides, checked like the mission file is (UsageError)."""
    if args.vehicles is not None:
        args.own_ids = parse_vehicle_list(args.vehicles, [v.vehicle_id for v in mission.vehicles])
        if args.lockstep:
            raise UsageError("--lockstep cannot be shared between ground stations (each "
                             "process keeps its own clock): drop --lockstep or --vehicles")
        if not 1.0 <= args.join_timeout <= 3600.0:
            raise UsageError(f"--join-timeout {args.join_timeout:g}: must be within 1..3600 s")
        if args.bus and args.bus_mode is None:
            args.bus_mode = "client"  # the others are reached through the router
    if args.speedup is not None:
        problem = RANGES["sitl.speedup"].problem(args.speedup)
        if problem:
            raise UsageError(f"--speedup {problem}")
    if args.lockstep and not mission.all_fake:
        real = next(v for v in mission.vehicles if v.connection != "fake")
        raise UsageError(f"--lockstep needs every vehicle to be connection = \"fake\"; "
                         f"vehicle {real.vehicle_id} is {real.connection} (a real autopilot "
                         "keeps its own clock): drop --lockstep")
    if args.lockstep and args.speedup is not None:
        raise UsageError("--lockstep runs as fast as the CPU allows; drop --speedup")
    if args.forward is not None:
        problem = forward_problem(args.forward)
        if problem:
            raise UsageError(problem)
    elif args.forward_allow_commands:
        raise UsageError("--forward-allow-commands needs --forward udpout:HOST:PORT")
    for ep in args.bus:
        problem = endpoint_problem(ep)
        if problem:
            raise UsageError(f"--bus {problem}")
    if args.bus_mode == "client" and not (args.bus or mission.bus.connect):
        raise UsageError("--bus-mode client needs the zenoh router to connect to: add "
                         "--bus tcp/HOST:PORT (or [bus] connect in the mission)")
    try:
        bus_config(mission, connect=args.bus, mode=args.bus_mode)
    except MissionError as exc:
        raise UsageError(f"--bus/--bus-mode: {exc}") from None


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    if args.from_current:
        mission = mission.with_starts({v.vehicle_id: None for v in mission.vehicles})
    check_options(args, mission)
    out = _out_dir(args, mission.output_dir, mission.name)
    with claim_out_dir(out, overwrite=args.overwrite):
        return _fly(args, mission, out)


class RunDisplay:
    """The runner's progress callback for the terminal: text lines, JSON lines (``--json``)
    or nothing but the final line (``--quiet``). A progress line equal to the one before
    (the same time and figures, e.g. the last tick repeated at the end) is not printed
    again."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self._last: str | None = None

    def __call__(self, event: dict[str, Any]) -> None:
        if self.args.json:
            self._print(json.dumps(event))
        elif not self.args.quiet:
            self._print(self._text(event))

    def _print(self, line: str) -> None:
        if line != self._last:
            print(line, flush=True)
        self._last = line

    @staticmethod
    def _text(event: Mapping[str, Any]) -> str:
        if event["event"] == "preflight":
            starts = event["vehicles"]
            off = [v["distance_m"] for v in starts if v["distance_m"] is not None]
            current = sum(v["start"] == "current" for v in starts)
            return (f"pre-flight ok: {len(starts)} vehicles, frame "
                    f"{event['frame']['alignment']}"
                    + (f", at most {max(off):.2f} m from their starts" if off else "")
                    + (f", {current} planned from where they are" if current else ""))
        if event["event"] == "ready":
            return f"all {len(event['vehicles'])} vehicles healthy; arming and taking off"
        return progress_line(event)


def _fly(args: argparse.Namespace, mission: Mission, out: FsPath) -> int:
    options = RunOptions(out_dir=out, speedup=args.speedup, autopilot=args.autopilot,
                         lockstep=args.lockstep, forward=args.forward,
                         forward_allow_commands=args.forward_allow_commands,
                         bus_connect=tuple(args.bus), bus_mode=args.bus_mode,
                         vehicles=getattr(args, "own_ids", None),
                         join_timeout_s=args.join_timeout, table_cache=args.table_cache)
    display = RunDisplay(args)
    runner = MissionRunner(mission, options, progress=display)

    # SIGTERM behaves like Ctrl-C: stop safely and still write the report.
    def on_signal(signum: int, frame: Any) -> None:
        runner.abort_reason = runner.abort_reason or f"stopped by signal {signum}"
        runner.stop_event.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_signal)
    try:
        report = runner.run()
    except KeyboardInterrupt:
        report = runner.report()
    refused = (report.get("preflight") or {}).get("refused")
    if refused:  # nothing armed: the run is refused like bad input
        if args.json:
            print(json.dumps({"event": "report", **report}), flush=True)
        for line in refused:
            print(f"swarm run: error: pre-flight: {line}", file=sys.stderr)
        print(f"swarm run: error: refused before arming, nothing armed (report in "
              f"{out}/report.json): put each vehicle at its mission start (swarm sitl "
              "--mission spawns them there) or fly from where they are with start = "
              "\"current\" (--from-current)", file=sys.stderr, flush=True)
        return 2
    not_armed = (report.get("ground_station") or {}).get("not_armed")
    if not_armed:  # stopped before anything armed: like bad input
        if args.json:
            print(json.dumps({"event": "report", **report}), flush=True)
        print(f"swarm run: error: {not_armed}", file=sys.stderr, flush=True)
        return 2
    swarm = report["swarm"]
    summary = summary_line(mission.name, swarm, f"{out}/report.json")
    if args.json:
        print(json.dumps({"event": "report", **report}), flush=True)
    else:
        print(summary, flush=True)
    problems = unsafe(swarm)
    if problems:  # a contact fails the run, whether it completed or not
        print(f"swarm run: error: unsafe flight: {', '.join(problems)} "
              f"({_first_contacts(swarm['safety'])}; {swarm['safety']['source']})",
              file=sys.stderr)
    if swarm["aborted"]:
        print(f"swarm run: error: mission stopped: {swarm['aborted']}", file=sys.stderr)
        return 130 if "interrupted" in swarm["aborted"] else 1
    return 0 if swarm["ok"] else 1


def _first_contacts(safety: dict[str, Any]) -> str:
    """The first event of each counter that counted, e.g. ``first separation at
    t=12.3 s (vehicles 1, 2)``."""
    return ", ".join(
        f"first {kind} at t={c['first_time_s']} s (vehicles "
        f"{', '.join(map(str, c['first_vehicles']))})"
        for kind, c in safety.items() if isinstance(c, dict) and c.get("count"))
