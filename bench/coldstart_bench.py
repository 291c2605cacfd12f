"""Benchmark the cold start of ``swarm run`` (issue 12.2): numba cache empty, then warm.

Runs ``swarm run MISSION --json`` twice as a subprocess, both times with
``NUMBA_CACHE_DIR`` pointing at one fresh temporary folder: the first run finds it
empty (cold: every planner kernel is compiled), the second finds what the first wrote
(warm). For each run it measures, from the moment the command is started:

* the first output: the first line on stdout or stderr;
* the compile message: when ``compiling planner kernels (first run only)`` appeared
  on stderr (only when compiling was needed);
* the first setpoint: the wall-clock stamp of the first SET_POSITION_TARGET_LOCAL_NED
  in the vehicles' ``.tlog`` files (a tlog stamps each packet with wall time);
* the whole command's wall time;

and reads from ``report.json`` the makespan, the mission time and the control tick's
compute time, so that the cold and the warm flight can be compared.

Prints a table and one JSON line. ``--mission`` and ``--speedup`` choose what is flown.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from links.tlog import iter_tlog  # noqa: E402
from planner.warmup import MESSAGE  # noqa: E402

SET_POSITION_TARGET_LOCAL_NED = 84


def _msgid(packet: bytes) -> int:
    if packet[0] == 0xFD:  # MAVLink 2: msgid is 3 bytes little-endian at offset 7
        return packet[7] | packet[8] << 8 | packet[9] << 16
    return packet[5]  # MAVLink 1


def first_setpoint_s(out_dir: Path) -> float | None:
    """The earliest wall-clock stamp (s since the epoch) of a setpoint in any tlog."""
    stamps = [t for tlog in out_dir.glob("*.tlog") for t, pkt in iter_tlog(tlog)
              if len(pkt) > 9 and _msgid(pkt) == SET_POSITION_TARGET_LOCAL_NED]
    return min(stamps) / 1e6 if stamps else None


def _swarm() -> str:
    found = shutil.which("swarm", path=str(Path(sys.executable).parent))
    return found or "swarm"


def run_once(mission: Path, out_dir: Path, cache_dir: Path, speedup: str | None
             ) -> dict[str, Any]:
    cmd = [_swarm(), "run", str(mission), "--out", str(out_dir), "--json"]
    if speedup:
        cmd += ["--speedup", speedup]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}
    seen: dict[str, float] = {}
    lock = threading.Lock()

    def read(name: str, stream: IO[str], lines: list[str]) -> None:
        for line in stream:
            now = time.time()
            with lock:
                seen.setdefault("first_output", now)
                if name == "stderr" and MESSAGE in line:
                    seen.setdefault("message", now)
            lines.append(line)

    t0 = time.time()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=REPO)
    out_lines: list[str] = []
    err_lines: list[str] = []
    threads = [threading.Thread(target=read, args=("stdout", proc.stdout, out_lines)),
               threading.Thread(target=read, args=("stderr", proc.stderr, err_lines))]
    for th in threads:
        th.start()
    rc = proc.wait()
    t_end = time.time()
    for th in threads:
        th.join()
    report_path = out_dir / "report.json"
    report = json.loads(report_path.read_text()) if report_path.is_file() else {}
    swarm = report.get("swarm", {})
    sp = first_setpoint_s(out_dir)

    def since(t: float | None) -> float | None:
        return round(t - t0, 3) if t is not None else None

    return {
        "rc": rc,
        "first_output_s": since(seen.get("first_output")),
        "compile_message_s": since(seen.get("message")),
        "first_setpoint_s": since(sp),
        "wall_s": round(t_end - t0, 3),
        "makespan_s": swarm.get("makespan_s"),
        "mission_time_s": swarm.get("mission_time_s"),
        "tick_ms_median": swarm.get("control_tick_ms_median"),
        "tick_ms_p95": swarm.get("control_tick_ms_p95"),
        "all_arrived": swarm.get("all_arrived"),
        "stderr_tail": "".join(err_lines[-3:]).strip() if rc != 0 else "",
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(REPO / "examples" / "crossing3.toml"))
    ap.add_argument("--speedup", help="passed to swarm run (default: the mission's)")
    args = ap.parse_args()
    mission = Path(args.mission).resolve()
    rows: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="coldstart-") as tmp:
        cache = Path(tmp) / "numba-cache"
        cache.mkdir()
        for label in ("cold", "warm"):
            rows[label] = run_once(mission, Path(tmp) / label, cache, args.speedup)

    cols = [("first_output_s", "first output s"), ("compile_message_s", "compile msg s"),
            ("first_setpoint_s", "first setpoint s"), ("wall_s", "wall s"),
            ("makespan_s", "makespan s"), ("mission_time_s", "mission s"),
            ("tick_ms_median", "tick ms p50"), ("tick_ms_p95", "tick ms p95"),
            ("all_arrived", "arrived"), ("rc", "rc")]
    print(f"swarm run {mission.name}" + (f" --speedup {args.speedup}" if args.speedup else ""))
    print(f"{'':6}" + "".join(f"{title:>17}" for _, title in cols))
    for label, row in rows.items():
        print(f"{label:6}" + "".join(f"{str(row[key]):>17}" for key, _ in cols))
    cold, warm = rows["cold"]["makespan_s"], rows["warm"]["makespan_s"]
    ratio = round(cold / warm, 4) if cold and warm else None
    print(f"makespan cold / warm: {ratio}")
    for label, row in rows.items():
        if row["stderr_tail"]:
            print(f"{label} run failed: {row['stderr_tail']}")
    print(json.dumps({"bench": "coldstart", "mission": mission.name, "speedup": args.speedup,
                      "cold": {k: v for k, v in rows["cold"].items() if k != "stderr_tail"},
                      "warm": {k: v for k, v in rows["warm"].items() if k != "stderr_tail"},
                      "makespan_cold_over_warm": ratio}))
    return 0 if all(r["rc"] == 0 for r in rows.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
