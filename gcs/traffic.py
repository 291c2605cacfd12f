"""The fleet's narrow passages in the control loop: which stretches of each route are
narrow (:func:`planner.passages.narrow_spans`), which of them are wide enough for two
lanes (the route keeps right there: :mod:`planner.two_way`), which of the others are one
passage, and each tick the timetable's speed caps (:func:`planner.passages.schedule`).

Owned by :class:`gcs.controller.SwarmController`, which rescans a vehicle's route when it
changes; it covers the vehicles this ground station flies.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from planner.dwa import DwaParams
from planner.lanes import lane_push, sub_polyline
from planner.passages import (
    PassageParams,
    PassageView,
    Schedule,
    Span,
    approach_cap,
    group_passages,
    narrow_spans,
    schedule,
)
from planner.two_way import keep_centre, keep_right
from planner.types import Path


class PassageTraffic:
    """Spans and passages per vehicle, the timetable's memory, and who is held for what."""

    def __init__(self, params: PassageParams, dwa: DwaParams,
                 field: tuple[NDArray[np.float64], float, float, float]) -> None:
        self.params = params
        self.dwa = dwa
        self.field = field
        self.timetable = Schedule()
        self.spans: dict[int, list[Span]] = {}
        """vehicle -> the single-track spans of its route (with a timetable)"""
        self.two_way: dict[int, list[Span]] = {}
        """vehicle -> the two-way spans of its route (it keeps right there)"""
        self.passages: dict[int, list[int]] = {}
        self.held_for: dict[int, tuple[Span, float]] = {}
        """vehicle -> the span it was last held before, and its entry time"""
        self.movers: dict[int, tuple[float, float]] = {}
        """this tick, vehicle -> (lane start, lane end in arc length along its route): the
        ones coming through a passage, whose lane others keep clear"""
        self.held: set[int] = set()
        """this tick, the vehicles slowed or held for a passage"""

    def scan(self, vid: int, route: Path, radius_m: float) -> Path:
        """The narrow spans of a vehicle's (new) route, and the route to fly: the same,
        but in the right lane of every two-way passage (:func:`planner.two_way.keep_right`;
        those are no single track) and down the middle of every single-track one
        (:func:`planner.two_way.keep_centre`). :meth:`regroup` after."""
        pp = self.params
        self.spans[vid], self.two_way[vid] = [], []
        if not pp.enabled:
            return route
        width = pp.width_for(radius_m)
        spans = narrow_spans(route.waypoints_m, radius_m, width, self.field, pp.sample_m)
        wide = [sp for sp in spans if pp.is_two_way(sp, radius_m)]
        laned: set[tuple[int, int]] = set()
        if wide:
            wp, done = keep_right(route.waypoints_m[:, :2], radius_m, wide, width,
                                  self.field, pp.sample_m)
            if done:
                route = Path(wp, route.expanded_nodes, route.planning_time_s, route.algorithm)
                spans = narrow_spans(wp, radius_m, width, self.field, pp.sample_m)
                # the moved route's spans there (its cells moved over by a lane's width)
                laned = {(cx + dx, cy + dy) for sp in done for cx, cy in sp.cells
                         for dx in range(-2, 3) for dy in range(-2, 3)}
        # down the middle of a single track (not of a two-way passage whose lane this
        # route could not move into: that one keeps its way, off the others' lanes)
        single = [sp for sp in spans if not pp.is_two_way(sp, radius_m)]
        if single and pp.centre_single_track:
            wp, done = keep_centre(route.waypoints_m[:, :2], radius_m, single, width,
                                   self.field, pp.sample_m)
            if done:
                route = Path(wp, route.expanded_nodes, route.planning_time_s, route.algorithm)
                spans = narrow_spans(wp, radius_m, width, self.field, pp.sample_m)
        for sp in spans:
            both = pp.is_two_way(sp, radius_m) and not laned.isdisjoint(sp.cells)
            (self.two_way[vid] if both else self.spans[vid]).append(sp)
        return route

    def regroup(self) -> None:
        """Which spans, across the vehicles, are one passage."""
        ids = sorted(self.spans)
        labels = group_passages([self.spans[v] for v in ids])
        self.passages = dict(zip(ids, labels, strict=True))

    def caps(self, ids: Sequence[int], route_length_m: Sequence[float],
             remaining_m: NDArray[np.float64], speed_m_s: NDArray[np.float64],
             arrived: Sequence[bool], radius_m: float, time_s: float,
             ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
        """The timetable this tick: per vehicle a speed cap that brings it to its entry at
        its entry time (inf when it is free to go), whether it is held (slowed to a
        hover), and whether it is inside a passage."""
        pp = self.params
        n = len(ids)
        cap = np.full(n, np.inf)
        waiting = np.zeros(n, dtype=bool)
        inside = np.zeros(n, dtype=bool)
        if not pp.enabled:
            return cap, waiting, inside
        views: list[PassageView] = []
        s_now: dict[int, float] = {}
        self.movers, self.held = {}, set()
        for k, vid in enumerate(ids):
            spans = self.spans.get(vid, [])
            two_way = self.two_way.get(vid, [])
            if arrived[k] or not (spans or two_way):
                continue
            s_v = route_length_m[k] - float(remaining_m[k])
            # in a two-way passage: no manoeuvre, nothing to wait for, and its way through
            # is its lane (flown straight along the route: steered by its DWA, a vehicle
            # edged off its lane away from those coming the other way, into the shield's
            # margin from the wall, which held it to a quarter of its speed)
            for sp in two_way:
                if sp.s_in_m <= s_v <= sp.s_out_m:
                    inside[k] = True
                    self.movers[vid] = (s_v, sp.s_out_m)
            if not spans:
                continue
            s_now[vid] = s_v
            # only the next passage on the route: a vehicle waits for a later one when it
            # gets there (e.g. in a bay), never for all of them at once
            for span, pid in zip(spans, self.passages[vid], strict=True):
                if s_v <= span.s_out_m:
                    views.append(PassageView(vid, pid, span, s_v))
                    break
                if s_v <= span.s_out_m + pp.exit_lane_m:
                    # just out of a passage: its way out is still its lane
                    self.movers[vid] = (s_v, span.s_out_m + pp.exit_lane_m)
        entry, inside_ids, facing = schedule(views, self.timetable, time_s, pp, radius_m)
        for v in views:
            if v.vehicle_id in inside_ids:
                self.movers[v.vehicle_id] = (v.s_m, v.span.s_out_m + pp.exit_lane_m)
        slot_m = 2.0 * radius_m + pp.slot_spacing_m
        brake = self.dwa.brake_accel_m_s2
        for k, vid in enumerate(ids):
            inside[k] = inside[k] or vid in inside_ids
            if vid not in entry:
                continue
            span, t_in = entry[vid]
            self.held_for[vid] = (span, t_in)
            dist = span.s_in_m - s_now[vid]
            if vid in facing:
                # one is coming out the other way: keep two slots clear of the mouth
                cap[k] = approach_cap(dist, max(t_in - time_s, 1.0), pp, brake, 2.0 * slot_m)
            elif t_in > time_s + dist / pp.approach_speed_m_s + 0.05:
                cap[k] = approach_cap(dist, t_in - time_s, pp, brake, slot_m)
            else:
                # on time: nothing to wait for; about to enter, its way through is a lane
                if dist <= pp.lane_before_m:
                    self.movers[vid] = (max(s_now[vid], span.s_in_m - pp.lane_before_m),
                                        span.s_out_m + pp.exit_lane_m)
                continue
            self.held.add(vid)
            waiting[k] = cap[k] < 0.2 and speed_m_s[k] < 0.3
        return cap, waiting, inside

    def lanes(self, ids: Sequence[int], routes: Sequence[NDArray[np.float64]],
              radius_m: NDArray[np.float64]) -> tuple[list[NDArray[np.float64]], list[float]]:
        """This tick's lanes (after :meth:`caps`): per vehicle coming through a passage,
        the stretch of its route it needs free, and its radius."""
        index = {vid: k for k, vid in enumerate(ids)}
        lines, radii = [], []
        for vid, (s0, s1) in sorted(self.movers.items()):
            k = index.get(vid)
            if k is not None:
                lines.append(sub_polyline(routes[k], s0, s1))
                radii.append(float(radius_m[k]))
        return lines, radii

    def off_lanes(self, ids: Sequence[int], routes: Sequence[NDArray[np.float64]],
                  x_m: NDArray[np.float64], y_m: NDArray[np.float64],
                  radius_m: NDArray[np.float64], arrived: Sequence[bool] | NDArray[np.bool_],
                  goals_xy_m: Sequence[tuple[float, float]], band_m: float = 0.3,
                  ) -> dict[int, tuple[float, float, float, bool]]:
        """Per vehicle (index into ``ids``) that must keep off a lane and is inside one or
        within ``band_m`` of one: ``(ux, uy, depth_m, goal_in_lane)``, the way out
        (:func:`planner.lanes.lane_push`), how deep it is in (> 0: inside; it steps out,
        else it holds where it is) and whether its goal lies in a lane (an arrived
        vehicle that made way does not return to it yet)."""
        lines, radii = self.lanes(ids, routes, radius_m)
        out: dict[int, tuple[float, float, float, bool]] = {}
        if not lines:
            return out
        clear = self.params.lane_clear_m
        # everyone not coming through keeps off every lane: a lane starts at its owner,
        # so one queued behind it is not on it, and one of that queue standing in front
        # of it (nearer the mouth, later on the timetable) is
        for k, vid in enumerate(ids):
            if vid in self.movers or not (arrived[k] or vid in self.held):
                continue
            ux, uy, depth = lane_push(float(x_m[k]), float(y_m[k]), float(radius_m[k]),
                                      lines, radii, clear)
            if depth <= -band_m:
                continue
            gx, gy = goals_xy_m[k]
            goal_in = lane_push(gx, gy, float(radius_m[k]), lines, radii, clear)[2] > -band_m
            out[k] = (ux, uy, depth, goal_in)
        return out
