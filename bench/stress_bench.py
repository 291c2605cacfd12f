"""Stress benchmark: ``swarm stress``'s random hard instances, flown by our controller and
by navground's ORCA and HRVO in the same run.

Every instance of a family (``gcs.stress.FAMILIES``) is flown three ways:

* ours: ``gcs.sim.simulate`` (jps-los routes, DWA, conflict rules, passages, shield);
* navground ORCA and HRVO, each with a safety margin of 0 and 0.1 m: holonomic agents
  (``Omni`` kinematics, which change velocity at once; and again with navground's
  ``LimitAcceleration`` at our vehicles' acceleration limit, the ``/a`` peers) at the
  same speed and radius, following the same jps-los route
  waypoints (a local planner alone would stop at the first wall), with every wall of the
  map as a navground line obstacle (the blocked squares' outlines and the map's edge).

Every run is measured by the same ground-truth monitor (``gcs.safety_monitor``: pair
separation below r1 + r2, a disc over a blocked square, a disc over the map's edge) and
the same arrival test. The intruder family has non-cooperative moving obstacles that
navground has no counterpart for; its peers are left out.

Per family it prints arrival, contacts and the makespan, and the ratio of our makespan to
the best collision-free peer's on the same instance (median over the instances where
both arrive and that peer is clean), against the peers as they are and against those
limited to our acceleration; then one JSON line.

    .venv/bin/python bench/stress_bench.py [--family F ...] [--seeds N] [--first-seed S]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs.safety_monitor import SafetyMonitor  # noqa: E402
from gcs.sim import Scenario, plan_routes, simulate  # noqa: E402
from gcs.stress import FAMILIES, StressOptions  # noqa: E402
from planner.errors import PlanningError  # noqa: E402
from planner.types import Grid  # noqa: E402

DT_S = 0.1
FREE = ("ORCA", "ORCA+0.1", "HRVO", "HRVO+0.1")
LIMITED = tuple(f"{p}/a" for p in FREE)
"""The same peers with navground's ``LimitAcceleration`` at our vehicles' acceleration
limit (``Omni`` kinematics alone changes velocity at once)."""
PEERS = FREE + LIMITED
NO_PEER = {"intruders"}


def wall_segments(grid: Grid) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """The outline of every blocked region and the map's edge, as line segments (runs
    of cell edges between a blocked and a free cell, merged along rows and columns)."""
    occ = np.pad(grid.occupancy.astype(bool), 1, constant_values=True)
    res = grid.resolution_m
    ox, oy = grid.origin_m
    segs: list[tuple[tuple[float, float], tuple[float, float]]] = []
    # horizontal edges: between rows r-1 and r of the padded grid (y = (r - 1) * res)
    diff_h = occ[1:, 1:-1] != occ[:-1, 1:-1]
    for r in range(diff_h.shape[0]):
        segs += [((ox + a * res, oy + r * res), (ox + b * res, oy + r * res))
                 for a, b in _runs(diff_h[r])]
    diff_v = occ[1:-1, 1:] != occ[1:-1, :-1]
    for c in range(diff_v.shape[1]):
        segs += [((ox + c * res, oy + a * res), (ox + c * res, oy + b * res))
                 for a, b in _runs(diff_v[:, c])]
    return segs


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index runs [a, b) where ``mask`` is True."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.nonzero(d == 1)[0].tolist(), np.nonzero(d == -1)[0].tolist(),
                    strict=True))


def _measure(scenario: Scenario, times: list[float], pos: np.ndarray) -> dict[str, Any]:
    """Arrival, contacts and makespan of a flight (positions T x N x 2), with the sim's
    own monitor and arrival tolerance."""
    ids = [v.vehicle_id for v in scenario.vehicles]
    mon = SafetyMonitor(scenario.grid, ids, [v.radius_m for v in scenario.vehicles])
    alt = np.array([v.altitude_m for v in scenario.vehicles])
    for t, p in zip(times, pos, strict=True):
        mon.step(t, np.column_stack([p, alt]))
    goals = np.array([v.goal_xy_m for v in scenario.vehicles])
    tol = scenario.controller.dwa.goal_tolerance_m
    reached = np.linalg.norm(pos - goals[None], axis=2) <= tol
    arrived = reached.any(axis=0)
    first = reached.argmax(axis=0)
    return {"arrived": int(arrived.sum()), "n": len(ids),
            "static": mon.count("static"), "geofence": mon.count("geofence"),
            "violations": mon.count("separation"),
            "makespan_s": float(times[int(first.max())]) if arrived.all() else None}


def run_peer(scenario: Scenario, routes: dict[int, Any], peer: str) -> dict[str, Any]:
    from navground import core, sim

    name, _, limit = peer.partition("/")
    behavior, _, margin = name.partition("+")
    speed = scenario.controller.dwa.max_speed_m_s
    tol = scenario.controller.dwa.goal_tolerance_m
    world = sim.World()
    for (x0, y0), (x1, y1) in wall_segments(scenario.grid):
        world.add_wall(sim.Wall(np.array([x0, y0]), np.array([x1, y1])))
    for v in scenario.vehicles:
        behav: Any = core.Behavior.make_type(behavior)
        behav.optimal_speed = speed
        behav.horizon = 5.0
        behav.safety_margin = float(margin or 0.0)
        if limit:
            acc: Any = core.BehaviorModulation.make_type("LimitAcceleration")
            acc.max_acceleration = scenario.controller.dwa.max_accel_m_s2
            behav.add_modulation(acc)
        kin: Any = core.Kinematics.make_type("Omni")
        kin.max_speed = speed
        task: Any = sim.Task.make_type("Waypoints")
        task.waypoints = [np.array(w) for w in np.asarray(routes[v.vehicle_id].waypoints_m)
                          [1:, :2]]
        task.tolerance = 0.9 * tol
        task.loop = False
        est: Any = sim.StateEstimation.make_type("Bounded")
        est.range = 10.0
        agent = sim.Agent(radius=v.radius_m, behavior=behav, kinematics=kin, task=task,
                          state_estimations=[est], control_period=DT_S)
        gx, gy = task.waypoints[0]
        agent.pose = core.Pose2(np.array(v.start_xy_m),
                                math.atan2(gy - v.start_xy_m[1], gx - v.start_xy_m[0]))
        world.add_agent(agent)
    goals = np.array([v.goal_xy_m for v in scenario.vehicles])
    times: list[float] = []
    pos: list[np.ndarray] = []
    t0 = time.perf_counter()
    for k in range(int(scenario.time_limit_s / DT_S)):
        world.update(DT_S)
        p = np.array([a.position[:2] for a in world.agents], dtype=float)
        times.append((k + 1) * DT_S)
        pos.append(p)
        if np.all(np.linalg.norm(p - goals, axis=1) <= tol):
            break
    out = _measure(scenario, times, np.array(pos))
    out["wall_s"] = time.perf_counter() - t0
    return out


def run_ours(scenario: Scenario) -> dict[str, Any]:
    t0 = time.perf_counter()
    r = simulate(scenario, record_every=2)
    return {"arrived": sum(r.arrived.values()), "n": r.n_vehicles,
            "static": r.static_contacts, "geofence": r.geofence_exits,
            "violations": r.violations, "makespan_s": r.makespan_s,
            "wall_s": time.perf_counter() - t0}


def clean(m: dict[str, Any]) -> bool:
    return m["arrived"] == m["n"] and m["static"] == m["geofence"] == m["violations"] == 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", action="append", choices=sorted(FAMILIES))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=0)
    args = ap.parse_args()
    logging.getLogger("gcs.safety_monitor").setLevel(logging.ERROR)  # counted, not logged
    fams = args.family or sorted(FAMILIES)
    opt = StressOptions()
    rows: dict[str, list[dict[str, Any]]] = {f: [] for f in fams}
    for fam in fams:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            sc = FAMILIES[fam](seed, opt)
            try:
                routes, _, _ = plan_routes(sc)
            except PlanningError:
                rows[fam].append({"seed": seed, "feasible": False})
                continue
            row: dict[str, Any] = {"seed": seed, "feasible": True, "name": sc.name,
                                   "ours": run_ours(sc)}
            if fam not in NO_PEER:
                for peer in PEERS:
                    row[peer] = run_peer(sc, routes, peer)
            rows[fam].append(row)
            print(f"{sc.name}: ours {_brief(row['ours'])}; " + "; ".join(
                f"{p} {_brief(row[p])}" for p in PEERS if p in row), flush=True)
    print()
    print("| family | instances | who | arrived | static contacts | geofence exits "
          "| violations | clean instances | makespan median (s) | ours / best clean peer "
          "(median) | ours / best clean peer at our acceleration (median) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    summary: dict[str, Any] = {}
    for fam in fams:
        feas = [r for r in rows[fam] if r["feasible"]]
        ratio, compared = _ratio(feas, FREE)
        ratio_a, compared_a = _ratio(feas, LIMITED)
        summary[fam] = {"instances": len(rows[fam]), "feasible": len(feas),
                        "ours_over_best_peer": ratio, "compared": compared,
                        "ours_over_best_limited_peer": ratio_a, "compared_limited": compared_a}
        for who in ("ours", *PEERS):
            ms = [r[who] for r in feas if who in r]
            if not ms:
                continue
            mk = [m["makespan_s"] for m in ms if m["makespan_s"] is not None]
            vs = {k: sum(m[k] for m in ms) for k in ("arrived", "n", "static", "geofence",
                                                      "violations")}
            vs["clean"] = sum(clean(m) for m in ms)
            mk_s = f"{statistics.median(mk):.1f}" if mk else "-"
            vs_peer = (f"{ratio:.3f} over {compared}" if ratio else "-") if who == "ours" \
                else ""
            vs_peer_a = (f"{ratio_a:.3f} over {compared_a}" if ratio_a else "-") \
                if who == "ours" else ""
            print(f"| {fam} | {len(feas)} | {who} | {vs['arrived']}/{vs['n']} | {vs['static']} "
                  f"| {vs['geofence']} | {vs['violations']} | {vs['clean']} | {mk_s} "
                  f"| {vs_peer} | {vs_peer_a} |")
            summary[fam][who] = vs
    print(json.dumps({"bench": "stress", "seeds": args.seeds, "first_seed": args.first_seed,
                      "families": summary}))
    return 0


def _ratio(rows: list[dict[str, Any]], peers: tuple[str, ...]) -> tuple[float | None, int]:
    """Median over the instances of our makespan over the best clean peer's (of
    ``peers``), counting only instances where ours is clean too; and how many."""
    ratios = []
    for r in rows:
        best = [r[p]["makespan_s"] for p in peers if p in r and clean(r[p])]
        if best and clean(r["ours"]):
            ratios.append(r["ours"]["makespan_s"] / min(best))
    return (round(statistics.median(ratios), 3) if ratios else None), len(ratios)


def _brief(m: dict[str, Any]) -> str:
    mk = f"{m['makespan_s']:.1f} s" if m["makespan_s"] is not None else "-"
    return (f"{m['arrived']}/{m['n']} st {m['static']} vio {m['violations']} mk {mk}")


if __name__ == "__main__":
    raise SystemExit(main())
