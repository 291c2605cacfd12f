"""Dynamic Window Approach (DWA) local planner, vectorised over vehicles and samples.

Each control period every vehicle picks one ``(v, omega)`` from the dynamic window

    V_r = V_m  ∩  V_F  ∩  V_safe

* ``V_m``: ``0 <= v <= v_max``, ``-omega_max <= omega <= omega_max`` (the limits);
* ``V_F`` (Eq. 7): reachable within one control period ``dt`` from the current
  ``(v0, omega0)``: speeding up by at most ``a dt``, slowing down by at most ``b dt``
  (the braking limit), and the same for ``|omega|`` with ``alpha`` and ``beta``;
* ``V_safe`` (Eq. 6): ``v <= sqrt(2 DS(v, omega) b)`` and
  ``|omega| <= sqrt(2 DS(v, omega) beta)`` where ``DS`` is, with ``closest_ds`` (the
  paper's), the closest distance between the predicted arc and the obstacles (the
  arc's smallest clearance), else the free arc length before the arc first comes
  within the safety margin of an obstacle (infinite when it never does within the
  horizon; Fox, Burgard and Thrun 1997); ``b``, ``beta`` are the braking accelerations. For a
  moving obstacle at gap ``h`` (less a quarter of the safety margin) the same braking
  bound applies to the speed at which the vehicle closes in on it along the line of
  centres: ``sqrt(2 b h)`` less the obstacle's own closing speed when it will not
  manoeuvre, ``sqrt(b h)`` (half the gap) when it is a vehicle running this planner, so
  that the pair can always brake apart. This is what keeps dense crowds from touching.

``V_r`` is sampled on a ``v_samples x omega_samples`` lattice; every sample's arc
(:mod:`planner.motion`) is predicted over the horizon and scored by normalised critics,
each in ``[0, 1]``: *heading* (``1 - |angle to the look-ahead point| / pi`` at the
arc's end), *clearance* (smallest distance to the static map - from the grid's distance
field - and to every dynamic obstacle's predicted position *at the same time step*,
capped), *velocity* (``v / v_hi``, the window's top speed), *progress* (how much
closer the arc gets to the look-ahead point, per ``v_hi`` times the horizon) and
*side* (the conflict rules' preferred turn). A critic may veto:
an arc that collides within ``veto_time_s`` is never chosen. A "collision" is the
clearance to a moving obstacle dropping below half the safety margin (the other half
is slack, so a vehicle at the edge of the margin can still manoeuvre), or to the
static map, from a conservative fine distance field (the cell minima of
:mod:`planner.fields`), below zero. A vehicle already
inside that limit may lose up to a quarter margin while above a quarter margin, and
nothing below it, so it can always back away or slide past. When no
sample is admissible the planner takes the sample that exceeds the moving-obstacle
braking bound least, then collides latest, then keeps most clearance (status
``NO_ADMISSIBLE``), so the caller can count it.

Two caps shrink the window further: the caller's (goal braking, the rules' give-way
speed) and the turning cap ``v <= omega_max d / (2 sin|delta|)`` for a target at
distance ``d`` and bearing ``delta``, without which a unicycle orbits its goal.
The conflict rules constrain the window per vehicle: a speed cap and a required
turn side (``side = -1``: turn right, left turns forbidden; ``+1``: turn left, right
turns forbidden), rewarded by the side critic. A target that lies on the forbidden side
(the vehicle has turned past where the rules' side leads) may still be turned back to,
no faster than lines the heading up with it by the horizon's end, and no side reward
is given then: the rules forbid turning towards the other vehicle, not back onto the way
(kept on one side through a crowd, a vehicle otherwise went round a full circle to face
its target: pillars-11 of ``swarm stress``). The hot loop is compiled with numba:
one call evaluates every vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from planner.dwa_params import (  # the kernel's packed parameters, and their layout
    _ACC,
    _BRK,
    _CCAP,
    _CDS,
    _DT,
    _MARGIN,
    _PDT,
    _TOL,
    _VETO,
    _VMAX,
    _WACC,
    _WBRK,
    _WC,
    _WH,
    _WMAX,
    _WP,
    _WS,
    _WV,
    DwaParams,
)
from planner.fields import cell_minima, fine_distance_field, lookup_cell
from planner.types import Grid

STATUS_OK = 0
ROTATE_FREELY_SPEED = 0.05  # below this fraction of v_max the rules' turn side is lifted
STATUS_NO_ADMISSIBLE = 1
STATUS_SKIPPED = 2  # not evaluated: the caller left the vehicle out (``DwaInput.evaluate``)

# Column layout of the per-sample table returned by ``evaluate_samples``.
COL_V, COL_W, COL_DS, COL_TTC, COL_MINCLEAR = 0, 1, 2, 3, 4
COL_HEADING, COL_CLEARANCE, COL_VELOCITY, COL_PROGRESS, COL_SIDE = 5, 6, 7, 8, 9
COL_ADMISSIBLE, COL_SCORE, COL_APPROACH = 10, 11, 12
N_COLS = 13


# --------------------------------------------------------------------------- windows

@njit(cache=True)
def _window(v0: float, w0: float, v_cap: float, side: int,
            prm: NDArray[np.float64], back: float = 0.0) -> tuple[float, float, float, float]:
    """V_m ∩ V_F with the speed cap and the forbidden side: (v_lo, v_hi, w_lo, w_hi).
    Eq. 7: speeding up is bounded by the acceleration limits, slowing down (and turning
    less fast) by the braking limits. ``back`` (>= 0): how fast the vehicle may still
    turn to the forbidden side (back towards a target that lies on that side)."""
    vmax, wmax = prm[_VMAX], prm[_WMAX]
    dt = prm[_DT]
    dv, dw = prm[_ACC] * dt, prm[_WACC] * dt
    bv, bw = prm[_BRK] * dt, prm[_WBRK] * dt
    v_lo = max(0.0, v0 - bv)
    v_lo = min(v_lo, vmax)
    v_hi = min(vmax, v0 + dv, max(v_cap, 0.0))
    if v_hi < v_lo:  # cannot brake below v_lo within one period
        v_hi = v_lo
    w_lo = max(-wmax, w0 - (bw if w0 > 0.0 else dw))
    w_hi = min(wmax, w0 + (bw if w0 < 0.0 else dw))
    if w_hi < w_lo:  # current omega outside V_m: come back as fast as allowed
        if w0 > wmax:
            w_lo = w_hi = max(-wmax, min(wmax, w0 - dw))
        else:
            w_lo = w_hi = min(wmax, max(-wmax, w0 + dw))
    if side < 0:  # left turns forbidden
        if w_lo > back:
            w_hi = w_lo
        else:
            w_hi = min(w_hi, back)
    elif side > 0:  # right turns forbidden
        if w_hi < -back:
            w_lo = w_hi
        else:
            w_lo = max(w_lo, -back)
    return v_lo, v_hi, w_lo, w_hi


@njit(cache=True)
def _turn_cap(x: float, y: float, th: float, tx: float, ty: float, wmax: float) -> float:
    """Speed at which the tightest arc (``r = v / omega_max``) still reaches the target.

    A target at distance ``d`` and bearing ``delta`` lies on the arc of radius
    ``d / (2 sin|delta|)``; faster than ``omega_max`` times that radius the vehicle
    can only circle it (the classic DWA orbit around a goal). Behind the vehicle the
    cap is ``omega_max d / 2``, the speed of turning round within ``d``.
    """
    d = math.hypot(tx - x, ty - y)
    if d < 1e-9:
        return 0.0
    delta = math.atan2(ty - y, tx - x) - th
    delta = (delta + math.pi) % (2.0 * math.pi) - math.pi
    sd = math.sin(abs(delta))
    if abs(delta) > 0.5 * math.pi:
        return wmax * d / 2.0
    if sd < 1e-6:
        return np.inf
    return wmax * d / (2.0 * sd)


@njit(cache=True)
def _eval_vehicle(x: float, y: float, th: float, v0: float, w0: float, radius: float,
                  v_cap: float, side: int, tx: float, ty: float,
                  obs_xy: NDArray[np.float64], obs_r: NDArray[np.float64],
                  obs_coop: NDArray[np.float64], obs_list: NDArray[np.int64],
                  dfield: NDArray[np.float64], res: float, ox: float, oy: float,
                  prm: NDArray[np.float64], nv: int, nw: int, steps: int,
                  table: NDArray[np.float64]) -> None:
    """Fill ``table`` (nv*nw x N_COLS) with every sample's prediction, critics and score."""
    v_cap = min(v_cap, _turn_cap(x, y, th, tx, ty, prm[_WMAX]))
    # Turning on the spot moves nothing, so a (nearly) stopped vehicle may turn to either
    # side as long as it does not move; once moving, the rules' side holds again. (A
    # side enforced at a standstill can pin a vehicle facing a hovering one.)
    free_turn = side != 0 and v0 < ROTATE_FREELY_SPEED * prm[_VMAX]
    pdt = prm[_PDT]
    horizon = steps * pdt
    # A target on the forbidden side (the vehicle has turned past the rules' side, or
    # the route has turned under it) may still be turned back to, no faster than lines
    # the heading up with it by the horizon's end: the rules forbid turning towards the
    # other vehicle, not back onto the way their side leads (without it, a vehicle kept
    # on one side through a crowd had to go round a full circle to face its target).
    bearing = math.atan2(ty - y, tx - x) - th
    bearing = (bearing + math.pi) % (2.0 * math.pi) - math.pi
    back = max(0.0, -side * bearing) / horizon
    v_lo, v_hi, w_lo, w_hi = _window(v0, w0, v_cap, 0 if free_turn else side, prm, back)
    vmax, wmax = prm[_VMAX], prm[_WMAX]
    margin = prm[_MARGIN]
    tol = prm[_TOL]
    d0 = math.hypot(tx - x, ty - y)
    # Clearance now: a vehicle already inside the margin (pushed there by a neighbour)
    # may keep or widen its clearance; only getting closer counts as a collision.
    c0 = lookup_cell(x, y, dfield, res, ox, oy) - radius + 0.5 * margin
    for m in obs_list:
        dd = math.hypot(x - obs_xy[m, 0, 0], y - obs_xy[m, 0, 1]) - radius - obs_r[m]
        if dd < c0:
            c0 = dd
    # Half the margin is slack, so a vehicle at the margin's edge can still manoeuvre:
    # it may lose a quarter margin (to slide past tangentially) down to a quarter
    # margin; one already closer than that may not get any closer.
    if c0 > 0.25 * margin:
        limit = min(0.5 * margin, max(c0 - 0.25 * margin, 0.25 * margin))
    else:
        limit = c0 - 1e-3
    # V_safe for moving obstacles: the speed at which the vehicle closes in on each one
    # (along the line of centres, with the velocity it will fly after one control period)
    # must be one it can brake away within its share of the gap h: sqrt(2 b h) for an
    # obstacle that will not manoeuvre (its own closing speed counted too), sqrt(b h) for
    # a cooperating vehicle (half the gap each, so the pair's sum stays brakeable).
    # Stored as n . u >= -rhs with n the unit vector from the obstacle to the vehicle.
    n_app = 0
    app_nx = np.empty(len(obs_list))
    app_ny = np.empty(len(obs_list))
    app_rhs = np.empty(len(obs_list))
    brk = prm[_BRK]
    for m in obs_list:
        ex = x - obs_xy[m, 0, 0]
        ey = y - obs_xy[m, 0, 1]
        d = math.hypot(ex, ey)
        if d < 1e-9:
            continue
        h = max(d - radius - obs_r[m] - 0.25 * margin, 0.0)
        nx = ex / d
        ny = ey / d
        if obs_coop[m] > 0.5:
            rhs = math.sqrt(brk * h)
        else:
            # the obstacle's own speed towards the vehicle uses up part of the budget
            onx = (obs_xy[m, 1, 0] - obs_xy[m, 0, 0]) / pdt
            ony = (obs_xy[m, 1, 1] - obs_xy[m, 0, 1]) / pdt
            rhs = math.sqrt(2.0 * brk * h) - (onx * nx + ony * ny)
        if rhs < vmax:  # otherwise no sample can violate it
            app_nx[n_app] = nx
            app_ny[n_app] = ny
            app_rhs[n_app] = rhs
            n_app += 1
    dt_ctl = prm[_DT]
    # Drop the obstacles no sample can come within the clearance cap of (the vehicle
    # moves at most v_hi t): they change neither a score nor a veto.
    cap_c = max(prm[_CCAP], limit)
    keep = np.empty(len(obs_list), dtype=np.int64)
    n_keep = 0
    for m in obs_list:
        for k in range(steps + 1):
            # d - v_hi t - radii < cap_c, squared (a root per step and obstacle was a
            # tenth of the kernel's time)
            ex = x - obs_xy[m, k, 0]
            ey = y - obs_xy[m, k, 1]
            reach = cap_c + v_hi * k * pdt + radius + obs_r[m]
            if reach > 0.0 and ex * ex + ey * ey < reach * reach:
                keep[n_keep] = m
                n_keep += 1
                break
    # the kept obstacles' predictions, step-major, with the sum of radii, sorted by it
    # into runs of equal sums (within a run, the nearest centre is the nearest disc)
    kept = keep[:n_keep][np.argsort(obs_r[keep[:n_keep]], kind="mergesort")]
    loc_x = np.empty((steps + 1, n_keep))
    loc_y = np.empty((steps + 1, n_keep))
    loc_rr = np.empty(n_keep)
    run_lo = np.empty(n_keep + 1, dtype=np.int64)
    n_run = 0
    for q in range(n_keep):
        m = kept[q]
        loc_rr[q] = radius + obs_r[m]
        if q == 0 or loc_rr[q] != loc_rr[q - 1]:
            run_lo[n_run] = q
            n_run += 1
        for k in range(steps + 1):
            loc_x[k, q] = obs_xy[m, k, 0]
            loc_y[k, q] = obs_xy[m, k, 1]
    run_lo[n_run] = n_keep
    v_norm = max(v_hi, 0.05 * vmax)
    closest = prm[_CDS] > 0.5
    sin0 = math.sin(th)
    cos0 = math.cos(th)
    # what depends on omega alone, once per omega rather than once per sample: omega,
    # the rotation of one step, the sine and cosine of the heading at the horizon and
    # after one control period
    per_w = np.empty((7, nw))
    for iw in range(nw):
        w = w_lo + (w_hi - w_lo) * iw / (nw - 1)
        per_w[0, iw] = w
        per_w[1, iw] = math.cos(w * pdt)
        per_w[2, iw] = math.sin(w * pdt)
        per_w[3, iw] = math.sin(th + w * horizon)
        per_w[4, iw] = math.cos(th + w * horizon)
        per_w[5, iw] = math.cos(th + w * dt_ctl)
        per_w[6, iw] = math.sin(th + w * dt_ctl)
    # Every sample's arc, step-major (arc_x[k, s]: sample s after k steps), and its
    # clearance at each step: the static map's, then the moving obstacles' (the hot loop
    # runs over the samples, the same obstacle point for all, without a branch).
    ns = nv * nw
    arc_x = np.empty((steps + 1, ns))
    arc_y = np.empty((steps + 1, ns))
    clear = np.empty((steps + 1, ns))
    s = 0
    for iv in range(nv):
        v = v_lo + (v_hi - v_lo) * iv / (nv - 1)
        for iw in range(nw):
            w = per_w[0, iw]
            turning = abs(w) > 1e-9
            r = v / w if turning else 0.0
            # heading after k steps by rotation recurrence (no trig in the loop)
            cd = per_w[1, iw]
            sd = per_w[2, iw]
            sk = sin0
            ck = cos0
            for k in range(1, steps + 1):
                if turning:
                    sk, ck = sk * cd + ck * sd, ck * cd - sk * sd
                    px = x + r * (sk - sin0)
                    py = y - r * (ck - cos0)
                else:
                    t = k * pdt
                    px = x + v * t * cos0
                    py = y + v * t * sin0
                arc_x[k, s] = px
                arc_y[k, s] = py
                # moving obstacles get the safety margin; the static map none (its
                # field is a lower bound): credit it with the slack below
                clear[k, s] = lookup_cell(px, py, dfield, res, ox, oy) - radius + 0.5 * margin
            s += 1
    near = np.empty(ns)
    for g in range(n_run):
        rr = loc_rr[run_lo[g]]
        for k in range(1, steps + 1):
            near[:] = np.inf
            ax = arc_x[k]
            ay = arc_y[k]
            for q in range(run_lo[g], run_lo[g + 1]):
                qx = loc_x[k, q]
                qy = loc_y[k, q]
                for j in range(ns):
                    ex = ax[j] - qx
                    ey = ay[j] - qy
                    near[j] = min(near[j], ex * ex + ey * ey)
            ck_row = clear[k]
            for j in range(ns):
                ck_row[j] = min(ck_row[j], math.sqrt(near[j]) - rr)
    s = 0
    for iv in range(nv):
        v = v_lo + (v_hi - v_lo) * iv / (nv - 1)
        for iw in range(nw):
            w = per_w[0, iw]
            ttc = np.inf
            ds = np.inf
            minclear = np.inf
            best2 = np.inf
            best_x = 0.0
            best_y = 0.0
            tied = np.inf
            turning = abs(w) > 1e-9
            r = v / w if turning else 0.0
            for k in range(1, steps + 1):
                px = arc_x[k, s]
                py = arc_y[k, s]
                c = clear[k, s]
                if c < minclear:
                    minclear = c
                # the closest approach to the target, tracked squared: math.hypot is
                # slow, and only the steps whose square is within rounding of the
                # smallest can have the smallest hypot, so it is taken for those only
                to_x = tx - px
                to_y = ty - py
                to_2 = to_x * to_x + to_y * to_y
                if to_2 < best2:
                    if best2 <= to_2 * (1.0 + 1e-12):
                        tied = min(tied, math.hypot(best_x, best_y))
                    best2 = to_2
                    best_x = to_x
                    best_y = to_y
                elif to_2 <= best2 * (1.0 + 1e-12):
                    tied = min(tied, math.hypot(to_x, to_y))
                if c < limit:
                    ttc = k * pdt
                    ds = v * (ttc - pdt)
                    break  # what follows a collision does not matter
            dmin = d0  # as the minimum of d0 and every step's hypot
            if best2 < np.inf:
                dmin = min(dmin, math.hypot(best_x, best_y), tied)
            # the arc's end pose (closed form, also when the loop stopped early)
            if turning:
                px = x + r * (per_w[3, iw] - sin0)
                py = y - r * (per_w[4, iw] - cos0)
            else:
                px = x + v * horizon * cos0
                py = y + v * horizon * sin0
            th_end = th + w * horizon
            ang = math.atan2(ty - py, tx - px) - th_end
            ang = (ang + math.pi) % (2.0 * math.pi) - math.pi
            heading = 1.0 - abs(ang) / math.pi
            if dmin < tol:  # the arc reaches the target: its end heading is irrelevant
                heading = 1.0
            clear_score = min(max(minclear, 0.0), prm[_CCAP]) / prm[_CCAP]
            # velocity and progress are normalised over the window (as Fox et al. do),
            # so that speeding up from a standstill is worth as much as cruising
            vel_score = v / v_norm
            gained = (d0 - dmin) / (v_norm * horizon)
            progress = 0.5 + 0.5 * min(1.0, max(-1.0, gained))
            side_score = 0.0
            if side != 0 and back == 0.0:  # (turned past the target: no reward to go on)
                side_score = max(0.0, side * w) / wmax
            admissible = 1.0
            if free_turn and v > 1e-12 and side * w < -back - 1e-12:
                admissible = 0.0  # moving to the forbidden side
            approach = 0.0
            if n_app > 0:
                ux = v * per_w[5, iw]  # along the heading after one control period
                uy = v * per_w[6, iw]
                for q in range(n_app):
                    excess = -(app_nx[q] * ux + app_ny[q] * uy) - app_rhs[q]
                    if excess > approach:
                        approach = excess
                if approach > 1e-9:
                    admissible = 0.0
            if closest:  # Eq. 6 with the paper's DS, for every arc
                ds = max(minclear, 0.0)
            if closest or ttc < np.inf:
                if v > math.sqrt(2.0 * ds * prm[_BRK]) + 1e-12:
                    admissible = 0.0
                if abs(w) > math.sqrt(2.0 * ds * prm[_WBRK]) + 1e-12:
                    admissible = 0.0
            if ttc <= prm[_VETO] + 1e-12:
                admissible = 0.0
            score = (prm[_WH] * heading + prm[_WC] * clear_score + prm[_WV] * vel_score
                     + prm[_WP] * progress + prm[_WS] * side_score)
            table[s, COL_V] = v
            table[s, COL_W] = w
            table[s, COL_DS] = ds
            table[s, COL_TTC] = ttc
            table[s, COL_MINCLEAR] = minclear
            table[s, COL_HEADING] = heading
            table[s, COL_CLEARANCE] = clear_score
            table[s, COL_VELOCITY] = vel_score
            table[s, COL_PROGRESS] = progress
            table[s, COL_SIDE] = side_score
            table[s, COL_ADMISSIBLE] = admissible
            table[s, COL_SCORE] = score
            table[s, COL_APPROACH] = approach
            s += 1


@njit(cache=True)
def _select(table: NDArray[np.float64]) -> tuple[int, int, int]:
    """Best admissible sample (index, status, admissible count); else the least unsafe."""
    best = -1
    best_score = -np.inf
    count = 0
    for s in range(table.shape[0]):
        if table[s, COL_ADMISSIBLE] > 0.5:
            count += 1
            if table[s, COL_SCORE] > best_score:
                best_score = table[s, COL_SCORE]
                best = s
    if best >= 0:
        return best, STATUS_OK, count
    # Nothing admissible: the sample that closes in on its neighbours least beyond what
    # it could brake (V_safe), then the arc that collides latest, then keeps most
    # clearance, then the slowest.
    best_app = np.inf
    best_ttc = -1.0
    best_clear = -np.inf
    best_v = np.inf
    for s in range(table.shape[0]):
        app = table[s, COL_APPROACH]
        ttc = table[s, COL_TTC]
        clear = table[s, COL_MINCLEAR]
        v = table[s, COL_V]
        better = False
        if app < best_app - 1e-6:
            better = True
        elif app > best_app + 1e-6:
            better = False
        elif ttc > best_ttc + 1e-9:
            better = True
        elif abs(ttc - best_ttc) <= 1e-9:
            if clear > best_clear + 1e-9:
                better = True
            elif abs(clear - best_clear) <= 1e-9 and v < best_v:
                better = True
        if better:
            best_app = app
            best_ttc = ttc
            best_clear = clear
            best_v = v
            best = s
    return best, STATUS_NO_ADMISSIBLE, 0


@njit(cache=True)
def _dwa_batch(x: NDArray[np.float64], y: NDArray[np.float64], th: NDArray[np.float64],
               v0: NDArray[np.float64], w0: NDArray[np.float64],
               radius: NDArray[np.float64], v_cap: NDArray[np.float64],
               side: NDArray[np.int64], tx: NDArray[np.float64], ty: NDArray[np.float64],
               obs_xy: NDArray[np.float64], obs_r: NDArray[np.float64],
               obs_coop: NDArray[np.float64], obs_ptr: NDArray[np.int64],
               obs_idx: NDArray[np.int64],
               dfield: NDArray[np.float64], res: float, ox: float, oy: float,
               prm: NDArray[np.float64], nv: int, nw: int, steps: int,
               evaluate: NDArray[np.bool_], out: NDArray[np.float64]) -> None:
    """Every vehicle's choice into ``out`` (N x 4: v, omega, status, admissible count);
    a vehicle not to ``evaluate`` gets (0, 0, STATUS_SKIPPED, 0)."""
    table = np.empty((nv * nw, N_COLS))
    for i in range(x.shape[0]):
        if not evaluate[i]:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            out[i, 2] = STATUS_SKIPPED
            out[i, 3] = 0
            continue
        _eval_vehicle(x[i], y[i], th[i], v0[i], w0[i], radius[i], v_cap[i], side[i],
                      tx[i], ty[i], obs_xy, obs_r, obs_coop,
                      obs_idx[obs_ptr[i]:obs_ptr[i + 1]],
                      dfield, res, ox, oy, prm, nv, nw, steps, table)
        best, status, count = _select(table)
        out[i, 0] = table[best, COL_V]
        out[i, 1] = table[best, COL_W]
        out[i, 2] = status
        out[i, 3] = count


# --------------------------------------------------------------------------- python API

def dynamic_window(v0_m_s: float, omega0_rad_s: float, params: DwaParams,
                   speed_cap_m_s: float = math.inf, side: int = 0,
                   ) -> tuple[float, float, float, float]:
    """V_m ∩ V_F (with an optional speed cap and forbidden side): (v_lo, v_hi, w_lo, w_hi)."""
    return _window(float(v0_m_s), float(omega0_rad_s), float(speed_cap_m_s), int(side),
                   params.packed())


def v_safe(speed_m_s: float, omega_rad_s: float, free_distance_m: float,
           params: DwaParams) -> bool:
    """Whether ``(v, omega)`` lies in V_safe for the free arc length ``DS``."""
    if math.isinf(free_distance_m):
        return True
    return (speed_m_s <= math.sqrt(2.0 * free_distance_m * params.brake_accel_m_s2) + 1e-12
            and abs(omega_rad_s)
            <= math.sqrt(2.0 * free_distance_m * params.brake_yaw_accel_rad_s2) + 1e-12)


@dataclass(frozen=True)
class DwaInput:
    """Everything one batched DWA evaluation needs, as arrays (N vehicles, M obstacles).

    ``obstacle_xy_m[m, k]`` is obstacle ``m``'s predicted map-frame position at
    ``k * predict_dt_s`` from now (``k = 0 .. steps``); vehicle ``i`` considers the
    obstacles ``obstacle_index[obstacle_ptr[i]:obstacle_ptr[i + 1]]``.
    ``obstacle_cooperative[m]`` marks the obstacles that are vehicles running this
    planner (they take half of each gap's braking budget); the others (dynamic
    obstacles, stalled or stale vehicles) are assumed not to give way. ``None``: none
    cooperates. ``evaluate[i]`` false leaves vehicle ``i`` out (one that hovers on its
    goal flies no arc: a fleet's arrived half cost the tick's DWA half its time);
    ``None``: every vehicle is evaluated.
    """

    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    theta_rad: NDArray[np.float64]
    speed_m_s: NDArray[np.float64]
    omega_rad_s: NDArray[np.float64]
    radius_m: NDArray[np.float64]
    speed_cap_m_s: NDArray[np.float64]
    side: NDArray[np.int64]
    target_x_m: NDArray[np.float64]
    target_y_m: NDArray[np.float64]
    obstacle_xy_m: NDArray[np.float64]
    obstacle_radius_m: NDArray[np.float64]
    obstacle_ptr: NDArray[np.int64]
    obstacle_index: NDArray[np.int64]
    obstacle_cooperative: NDArray[np.bool_] | None = None
    evaluate: NDArray[np.bool_] | None = None


class DwaBatch:
    """The DWA for a whole fleet on one grid: one compiled call per control tick."""

    def __init__(self, grid: Grid, params: DwaParams) -> None:
        self.grid = grid
        self.params = params
        self._prm = params.packed()
        self._dfield, self._res = fine_distance_field(grid)
        self._cells = cell_minima(self._dfield)  # the inner loop's field

    @property
    def field(self) -> tuple[NDArray[np.float64], float, float, float]:
        """The fine static distance field, a node field (:mod:`planner.fields`): (field,
        cell size, origin x, origin y)."""
        return self._dfield, self._res, self.grid.origin_m[0], self.grid.origin_m[1]

    def choose(self, inp: DwaInput) -> NDArray[np.float64]:
        """Chosen commands, N x 4: v (m/s), omega (rad/s), status, admissible count."""
        n = len(inp.x_m)
        out = np.zeros((n, 4))
        p = self.params
        _dwa_batch(
            _f(inp.x_m), _f(inp.y_m), _f(inp.theta_rad), _f(inp.speed_m_s),
            _f(inp.omega_rad_s), _f(inp.radius_m), _f(inp.speed_cap_m_s),
            np.ascontiguousarray(inp.side, dtype=np.int64), _f(inp.target_x_m),
            _f(inp.target_y_m), _obs3(inp.obstacle_xy_m, p.steps),
            _f(inp.obstacle_radius_m), _coop(inp),
            np.ascontiguousarray(inp.obstacle_ptr, dtype=np.int64),
            np.ascontiguousarray(inp.obstacle_index, dtype=np.int64),
            self._cells, self._res, self.grid.origin_m[0],
            self.grid.origin_m[1], self._prm, p.v_samples, p.omega_samples, p.steps,
            _evaluate(inp, n), out,
        )
        return out

    def evaluate_samples(self, inp: DwaInput, vehicle: int = 0) -> NDArray[np.float64]:
        """The full per-sample table (see ``COL_*``) of one vehicle, for tests and plots."""
        p = self.params
        table = np.zeros((p.v_samples * p.omega_samples, N_COLS))
        i = vehicle
        lo, hi = int(inp.obstacle_ptr[i]), int(inp.obstacle_ptr[i + 1])
        _eval_vehicle(
            float(inp.x_m[i]), float(inp.y_m[i]), float(inp.theta_rad[i]),
            float(inp.speed_m_s[i]), float(inp.omega_rad_s[i]), float(inp.radius_m[i]),
            float(inp.speed_cap_m_s[i]), int(inp.side[i]), float(inp.target_x_m[i]),
            float(inp.target_y_m[i]), _obs3(inp.obstacle_xy_m, p.steps),
            _f(inp.obstacle_radius_m), _coop(inp),
            np.ascontiguousarray(inp.obstacle_index[lo:hi], dtype=np.int64),
            self._cells, self._res, self.grid.origin_m[0],
            self.grid.origin_m[1], self._prm, p.v_samples, p.omega_samples, p.steps, table,
        )
        return table


def _f(a: NDArray[np.float64] | Sequence[float]) -> NDArray[np.float64]:
    return np.ascontiguousarray(a, dtype=np.float64)


def _coop(inp: DwaInput) -> NDArray[np.float64]:
    m = len(inp.obstacle_radius_m)
    if inp.obstacle_cooperative is None:
        return np.zeros(m)
    coop = np.ascontiguousarray(inp.obstacle_cooperative, dtype=np.float64)
    if coop.shape != (m,):
        raise ValueError(f"obstacle_cooperative must have {m} entries, got {coop.shape}")
    return coop


def _evaluate(inp: DwaInput, n: int) -> NDArray[np.bool_]:
    if inp.evaluate is None:
        return np.ones(n, dtype=np.bool_)
    ev = np.ascontiguousarray(inp.evaluate, dtype=np.bool_)
    if ev.shape != (n,):
        raise ValueError(f"evaluate must have {n} entries, got {ev.shape}")
    return ev


def _obs3(a: NDArray[np.float64], steps: int) -> NDArray[np.float64]:
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, steps + 1, 2))
    if arr.ndim != 3 or arr.shape[1] != steps + 1 or arr.shape[2] != 2:
        raise ValueError(f"obstacle_xy_m must be M x {steps + 1} x 2, got {arr.shape}")
    return arr
