"""Fig. 7 through sitl_fake's physics: one UAV flown over real UDP MAVLink.

The in-process simulation has no vertical dynamics, so its Z error is 0 by
construction. Here the mission is flown as ``swarm run`` flies it (arm, take-off and
climb by the autopilot, then the DWA's velocity setpoints through turns), once per
global planner, and the ground-truth position of sitl_fake is measured against the
planned trajectory: X and Y against the closest point of the planned route, Z against
the cruise altitude, over the en-route phase (from the end of the climb to arrival).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path as FsPath
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)


def route_errors(truth_xyz: list[tuple[float, float, float]], route_xy: np.ndarray,
                 altitude_m: float) -> np.ndarray:
    """T x 3 errors (x, y, z) of the true positions against the route and altitude."""
    from gcs.sim import _project

    pts = np.asarray(truth_xyz, dtype=float).reshape(-1, 3)
    err = np.zeros_like(pts)
    for k, p in enumerate(pts):
        err[k, :2] = p[:2] - _project(route_xy, p[:2])
    err[:, 2] = pts[:, 2] - altitude_m
    return err


def fly_fig7(mission_path: FsPath, planners: tuple[str, ...], out: FsPath,
             speedup: float = 5.0) -> list[dict[str, Any]]:
    """Fly the mission's first vehicle once per planner; RMS and maximum X, Y, Z errors."""
    from gcs.mission import load_mission
    from gcs.runner import MissionRunner, RunOptions

    base = load_mission(mission_path)
    rows = []
    for algo in planners:
        mission = dataclasses.replace(base, planner=algo,
                                      dwa={**base.dwa, "closest_ds": True})
        runner = MissionRunner(mission, RunOptions(out_dir=out / f"fig7-{algo}",
                                                   speedup=speedup))
        report = runner.run()
        vid = mission.vehicles[0].vehicle_id
        rec = runner.records[vid]
        route = np.asarray(runner.routes[vid].waypoints_m)[:, :2]
        t = np.asarray(rec.t[:len(rec.truth_xyz)])
        end = rec.arrived_s if rec.arrived_s is not None else np.inf
        enroute = t <= end  # not the landing after arrival
        t = t[enroute]
        err = route_errors([p for p, e in zip(rec.truth_xyz, enroute, strict=True) if e],
                           route, mission.vehicles[0].altitude_m)
        row: dict[str, Any] = {"scenario": mission.name, "planner": algo,
                               "arrived": rec.arrived_s is not None,
                               "flight_time_s": report["swarm"]["makespan_s"],
                               "samples": len(err)}
        for k, axis in enumerate("xyz"):
            row[f"rms_{axis}_m"] = round(float(np.sqrt(np.mean(err[:, k] ** 2))), 4)
            row[f"max_{axis}_m"] = round(float(np.max(np.abs(err[:, k]))), 4)
        rows.append(row)
        plot_errors(t, err, f"{mission.name} [{algo}] through sitl_fake",
                    out / f"fig7-{algo}.png")
        logger.info("fig. 7 [%s] done", algo)
    return rows


def plot_errors(t: np.ndarray, err: np.ndarray, title: str, path: FsPath) -> None:
    """X, Y and Z error over time, one panel each (the layout of the paper's Fig. 7)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    n = min(len(t), len(err))
    for k, axis in enumerate("XYZ"):
        axes[k].plot(t[:n], err[:n, k], lw=1.0)
        axes[k].set_ylabel(f"{axis} error [m]")
        axes[k].grid(alpha=0.3)
    axes[-1].set_xlabel("mission time [s]")
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
