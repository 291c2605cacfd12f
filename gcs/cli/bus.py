"""`swarm bus --listen tcp/HOST:PORT [--credentials FILE]`: a zenoh router for a swarm
flown by several ground stations (`links.statebus.ZenohRouter`, from the Python package;
no separate binary).

Every ``swarm run MISSION.toml --vehicles IDS --bus tcp/HOST:PORT`` connects to it as a
zenoh client; it routes their states and presence between them until Ctrl-C or SIGTERM.
With ``--credentials`` (zenoh's ``usrpwd`` dictionary, the same file the missions' ``[bus]
credentials_file`` names) it admits only the file's users. It prints one line once it
listens, then nothing until it stops.
"""

from __future__ import annotations

import argparse
import signal
import threading
from typing import Any

from links.busconfig import endpoint_problem
from planner.errors import SwarmError


class BusUsageError(SwarmError):
    """A `swarm bus` option is invalid: one line, exit 2."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", metavar="ENDPOINT", action="append", required=True,
                   help="zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--credentials", metavar="FILE", help="zenoh usrpwd dictionary (one "
                   "user:password per line, chmod 600): admit only its users")
    p.add_argument("--user", help="the user the router authenticates as (default: the "
                   "file's first)")
    p.add_argument("--lease", type=float, default=1.0, metavar="S",
                   help="zenoh lease: a silent peer is dropped after S seconds (default 1)")


def run(args: argparse.Namespace) -> int:
    from links.statebus import ZenohRouter

    for ep in args.listen:
        problem = endpoint_problem(ep)  # a router others reach needs a concrete port
        if problem:
            raise BusUsageError(f"--listen {problem}")
    if args.user is not None and args.credentials is None:
        raise BusUsageError("--user needs --credentials FILE (the usrpwd dictionary)")
    if not 0.1 <= args.lease <= 60.0:
        raise BusUsageError(f"--lease {args.lease:g}: must be within 0.1..60 s")
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    router = ZenohRouter(tuple(args.listen), lease_s=args.lease,
                         credentials_file=args.credentials, user=args.user)
    try:
        print(f"zenoh router listening on {', '.join(args.listen)}"
              + (" (usrpwd authentication)" if args.credentials else "")
              + "; Ctrl-C to stop", flush=True)
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        router.close()
    return 0
