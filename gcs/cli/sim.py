"""``swarm sim``: simulate a scenario in-process (`gcs.sim`), print its metrics, write its
JSON (and plots)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path as FsPath

from gcs.sim import load_scenario, plot_gif, plot_png, sim_report, simulate
from gcs.table_store import add_table_cache_argument, store_for


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``swarm sim``."""
    parser.add_argument("scenario", help="scenario / mission TOML file")
    from gcs.controller import MODES

    parser.add_argument("--mode", choices=MODES, default=None,
                        help="controller mode (default: the file's, else conflict)")
    parser.add_argument("--out", default="out/sim", help="output directory")
    parser.add_argument("--png", action="store_true", help="write a trajectory plot")
    parser.add_argument("--gif", action="store_true", help="write an animation")
    parser.add_argument("--time-limit", type=float, default=None,
                        help="override the scenario's time limit (s)")
    add_table_cache_argument(parser)


def run(args: argparse.Namespace) -> int:
    """``swarm sim``: simulate, print the metrics, write JSON (and plots)."""
    from dataclasses import replace

    # a bad scenario raises SwarmError: gcs.cli prints it as one line and exits 2
    scenario = load_scenario(args.scenario, args.mode)
    if args.time_limit is not None:
        scenario = replace(scenario, time_limit_s=float(args.time_limit))
    from gcs.cli import stderr_line
    from planner.warmup import warm_up  # issue 12.2: compile before simulating

    warm_up(stderr_line)  # one line on stderr when the kernels have to be compiled
    result = simulate(scenario, table_store=store_for(args.table_cache))
    out = FsPath(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{scenario.name}-{result.mode}"
    summary = result.summary()
    (out / f"{stem}.json").write_text(json.dumps(sim_report(result, scenario), indent=2,
                                                 allow_nan=False) + "\n")
    for key, value in summary.items():
        if key != "safety":
            print(f"{key:>20}: {value}")
    for kind, c in summary["safety"].items():
        print(f"{'safety ' + kind:>20}: {c['count']}" + (
            f" (first at t={c['first_time_s']} s, vehicles {c['first_vehicles']}; all "
            f"{c['vehicles']}; worst {c['worst_depth_m']} m deep)" if c["count"] else ""))
    if args.png:
        plot_png(result, scenario, out / f"{stem}.png")
        print(f"{'png':>20}: {out / (stem + '.png')}")
    if args.gif:
        plot_gif(result, scenario, out / f"{stem}.gif")
        print(f"{'gif':>20}: {out / (stem + '.gif')}")
    return 0 if result.ok else 1
