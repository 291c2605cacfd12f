"""The `swarm` command line: one program, one subcommand per job.

Every subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``.
Errors the product raises on purpose (`SwarmError`) become one line on stderr and exit
code 2; so do argument errors. Tracebacks are for bugs only.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from typing import NoReturn

from planner.errors import SwarmError

# name -> (module, one-line help). Modules are imported only when their command runs.
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("gcs.plancmd", "plan a route on a grid map (A*, JPS, JPS + line of sight)"),
    "sitl": ("gcs.sitlcmd", "run simulated MAVLink vehicles (the embedded sitl_fake)"),
    "check": ("gcs.checkcmd", "validate a mission file without flying"),
    "run": ("gcs.runcmd", "plan and fly a mission over MAVLink, then write a report"),
    "bus": ("gcs.buscmd", "run a zenoh router for a swarm flown by several ground stations"),
    "sim": ("gcs.sim", "simulate a scenario in-process with the same controllers"),
    "experiment": ("gcs.experiment", "reproduce the paper's experiments and write a report"),
    "stress": ("gcs.stress", "fly random hard instances (corridors, bottlenecks, clutter)"),
}


def stderr_line(text: str) -> None:
    """One line for the operator on stderr, at once (progress the CLI reports)."""
    print(text, file=sys.stderr, flush=True)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2 (not the usage text)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(argv: Sequence[str]) -> tuple[argparse.ArgumentParser, object | None]:
    """The parser; only the module of the command named in ``argv`` is imported."""
    parser = _Parser(prog="swarm", description="MAVLink ground-control swarm orchestrator.")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    chosen = next((a for a in argv if not a.startswith("-")), None)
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
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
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
