"""A vehicle's route, changed while it flies (``SwarmController`` decides when):

* :meth:`Rerouter.replan`: stalled (no progress for the stall time), a new route from
  where it is with the neighbours and obstacles that block it marked on the map;
* :meth:`Rerouter.detour`: held long before a narrow passage, a route around the
  passage, taken when it is shorter than what the wait would fly;
* :meth:`Rerouter.around_hovering`: vehicles holding still (arrived ones, hovering at
  their goals) on its route ahead, a route around them, taken when it is at most
  ``around_detour_m`` longer (before it gets there: threading a field of arrived
  vehicles on the DWA, one after the other, is slow).

Every new route has its narrow passages scanned afresh (:class:`gcs.traffic.PassageTraffic`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence

import numpy as np

from gcs.controller_types import ControllerParams, VehicleSpec, VehicleStatus
from gcs.recovery import away_from, blockers_near, in_the_way, route_around
from gcs.traffic import PassageTraffic
from planner.conflict import FleetSnapshot
from planner.passages import point_at
from planner.types import DynamicObstacle, GlobalPlanner, Grid, Path

logger = logging.getLogger(__name__)


class Rerouter:
    """Route changes for the vehicles of one controller (its status, which it updates)."""

    def __init__(self, replanner: GlobalPlanner | None, plan_grid: Grid,
                 traffic: PassageTraffic, specs: Mapping[int, VehicleSpec],
                 status: Mapping[int, VehicleStatus], params: ControllerParams) -> None:
        self.replanner = replanner
        self.plan_grid = plan_grid
        self.traffic = traffic
        self.specs = specs
        self.status = status
        self.params = params

    def detour(self, vid: int, x: float, y: float, snap: FleetSnapshot,
                obstacles: Sequence[DynamicObstacle], time_s: float) -> None:
        """A vehicle held long before a passage: a route around it, with the passage
        marked blocked, when that route is no longer than the wait would fly."""
        s = self.status[vid]
        span, t_in = self.traffic.held_for[vid]
        route = np.asarray(s.route.waypoints_m)[:, :2]
        n = max(2, int((span.s_out_m - span.s_in_m) / 0.5) + 1)
        plug = [(*point_at(route, float(a)), 0.3)
                for a in np.linspace(span.s_in_m, span.s_out_m, n)]
        budget = s.remaining_m + max(t_in - time_s, 0.0) * self.params.dwa.max_speed_m_s
        if self.replan(vid, x, y, snap, obstacles, time_s, avoid=plug, max_length_m=budget):
            s.held_s = 0.0

    def replan(self, vid: int, x: float, y: float, snap: FleetSnapshot,
                obstacles: Sequence[DynamicObstacle], time_s: float,
                avoid: Sequence[tuple[float, float, float]] = (),
                max_length_m: float = math.inf) -> bool:
        """New route from here with the blocking neighbours and obstacles marked (and the
        ``avoid`` discs); kept only when no longer than ``max_length_m``. Whether the
        route changed."""
        s = self.status[vid]
        s.last_replan_s = time_s
        s.last_progress_s = time_s  # give the new route (or the old one) a fresh chance
        s.best_remaining_m = s.remaining_m
        if self.replanner is None:
            logger.info("vehicle %d stalled at t=%.1f s; no global planner to replan with",
                        vid, time_s)
            return False
        spec = self.specs[vid]
        blockers = list(avoid) + blockers_near(snap, obstacles, vid, x, y,
                                               self.params.block_radius_m, time_s)
        new = route_around(self.replanner, self.plan_grid, (x, y), spec.goal_xy_m, blockers,
                           self._extra(spec))
        if new is None:
            logger.info("vehicle %d: replan with %d blockers failed; keeping its route",
                        vid, len(blockers))
            return False
        if new.length_m > max_length_m:
            logger.info("vehicle %d: a detour of %.1f m is longer than waiting (%.1f m)",
                        vid, new.length_m, max_length_m)
            return False
        self._adopt(vid, new)
        logger.info("vehicle %d replanned at t=%.1f s around %d blockers (%.1f m)",
                    vid, time_s, len(blockers), s.route.length_m)
        return True

    def _extra(self, spec: VehicleSpec) -> float:
        """How far beyond its radius a new route keeps clear of each marked disc: the
        vehicle's radius, the DWA's margin and a cell (routes join cell centres)."""
        return spec.radius_m + self.params.dwa.safety_margin_m + self.plan_grid.resolution_m

    def _adopt(self, vid: int, route: Path) -> None:
        """Fly ``route`` from now on (its passages scanned afresh)."""
        s = self.status[vid]
        s.route = self.traffic.scan(vid, route, self.specs[vid].radius_m)
        # measure progress along the new route from scratch (it may be longer than what
        # was left of the old one)
        s.best_remaining_m = math.inf
        s.segment = 0
        s.replans += 1
        self.traffic.regroup()

    def around_hovering(self, vid: int, x: float, y: float,
                         discs: Sequence[tuple[float, float, float]], time_s: float) -> None:
        """A route around the vehicles holding still (``discs``) when one of them is on
        the route ahead and the new route is at most ``around_detour_m`` longer than what
        is left (:attr:`ControllerParams.around_hovering_m`). It looks again in a second,
        or in five when there was no such route."""
        s, spec, p = self.status[vid], self.specs[vid], self.params
        s.around_check_s = time_s + 1.0
        # those about its goal make way for it when it lands (marked, they fenced the
        # goal in: in the pillars family the route went round the ring of arrived
        # vehicles, along the map's edge)
        discs = away_from(discs, spec.goal_xy_m, spec.radius_m, p.landing_m)
        # on the route, within both radii of it (one it passes by within the DWA's margin
        # it flies round on the DWA: routed around, the pillars family, under noise, had
        # its vehicles' routes changed as they neared their goals, and flew slower)
        if self.replanner is None or not in_the_way(
                s.route.waypoints_m, s.route.length_m - s.remaining_m, p.around_hovering_m,
                spec.radius_m, discs, 0.0):
            return
        new = route_around(self.replanner, self.plan_grid, (x, y), spec.goal_xy_m, discs,
                           self._extra(spec))
        if new is None or new.length_m > s.remaining_m + p.around_detour_m:
            s.around_check_s = time_s + 5.0
            return
        s.last_replan_s = time_s
        self._adopt(vid, new)
        logger.info("vehicle %d took a route around %d vehicles holding still at t=%.1f s "
                    "(%.1f m)", vid, len(discs), time_s, s.route.length_m)
