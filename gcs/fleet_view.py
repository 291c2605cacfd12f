"""What a :class:`gcs.controller.SwarmController` sees of the fleet each tick: the
snapshot the state bus delivers (the shared intents, for the conflict rules, and each
vehicle's constant-velocity prediction, for the DWA), and the DWA's moving obstacles
(perceived vehicles, then dynamic obstacles) with each vehicle's nearest ones."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from gcs.controller_types import ControllerParams, VehicleSpec
from planner.conflict import FleetSnapshot
from planner.gaps import nearest_lists, obstacle_gaps
from planner.motion import heading_from_state
from planner.prediction import neighbour_prediction
from planner.types import DynamicObstacle, Neighbour, VehicleState


def perceive(nbs: Sequence[Neighbour], time_s: float, specs: Mapping[int, VehicleSpec],
             params: ControllerParams, intent_steps: int, isolated: bool
             ) -> tuple[FleetSnapshot, NDArray[np.float64]]:
    """The fleet as the bus delivers it (``nbs``; one bus serves the whole GCS): a
    snapshot whose trajectories are the shared intents over ``intent_steps`` (for the
    rules), and each vehicle's constant-velocity prediction from its perceived state (for
    the DWA). An ``isolated`` controller never reads an intent: radii are the fleet's,
    nobody stalls."""
    p = params.dwa
    m = len(nbs)
    steps = p.steps
    isteps = intent_steps
    intent_xy = np.zeros((m, isteps + 1, 2))
    default_r = next(iter(specs.values())).radius_m if specs else 0.5
    # one pass in plain Python values, the arrays built at once after it
    ids_l: list[int] = []
    xy_l: list[tuple[float, float]] = []
    alt_l: list[float] = []
    rad_l: list[float] = []
    stalled_l: list[bool] = []
    vel_l: list[tuple[float, float]] = []
    age_l: list[float] = []
    th_l: list[float] = []
    shared_k: list[int] = []  # the neighbours whose shared intent is this tick's
    shared_tr: list[NDArray[np.float64]] = []
    slow: list[tuple[int, VehicleState]] = []  # headings from their predictions
    for k, nb in enumerate(nbs):
        st = nb.state
        north, east, down = st.position_ned_m
        ids_l.append(st.vehicle_id)
        xy_l.append((east, north))
        alt_l.append(-down)
        it = None if isolated else nb.intent
        spec = specs.get(int(st.vehicle_id))
        rad_l.append(it.radius_m if it is not None
                     else spec.radius_m if spec is not None else default_r)
        stalled_l.append(nb.stale or (it is not None and it.stalled))
        if nb.stale:
            vel_l.append((0.0, 0.0))
            age_l.append(0.0)
        else:
            vel_l.append((st.velocity_ned_m_s[1], st.velocity_ned_m_s[0]))
            age_l.append(time_s - st.time_s)
        tr = it.trajectory_ned_m if it is not None else None
        if (it is not None and tr is not None and not nb.stale
                and len(tr) == isteps + 1 and abs(it.time_s - time_s) < 1e-9
                and abs(it.dt_s - p.predict_dt_s) < 1e-12):
            shared_k.append(k)
            shared_tr.append(tr)
        else:
            intent_xy[k] = neighbour_prediction(nb, time_s, isteps, p.predict_dt_s,
                                                not isolated)
        if st.speed_m_s >= 0.2:
            th_l.append(heading_from_state(st))
        else:
            th_l.append(0.0)
            slow.append((k, st))
    if shared_k:  # north, east -> x (east), y (north)
        shared = np.array(shared_tr, dtype=np.float64)
        rows = slice(None) if len(shared_k) == m else shared_k  # all of them, mostly
        intent_xy[rows, :, 0] = shared[:, :, 1]
        intent_xy[rows, :, 1] = shared[:, :, 0]
    for k, st in slow:
        d = intent_xy[k, 1] - intent_xy[k, 0]
        th_l[k] = (math.atan2(d[1], d[0]) if math.hypot(d[0], d[1]) > 1e-4
                   else heading_from_state(st))
    ids = np.array(ids_l, dtype=np.int64)
    xy, alt = np.array(xy_l, dtype=float).reshape(m, 2), np.array(alt_l, dtype=float)
    rad, th = np.array(rad_l, dtype=float), np.array(th_l, dtype=float)
    stalled = np.array(stalled_l, dtype=bool)
    vel, age = np.array(vel_l, dtype=float).reshape(m, 2), np.array(age_l, dtype=float)
    # constant velocity from the perceived state (stale ones held still)
    t = np.arange(steps + 1) * p.predict_dt_s
    moving_xy = (xy[:, None, :] + vel[:, None, :] * (age[:, None, None]
                                                      + t[None, :, None]))
    snap = FleetSnapshot(ids, xy, th, rad, alt, intent_xy, p.predict_dt_s, stalled)
    return snap, moving_xy


def obstacle_lists(ids: list[int], x: NDArray[np.float64], y: NDArray[np.float64],
                   alt: NDArray[np.float64], radius: NDArray[np.float64], snap: FleetSnapshot,
                   moving_xy: NDArray[np.float64], obstacles: Sequence[DynamicObstacle],
                   time_s: float, params: ControllerParams, isolated: bool,
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_],
                              NDArray[np.int64], NDArray[np.int64]]:
    """All predicted obstacles (perceived vehicles, then dynamic obstacles), which of
    them cooperate (vehicles that are neither stalled nor stale), and each vehicle's
    nearest ones within reach of its horizon, as CSR index lists."""
    p = params.dwa
    steps = p.steps
    t = np.arange(steps + 1) * p.predict_dt_s
    dyn = np.zeros((len(obstacles), steps + 1, 2))
    dyn_r = np.zeros(len(obstacles))
    for k, ob in enumerate(obstacles):
        pos = np.array(ob.position_at(time_s))
        dyn[k] = pos[None, :] + np.array(ob.velocity_m_s)[None, :] * t[:, None]
        dyn_r[k] = ob.radius_m
    all_xy = np.concatenate([moving_xy, dyn]) if len(dyn) else moving_xy
    all_r = np.concatenate([snap.radius_m, dyn_r])
    all_ids = np.concatenate([snap.ids, np.full(len(dyn), -1, dtype=np.int64)])
    coop = np.concatenate([~snap.stalled & (not isolated),
                           np.zeros(len(dyn), dtype=bool)])
    n, m = len(ids), len(all_r)
    if m == 0:
        return (np.zeros((0, steps + 1, 2)), np.zeros(0), np.zeros(0, dtype=bool),
                np.zeros(n + 1, dtype=np.int64), np.zeros(0, dtype=np.int64))
    # in reach when both could close the gap within the horizon; vehicles far enough
    # above or below are no obstacle (a climb over one, layers)
    reach = 2.0 * p.max_speed_m_s * p.horizon_s + p.clearance_cap_m
    dist = obstacle_gaps(x, y, radius, alt, ids, all_xy[:, 0], all_r, all_ids,
                         snap.altitude_m, params.conflict.vertical_separation_m, reach)
    # the nearest max_obstacles of each vehicle that has more in reach
    ptr, cols = nearest_lists(dist, int(params.max_obstacles))
    return all_xy, all_r, coop, ptr, cols
