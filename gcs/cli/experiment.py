"""``swarm experiment paper``: run the paper's experiments (`gcs.experiment`), write the
report, print each claim; exit 1 when a claim does not hold."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path as FsPath

from gcs.experiment import DEFAULT_SEEDS, claims, run_experiments, write_report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``swarm experiment``."""
    parser.add_argument("suite", choices=["paper"], help="which experiment suite")
    parser.add_argument("--out", default="out/experiment", help="output directory")
    parser.add_argument("--only", nargs="*", default=None,
                        help="run only these scenarios (names as in scenarios/)")
    parser.add_argument("--seeds", type=int, default=DEFAULT_SEEDS,
                        help="noisy runs per multi-UAV scenario and mode (default "
                        f"{DEFAULT_SEEDS}, the fewest a sign test can decide with)")


def run(args: argparse.Namespace) -> int:
    """``swarm experiment paper``: run, write the report, print where it is and each
    claim; the exit status is 1 when a claim does not hold."""
    from gcs.cli import stderr_line
    from planner.errors import ConfigError
    from planner.warmup import warm_up

    if args.seeds < 1:
        raise ConfigError(f"--seeds must be a whole number >= 1, got {args.seeds}")
    out = FsPath(args.out)
    warm_up(stderr_line)  # compile once, before any query is timed
    monitor = logging.getLogger("gcs.safety_monitor")
    level = monitor.level
    monitor.setLevel(logging.ERROR)  # the baseline's contacts are counted in the report
    try:
        # SwarmError: one line from gcs.cli, exit 2
        results = run_experiments(out, args.only, args.seeds)
    finally:
        monitor.setLevel(level)
    path = write_report(results, out)
    print(f"report: {path}")
    checked = claims(results)
    for line, _ in checked:
        print(line)
    failed = sum(1 for _, ok in checked if not ok)
    if failed:
        print(f"swarm experiment: {failed} of {len(checked)} claims do not hold (see {path})",
              file=sys.stderr)
        return 1
    return 0
