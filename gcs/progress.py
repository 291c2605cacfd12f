"""What `swarm run` prints while it flies: one compact progress line per event, and the
closing summary line.

A progress line never exceeds :data:`MAX_LINE` characters and never shows "None": up to
:data:`DETAIL_VEHICLES` vehicles each get a cell (id, phase, distance to goal, speed);
past that, or when the cells would not fit, the line aggregates (how many vehicles are in
each phase, the farthest from its goal, the fastest, the closest pair now).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

MAX_LINE = 119
"""A progress line is at most this long (fits a 120-column terminal)."""
DETAIL_VEHICLES = 3
"""Up to this many vehicles, one cell each; past it, counts."""


def _closest(vehicles: Sequence[Mapping[str, Any]]) -> str:
    near = [(v["nearest_now_m"], v["id"]) for v in vehicles if v.get("nearest_now_m") is not None]
    if not near:
        return ""
    d = min(near)[0]
    pair = sorted(vid for dist, vid in near if dist == d)[:2]
    who = f" (v{pair[0]}-v{pair[1]})" if len(pair) == 2 else ""
    return f" | closest {d:.2f} m{who}"


def _cell(v: Mapping[str, Any]) -> str:
    return f"v{v['id']} {v['phase']} {v['to_goal_m']:.1f} m {v['speed_m_s']:.1f} m/s"


def _aggregate(vehicles: Sequence[Mapping[str, Any]]) -> str:
    phases = Counter(v["phase"] for v in vehicles)
    counts = ", ".join(f"{k} {n}" for k, n in sorted(phases.items(), key=lambda kv: -kv[1]))
    far = max(vehicles, key=lambda v: v["to_goal_m"])
    fast = max(v["speed_m_s"] for v in vehicles)
    return (f"{len(vehicles)} vehicles: {counts} | farthest v{far['id']} "
            f"{far['to_goal_m']:.1f} m | fastest {fast:.1f} m/s")


def progress_line(event: Mapping[str, Any]) -> str:
    """The one line shown for a ``progress`` event (see the module docstring)."""
    vehicles = event["vehicles"]
    head = f"t={event['t_s']:6.1f} s | "
    if not vehicles:
        return head + "no telemetry yet"
    closest = _closest(vehicles)
    if len(vehicles) <= DETAIL_VEHICLES:
        line = head + " | ".join(_cell(v) for v in vehicles) + closest
        if len(line) <= MAX_LINE:
            return line
    line = head + _aggregate(vehicles) + closest
    return line if len(line) <= MAX_LINE else line[:MAX_LINE - 3] + "..."


def _m(value: float | None, unit: str, missing: str) -> str:
    return f"{value} {unit}" if value is not None else missing


def summary_line(name: str, swarm: Mapping[str, Any], report_path: str) -> str:
    """The closing line of a run: arrivals, safety counters, makespan, where the report is
    (a figure the run has not got, e.g. no makespan when not all arrived, is said in words)."""
    sep = _m(swarm["min_separation_m"], "m", "n/a (one vehicle)" if swarm["vehicles"] < 2
             else "n/a (none flew)")
    makespan = _m(swarm["makespan_s"], "s", "n/a (not all arrived)")
    return (f"{name}: {swarm['arrived']}/{swarm['vehicles']} arrived, min separation {sep}, "
            f"{swarm['separation_violations']} separation violations, "
            f"{swarm['static_contacts']} static contacts, "
            f"{swarm['geofence_exits']} geofence exits, makespan {makespan}; "
            f"report in {report_path}")
