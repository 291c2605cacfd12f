"""``swarm stress``: fly `gcs.stress`'s random hard instances, one line per failed one, a
table per family and a JSON line; exit 1 when any feasible instance failed."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from gcs.controller import MODES
from gcs.stress import FAMILIES, Outcome, StressOptions, instances, run_instance, table


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``swarm stress``."""
    parser.add_argument("--family", action="append", choices=sorted(FAMILIES),
                        help="a family to run (repeatable; default: all)")
    parser.add_argument("--seeds", type=int, default=10, help="instances per family")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--mode", choices=MODES, default="conflict")
    parser.add_argument("--noise", action="store_true",
                        help="perception noise: 0.05 m position, 0.05 m/s velocity")
    parser.add_argument("--bus-loss", type=float, default=0.0,
                        help="fraction of bus messages lost (e.g. 0.1)")
    parser.add_argument("--out", default=None, help="write outcomes as JSON lines here")


def run(args: argparse.Namespace) -> int:
    """``swarm stress``: run, print one line per failed instance and the table; exit 1
    when any feasible instance failed."""
    problem = ("--seeds must be a whole number >= 1" if args.seeds < 1 else
               "--first-seed must be >= 0" if args.first_seed < 0 else
               "--bus-loss must be in [0, 1)" if not 0.0 <= args.bus_loss < 1.0 else None)
    if problem:
        print(f"swarm stress: error: {problem}", file=sys.stderr)
        return 2
    opt = StressOptions(mode=args.mode, position_noise_m=0.05 if args.noise else 0.0,
                        velocity_noise_m_s=0.05 if args.noise else 0.0,
                        bus_loss=args.bus_loss)
    fams = args.family or sorted(FAMILIES)
    outcomes: list[Outcome] = []
    try:
        out_f = open(args.out, "w") if args.out else None  # noqa: SIM115 (closed below)
    except OSError as exc:
        print(f"swarm stress: error: --out {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    try:
        for fam, seed in instances(fams, args.seeds, args.first_seed):
            o, _ = run_instance(fam, seed, opt)
            outcomes.append(o)
            if out_f is not None:
                out_f.write(json.dumps(_as_dict(o)) + "\n")
                out_f.flush()
            if not o.ok:
                print(f"FAIL {o.name}: arrived {o.arrived}/{o.n_vehicles}, static contacts "
                      f"{o.static_contacts}, geofence exits {o.geofence_exits}, violations "
                      f"{o.violations}, deadlocked {o.deadlocked}", flush=True)
    finally:
        if out_f is not None:
            out_f.close()
    print(table(outcomes))
    summary = {"instances": len(outcomes), "failed": sum(not o.ok for o in outcomes),
               "infeasible": sum(not o.feasible for o in outcomes), "mode": args.mode}
    print(json.dumps(summary))
    return 0 if summary["failed"] == 0 else 1


def _as_dict(o: Outcome) -> dict[str, Any]:
    d = dict(o.__dict__)
    d["ok"] = o.ok
    return d
