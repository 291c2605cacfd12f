"""The swarm control loop shared by ``swarm sim`` and ``swarm run``.

One :class:`SwarmController` owns the local planning of a fleet. Each control tick it

0. takes each vehicle's reported position smoothed by :class:`planner.jitter.ReportSmoother`
   (the mean of its last reports carried forward along their velocities, over as many
   as its measured jitter calls for; the report itself when it does not jitter), and
   everything below flies on that (:class:`gcs.own_fleet.OwnFleet`);
1. publishes every vehicle's state and intent (its route ahead over the horizon, at
   no less than ``intent_speed_factor`` of the maximum speed) on the state bus;
2. reads the fleet back from the bus: every vehicle learns the others *only* from
   what the bus delivers (perceived state + intent, stale ones held still), never
   from the caller's ground truth;
3. applies the conflict rules (mode ``"conflict"``) to the shared intents to get each
   vehicle's required turn side, speed cap and climb; ``"dwa-jps-coop"`` skips them.
   A pair whose lower id another ground station flies takes that station's agreement,
   shared in its intent, while it is fresh; this station shares its own for the pairs
   whose lower id it flies (:mod:`gcs.agreements`).
   In both modes the DWA sees the others as moving obstacles predicted at
   constant velocity from their perceived state (except those at least the rules'
   ``vertical_separation_m`` above or below: a climb over one, or altitude layers).
   The paper's baseline ``"dwa-jps"`` exchanges nothing but the measured state: no
   intent is published or read, no vehicle counts on another braking (all are
   non-cooperating moving obstacles), and there are no passage timetables, stall
   replans, making way or sliding out; only the DWA and the shield of step 7;
4. runs the DWA for all vehicles in one compiled call (:class:`planner.dwa.DwaBatch`);
5. compensates the vehicles' first-order velocity response (``velocity_lag_s``, the
   time constant of PX4/ArduPilot-like velocity loops and of sitl_fake and the
   simulator: 0.25 s) with a feed-forward term, so that the flown velocity follows
   the DWA's plan instead of lagging it (without it, dense crowds collide); the
   setpoint's speed stays within the limit (``lag_headroom`` may allow a margin above
   it for vehicles whose limit is enforced on board; 0 by default);
6. handles arrival (latched within the goal tolerance; the vehicle then hovers) and
   recovery: a vehicle that makes no progress along its route for ``stall_time_s``
   has its route replanned from where it is, with the blocking neighbours and
   obstacles marked on the map;
   outside the paper's baseline, no command closes the gap to a neighbour faster
   than the gap allows (:mod:`planner.separation`, the pairs' barrier: under
   perception noise every branch's margin check is otherwise a ratchet);
7. passes every horizontal command through the static-obstacle and geofence shield
   (:mod:`planner.safety`), last, so that nothing above can fly a vehicle into a
   building or off the map: a command the vehicle could not brake from in time is
   replaced by the closest safe one (slower, along the wall, braking, or away).

The caller owns time and I/O: the simulator feeds it kinematic states, ``swarm run``
MAVLink telemetry; both stream the returned setpoints.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from gcs.agreements import SharedAgreements
from gcs.controller_types import (
    ISOLATED_MODES,
    MODES,
    Bus,
    ControllerParams,
    VehicleSpec,
    VehicleStatus,
    publish_all,
)
from gcs.fleet_view import obstacle_lists, perceive
from gcs.own_fleet import OwnFleet
from gcs.recovery import (
    Landing,
    count_spin,
    holonomic,
    hovering,
    landing_reach_m,
    landing_way,
    make_way,
)
from gcs.rerouting import Rerouter
from gcs.traffic import PassageTraffic
from planner.conflict import FleetSnapshot, PairMemory, resolve
from planner.dwa import STATUS_NO_ADMISSIBLE, DwaBatch, DwaInput
from planner.errors import ConfigError
from planner.fields import fine_distance_field
from planner.motion import command_velocity, theta_to_yaw_ned, wrap_angle
from planner.passages import clamp_offsets, lane_speed, point_at
from planner.recovery import Response, dodge, escape_fan, pair_blocker, straight_escape
from planner.safety import (
    PASSED,
    Neighbours,
    StaticField,
    away_from_obstacles,
    shield,
)
from planner.separation import PairBarrier
from planner.tracking import PackedRoutes, in_sight, route_intents, track_routes
from planner.types import (
    DynamicObstacle,
    GlobalPlanner,
    Grid,
    Intent,
    Path,
    Setpoint,
    VehicleState,
)

logger = logging.getLogger(__name__)

__all__ = ["ISOLATED_MODES", "MODES", "Bus", "ControllerParams", "SwarmController",
           "VehicleSpec", "VehicleStatus"]

class SwarmController:
    """DWA + conflict rules for a fleet, fed by any telemetry source (see module doc)."""

    def __init__(self, grid: Grid, routes: Mapping[int, Path], vehicles: Sequence[VehicleSpec],
                 params: ControllerParams, bus: Bus,
                 planner: GlobalPlanner | None = None, plan_grid: Grid | None = None) -> None:
        self.grid = grid
        self.params = params
        self.bus = bus
        # replans search a freshly marked grid once: no per-map tables for those
        one_off = getattr(planner, "for_one_off_grids", None)
        self.replanner: GlobalPlanner | None = one_off() if callable(one_off) else planner
        self.plan_grid = plan_grid if plan_grid is not None else grid
        self.specs = {v.vehicle_id: v for v in vehicles}
        missing = sorted(set(self.specs) - set(routes))
        if missing:
            raise ConfigError(f"no route for vehicles {missing}")
        self.status = {vid: VehicleStatus(route=routes[vid],
                                          planned_length_m=routes[vid].length_m)
                       for vid in self.specs}
        self.dwa = DwaBatch(grid, params.dwa)
        # the shield's own field, finer than the DWA's: its error (a lower bound, short by
        # half a fine cell at most, under a millimetre off a wall's face) is what a
        # vehicle loses of a wall's clearance
        dfield, cell_m = fine_distance_field(grid, max_cell_m=0.04, max_cells=6_000_000)
        self.static_field = StaticField(dfield, cell_m, grid.origin_m, grid.size_m)
        sp = params.safety
        self.shield_params = replace(
            sp, command_period_s=params.dwa.control_dt_s,
            brake_accel_m_s2=(params.dwa.brake_accel_m_s2 if sp.brake_accel_m_s2 is None
                              else sp.brake_accel_m_s2))
        self.intent_steps = max(1, int(math.ceil(params.conflict.horizon_s
                                                 / params.dwa.predict_dt_s)))
        self._side_memory: PairMemory = {}
        # across ground stations: one decision per pair, the lower id's station's
        self.agreements = SharedAgreements(self.specs)
        self._imposed: PairMemory = {}
        self.isolated = params.mode in ISOLATED_MODES  # the paper's baseline: no exchange
        passages = replace(params.passages, enabled=False) if self.isolated else params.passages
        self.traffic = PassageTraffic(passages, params.dwa, self.dwa.field)
        for vid in self.specs:
            self.status[vid].route = self.traffic.scan(vid, self.status[vid].route,
                                                       self.specs[vid].radius_m)
        self.traffic.regroup()
        self.reroute = Rerouter(self.replanner, self.plan_grid, self.traffic, self.specs,
                                self.status, params)
        # the pairs' gap estimates live across ticks; it keeps the shield's margin from
        # the neighbours as the shield does from the walls (without it, under noise, a
        # vehicle closing in at the limit touched one holding still, 0.004 m deep:
        # pillars-22 of swarm stress, seeds 20-39, noise and bus loss)
        # and a leader's speed away is room only beyond what its braking can take back
        # before this vehicle has reacted (over the command period and the response)
        sp = self.shield_params
        self.barrier = PairBarrier(
            buffer_m=sp.margin_m,
            credit_drop_m_s=sp.brake_m_s2 * (sp.command_period_s + sp.response_tau_s))
        # the vehicles as the loop sees them: smoothed positions, limits
        self.own = OwnFleet(self.specs, params.dwa, self.shield_params.jitter_sigmas)
        self._packed: PackedRoutes | None = None
        self.tick_compute_s: list[float] = []
        self.last_conflicts: int = 0
        self.conflict_ticks = 0

    # ------------------------------------------------------------------ helpers
    def _perceive(self, time_s: float) -> tuple[FleetSnapshot, NDArray[np.float64]]:
        """The fleet as the bus delivers it (:func:`gcs.fleet_view.perceive`), and the
        agreements other stations decided for pairs with one of ours (fresh ones)."""
        nbs = self.bus.neighbours(-1)
        self._imposed = {} if self.isolated else self.agreements.imposed(nbs)
        return perceive(nbs, time_s, self.specs, self.params, self.intent_steps,
                        self.isolated)

    # ------------------------------------------------------------------ tick
    def tick(self, states: Mapping[int, VehicleState], time_s: float,
             obstacles: Sequence[DynamicObstacle] = ()) -> dict[int, Setpoint]:
        """One control period: publish, perceive, apply the rules, plan; the setpoints."""
        t_start = time.perf_counter()
        p = self.params.dwa
        ids = [vid for vid in sorted(self.specs) if vid in states]
        if not ids:
            return {}
        states = self.own.smoothed(ids, states)
        x, y, th, v0, w0, alt = self.own.kinematics(ids, states, self.status)
        radius = np.array([self.specs[v].radius_m for v in ids])
        shield_r = radius + np.array([self.own.allowance_m[v] for v in ids])
        own_v, own_a, own_climb = self.own.limits(ids)

        # 1. publish state + intent (the route ahead over the horizon)
        seg = np.array([self.status[v].segment for v in ids], dtype=np.int64)
        routes = [self.status[v].route.waypoints_m for v in ids]
        # (packed for the kernels once, while the routes stay the same)
        packed = self._packed = (PackedRoutes(routes) if self._packed is None
                                 else self._packed.of(routes))
        track = track_routes(packed, seg, x, y, p.lookahead_m, radius, self.dwa.field)
        arrived = np.array([self.status[v].arrived for v in ids])
        # narrow passages: who may enter, who waits at its waiting point (a waiting
        # vehicle tells the others it holds still)
        pass_cap, waiting, inside = self.traffic.caps(
            ids, [self.status[v].route.length_m for v in ids], track[:, 3], v0,
            [self.status[v].arrived for v in ids],
            max(self.specs[v].radius_m for v in ids), time_s)
        # lanes: who comes through a passage now; whoever waits or has arrived keeps off
        # their way (steps out of it, or holds at its edge), and they make no manoeuvre
        # of the rules there (a turn there only takes them round in circles)
        goals = [self.specs[v].goal_xy_m for v in ids]
        off_lane = self.traffic.off_lanes(ids, routes, x, y, radius, arrived, goals)
        for k in off_lane:
            if not arrived[k]:
                pass_cap[k], waiting[k] = 0.0, True
        lane_owner = np.array([v in self.traffic.movers for v in ids], dtype=bool)
        v_int = np.where(arrived | waiting, 0.0,
                         np.maximum(v0, self.params.intent_speed_factor * own_v))
        isteps = self.intent_steps
        intents = route_intents(packed, track[:, 2].astype(np.int64), x, y, v_int, isteps,
                                p.predict_dt_s)
        ned = np.empty((len(ids), isteps + 1, 3))
        ned[:, :, 0] = intents[:, :, 1]
        ned[:, :, 1] = intents[:, :, 0]
        ned[:, :, 2] = -alt[:, None]
        shared = self.agreements.outgoing(self._side_memory) if self._side_memory else {}
        items: list[tuple[VehicleState, Intent | None]] = []
        v_int_l, radius_l = v_int.tolist(), radius.tolist()
        stalled_l = (arrived | waiting).tolist()
        for k, vid in enumerate(ids):
            if self.isolated:
                items.append((states[vid], None))
                continue
            traj = ned[k].copy()  # its own and read-only: the bus need not copy it again
            traj.setflags(write=False)
            items.append((states[vid], Intent(
                vehicle_id=vid, time_s=time_s, dt_s=p.predict_dt_s, trajectory_ned_m=traj,
                speed_m_s=v_int_l[k], radius_m=radius_l[k], stalled=stalled_l[k],
                agreements=shared.get(vid, ()))))
        publish_all(self.bus, items)

        # 2. perceive through the bus only
        snap, moving_xy = self._perceive(time_s)

        # 3. conflict rules
        side = np.zeros(len(ids), dtype=np.int64)
        cap = np.full(len(ids), np.inf)
        climb = np.zeros(len(ids))
        offset = np.zeros(len(ids))
        if self.params.mode == "conflict" and len(snap.ids) >= 2:
            cons, self._side_memory = resolve(snap, self.params.conflict, p.max_speed_m_s,
                                              self._side_memory, self._imposed)
            self.agreements.account(self._imposed, self._side_memory)
            index = {v: j for j, v in enumerate(snap.ids.tolist())}
            pairs = [(k, index[vid]) for k, vid in enumerate(ids) if vid in index]
            mine = np.array([k for k, _ in pairs], dtype=np.int64)  # ours as the bus has them
            theirs = np.array([j for _, j in pairs], dtype=np.int64)
            side[mine], cap[mine] = cons.side[theirs], cons.speed_cap_m_s[theirs]
            climb[mine], offset[mine] = cons.climb_m[theirs], cons.heading_offset_rad[theirs]
            self.last_conflicts = len(cons.conflicts) // 2
            if cons.conflicts:
                self.conflict_ticks += 1

        # no manoeuvre inside a narrow passage (there is no room for one), on a lane, or
        # near the goal (a turn away from a vehicle that has landed beside it takes it
        # round that one in circles); elsewhere a manoeuvre's turn never aims at a wall
        near_goal = np.hypot(x - np.array([g[0] for g in goals]),
                             y - np.array([g[1] for g in goals])) < self.params.landing_m
        # nor for one that went round a full circle without progress (it flies straight
        # along its route for a while; should that way be taken, the DWA flies it alone)
        looping = np.array([time_s < self.status[v].unloop_until_s for v in ids])
        no_turn = inside | lane_owner | near_goal | looping
        side[no_turn] = 0
        offset[no_turn] = 0.0
        # 4. the DWA (a manoeuvring vehicle's target is rotated towards its side)
        tx, ty = track[:, 0].copy(), track[:, 1].copy()
        if np.any(offset != 0.0):
            offset = clamp_offsets(x, y, tx, ty, offset, radius, self.dwa.field)
        turn = offset != 0.0
        if np.any(turn):
            dx, dy = tx[turn] - x[turn], ty[turn] - y[turn]
            c, s_ = np.cos(offset[turn]), np.sin(offset[turn])
            tx[turn] = x[turn] + c * dx - s_ * dy
            ty[turn] = y[turn] + s_ * dx + c * dy
        remaining = track[:, 3]
        brake_cap = np.sqrt(2.0 * p.brake_accel_m_s2
                            * np.clip(remaining - 0.5 * p.goal_tolerance_m, 0.0, None))
        obs_xy, obs_r, coop, ptr, idx = obstacle_lists(ids, x, y, alt, radius, snap, moving_xy,
                                                       obstacles, time_s, self.params,
                                                       self.isolated)
        out = self.dwa.choose(DwaInput(
            x_m=x, y_m=y, theta_rad=th, speed_m_s=v0, omega_rad_s=w0, radius_m=radius,
            speed_cap_m_s=np.minimum(np.minimum(np.minimum(cap, brake_cap), pass_cap), own_v),
            side=side,
            target_x_m=tx, target_y_m=ty, obstacle_xy_m=obs_xy, obstacle_radius_m=obs_r,
            obstacle_ptr=ptr, obstacle_index=idx, obstacle_cooperative=coop,
            evaluate=~arrived))  # an arrived vehicle hovers (or makes way) without one

        # 5. arrival, recovery, setpoints
        setpoints: dict[int, Setpoint] = {}
        fed = np.zeros(len(ids))  # the lag compensation's gain in each command (0: none)
        # vehicles on their way held still (since the last tick): arrived ones make way
        stuck = [j for j, v in enumerate(ids)
                 if not self.status[v].arrived and self.status[v].held_still_s >= 1.0]
        # and for those that have made no progress for the stall time (one wandering to
        # and fro beside an arrived vehicle it cannot pass is never held still)
        in_need = stuck + [j for j, v in enumerate(ids) if j not in stuck
                           and not self.status[v].arrived
                           and time_s - self.status[v].last_progress_s > self.params.stall_time_s]
        # and for those about to reach a goal next to theirs
        landing = [j for j, v in enumerate(ids) if not self.status[v].arrived
                   and math.dist((x[j], y[j]), self.specs[v].goal_xy_m) < 4.0]
        landing_near = Landing(
            landing, [landing_way(routes[j], self.status[ids[j]]) for j in landing]
            if arrived.any() else [], goals, x, y, radius, landing_reach_m(self.params))
        # the obstacles that may run into a vehicle whatever it does: those not of the
        # fleet (the fleet's, stalled ones too, keep clear themselves: made threats, the
        # vehicles that make way dragged queues along, bottleneck 1.6 % slower); the
        # dodge takes the moving ones of them (None: there are none)
        threat: NDArray[np.bool_] | None = None
        if len(obs_r) > len(snap.ids):
            threat = np.zeros(len(obs_r), dtype=bool)
            threat[len(snap.ids):] = True
        # the loop reads plain Python values: a numpy scalar is slow to index and compute with
        x_l, y_l, th_l, alt_l = x.tolist(), y.tolist(), th.tolist(), alt.tolist()
        v0_l, r_l, climb_l = v0.tolist(), radius.tolist(), climb.tolist()
        cap_l, brake_l = cap.tolist(), brake_cap.tolist()
        pass_l, waiting_l, owner_l = pass_cap.tolist(), waiting.tolist(), lane_owner.tolist()
        own_v_l, own_a_l, own_climb_l = own_v.tolist(), own_a.tolist(), own_climb.tolist()
        out_l, track_l, ptr_l = out.tolist(), track.tolist(), ptr.tolist()
        hover: dict[int, tuple[float, float, float]] | None = None  # when first asked
        for k, vid in enumerate(ids):
            s = self.status[vid]
            spec = self.specs[vid]
            xk, yk, thk, rk, vmax_k = x_l[k], y_l[k], th_l[k], r_l[k], own_v_l[k]
            s.segment = int(track_l[k][2])
            s.cross_track_m = track_l[k][4]
            s.remaining_m = track_l[k][3]
            gx, gy = spec.goal_xy_m
            if not s.arrived and math.hypot(gx - xk, gy - yk) <= p.goal_tolerance_m:
                s.arrived = True
                s.arrival_time_s = time_s
                logger.info("vehicle %d arrived at t=%.2f s", vid, time_s)
            target_alt = spec.altitude_m + climb_l[k]
            vz = max(-own_climb_l[k], min(own_climb_l[k],
                                        p.altitude_gain_1_s * (target_alt - alt_l[k])))
            lo, hi = ptr_l[k], ptr_l[k + 1]
            if s.arrived:
                s.speed_cmd_m_s, s.omega_cmd_rad_s, s.theta_cmd_rad = 0.0, 0.0, thk
                ex, ey = self._dodge(states[vid], xk, yk, rk, vmax_k, obs_xy, obs_r, threat,
                                     idx[lo:hi])
                if ex != 0.0 or ey != 0.0:
                    setpoints[vid] = Setpoint(time_s, (ey, ex, -vz), yaw_rate_rad_s=0.0)
                    continue
                if self.isolated:
                    ex, ey = 0.0, 0.0
                else:
                    landing_k, ways_k = landing_near.near(k)
                    ex, ey = make_way(
                        k, goals, in_need, landing_k, x, y, radius, obs_xy[idx[lo:hi]],
                        obs_r[idx[lo:hi]], s, self.params,
                        self.params.unstick_speed_factor * vmax_k, off_lane.get(k), ways_k)
                setpoints[vid] = Setpoint(time_s, (ey, ex, -vz), yaw_rate_rad_s=0.0)
                continue
            v_cmd, w_cmd = out_l[k][0], out_l[k][1]
            if own_a_l[k] < p.max_accel_m_s2:  # a sluggish vehicle speeds up by its own limit
                v_cmd = min(v_cmd, v0_l[k] + own_a_l[k] * p.control_dt_s)
            if int(out_l[k][2]) == STATUS_NO_ADMISSIBLE:
                s.no_admissible_ticks += 1
            if v_cmd < 0.2 or int(out_l[k][2]) == STATUS_NO_ADMISSIBLE:
                # held (or all but) where an intruder will run into it: out of its way
                ex, ey = self._dodge(states[vid], xk, yk, rk, vmax_k, obs_xy, obs_r, threat,
                                     idx[lo:hi])
                if ex != 0.0 or ey != 0.0:
                    setpoints[vid] = holonomic(s, time_s, ex, ey, vz)
                    continue
            if pass_l[k] < math.inf:
                # slowed or held for a passage: that is not a stall; held long, it looks
                # for a way around the passage (taken when shorter than the wait)
                s.last_progress_s = time_s
                s.held_s = s.held_s + p.control_dt_s if waiting_l[k] else 0.0
                if (s.held_s >= self.params.detour_after_s and vid in self.traffic.held_for
                        and time_s - s.last_replan_s > self.params.replan_cooldown_s):
                    self.reroute.detour(vid, xk, yk, snap, obstacles, time_s)
            else:
                s.held_s = 0.0
            # loops (a full circle without getting closer to the goal) are counted outside
            # a passage's traffic, which has its own order, and not in the paper's
            # baseline, which keeps to its DWA (measured under noise: straight moves in a
            # bottleneck's queue jammed it, 12 of 58 arrived)
            free_of_traffic = pass_l[k] == math.inf and not waiting_l[k] and not owner_l[k]
            to_goal = math.hypot(gx - xk, gy - yk)
            if free_of_traffic and not self.isolated:
                if count_spin(s, thk, v0_l[k], time_s, to_goal, self.params):
                    logger.info("vehicle %d went round a full circle without progress at "
                                "t=%.1f s; straight along its route for %.1f s", vid, time_s,
                                self.params.unloop_s)
            else:  # (so a loop's straight move below never runs in either)
                s.spin_rad, s.last_theta_rad, s.unloop_until_s = 0.0, None, -math.inf
            if s.remaining_m < s.best_remaining_m - self.params.stall_progress_m:
                s.best_remaining_m = s.remaining_m
                s.last_progress_s = time_s
            elif math.isinf(s.best_remaining_m):
                s.best_remaining_m, s.last_progress_s = s.remaining_m, time_s
            if (not self.isolated and time_s - s.last_progress_s > self.params.stall_time_s
                    and time_s - s.last_replan_s > self.params.replan_cooldown_s):
                self.reroute.replan(vid, xk, yk, snap, obstacles, time_s)
            if (free_of_traffic and not self.isolated and self.params.around_hovering_m > 0
                    and time_s >= s.around_check_s and time_s - s.last_replan_s >= 1.0):
                if hover is None:
                    hover = hovering(snap, {v: self.status[v].arrived for v in ids})
                self.reroute.around_hovering(vid, xk, yk,
                                             [d for o, d in hover.items() if o != vid],
                                             time_s)
            lane = off_lane.get(k)
            if lane is not None and lane[2] > 0.0:
                # in the lane of one coming through a passage: step sideways out of it
                ex, ey = escape_fan(
                    xk, yk, lane[0], lane[1],
                    self.params.unstick_speed_factor * vmax_k, rk,
                    obs_xy[idx[lo:hi]], obs_r[idx[lo:hi]], p.predict_dt_s,
                    0.5 * p.safety_margin_m,
                    accept=self._shield_check(states[vid], rk))
                if ex != 0.0 or ey != 0.0:
                    setpoints[vid] = holonomic(s, time_s, ex, ey, vz, face=False)
                    continue
            # held still (by the DWA, or by the shield vetoing what the DWA asks) although
            # nothing asks it to stop: slide out
            free_cap = min(cap_l[k], brake_l[k], pass_l[k])
            if free_cap > 0.3 and states[vid].speed_m_s < 0.1:
                s.held_still_s += p.control_dt_s
            else:
                s.held_still_s = 0.0
            if (owner_l[k] and not waiting_l[k] and not self.isolated
                    and s.held_still_s < self.params.unstick_after_s):
                # coming through a passage: a multirotor flies along its lane, straight
                # at the point a metre on along its route (a unicycle lines up with a
                # gap only by circling in front of it), unless a neighbour's prediction
                # ahead is in the way; more than its radius off its route (beside the
                # mouth), that point may be round the wall's corner: then at the
                # tracker's look-ahead point, which it sees (straight at the corner, the
                # shield slid it along the wall for good: bottleneck-13)
                aim_x, aim_y = point_at(routes[k], s.route.length_m - s.remaining_m + 1.0)
                if (track_l[k][4] > rk
                        and not in_sight(xk, yk, aim_x, aim_y, rk, self.dwa.field)):
                    aim_x, aim_y = track_l[k][0], track_l[k][1]
                free = min(cap_l[k], brake_l[k], pass_l[k], vmax_k)
                ex, ey = 0.0, 0.0
                # as fast as it may, slowing for the route's turns (flown at the point's
                # pace, a metre a second at most, passages were the fleet's slowest
                # part), where the shield lets that through unchanged (faster near a
                # wall of a map of 1 m cells, it was vetoed and the vehicle hovered);
                # else at the point's pace
                fast = (lane_speed(routes[k], s.route.length_m - s.remaining_m, free,
                                   self.traffic.params.corner_speed_m_s, p.brake_accel_m_s2)
                        if s.remaining_m > 1.0 else 0.0)
                d = math.hypot(aim_x - xk, aim_y - yk)
                if 1e-6 < d < fast:
                    ex, ey = straight_escape(
                        xk, yk, xk + (aim_x - xk) * fast / d, yk + (aim_y - yk) * fast / d,
                        fast, rk, obs_xy[idx[lo:hi]], obs_r[idx[lo:hi]],
                        p.predict_dt_s, 0.5 * p.safety_margin_m, ignore_behind=True)
                    if ((ex != 0.0 or ey != 0.0) and math.hypot(ex, ey) > d
                            and not self._shield_check(states[vid], rk)(ex, ey)):
                        ex, ey = 0.0, 0.0
                if ex == 0.0 and ey == 0.0:
                    ex, ey = straight_escape(
                        xk, yk, aim_x, aim_y, free,
                        rk, obs_xy[idx[lo:hi]], obs_r[idx[lo:hi]],
                        p.predict_dt_s, 0.5 * p.safety_margin_m, ignore_behind=True)
                if ex != 0.0 or ey != 0.0:
                    setpoints[vid] = holonomic(s, time_s, ex, ey, vz)
                    continue
            if time_s < s.unloop_until_s and to_goal > s.unloop_goal_m - 1.0:
                # it went round a full circle without progress (a unicycle's window holds
                # only turns to the side it is turning to, and the DWA kept the tightest,
                # round a target it could not reach): a multirotor flies straight on
                # along its route, for a while or until a metre closer to its goal
                speed = min(free_cap, self.params.unstick_speed_factor * vmax_k)
                ex, ey = self._towards_route(xk, yk, track_l[k][0], track_l[k][1], speed, rk,
                                             routes[k], s, obs_xy[idx[lo:hi]],
                                             obs_r[idx[lo:hi]],
                                             self._shield_check(states[vid], rk))
                if ex != 0.0 or ey != 0.0:
                    setpoints[vid] = holonomic(s, time_s, ex, ey, vz)
                    continue
            if s.held_still_s >= self.params.unstick_after_s and not self.isolated:
                aim_x, aim_y = track_l[k][0], track_l[k][1]
                speed = min(free_cap, self.params.unstick_speed_factor * vmax_k)
                away_x, away_y, clear = away_from_obstacles(self.static_field, xk, yk)
                margin = self.shield_params.margin_m
                if (s.held_still_s >= 2.0 * self.params.unstick_after_s
                        and clear < rk + 3.0 * margin + 0.05
                        and (away_x != 0.0 or away_y != 0.0)):
                    # wedged at a wall (the shield refuses the way on): back off first
                    # (odd half seconds), then try the way on again from there
                    if int(s.held_still_s / self.params.unstick_after_s) % 2 == 0:
                        aim_x, aim_y = xk + 0.5 * away_x, yk + 0.5 * away_y
                        speed = min(speed, self.shield_params.escape_speed_m_s)
                static_ok = self._shield_check(states[vid], rk)
                ex, ey = self._towards_route(xk, yk, aim_x, aim_y, speed, rk, routes[k], s,
                                             obs_xy[idx[lo:hi]], obs_r[idx[lo:hi]], static_ok)
                if ex == 0.0 and ey == 0.0:
                    # two held still against each other: the higher id backs away
                    blocker = pair_blocker(k, stuck, ids, x, y, radius)
                    if blocker is not None:
                        ex, ey = escape_fan(
                            xk, yk, xk - x_l[blocker],
                            yk - y_l[blocker], speed, rk,
                            obs_xy[idx[lo:hi]], obs_r[idx[lo:hi]], p.predict_dt_s,
                            0.5 * p.safety_margin_m, accept=static_ok)
                if ex != 0.0 or ey != 0.0:
                    setpoints[vid] = holonomic(s, time_s, ex, ey, vz)
                    continue
            heading, vn, ve = command_velocity(thk, v_cmd, w_cmd, p.control_dt_s)
            lag = self.params.velocity_lag_s
            if lag > 0:
                # feed-forward for a first-order velocity response: ask for more than the
                # plan by the lag, so that the vehicle's actual velocity follows the plan
                an, ae, _ = states[vid].velocity_ned_m_s
                gain = lag / p.control_dt_s
                en, ee = vn - an, ve - ae
                dead = self.params.lag_deadband_m_s
                if dead > 0.0:  # a difference within the velocity's noise is not a lag
                    err = math.hypot(en, ee)
                    shrink = max(err - dead, 0.0) / err if err > 0.0 else 0.0
                    en, ee = en * shrink, ee * shrink
                cn, ce = vn + gain * en, ve + gain * ee
                norm = math.hypot(cn, ce)
                limit = vmax_k * (1.0 + self.params.lag_headroom)
                if norm > limit:
                    cn, ce = cn * limit / norm, ce * limit / norm
                vn, ve = cn, ce
                fed[k] = gain
            # command_to_setpoint's setpoint, with the velocity compensated for the lag
            setpoints[vid] = Setpoint(time_s, (vn, ve, -vz), -w_cmd, theta_to_yaw_ned(heading))
            s.speed_cmd_m_s, s.omega_cmd_rad_s = v_cmd, w_cmd
            s.theta_cmd_rad = wrap_angle(heading)
        # the obstacles' positions now and velocities, from their predictions
        if len(obs_r):
            nb_v = (obs_xy[:, 1] - obs_xy[:, 0]) / p.predict_dt_s
            nbs = Neighbours(obs_xy[:, 0], nb_v, obs_r, ptr, idx,
                             margin_m=0.5 * p.safety_margin_m)
        else:
            nbs = Neighbours.none(len(ids))
        for k, vid in enumerate(ids):  # a vehicle's own speed limit, every command
            vn, ve, vd = setpoints[vid].velocity_ned_m_s
            norm, limit = math.hypot(vn, ve), float(own_v[k]) * (1.0 + self.params.lag_headroom)
            if norm > limit:
                old = setpoints[vid]
                setpoints[vid] = Setpoint(old.time_s, (vn * limit / norm, ve * limit / norm, vd),
                                          old.yaw_rate_rad_s, old.yaw_rad)
        # the pairs' barrier (step 6), then the shield (step 7), on one pair of arrays
        n = len(ids)
        vel = np.array([states[v].velocity_ned_m_s[1::-1] for v in ids], dtype=float)
        cmd = np.array([setpoints[v].velocity_ned_m_s[1::-1] for v in ids], dtype=float)
        vel, cmd = vel.reshape(n, 2), cmd.reshape(n, 2)
        changed = np.zeros(n, dtype=bool)
        if len(obs_r) and not self.isolated:  # nobody closes a gap faster than it allows
            nb_ids = np.concatenate([snap.ids, np.full(len(obs_r) - len(snap.ids), -1)])
            cmd, cut = self.barrier.apply(
                np.asarray(ids), np.column_stack([x, y]), vel, cmd, radius, nb_ids,
                obs_xy[:, 0], nbs.velocity_m_s, obs_r, coop, ptr, idx, p.control_dt_s,
                self.params.lag_deadband_m_s, fed)
            changed[cut] = True
        safe, status, _ = shield(self.static_field, self.shield_params, p.max_speed_m_s,
                                 np.column_stack([x, y]), vel, cmd, shield_r, nbs)
        shielded = status != 0
        final = np.where(shielded[:, None], safe, cmd)
        for k in np.nonzero(changed | shielded)[0].tolist():  # only the commands changed
            old = setpoints[ids[k]]
            east, north = float(final[k, 0]), float(final[k, 1])
            setpoints[ids[k]] = Setpoint(old.time_s, (north, east, old.velocity_ned_m_s[2]),
                                         old.yaw_rate_rad_s, old.yaw_rad)
        self.tick_compute_s.append(time.perf_counter() - t_start)
        return setpoints

    def _towards_route(self, x: float, y: float, aim_x: float, aim_y: float, speed: float,
                       radius: float, route: NDArray[np.float64], s: VehicleStatus,
                       obs_xy: NDArray[np.float64], obs_r: NDArray[np.float64],
                       static_ok: Callable[[float, float], bool]) -> tuple[float, float]:
        """A holonomic move straight at the aim point, free of the neighbours' predictions;
        when a neighbour takes that way, or the shield refuses it (it cuts a corner: in
        clutter a corridor leaves centimetres), along the route itself, half a metre on,
        or the nearest way to it that is free. Zero when none is."""
        p = self.params.dwa
        ex, ey = straight_escape(x, y, aim_x, aim_y, speed, radius, obs_xy, obs_r,
                                 p.predict_dt_s, 0.5 * p.safety_margin_m)
        if (ex != 0.0 or ey != 0.0) and static_ok(ex, ey):
            return ex, ey
        on_x, on_y = point_at(route, s.route.length_m - s.remaining_m + 0.5)
        return escape_fan(x, y, on_x - x, on_y - y, speed, radius, obs_xy, obs_r,
                          p.predict_dt_s, 0.5 * p.safety_margin_m, accept=static_ok)

    def _shield_check(self, state: VehicleState, radius_m: float
                      ) -> Callable[[float, float], bool]:
        """Whether the shield lets a horizontal command (east, north) of this vehicle
        through unchanged (static obstacles and the map's edge only: the caller checks
        the neighbours), its jitter allowance included as in the tick's shield."""
        vn, ve, _ = state.velocity_ned_m_s
        xy = np.array([[state.position_ned_m[1], state.position_ned_m[0]]])
        vel = np.array([[ve, vn]])
        rad = np.array([radius_m + self.own.allowance_m.get(state.vehicle_id, 0.0)])

        def passes(east_m_s: float, north_m_s: float) -> bool:
            _, status, _ = shield(self.static_field, self.shield_params,
                                  self.params.dwa.max_speed_m_s, xy, vel,
                                  np.array([[east_m_s, north_m_s]]), rad)
            return int(status[0]) == PASSED
        return passes

    def _dodge(self, state: VehicleState, x_m: float, y_m: float, radius_m: float,
               speed_m_s: float, obs_xy: NDArray[np.float64], obs_r: NDArray[np.float64],
               threat: NDArray[np.bool_] | None, near: NDArray[np.int64]
               ) -> tuple[float, float]:
        """:func:`planner.recovery.dodge` for a vehicle against the obstacles near it that
        may threaten it (``threat``: obstacles not of the fleet; intruders keep their
        course), at full speed, the shield's say included; zero when none runs into
        it, and always in the paper's baseline."""
        if self.isolated or threat is None or not len(near) or not threat[near].any():
            return 0.0, 0.0
        p = self.params.dwa
        vn, ve, _ = state.velocity_ned_m_s
        response = Response((ve, vn), self.shield_params.brake_m_s2,
                            self.shield_params.response_tau_s)
        return dodge(x_m, y_m, speed_m_s, radius_m, obs_xy[near], obs_r[near], threat[near],
                     p.predict_dt_s, 0.5 * p.safety_margin_m, p.horizon_s,
                     accept=self._shield_check(state, radius_m), response=response)

    @property
    def all_arrived(self) -> bool:
        return all(s.arrived for s in self.status.values())
