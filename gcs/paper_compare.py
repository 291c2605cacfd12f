"""The paper's published numbers beside ours, and which of its rules our runs use.

:func:`measured` finds our figure for a :class:`gcs.paper_numbers.Published` key in the
results of :func:`gcs.experiment.run_experiments`; :func:`published_section` renders
the tables ("paper (published)" | "ours (measured)") and the numbers we doubt;
:func:`rules_section` says which of the paper's rules were on.
"""

from __future__ import annotations

import statistics
from typing import Any

from gcs.controller import ControllerParams
from gcs.paper_numbers import DOUBTS, PUBLISHED, Published

TABLE2_MAPS = ("crossing3_10", "crossing3_19", "crossing3_29", "crossing3_38")
Measured = tuple[float | None, str]


def _flight_time(results: dict[str, Any], scenario: str, mode: str, vid: int) -> Measured:
    rows = [r for r in results["per_vehicle"] if r["scenario"] == scenario
            and r["mode"] == mode and r["vehicle"] == vid]
    if not rows:
        return None, "not run"
    times = [r["flight_time_s"] for r in rows if r["arrived"]]
    missing = len(rows) - len(times)
    if missing:
        return None, f"did not arrive in {missing} of {len(rows)} runs"
    return statistics.mean(times), f"mean of {len(rows)} runs" if len(rows) > 1 else ""


def _fleet(results: dict[str, Any], scenario: str, mode: str, metric: str) -> Measured:
    rows = [r for r in results["multi"] if r["scenario"] == scenario and r["mode"] == mode]
    if not rows:
        return None, "not run"
    values = [r[metric] for r in rows if r.get(metric) is not None]
    if not values:
        return None, "no UAV arrived"
    arrived = statistics.mean(r["arrival_rate"] for r in rows)
    note = f"mean of {len(rows)} runs over the arrived UAVs"
    if arrived < 1.0:
        note += f" (arrival rate {arrived:.2f})"
    return statistics.mean(values), note


def measured(key: str | None, results: dict[str, Any]) -> Measured:
    """Our figure for a published number's key (see :mod:`gcs.paper_numbers`) and a note;
    ``None`` with the reason when we have none."""
    if key is None:
        return None, "no counterpart in our runs"
    kind, *rest = key.split(":")
    if kind == "flight_time":
        scenario, mode, vid = rest
        return _flight_time(results, scenario, mode, int(vid))
    if kind == "flight_time_mean":
        mode, vid = rest
        per_map = [_flight_time(results, m, mode, int(vid)) for m in TABLE2_MAPS]
        if any(v is None for v, _ in per_map):
            return None, "not every Table II map arrived or ran"
        return statistics.mean(v for v, _ in per_map if v is not None), "mean of our four maps"
    if kind == "plan":
        scenario, planner, metric = rest
        row = next((r for r in results["planners"]
                    if r["map"] == scenario and r["planner"] == planner), None)
        if row is None:
            return None, "not run"
        if metric == "time_ms":
            return row["warm_ms"], f"warm; first query with tables {row['cold_ms']} ms"
        return row[{"length_m": "length_m", "expanded": "expanded_nodes"}[metric]], ""
    if kind == "dyn":
        scenario, planner, metric = rest
        row = next((r for r in results.get("dynamic", [])
                    if r["scenario"] == scenario and r["planner"] == planner), None)
        if row is None:
            return None, "not run"
        return row[metric], "" if row["arrived"] else "did not arrive"
    if kind == "fleet":
        scenario, mode, metric = rest
        return _fleet(results, scenario, mode, metric)
    if kind == "expanded":
        scenario, mode, vid = rest
        rows = [r["expanded_nodes"] for r in results["per_vehicle"] if r["scenario"] == scenario
                and r["mode"] == mode and r["vehicle"] == int(vid)]
        if not rows:
            return None, "not run"
        return statistics.mean(rows), "every route it flew, replans included"
    if kind == "track":
        scenario, axis = rest
        flown = next((r for r in results.get("fig7", []) if r["scenario"] == scenario
                      and r["planner"] == "jps-los"), None)
        if flown is not None:
            return flown[f"rms_{axis}_m"], "RMS, flown through sitl_fake (en route)"
        row = next((r for r in results["single"] if r["scenario"] == scenario), None)
        if row is None or f"rms_{axis}_m" not in row:
            return None, "not run"
        return row[f"rms_{axis}_m"], "RMS, in-process sim" + (
            " (no vertical dynamics: 0 by construction)" if axis == "z" else "")
    raise ValueError(f"unknown published-number key {key!r}")


def _value(v: float | None, unit: str) -> str:
    if v is None:
        return "-"
    text = f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return f"{text} {unit}".strip()


def published_rows(results: dict[str, Any]) -> list[tuple[Published, Measured]]:
    """Every published number with ours beside it."""
    return [(p, measured(p.key, results)) for p in PUBLISHED]


# the plots that stand for each of the paper's figures, beside its table (when drawn)
FIGURES = {
    "Table II": ["table2.png"],
    "Fig. 8": ["planners.png", "single_30.png"],
    "Fig. 9a": ["single_38.png"],
    "Fig. 9b": ["dynamic_38-astar.png", "dynamic_38-jps.png", "dynamic_38-jps-los.png"],
    "Fig. 11": ["crossing3_30-dwa-jps.png", "crossing3_30-conflict.png"],
    "Fig. 7": ["fig7-astar.png", "fig7-jps.png", "fig7-jps-los.png"],
}


def plot_table2(results: dict[str, Any], path: Any) -> None:
    """Table II as the paper's bar chart: flight time per map and UAV, the paper's two
    columns beside ours (a missing bar: not published, or not arrived in every run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    maps = (10, 19, 29, 38)
    series = [("paper DWA-JPS", "dwa-jps", True), ("paper Ours", "conflict", True),
              ("ours dwa-jps", "dwa-jps", False), ("ours conflict", "conflict", False)]
    published = {p.key: p.value for p in PUBLISHED if p.ref == "Table II"}
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharey=True)
    for vid, ax in enumerate(axes, start=1):
        for j, (label, mode, paper) in enumerate(series):
            vals = []
            for size in maps:
                key = f"flight_time:crossing3_{size}:{mode}:{vid}"
                v = published.get(key) if paper else measured(key, results)[0]
                vals.append(np.nan if v is None else v)
            ax.bar(np.arange(len(maps)) + 0.2 * (j - 1.5), vals, 0.2, label=label)
        ax.set_xticks(range(len(maps)), [f"{m} m" for m in maps])
        ax.set_title(f"UAV {vid}", fontsize=9)
    axes[0].set_ylabel("flight time [s]")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def published_section(results: dict[str, Any], out: Any = None) -> list[str]:
    """Markdown: one table per figure or table of the paper with the plots that stand
    for it (those drawn in ``out``), then the doubts."""
    md = ["## The paper's numbers beside ours", "",
          "Published values as printed (`gcs/paper_numbers.py`, each with its table or "
          "figure); ours from this run. Our maps are rebuilt from the paper's text, so "
          "compare orderings and ratios; the absolute milliseconds of another machine "
          "and language say little.", ""]
    refs: list[str] = []
    for p in PUBLISHED:
        if p.ref not in refs:
            refs.append(p.ref)
    rows = published_rows(results)
    for ref in refs:
        md += [f"### {ref}", "",
               "| quantity | subject | paper (published) | ours (measured) | note |",
               "|---|---|---|---|---|"]
        for p, (value, note) in rows:
            if p.ref != ref:
                continue
            notes = "; ".join(n for n in (p.note, note) if n)
            published = "not transcribed" if p.value is None else _value(p.value, p.unit)
            md.append(f"| {p.quantity} | {p.subject} | {published} | "
                      f"{_value(value, p.unit)} | {notes} |")
        md.append("")
        drawn = [f for f in FIGURES.get(ref, []) if out is not None and (out / f).exists()]
        if drawn:
            md += [" ".join(f"![{ref} {f}]({f})" for f in drawn), ""]
    md += ["### Published numbers that cannot be right as printed", ""]
    md += [f"- {ref}: {text}" for ref, text in DOUBTS] + [""]
    return md


def rules_section(params: ControllerParams) -> list[str]:
    """Markdown: which of the paper's rules and settings the ``conflict`` runs use."""
    c, d = params.conflict, params.dwa
    on = "on"
    rows = [
        ("collision field, r_rule = r1 + r2 + (v1 + v2) t_i", on,
         f"t_i = {c.horizon_s:g} s, fleet speed {c.fleet_max_speed_m_s:g} m/s"),
        ("azimuth sectors (front, right, left, rear)", on, "front within 5 degrees"),
        ("head-on: both turn", on if c.climb_m == 0 else "replaced by the climb",
         f"turn of {c.avoid_angle_rad:.3g} rad to {c.side_policy}"),
        ("the upward option (head-on: one climbs over)",
         f"on, {c.climb_m:g} m" if c.climb_m > 0 else "off (climb_m = 0, the default)",
         "the runs are horizontal: every vehicle keeps its altitude"),
        ("crossing from the right: give way", on,
         f"slows to {c.give_way_speed_factor:g} of the speed limit and turns"),
        ("overtaking: the rear vehicle avoids", on, ""),
        ("Eq. 6: V_safe with DS the closest distance between arc and obstacle",
         on if d.closest_ds else "off ([dwa] closest_ds = false)",
         f"v <= sqrt(2 DS b), |omega| <= sqrt(2 DS beta), b = {d.brake_accel_m_s2:g} m/s^2, "
         f"beta = {d.brake_yaw_accel_rad_s2:g} rad/s^2"),
        ("Eq. 7: the window slows down by the braking limits", on,
         f"speeds up by a = {d.max_accel_m_s2:g} m/s^2, alpha = {d.max_yaw_accel_rad_s2:g} "
         "rad/s^2 (equal to b and beta in these missions)"),
        ("one prediction horizon t_i for the DWA and the field", "no",
         f"DWA {d.horizon_s:g} s, field {c.horizon_s:g} s: the field must see a conflict "
         "before the DWA's window can resolve it"),
        ("DWA baseline (dwa-jps): no information exchange, no rules", on,
         "the others are moving obstacles from their measured position and velocity"),
        ("static-obstacle and geofence shield", "on in every mode",
         "ours, not the paper's: nothing may fly into a building"),
    ]
    md = ["## Which of the paper's rules are on", "",
          "| rule | in these runs | detail |", "|---|---|---|"]
    md += [f"| {a} | {b} | {c_} |" for a, b, c_ in rows]
    return md + [""]
