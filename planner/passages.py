"""Narrow passages: one direction at a time, and manoeuvres that fit between the walls.

Two vehicles cannot meet head-on in a corridor, a doorway or a gap narrower than the
two of them side by side: turning starboard (the right-of-way rules) only presses both
into the walls, and neither can back out with a unicycle. So:

* every route is scanned for *narrow spans*: stretches where the free width across the
  route (both ways along the normal, traced in the static distance field of
  :mod:`planner.fields`) is below ``pass_width_m`` (default ``4 r + 1.2 m``); narrow
  stretches less than ``merge_gap_m`` apart (a bay, a small room between two doors)
  are one span;
* spans of different vehicles that overlap on the map belong to one *passage*;
* a passage is a single track with a timetable (:func:`schedule`): every vehicle
  approaching it gets an entry time, a headway after the vehicle before it in the same
  direction and a little after the last one against it has left (the next one in the
  passage's current direction goes first while one comes soon enough; once a vehicle
  has waited ``max_wait_s`` its direction goes next); it slows down on its way so as
  to arrive then (:func:`approach_cap`), so that queues form spread out along the
  routes instead of as a crowd at the mouth, and one facing a vehicle coming out keeps
  clear of the mouth;
* inside a passage no manoeuvre of the conflict rules applies (there is no room for
  one), and outside, the turn a manoeuvre asks for is clamped to what the walls leave
  (:func:`clamp_offsets`).
* a vehicle coming through (inside, on time within ``lane_before_m`` of the mouth, or
  less than ``exit_lane_m`` out of it) owns a *lane* (:mod:`planner.lanes`): whoever
  waits or has arrived keeps off it, and the owner flies it straight along its route,
  as a multirotor can.

The timetable is the ground station's: it covers the vehicles it flies. Pure:
numpy and numba, state passed in and out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np
from numba import njit
from numpy.typing import NDArray

from planner.errors import ConfigError
from planner.fields import lookup_clearance


@dataclass(frozen=True)
class PassageParams:
    """Narrow-passage detection and reservation (TOML table ``[passages]``)."""

    enabled: bool = True
    pass_width_m: float = 0.0
    """Free width below which two vehicles cannot meet; 0: ``4 r + pass_slack_m``."""
    pass_slack_m: float = 1.2
    two_way_slack_m: float = 0.3
    """A narrow passage at least ``4 r + two_way_slack_m`` wide (and ``two_way_length_m``
    long) has two lanes: each vehicle keeps to the right half (:mod:`planner.two_way`)
    and nobody waits for the other direction. At or above ``pass_slack_m``: one
    direction at a time everywhere."""
    two_way_length_m: float = 5.0
    """A shorter passage (a gap in a wall, a door) stays one direction at a time: it is
    crossed in a few seconds, and a crowd's queue through it flows better than two
    lanes (measured in ``swarm stress``'s bottleneck family: with lanes in its gaps the
    flown / planned median rose from 1.01 to 1.11, and one instance deadlocked)."""
    centre_single_track: bool = True
    """A route through a single-track passage runs down its middle
    (:func:`planner.two_way.keep_centre`) where that keeps it as clear of the walls."""
    sample_m: float = 0.2
    approach_m: float = 20.0
    approach_speed_m_s: float = 1.0
    slot_spacing_m: float = 0.6
    turn_s: float = 1.0
    max_wait_s: float = 30.0
    lane_before_m: float = 3.0
    """A vehicle on time for a passage and this close to its mouth has a lane
    (:mod:`planner.lanes`) from here through the passage."""
    exit_lane_m: float = 4.0
    """How far out of the far mouth a lane runs."""
    lane_clear_m: float = 0.4
    """How far beyond both radii a waiting or arrived vehicle keeps off a lane."""
    corner_speed_m_s: float = 1.0
    """How fast a vehicle flying its lane takes a turn of its route sharper than 20
    degrees (:func:`lane_speed`); on the straight it flies as fast as it may."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("enabled", "centre_single_track"):
                if not isinstance(value, bool):
                    raise ConfigError(f"[passages] {f.name} must be true or false")
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"[passages] {f.name} must be a finite number >= 0, "
                                  f"got {value!r}")
        if not 0.05 <= self.sample_m <= 1.0:
            raise ConfigError("[passages] sample_m must be in [0.05, 1]")
        if (self.pass_width_m > 50 or self.two_way_slack_m > 50 or self.approach_m > 200
                or self.turn_s > 60 or self.two_way_length_m > 1000):
            raise ConfigError("[passages] pass_width_m <= 50, two_way_slack_m <= 50, "
                              "two_way_length_m <= 1000, approach_m <= 200 and "
                              "turn_s <= 60")
        if self.lane_before_m > 50 or self.exit_lane_m > 50 or self.lane_clear_m > 10:
            raise ConfigError("[passages] lane_before_m <= 50, exit_lane_m <= 50 and "
                              "lane_clear_m <= 10")
        if not self.approach_speed_m_s > 0 or not 0 < self.corner_speed_m_s <= 50:
            raise ConfigError("[passages] approach_speed_m_s must be > 0 and "
                              "corner_speed_m_s in (0, 50]")

    def width_for(self, radius_m: float) -> float:
        return self.pass_width_m if self.pass_width_m > 0 else \
            4.0 * radius_m + self.pass_slack_m

    def two_way_for(self, radius_m: float) -> float:
        """The free width from which a narrow passage has two lanes."""
        return 4.0 * radius_m + self.two_way_slack_m

    def is_two_way(self, span: Span, radius_m: float) -> bool:
        """Whether a narrow span of a route has two lanes (wide and long enough)."""
        return (span.width_m >= self.two_way_for(radius_m)
                and span.s_out_m - span.s_in_m >= self.two_way_length_m + 2.0 * radius_m)


# --------------------------------------------------------------------------- geometry

@njit(cache=True)
def _ray(px: float, py: float, dx: float, dy: float, limit: float,
         dfield: NDArray[np.float64], res: float, ox: float, oy: float) -> float:
    """Free distance from ``p`` along the unit direction ``d`` (sphere tracing)."""
    t = 0.0
    for _ in range(400):
        c = lookup_clearance(px + t * dx, py + t * dy, dfield, res, ox, oy)
        if c < 0.5 * res:
            return t
        t += max(c, 0.5 * res)
        if t >= limit:
            return limit
    return t


@njit(cache=True)
def _widths(route: NDArray[np.float64], step: float, limit: float,
            dfield: NDArray[np.float64], res: float, ox: float, oy: float,
            ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                       NDArray[np.float64]]:
    """Samples along the polyline every ``step``: arc length, x, y, and the free
    distances to the left and to the right of the route (each at most ``limit``)."""
    m = route.shape[0]
    cum = np.zeros(m)
    for j in range(m - 1):
        cum[j + 1] = cum[j] + math.hypot(route[j + 1, 0] - route[j, 0],
                                         route[j + 1, 1] - route[j, 1])
    total = cum[m - 1]
    n = int(total / step) + 2
    s_out = np.zeros(n)
    xy = np.zeros((n, 2))
    left = np.full(n, limit)
    right = np.full(n, limit)
    j = 0
    for k in range(n):
        s = min(k * step, total)
        while j < m - 2 and cum[j + 1] < s:
            j += 1
        ex, ey = route[j + 1, 0] - route[j, 0], route[j + 1, 1] - route[j, 1]
        ll = cum[j + 1] - cum[j]
        if ll < 1e-9:
            nx, ny, t = 0.0, 0.0, 0.0
        else:
            nx, ny, t = -ey / ll, ex / ll, (s - cum[j]) / ll
        px, py = route[j, 0] + t * ex, route[j, 1] + t * ey
        s_out[k] = s
        xy[k, 0], xy[k, 1] = px, py
        if ll >= 1e-9:
            left[k] = _ray(px, py, nx, ny, limit, dfield, res, ox, oy)
            right[k] = _ray(px, py, -nx, -ny, limit, dfield, res, ox, oy)
    return s_out, xy, left, right


def side_widths(route_xy_m: NDArray[np.float64], sample_m: float, limit_m: float,
                static_field: tuple[NDArray[np.float64], float, float, float],
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                           NDArray[np.float64]]:
    """Samples along a route every ``sample_m``: arc lengths, points (K x 2), and the free
    distances from each point to the left and to the right of the route, across it
    (each at most ``limit_m``)."""
    dfield, res, ox, oy = static_field
    route = np.ascontiguousarray(np.asarray(route_xy_m, dtype=np.float64)[:, :2])
    return _widths(route, float(sample_m), float(limit_m), dfield, float(res), float(ox),
                   float(oy))


@dataclass(frozen=True)
class Span:
    """A narrow stretch of one route: arc lengths of entry and exit (m, along the route,
    the disc's radius already added on both sides), entry/exit points, and the cells of
    the coarse passage grid it covers."""

    s_in_m: float
    s_out_m: float
    entry_xy_m: tuple[float, float]
    exit_xy_m: tuple[float, float]
    cells: frozenset[tuple[int, int]]
    width_m: float = math.inf
    """the least free width across the route in the span"""

    @property
    def direction(self) -> tuple[float, float]:
        dx = self.exit_xy_m[0] - self.entry_xy_m[0]
        dy = self.exit_xy_m[1] - self.entry_xy_m[1]
        n = math.hypot(dx, dy)
        return (dx / n, dy / n) if n > 1e-9 else (0.0, 0.0)


def narrow_spans(route_xy_m: NDArray[np.float64], radius_m: float, width_m: float,
                 static_field: tuple[NDArray[np.float64], float, float, float],
                 sample_m: float = 0.2, cell_m: float = 0.5,
                 merge_gap_m: float = 6.0) -> list[Span]:
    """The narrow spans of a route (see the module docstring)."""
    route = np.ascontiguousarray(np.asarray(route_xy_m, dtype=np.float64)[:, :2])
    if len(route) < 2:
        return []
    s, xy, left, right = side_widths(route, sample_m, float(width_m) + 1.0, static_field)
    w = np.minimum(left + right, float(width_m) + 1.0)
    narrow = w < width_m
    spans: list[Span] = []
    total = float(s[-1]) if len(s) else 0.0
    k = 0
    while k < len(s):
        if not narrow[k]:
            k += 1
            continue
        j = k
        # narrow runs less than ``merge_gap_m`` apart are one span: a short wide stretch
        # between them (a bay, a small room) is no place for a queue to wait in
        while True:
            while j + 1 < len(s) and narrow[j + 1]:
                j += 1
            nxt = j + 1
            while nxt < len(s) and not narrow[nxt] and s[nxt] - s[j] <= merge_gap_m:
                nxt += 1
            if nxt < len(s) and narrow[nxt]:
                j = nxt
                continue
            break
        a = max(0.0, float(s[k]) - radius_m)
        b = min(total, float(s[j]) + radius_m)
        pts = xy[k:j + 1]
        cells = frozenset((int(math.floor(px / cell_m)), int(math.floor(py / cell_m)))
                          for px, py in pts)
        spans.append(Span(a, b, point_at(route, a), point_at(route, b), cells,
                          float(w[k:j + 1].min())))
        k = j + 1
    return spans


def point_at(route: NDArray[np.float64], s_m: float) -> tuple[float, float]:
    """The point at arc length ``s_m`` of a polyline."""
    left = s_m
    for j in range(len(route) - 1):
        e = route[j + 1] - route[j]
        ll = float(math.hypot(e[0], e[1]))
        if left <= ll or j == len(route) - 2:
            t = 0.0 if ll < 1e-12 else min(1.0, left / ll)
            p = route[j] + t * e
            return float(p[0]), float(p[1])
        left -= ll
    return float(route[-1, 0]), float(route[-1, 1])


def lane_speed(route: NDArray[np.float64], s_m: float, free_m_s: float, corner_m_s: float,
               brake_accel_m_s2: float, lead_m: float = 1.0,
               min_turn_rad: float = math.pi / 9) -> float:
    """How fast a vehicle at arc length ``s_m`` may fly straight along its lane: up to
    ``free_m_s`` on the straight, slowing at ``brake_accel_m_s2`` so as to be at
    ``corner_m_s`` ``lead_m`` before every turn of the route sharper than
    ``min_turn_rad`` (it starts turning there, aiming ``lead_m`` ahead)."""
    speed = free_m_s
    if speed <= corner_m_s:
        return speed
    reach = s_m + lead_m + speed * speed / (2.0 * brake_accel_m_s2)
    cum = 0.0
    for j in range(1, len(route) - 1):
        a = route[j] - route[j - 1]
        b = route[j + 1] - route[j]
        cum += float(math.hypot(a[0], a[1]))
        if cum <= s_m:
            continue
        if cum > reach:
            break
        la, lb = float(math.hypot(a[0], a[1])), float(math.hypot(b[0], b[1]))
        if la < 1e-9 or lb < 1e-9:
            continue
        cos_turn = float(a[0] * b[0] + a[1] * b[1]) / (la * lb)
        if cos_turn < math.cos(min_turn_rad):
            run = max(0.0, cum - s_m - lead_m)
            speed = min(speed, math.sqrt(corner_m_s ** 2 + 2.0 * brake_accel_m_s2 * run))
    return speed


def group_passages(spans: Sequence[Sequence[Span]]) -> list[list[int]]:
    """Per vehicle (index into ``spans``) and span, the passage it belongs to: spans of
    any vehicles that cover neighbouring cells of the coarse grid are one passage."""
    parent: dict[int, int] = {}

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    flat: list[tuple[int, int]] = []
    owner: dict[tuple[int, int], int] = {}
    for i, vs in enumerate(spans):
        for j, sp in enumerate(vs):
            node = len(flat)
            flat.append((i, j))
            parent[node] = node
            for cx, cy in sp.cells:
                for dx in (-1, 0, 1):
                    for dy in (-1, 0, 1):
                        other = owner.get((cx + dx, cy + dy))
                        if other is not None:
                            ra, rb = find(node), find(other)
                            if ra != rb:
                                parent[max(ra, rb)] = min(ra, rb)
                owner.setdefault((cx, cy), node)
    labels: dict[int, int] = {}
    out: list[list[int]] = [[0] * len(vs) for vs in spans]
    for node, (i, j) in enumerate(flat):
        root = find(node)
        out[i][j] = labels.setdefault(root, len(labels))
    return out


# --------------------------------------------------------------------------- reservations

@dataclass(frozen=True)
class PassageView:
    """One vehicle's position against one of its spans."""

    vehicle_id: int
    passage: int
    span: Span
    s_m: float
    """the vehicle's arc length along its route now"""


@dataclass
class Schedule:
    """Since when each vehicle has been kept from a passage (owned by the controller):
    the fairness memory of :func:`schedule`."""

    waiting_since_s: dict[tuple[int, int], float] = field(default_factory=dict)


def schedule(views: Sequence[PassageView], state: Schedule, time_s: float,
             params: PassageParams, radius_m: float,
             ) -> tuple[dict[int, tuple[Span, float]], set[int], set[int]]:
    """Entry times for every vehicle approaching a passage, one direction at a time.

    Each passage is a single track. The vehicles inside it hold it; those within
    ``approach_m`` of its entry are given entry times in turn: the next is the one
    earliest at its entry (at ``approach_speed_m_s``) in the passage's current direction
    while one is coming soon enough (within one crossing time of the first one in the
    other direction) and nobody on the other side has waited ``max_wait_s``; else the
    direction turns. Vehicles in one direction enter a headway apart; the first one
    against them enters when the last one has left, plus ``turn_s``.

    Returns per approaching vehicle its span and its entry time (the caller slows it so
    that it arrives then, not before), the vehicles inside a passage (no manoeuvre
    applies there), and the approaching vehicles that face a vehicle inside coming the
    other way (they must keep well clear of the mouth it comes out of)."""
    inside: set[int] = set()
    facing: set[int] = set()
    by_passage: dict[int, list[PassageView]] = {}
    for v in views:
        by_passage.setdefault(v.passage, []).append(v)
    v_ref = params.approach_speed_m_s
    headway_s = (2.0 * radius_m + params.slot_spacing_m) / v_ref
    entry: dict[int, tuple[Span, float]] = {}
    waiting_now: set[tuple[int, int]] = set()
    for pid, vs in by_passage.items():
        # per direction (+1 along the first view's axis, -1 against): last entry, last exit
        axis = vs[0].span.direction

        def way(v: PassageView, axis: tuple[float, float] = axis) -> int:
            return 1 if _dot(v.span.direction, axis) >= 0.0 else -1

        last_in = {1: -math.inf, -1: -math.inf}
        last_out = {1: -math.inf, -1: -math.inf}
        current = 0
        occupied = {1: False, -1: False}
        for v in vs:
            if v.span.s_in_m <= v.s_m <= v.span.s_out_m:
                inside.add(v.vehicle_id)
                w = way(v)
                current = w
                occupied[w] = True
                last_in[w] = max(last_in[w], time_s - (v.s_m - v.span.s_in_m) / v_ref)
                last_out[w] = max(last_out[w], time_s + (v.span.s_out_m - v.s_m) / v_ref)
        todo = sorted((v for v in vs if v.span.s_in_m - params.approach_m <= v.s_m
                       < v.span.s_in_m), key=lambda v: (v.span.s_in_m - v.s_m, v.vehicle_id))
        facing.update(v.vehicle_id for v in todo if occupied[-way(v)])
        while todo:
            first = {w: next((v for v in todo if way(v) == w), None) for w in (1, -1)}
            if current == 0 or first[current] is None:
                pick = todo[0]
            else:
                here, there = first[current], first[-current]
                assert here is not None
                pick = here
                if there is not None:
                    eta_here = (here.span.s_in_m - here.s_m) / v_ref
                    eta_there = (there.span.s_in_m - there.s_m) / v_ref
                    crossing = (there.span.s_out_m - there.span.s_in_m) / v_ref
                    starved = (time_s - state.waiting_since_s.get(
                        (pid, there.vehicle_id), time_s) >= params.max_wait_s)
                    if starved or eta_here > eta_there + crossing:
                        pick = there
            w = way(pick)
            eta = time_s + (pick.span.s_in_m - pick.s_m) / v_ref
            t_in = max(eta, last_in[w] + headway_s, last_out[-w] + params.turn_s)
            last_in[w] = t_in
            last_out[w] = max(last_out[w], t_in + (pick.span.s_out_m - pick.span.s_in_m)
                              / v_ref)
            current = w
            todo.remove(pick)
            prev = entry.get(pick.vehicle_id)
            if prev is None or t_in > prev[1]:
                entry[pick.vehicle_id] = (pick.span, t_in)
            if t_in > eta + 0.5:
                waiting_now.add((pid, pick.vehicle_id))
                state.waiting_since_s.setdefault((pid, pick.vehicle_id), time_s)
    for key in [k for k in state.waiting_since_s if k not in waiting_now]:
        state.waiting_since_s.pop(key, None)
    return entry, inside, facing


def approach_cap(distance_to_entry_m: float, entry_in_s: float, params: PassageParams,
                 brake_accel_m_s2: float, standoff_m: float) -> float:
    """Speed cap that brings a vehicle to its entry at its entry time: it may close in
    at full speed on a point that moves towards the entry at ``approach_speed_m_s`` and
    reaches it at the entry time, kept ``standoff_m`` further back while the entry time
    is more than a second away (a vehicle waiting its turn leaves the mouth free for
    the one before it); a metre past that point it is stopped; it never enters early."""
    if entry_in_s <= 0.0:
        return math.inf
    if distance_to_entry_m <= 0.0:
        return 0.0
    v_ref = params.approach_speed_m_s
    gap = distance_to_entry_m - v_ref * entry_in_s - standoff_m * min(1.0, entry_in_s)
    if gap >= 0.0:
        return v_ref + math.sqrt(2.0 * brake_accel_m_s2 * gap)
    return v_ref * max(0.0, 1.0 + gap)


def _dot(a: tuple[float, float], b: tuple[float, float]) -> float:
    return a[0] * b[0] + a[1] * b[1]


# --------------------------------------------------------------------------- manoeuvres

@njit(cache=True)
def _clamp_offsets(x: NDArray[np.float64], y: NDArray[np.float64],
                   tx: NDArray[np.float64], ty: NDArray[np.float64],
                   offset: NDArray[np.float64], need: NDArray[np.float64],
                   dfield: NDArray[np.float64], res: float, ox: float, oy: float,
                   out: NDArray[np.float64]) -> None:
    for i in range(x.shape[0]):
        out[i] = offset[i]
        if offset[i] == 0.0:
            continue
        dx, dy = tx[i] - x[i], ty[i] - y[i]
        here = lookup_clearance(x[i], y[i], dfield, res, ox, oy)
        req = min(need[i], here - 1e-3)
        for q in range(5):
            a = offset[i] * (1.0 - 0.25 * q)
            c, s = math.cos(a), math.sin(a)
            ex, ey = x[i] + c * dx - s * dy, y[i] + s * dx + c * dy
            n = int(math.hypot(ex - x[i], ey - y[i]) / max(res, 0.05)) + 1
            ok = True
            for k in range(n + 1):
                t = k / n
                if lookup_clearance(x[i] + t * (ex - x[i]), y[i] + t * (ey - y[i]), dfield, res, ox,
                          oy) < req:
                    ok = False
                    break
            if ok:
                out[i] = a
                break
            out[i] = 0.0


def clamp_offsets(x_m: NDArray[np.float64], y_m: NDArray[np.float64],
                  target_x_m: NDArray[np.float64], target_y_m: NDArray[np.float64],
                  offset_rad: NDArray[np.float64], need_m: NDArray[np.float64],
                  static_field: tuple[NDArray[np.float64], float, float, float],
                  ) -> NDArray[np.float64]:
    """The conflict rules' heading offsets, shrunk (to 0 at most) until the rotated
    look-ahead point is in straight, ``need_m``-clear line of sight: a manoeuvre never
    aims a vehicle at a wall."""
    dfield, res, ox, oy = static_field
    out = np.zeros(len(x_m))
    _clamp_offsets(np.ascontiguousarray(x_m, dtype=np.float64),
                   np.ascontiguousarray(y_m, dtype=np.float64),
                   np.ascontiguousarray(target_x_m, dtype=np.float64),
                   np.ascontiguousarray(target_y_m, dtype=np.float64),
                   np.ascontiguousarray(offset_rad, dtype=np.float64),
                   np.ascontiguousarray(need_m, dtype=np.float64), dfield, float(res),
                   float(ox), float(oy), out)
    return out
