"""The `swarm` command line: one program, one subcommand per job.

Every subcommand module (``gcs/cli/<command>.py``) exposes ``add_arguments(parser)``
and ``run(args) -> int``; they and this module are the only ones that print.
Errors the product raises on purpose (`SwarmError`) become one line on stderr and exit
code 2; so do argument errors. Tracebacks are for bugs only.

Logging: ``-v`` (info) and ``-vv`` (debug), or ``--log-level LEVEL``, set the level of
this project's own loggers (gcs, planner, links, sitl_fake); every other library's
(matplotlib, numba, zenoh, ...) stays at WARNING unless named: ``--log-level
matplotlib=debug`` (repeatable, ``NAME=LEVEL``).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import logging
import sys
from collections.abc import Sequence
from typing import NoReturn

from planner.errors import SwarmError

# name -> (module, one-line help). Modules are imported only when their command runs.
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("gcs.cli.plan", "plan a route on a grid map (A*, JPS, JPS + line of sight)"),
    "sitl": ("gcs.cli.sitl", "run simulated MAVLink vehicles (the embedded sitl_fake)"),
    "check": ("gcs.cli.check", "validate a mission file without flying"),
    "run": ("gcs.cli.run", "plan and fly a mission over MAVLink, then write a report"),
    "bus": ("gcs.cli.bus", "run a zenoh router for a swarm flown by several ground stations"),
    "sim": ("gcs.cli.sim", "simulate a scenario in-process with the same controllers"),
    "experiment": ("gcs.cli.experiment", "reproduce the paper's experiments and write a report"),
    "stress": ("gcs.cli.stress", "fly random hard instances (corridors, bottlenecks, clutter)"),
}


OWN_LOGGERS = ("gcs", "planner", "links", "sitl_fake")
"""The project's top-level logger names: ``-v``/``--log-level`` set these."""
LEVELS = ("debug", "info", "warning", "error")


def version() -> str:
    """The installed distribution's version (the source tree's when not installed)."""
    try:
        return importlib.metadata.version("swarm-gcs")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


def _log_level(text: str) -> tuple[str | None, int]:
    """``LEVEL`` (ours) or ``NAME=LEVEL`` (any logger) -> (name or None, level)."""
    name, _, level = text.rpartition("=")
    if level.lower() not in LEVELS or (_ and not name):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give one of {', '.join(LEVELS)}, or NAME=LEVEL for another "
            "library's logger (e.g. matplotlib=debug)")
    return (name or None), getattr(logging, level.upper())


def configure_logging(verbose: int, levels: Sequence[tuple[str | None, int]]) -> None:
    """Our loggers at the level asked for (``-v`` info, ``-vv`` debug, or the last plain
    ``--log-level``), every other logger at WARNING unless a ``NAME=LEVEL`` names it."""
    ours = logging.WARNING - 10 * min(verbose, 2)
    named: dict[str, int] = {}
    for name, level in levels:
        if name is None:
            ours = level
        else:
            named[name] = level
    logging.basicConfig(level=logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    for name in OWN_LOGGERS:
        logging.getLogger(name).setLevel(ours)
    for name, level in named.items():
        logging.getLogger(name).setLevel(level)


def stderr_line(text: str) -> None:
    """One line for the operator on stderr, at once (progress the CLI reports)."""
    print(text, file=sys.stderr, flush=True)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2 (not the usage text)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(argv: Sequence[str]) -> tuple[argparse.ArgumentParser, object | None]:
    """The parser; only the module of the command named in ``argv`` is imported."""
    parser = _Parser(prog="swarm", description="MAVLink ground-control swarm orchestrator.")
    parser.add_argument("--version", action="version", version=f"swarm {version()}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output of ours: -v info, -vv debug")
    parser.add_argument("--log-level", metavar="[NAME=]LEVEL", type=_log_level, action="append",
                        default=[], help=f"our loggers' level ({', '.join(LEVELS)}), or "
                        "NAME=LEVEL for another library's (default: warning; repeatable)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    chosen = next((a for a in argv if a in COMMANDS), None)
    module = None
    for name, (module_name, text) in COMMANDS.items():
        p = sub.add_parser(name, help=text, description=text)
        if name == chosen:
            module = importlib.import_module(module_name)
            module.add_arguments(p)
    return parser, module


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser, module = build_parser(argv)
    args = parser.parse_args(argv)
    configure_logging(args.verbose, args.log_level)
    if args.command is None or module is None:
        parser.print_help()
        return 2
    try:
        return int(module.run(args))  # type: ignore[attr-defined]
    except SwarmError as exc:
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"swarm {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
