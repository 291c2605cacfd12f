"""Lockstep benchmark: how much faster than real time `swarm run --lockstep` flies, for N
vehicles, and whether two lockstep runs agree; the peer in the same run is the default
real-time clock (`--speedup 1`) on the same mission.

The mission is N vehicles on parallel lanes 1.5 m apart, each flying 8 m east (they see
each other over the bus, but their routes do not cross). Each run is a `swarm run`
subprocess (real UDP MAVLink to the in-process sitl_fake, a real zenoh bus); its
report gives the flight's speedup (mission seconds flown per wall second, bring-up
excluded), the wall time of the whole run is measured around the process. Prints a
table, then one JSON line.

    .venv/bin/python bench/lockstep_bench.py [--vehicles 3 24 100] [--repeat 2]
        [--no-real-time] [--autopilot px4]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
SWARM = shutil.which("swarm", path=str(Path(sys.executable).parent)) or "swarm"
LANE_M = 1.5


def lanes_mission(n: int) -> str:
    height_m = LANE_M * (n + 1)
    text = (f'[mission]\nname = "lanes{n}"\ntime_limit_s = 120\n\n[map]\n'
            f"size_m = [12, {height_m:g}]\nresolution_m = 0.5\n\n[limits]\n"
            "max_speed_m_s = 2.0\nmax_accel_m_s2 = 2.0\n")
    for k in range(n):
        y = LANE_M * (k + 1)
        text += (f"\n[[vehicles]]\nid = {k + 1}\nstart = [2, {y:g}]\ngoal = [10, {y:g}]\n"
                 "altitude_m = 4\n")
    return text


def fly(mission: Path, out: Path, *extra: str) -> dict[str, Any]:
    t0 = time.perf_counter()
    proc = subprocess.run([SWARM, "run", str(mission), "--out", str(out), "--quiet", *extra],
                          capture_output=True, text=True, timeout=1800)
    wall_s = time.perf_counter() - t0
    report_path = out / "report.json"
    if not report_path.exists():
        return {"ok": False, "wall_s": wall_s, "error": proc.stderr.strip()[-300:]}
    report = json.loads(report_path.read_text())
    swarm = report["swarm"]
    return {
        "ok": bool(swarm["ok"]), "wall_s": round(wall_s, 2), "speedup": report["speedup"],
        "mission_time_s": swarm["mission_time_s"], "arrived": swarm["arrived"],
        "makespan_s": swarm["makespan_s"], "violations": swarm["separation_violations"],
        "figures": [(v["arrival_time_s"], v["path_length_flown_m"], v["min_separation_m"])
                    for v in report["vehicles"]],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, nargs="+", default=[3, 24, 100])
    ap.add_argument("--repeat", type=int, default=2, help="lockstep runs per N (>= 2 "
                    "checks that they agree)")
    ap.add_argument("--no-real-time", action="store_true", help="skip the real-time peer")
    ap.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="lockstep-bench-") as tmp:
        root = Path(tmp)
        for n in args.vehicles:
            mission = root / f"lanes{n}.toml"
            mission.write_text(lanes_mission(n))
            runs = [fly(mission, root / f"ls{n}-{k}", "--lockstep", "--autopilot",
                        args.autopilot) for k in range(args.repeat)]
            real = None if args.no_real_time else fly(mission, root / f"rt{n}", "--speedup",
                                                      "1", "--autopilot", args.autopilot)
            first = runs[0]
            rows.append({
                "n_vehicles": n,
                "lockstep": {k: first.get(k) for k in ("ok", "wall_s", "speedup",
                                                       "mission_time_s", "makespan_s",
                                                       "violations")},
                "lockstep_wall_s": [r["wall_s"] for r in runs],
                "lockstep_repeatable": (all(r.get("figures") == first.get("figures")
                                            for r in runs) if len(runs) > 1 else None),
                "real_time": ({k: real.get(k) for k in ("ok", "wall_s", "speedup",
                                                        "mission_time_s", "makespan_s",
                                                        "violations")}
                              if real is not None else None),
            })
    print(f"swarm run on {args.autopilot} sitl_fake, N vehicles on parallel 8 m lanes; "
          "speedup = mission s per wall s in flight")
    print(f"{'N':>4} {'lockstep x':>10} {'wall s':>8} {'makespan s':>10} {'repeatable':>10} "
          f"{'ok':>4} | {'real-time x':>11} {'wall s':>8} {'makespan s':>10} {'ok':>4}")
    for r in rows:
        ls, rt = r["lockstep"], r["real_time"] or {}
        print(f"{r['n_vehicles']:>4} {ls['speedup'] or 0:>10.1f} {ls['wall_s']:>8.1f} "
              f"{ls['makespan_s'] or float('nan'):>10.2f} {str(r['lockstep_repeatable']):>10} "
              f"{str(ls['ok']):>4} | {rt.get('speedup') or 0:>11.2f} "
              f"{rt.get('wall_s') or 0:>8.1f} {rt.get('makespan_s') or float('nan'):>10.2f} "
              f"{str(rt.get('ok')):>4}")
    print(json.dumps({"bench": "lockstep", "autopilot": args.autopilot, "runs": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
