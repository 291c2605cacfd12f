"""``swarm experiment paper --out DIR``: the paper's experiments, rebuilt and re-run.

Runs the scenarios of ``scenarios/`` (see ``scenarios/generate.py``) and writes
``DIR/report.md`` with tables in the shape of the paper's figures and Table II, the
paper's published numbers beside ours (:mod:`gcs.paper_numbers`,
:mod:`gcs.paper_compare`), PNG plots and ``DIR/results.json``:

* global planners (A* vs JPS vs JPS + line of sight) on the 30 m and 38 m maps:
  planning time of the first query (per-map tables built) and of later ones, route
  length, expanded nodes (jps-los: JPS's plus its corner search's);
* one UAV among static obstacles (30 m, 38 m) and among moving obstacles (38 m, flown
  on each planner's route): arrival, contacts, path length, tracking error along X, Y, Z;
* the head-on local conflict of two UAVs; three UAVs meeting at the intersection of
  the 10, 19, 29 and 38 m maps (Table II) and of the 30 m map (Fig. 11); the antipodal
  circle with 8 to 64 UAVs; random crossings among obstacles: each with the conflict
  rules ("conflict") and with the paper's baseline ("dwa-jps": no information exchange,
  no rules), flown ``--seeds`` times with perception noise, from ground truth; our
  cooperative variant without rules ("dwa-jps-coop") once, for context.

A claim that one mode does better holds only when it does so beyond run-to-run noise:
the per-seed paired differences must pass a two-sided sign test at ``ALPHA``; otherwise
the report says "no difference" and why, and the claim does not hold.
"""

from __future__ import annotations

import json
import logging
import math
import statistics
import time
from dataclasses import replace
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from gcs.sim import Scenario, SimResult, load_scenario, plot_png, simulate

logger = logging.getLogger(__name__)

SCENARIO_DIR = FsPath(__file__).resolve().parent.parent / "scenarios"
PLANNER_NAMES = ("astar", "jps", "jps-los")
MULTI = ["headon_2", "overtaking_2", "crossing3_10", "crossing3_19", "crossing3_29",
         "crossing3_30", "crossing3_38", "antipodal_8", "antipodal_16", "antipodal_32",
         "antipodal_64", "random_12"]
SINGLE = ["single_30", "single_38", "dynamic_38"]
RULES, BASELINE, COOP = "conflict", "dwa-jps", "dwa-jps-coop"
MODES = (RULES, BASELINE, COOP)
PER_VEHICLE = ("headon_2", "crossing3_10", "crossing3_19", "crossing3_29", "crossing3_30",
               "crossing3_38")
# perception noise of the seeded runs (drawn afresh every tick); the margins grow with it
# as gcs.stress does: the shield's to five standard deviations, the DWA's by six
NOISE_POSITION_M = 0.02
NOISE_VELOCITY_M_S = 0.02
DEFAULT_SEEDS = 6  # the fewest with which a sign test can reach ALPHA (2 / 2^6 = 0.031)
ALPHA = 0.05


def as_paper(sc: Scenario) -> Scenario:
    """``sc`` with the paper's V_safe: DS of Eq. 6 is the closest distance between each
    arc and the obstacles (``[dwa] closest_ds``)."""
    ctl = sc.controller
    return replace(sc, controller=replace(ctl, dwa=replace(ctl.dwa, closest_ds=True)))


def noisy(sc: Scenario, seed: int) -> Scenario:
    """``sc`` as the paper's (:func:`as_paper`) with the experiment's perception noise,
    drawn from ``seed``."""
    sc = as_paper(sc)
    ctl = sc.controller
    return replace(
        sc, position_noise_m=NOISE_POSITION_M, velocity_noise_m_s=NOISE_VELOCITY_M_S,
        seed=seed, controller=replace(
            ctl, dwa=replace(ctl.dwa, safety_margin_m=ctl.dwa.safety_margin_m
                             + 6.0 * NOISE_POSITION_M),
            safety=replace(ctl.safety, margin_m=max(ctl.safety.margin_m,
                                                    5.0 * NOISE_POSITION_M))))


def planner_comparison(names: list[str], repeats: int = 5) -> list[dict[str, Any]]:
    """Plan each scenario's first vehicle with every global planner: the first query of
    ``repeats`` fresh planners (their per-map tables built then; the kernels already
    compiled) and ``repeats`` later queries of one; medians, and the samples for
    :func:`time_verdict`."""
    from gcs.mission import load_mission
    from planner.global_planners import PLANNERS

    rows = []
    for name in names:
        mission = load_mission(SCENARIO_DIR / f"{name}.toml")
        v = mission.vehicles[0]
        assert v.start_m is not None, "the paper's scenarios give every start"
        grid = mission.planning_grid(v.radius_m)
        start, goal = grid.world_to_cell(v.start_m), grid.world_to_cell(v.goal_m)
        for algo in PLANNER_NAMES:
            PLANNERS.create(algo).plan(grid, start, goal)  # compile, on another instance
            cold = []
            for _ in range(repeats):
                planner = PLANNERS.create(algo)
                t0 = time.perf_counter()
                path = planner.plan(grid, start, goal)
                cold.append(1e3 * (time.perf_counter() - t0))
            warm = []
            for _ in range(repeats):
                path = planner.plan(grid, start, goal)
                warm.append(1e3 * path.planning_time_s)
            row = {"map": name, "planner": algo, "length_m": round(path.length_m, 3),
                   "expanded_nodes": int(path.expanded_nodes),
                   "waypoints": int(len(path.waypoints_m)),
                   "cold_ms": round(statistics.median(cold), 4),
                   "warm_ms": round(statistics.median(warm), 4),
                   "cold_samples_ms": [round(t, 4) for t in cold],
                   "warm_samples_ms": [round(t, 4) for t in warm]}
            split = getattr(planner, "last_expansions", None)
            if split is not None:
                row["search_expanded"], row["corner_expanded"] = split
            rows.append(row)
    return rows


def time_verdict(ours: list[float], theirs: list[float]) -> tuple[str, str]:
    """"faster", "slower" or "no difference" for two samples of planning times, and why:
    a difference holds only when every sample of one is below every sample of the other
    (with 5 and 5, an exact rank test's two-sided p = 2/252 = 0.008)."""
    from math import comb

    p = 2.0 / comb(len(ours) + len(theirs), len(ours))
    if max(ours) < min(theirs):
        return "faster", f"all {len(ours)} below all {len(theirs)}, rank test p = {p:.3f}"
    if min(ours) > max(theirs):
        return "slower", f"all {len(ours)} above all {len(theirs)}, rank test p = {p:.3f}"
    return "no difference", (f"the samples overlap ({min(ours):.4g}-{max(ours):.4g} vs "
                             f"{min(theirs):.4g}-{max(theirs):.4g} ms): within noise")


def dynamic_comparison(name: str, out: FsPath) -> list[dict[str, Any]]:
    """Fig. 9b: one UAV among the moving obstacles on each planner's route: flown
    length and contacts, and the conflict points of the route (the contacts when the
    obstacles are not avoided); a plot per planner with those points marked."""
    rows = []
    base = as_paper(load_scenario(SCENARIO_DIR / f"{name}.toml"))
    for algo in PLANNER_NAMES:
        sc = replace(base, planner=algo)
        r = simulate(sc)
        blind = simulate(sc, sense_obstacles=False)
        rows.append({"scenario": name, "planner": algo, "arrived": r.arrival_rate == 1.0,
                     "length_m": round(r.sum_path_length_m, 2),
                     "planned_length_m": round(sum(r.planned_length_m.values()), 2),
                     "contacts": r.obstacle_contacts, "conflicts": blind.obstacle_contacts})
        plot_png(r, sc, out / f"{name}-{algo}.png", marks=contact_points(blind, sc))
    return rows


def contact_points(r: SimResult, sc: Scenario) -> list[tuple[float, float]]:
    """Where a vehicle first touched a moving obstacle, once per contact (recorded ticks)."""
    if r.obstacle_positions.ndim != 3 or r.obstacle_positions.shape[1] == 0:
        return []
    radii = np.array([o.radius_m for o in sc.obstacles])
    points = []
    for k, v in enumerate(sc.vehicles):
        d = r.positions[:, k, None, :2] - r.obstacle_positions
        gap = np.hypot(d[..., 0], d[..., 1])
        inside = gap < v.radius_m + radii[None, :]
        entered = inside & ~np.vstack([np.zeros((1, len(radii)), dtype=bool), inside[:-1]])
        for t in np.nonzero(entered.any(axis=1))[0].tolist():
            points.append((float(r.positions[t, k, 0]), float(r.positions[t, k, 1])))
    return points


def _mean_times(r: SimResult, time_limit_s: float) -> dict[str, float | None]:
    """Mean flight time over the arrived UAVs, mean path length over them, and the mean
    flight time with a UAV that never arrived counted at the time limit."""
    done = [t for t in r.arrival_time_s.values() if t is not None]
    pen = [t if t is not None else time_limit_s for t in r.arrival_time_s.values()]
    return {"mean_time_s": round(statistics.mean(done), 3) if done else None,
            "mean_length_m": round(r.sum_path_length_m / len(done), 3) if done else None,
            "penalised_mean_time_s": round(statistics.mean(pen), 3)}


def tracking_stats(result: SimResult) -> dict[str, float]:
    """RMS and maximum tracking error along X, Y, Z (vehicle 0) over the flight."""
    err = result.tracking_error[:, 0, :]
    if len(err) == 0:
        return {}
    out = {}
    for k, axis in enumerate("xyz"):
        out[f"rms_{axis}_m"] = round(float(np.sqrt(np.mean(err[:, k] ** 2))), 4)
        out[f"max_{axis}_m"] = round(float(np.max(np.abs(err[:, k]))), 4)
    return out


def plot_tracking(result: SimResult, path: FsPath) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for k, axis in enumerate("XYZ"):
        axes[k].plot(result.times_s, result.tracking_error[:, 0, k], lw=1.0)
        axes[k].set_ylabel(f"{axis} error [m]")
        axes[k].grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"{result.name}: path-tracking error (ground truth vs route)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_planners(rows: list[dict[str, Any]], path: FsPath) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    maps = sorted({r["map"] for r in rows})
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.4))
    for k, (key, label) in enumerate((("cold_ms", "first query, tables built [ms]"),
                                      ("warm_ms", "later queries [ms]"),
                                      ("length_m", "route length [m]"),
                                      ("expanded_nodes", "expanded nodes"))):
        for j, algo in enumerate(PLANNER_NAMES):
            vals = [next(r[key] for r in rows if r["map"] == m and r["planner"] == algo)
                    for m in maps]
            axes[k].bar(np.arange(len(maps)) + 0.27 * (j - 1), vals, 0.27, label=algo)
        axes[k].set_xticks(range(len(maps)), maps)
        axes[k].set_title(label, fontsize=9)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


def _table(rows: list[dict[str, Any]], cols: list[str]) -> str:
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |")
    return "\n".join(lines)


def run_experiments(out: FsPath, names: list[str] | None = None,
                    seeds: int = DEFAULT_SEEDS, fig7: bool = True) -> dict[str, Any]:
    """Run everything, write the plots, return the collected results (``fig7``: also fly
    Fig. 7 through sitl_fake, about a quarter of a minute per planner)."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results: dict[str, Any] = {"planners": [], "single": [], "dynamic": [], "multi": [],
                               "per_vehicle": [], "seeds": seeds,
                               "noise": {"position_m": NOISE_POSITION_M,
                                         "velocity_m_s": NOISE_VELOCITY_M_S}}
    singles = [n for n in SINGLE if names is None or n in names]
    multis = [n for n in MULTI if names is None or n in names]
    planner_maps = [n for n in ("single_30", "single_38") if names is None or n in names]
    if planner_maps:
        results["planners"] = planner_comparison(planner_maps)
        plot_planners(results["planners"], out / "planners.png")
    for name in singles:
        sc = as_paper(load_scenario(SCENARIO_DIR / f"{name}.toml"))
        r = simulate(sc)
        row = r.summary() | tracking_stats(r)
        if name.startswith("dynamic"):
            results["dynamic"] = dynamic_comparison(name, out)
            row["contacts_if_obstacles_unseen"] = next(
                d["conflicts"] for d in results["dynamic"] if d["planner"] == sc.planner)
        results["single"].append(row)
        plot_png(r, sc, out / f"{name}.png")
        plot_tracking(r, out / f"{name}-tracking.png")
        logger.info("%s done", name)
    if "single_38" in singles and fig7:
        from gcs.paper_fig7 import fly_fig7

        results["fig7"] = fly_fig7(SCENARIO_DIR / "single_38.toml", PLANNER_NAMES, out)
    for name in multis:
        for mode in MODES:
            sc = load_scenario(SCENARIO_DIR / f"{name}.toml", mode=mode)
            for seed in range(seeds if mode != COOP else 1):
                r = simulate(noisy(sc, seed))
                results["multi"].append(r.summary() | _mean_times(r, sc.time_limit_s) | {
                    "seed": seed, "time_limit_s": sc.time_limit_s})
                if name in PER_VEHICLE:
                    for vid in r.vehicle_ids:
                        results["per_vehicle"].append({
                            "scenario": name, "mode": mode, "seed": seed, "vehicle": vid,
                            "arrived": r.arrived[vid],
                            "flight_time_s": r.arrival_time_s[vid],
                            "path_length_m": round(r.path_length_m[vid], 2),
                            "planned_length_m": round(r.planned_length_m[vid], 2),
                            "expanded_nodes": r.expanded_nodes[vid]})
                if seed == 0:
                    plot_png(r, sc, out / f"{name}-{mode}.png")
            logger.info("%s [%s] done", name, mode)
    results["wall_s"] = round(time.perf_counter() - t0, 1)
    return results


def _mean(values: list[Any]) -> float | None:
    vals = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return round(float(statistics.mean(vals)), 3) if vals else None


def aggregate(rows: list[dict[str, Any]], keys: tuple[str, ...]) -> list[dict[str, Any]]:
    """Rows of the seeded runs merged per ``keys``: counts summed, minima kept, the rest
    averaged (over the runs that have a value), with the number of runs."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for key, grp in groups.items():
        row: dict[str, Any] = dict(zip(keys, key, strict=True)) | {"runs": len(grp)}
        for f, v in grp[0].items():
            if f in keys or f in ("seed", "safety") or isinstance(v, (str, dict, list)):
                continue
            vals = [g.get(f) for g in grp]
            if f in ("violations", "static_contacts", "obstacle_contacts", "geofence_exits"):
                row[f] = sum(int(x or 0) for x in vals)
            elif f == "min_separation_m":
                row[f] = min(float(x) for x in vals if x is not None)
            elif f == "arrived":
                row[f] = f"{sum(bool(x) for x in vals)}/{len(vals)}"
            else:
                row[f] = _mean(vals)
        out.append(row)
    return out


def write_report(results: dict[str, Any], out: FsPath) -> FsPath:
    """``report.md`` beside the plots."""
    from gcs.paper_compare import plot_table2, published_section, rules_section

    seeds = results.get("seeds", 1)
    noise = results.get("noise", {})
    md = ["# Paper experiments, reproduced", "",
          "Generated by `swarm experiment paper`. Scenarios: `scenarios/*.toml` (maps "
          "rebuilt from the paper's text: sizes and encounter geometries; obstacles are "
          "our own). Every metric comes from the simulator's ground truth. Multi-UAV "
          f"scenarios are flown {seeds} times per mode, each with perception noise "
          f"(position {noise.get('position_m')} m, velocity {noise.get('velocity_m_s')} "
          "m/s, a fresh seed each run); a claim that one mode does better holds only when "
          f"a two-sided sign test over the paired seeds gives p < {ALPHA} (else the report "
          "says \"no difference\").", ""]
    md += rules_section(as_paper(load_scenario(SCENARIO_DIR / "crossing3_10.toml")).controller)
    if results["per_vehicle"]:
        plot_table2(results, out / "table2.png")
    md += published_section(results, out)
    if results["planners"]:
        md += ["## Global planners (Figs. 8 and 9a): A* vs JPS vs JPS + LOS", "",
               "`cold_ms`: the median first query of five fresh planners, their per-map "
               "tables (JPS+ jump table, corner tables) built then; `warm_ms`: the median "
               "of five later queries of one. A timing claim holds only when every sample "
               "of one planner is below every sample of the other. jps-los's expanded "
               "nodes are JPS's (`search_expanded`) plus its corner search's "
               "(`corner_expanded`).", "",
               _table(results["planners"], ["map", "planner", "cold_ms", "warm_ms",
                                            "length_m", "expanded_nodes", "search_expanded",
                                            "corner_expanded", "waypoints"]),
               "", "![planners](planners.png)", ""]
    if results["single"]:
        md += ["## One UAV among static and moving obstacles (Figs. 7 and 9)", "",
               "Path lengths are summed over the UAVs that arrived; tracking errors are "
               "against the planned route in the in-process simulation, which has no "
               "vertical dynamics (Z is 0 by construction).", "",
               _table(results["single"], ["scenario", "arrival_rate", "static_contacts",
                                          "obstacle_contacts", "contacts_if_obstacles_unseen",
                                          "makespan_s", "sum_path_length_m",
                                          "length_ratio", "rms_x_m", "rms_y_m", "rms_z_m",
                                          "max_x_m", "max_y_m", "max_z_m",
                                          "tick_ms_median"]), ""]
        for r in results["single"]:
            md += [f"![{r['scenario']}]({r['scenario']}.png) "
                   f"![{r['scenario']} tracking]({r['scenario']}-tracking.png)", ""]
    if results.get("fig7"):
        md += ["### Fig. 7 through sitl_fake: take-off, climb and turns over real MAVLink",
               "", "One UAV on the 38 m map flown as `swarm run` flies it, once per "
               "planner; errors of sitl_fake's true position against the planned route "
               "(X, Y) and the cruise altitude (Z), en route (after the climb, until "
               "arrival).", "",
               _table(results["fig7"], ["scenario", "planner", "arrived", "flight_time_s",
                                        "samples", "rms_x_m", "rms_y_m", "rms_z_m",
                                        "max_x_m", "max_y_m", "max_z_m"]), "",
               " ".join(f"![fig7 {r['planner']}](fig7-{r['planner']}.png)"
                        for r in results["fig7"]), ""]
    if results.get("dynamic"):
        md += ["### Fig. 9b: each planner's route among the moving obstacles", "",
               "`conflicts`: contacts when the obstacles are not avoided (where the route "
               "meets them; crosses on the plots); `contacts`: with the DWA avoiding them.",
               "", _table(results["dynamic"], ["scenario", "planner", "arrived",
                                               "planned_length_m", "length_m", "contacts",
                                               "conflicts"]), ""]
        md += [" ".join(f"![{d['planner']}]({d['scenario']}-{d['planner']}.png)"
                        for d in results["dynamic"]), ""]
    if results["multi"]:
        md += ["## Several UAVs: the rules vs the paper's dwa-jps (Figs. 11-12, Table II)", "",
               "Means over the runs (`runs`); violations and contacts summed; "
               "`mean_time_s` and path sums over the UAVs that arrived, what the others "
               "flew in `unarrived_path_length_m`; `penalised_mean_time_s` counts a UAV that "
               "never arrived at the time limit. dwa-jps-coop (shared intents, cooperative "
               "braking and recovery, no rules) is flown once, for context.", "",
               _table(aggregate(results["multi"], ("scenario", "mode")),
                      ["scenario", "mode", "runs", "vehicles", "arrival_rate", "violations",
                       "min_separation_m", "deadlocked", "makespan_s", "mean_time_s",
                       "penalised_mean_time_s", "sum_path_length_m",
                       "unarrived_path_length_m", "replans", "tick_ms_median"]), ""]
        for n in dict.fromkeys(r["scenario"] for r in results["multi"]):
            md += [" ".join(f"![{n} {m}]({n}-{m}.png)" for m in MODES), ""]
    if results["per_vehicle"]:
        md += ["### Per UAV (Table II, Fig. 11): flight time, path length, expansions", "",
               "Flight time and path length over the runs in which that UAV arrived "
               "(`arrived`: in how many); expansions of every route it flew.", "",
               _table(aggregate(results["per_vehicle"], ("scenario", "mode", "vehicle")),
                      ["scenario", "mode", "vehicle", "arrived", "flight_time_s",
                       "path_length_m", "planned_length_m", "expanded_nodes"]), ""]
    md += ["## Claims checked", ""] + [line for line, _ in claims(results)] + ["",
           f"Total wall time: {results['wall_s']} s.", ""]
    path = out / "report.md"
    path.write_text("\n".join(md))
    (out / "results.json").write_text(json.dumps(results, indent=1, default=str) + "\n")
    return path


def sign_test(diffs: list[float], tie_s: float = 1e-6) -> tuple[int, int, float]:
    """Two-sided exact sign test: (positive, negative, p); ties (|d| <= tie_s) dropped."""
    pos = sum(1 for d in diffs if d > tie_s)
    neg = sum(1 for d in diffs if d < -tie_s)
    n = pos + neg
    if n == 0:
        return 0, 0, 1.0
    k = min(pos, neg)
    p = 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return pos, neg, min(1.0, p)


def compare_modes(rules: list[dict[str, Any]], base: list[dict[str, Any]],
                  metric: str = "penalised_mean_time_s") -> tuple[str, str]:
    """Whether the rules beat the baseline on ``metric`` (lower is better) beyond the
    noise, over the seeds both flew: ("better" | "worse" | "no difference", why)."""
    by_seed = {r["seed"]: r[metric] for r in base}
    diffs = [by_seed[r["seed"]] - r[metric] for r in rules if r["seed"] in by_seed]
    pos, neg, p = sign_test(diffs)
    mean = statistics.mean(diffs) if diffs else 0.0
    stats = (f"the rules are faster in {pos}, slower in {neg} of {len(diffs)} seeds, "
             f"mean difference {mean:+.2f} s, sign test p = {p:.3g}")
    if p < ALPHA:
        return ("better" if pos > neg else "worse"), stats
    why = (f"{stats} >= {ALPHA}: within run-to-run noise" if len(diffs) >= 6 else
           f"{stats}: {len(diffs)} seeds cannot reach p < {ALPHA} (6 are needed)")
    return "no difference", why


def claims(results: dict[str, Any]) -> list[tuple[str, bool]]:
    """One line per paper claim, stating what the numbers above show, and whether the
    claim holds."""
    lines: list[tuple[str, bool]] = []
    by_map: dict[str, dict[str, dict[str, Any]]] = {}
    for r in results["planners"]:
        by_map.setdefault(r["map"], {})[r["planner"]] = r
    for m, rows in by_map.items():
        if len(rows) == 3:
            los, astar, jps = rows["jps-los"], rows["astar"], rows["jps"]
            shortest = all(los["length_m"] <= rows[a]["length_m"] + 1e-9 for a in rows)
            fewer = los["expanded_nodes"] <= astar["expanded_nodes"]
            verdict = "the shortest" if shortest else "NOT the shortest"
            lines.append((
                f"- {m}: JPS+LOS route is {verdict} ({los['length_m']} m vs A* "
                f"{astar['length_m']} m, JPS {jps['length_m']} m); JPS+LOS expands "
                f"{'fewer' if fewer else 'MORE'} nodes than A* ({los['expanded_nodes']}, of "
                f"which {los.get('corner_expanded', 0)} in the corner search, vs "
                f"{astar['expanded_nodes']}).", shortest and fewer))
            for when, key in (("warm (tables built)", "warm"),
                              ("on its first query (tables built then)", "cold")):
                verdict_t, why = time_verdict(los[f"{key}_samples_ms"],
                                              astar[f"{key}_samples_ms"])
                said = {"faster": "faster than", "slower": "SLOWER than",
                        "no difference": "no differently from"}[verdict_t]
                lines.append((
                    f"- {m}: JPS+LOS plans {said} A* {when}: median {los[key + '_ms']} ms "
                    f"vs {astar[key + '_ms']} ms (plain JPS {jps[key + '_ms']} ms; {why}).",
                    verdict_t == "faster"))
    runs: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for r in results["multi"]:
        runs.setdefault(r["scenario"], {}).setdefault(r["mode"], []).append(r)
    for name, modes in runs.items():
        if RULES not in modes or BASELINE not in modes:
            continue
        c, b = modes[RULES], modes[BASELINE]
        safe = sum(1 for r in c if r["arrival_rate"] == 1.0 and r["violations"] == 0
                   and r["deadlocked"] == 0 and r["static_contacts"] == 0
                   and r["obstacle_contacts"] == 0)
        verdict = (f"all arrive, no violation in {safe} of {len(c)} runs" if safe == len(c)
                   else f"NOT all safe: {len(c) - safe} of {len(c)} runs with a UAV "
                   "not arrived, a violation, a deadlock or a contact")
        base = (f"dwa-jps: arrival {_mean([r['arrival_rate'] for r in b])}, violations "
                f"{sum(r['violations'] for r in b)}, deadlocked "
                f"{_mean([r['deadlocked'] for r in b])} (means and sums over {len(b)} runs)")
        outcome, why = compare_modes(c, b)
        t_c = _mean([r["penalised_mean_time_s"] for r in c])
        t_b = _mean([r["penalised_mean_time_s"] for r in b])
        result = {"better": "the rules do better", "worse": "the rules do WORSE",
                  "no difference": "no difference"}[outcome]
        lines.append((f"- {name}: with rules {verdict}; {base}; mean flight time (a UAV "
                      f"that never arrived counted at the time limit) {t_c} s vs {t_b} s: "
                      f"{result} ({why}).", safe == len(c) and outcome == "better"))
    return lines
