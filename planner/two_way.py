"""Routes through narrow passages: in a corridor wide enough for two, everyone keeps
right; through a single track, down its middle.

A narrow passage (:mod:`planner.passages`) is a single track with a timetable: one
direction waits while the other comes through. Where the passage is at least
``4 r + two_way_slack_m`` wide, two vehicles fit side by side with room to spare, and
waiting wastes the corridor: instead, each route is moved over into the right half of
the passage (right as seen along the route), its disc ``g`` clear of the right wall,
where ``g = (w - 4 r) / 4`` splits the spare width ``w - 4 r`` evenly between the two
walls and the two vehicles. Two vehicles meeting head-on then pass ``2 g`` apart, each
on its own lane, and nobody turns (the conflict rules make no manoeuvre in a passage).

The lane follows the right wall sample by sample, whichever way the route crosses the
corridor, and runs straight on over a wider stretch within it (a bay). The route moves
over along a ramp of ``taper_m`` before the passage and back after it (twice and four
times as long if need be), and only when the moved stretch keeps the disc at least
``min(g, clear_m)`` from the walls; where it does not (the passage starts right at a
corner of the route, or too close to its ends), the passage stays a single track for
that vehicle.

A single-track passage (a door, a gap in a wall) is flown down its middle
(:func:`keep_centre`), the same way, where the moved stretch is nowhere closer to the
walls than the route was: a route planned in the configuration space passes a gap's
jamb at the least clearance it allows, and turns there.

Pure: numpy; the distance field of :mod:`planner.fields`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from planner.passages import Span, side_widths
from planner.tracking import segment_clear, segment_least_clearance


def _cum(route: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])


def _offset_points(route: NDArray[np.float64], cum: NDArray[np.float64],
                   s_m: NDArray[np.float64], shift_m: NDArray[np.float64]
                   ) -> NDArray[np.float64]:
    """The points at arc lengths ``s_m`` moved ``shift_m`` to the right of the route (a
    corner's point along the mitred normal of its two segments)."""
    seg = np.diff(route, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    unit = seg / np.maximum(length, 1e-12)[:, None]
    right = np.column_stack([unit[:, 1], -unit[:, 0]])
    out = np.empty((len(s_m), 2))
    for k, (s, d) in enumerate(zip(s_m.tolist(), shift_m.tolist(), strict=True)):
        j = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1))
        t = (s - cum[j]) / max(length[j], 1e-12)
        p = route[j] + min(max(t, 0.0), 1.0) * seg[j]
        n = right[j]
        if 0 < j and abs(s - cum[j]) < 1e-9:  # at a corner: the mitre of both normals
            m = right[j - 1] + right[j]
            mn = math.hypot(m[0], m[1])
            if mn > 1e-6:
                m = m / mn
                n = m / max(float(m @ right[j]), 0.5)
        out[k] = p + d * n
    return out


def _least_clearance(route: NDArray[np.float64],
                     static_field: tuple[NDArray[np.float64], float, float, float]) -> float:
    """The least distance to the walls along the polyline (sampled as :func:`_clear`)."""
    dfield, res, ox, oy = static_field
    step = max(0.5 * float(res), 0.02)
    return min(segment_least_clearance(float(a[0]), float(a[1]), float(b[0]), float(b[1]),
                                       dfield, float(res), float(ox), float(oy), step)
               for a, b in zip(route[:-1], route[1:], strict=True))


def _clear(route: NDArray[np.float64], need_m: float,
           static_field: tuple[NDArray[np.float64], float, float, float]) -> bool:
    """Whether every point of the polyline is at least ``need_m`` from the walls."""
    dfield, res, ox, oy = static_field
    step = max(0.5 * float(res), 0.02)
    return all(segment_clear(float(a[0]), float(a[1]), float(b[0]), float(b[1]), need_m,
                             dfield, float(res), float(ox), float(oy), step)
               for a, b in zip(route[:-1], route[1:], strict=True))


def _simplify(points: NDArray[np.float64], tol_m: float) -> NDArray[np.float64]:
    """Douglas-Peucker: the polyline with every point dropped that lies within ``tol_m``
    of the segment its kept neighbours span."""
    keep = np.zeros(len(points), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(points) - 1)]
    while stack:
        a, b = stack.pop()
        if b <= a + 1:
            continue
        d = points[b] - points[a]
        n = math.hypot(d[0], d[1])
        rel = points[a + 1:b] - points[a]
        dist = (np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]) / n if n > 1e-12
                else np.hypot(rel[:, 0], rel[:, 1]))
        k = int(np.argmax(dist))
        if dist[k] > tol_m:
            keep[a + 1 + k] = True
            stack += [(a, a + 1 + k), (a + 1 + k, b)]
    return points[keep]


def keep_right(route_xy_m: NDArray[np.float64], radius_m: float, spans: Sequence[Span],
               pass_width_m: float,
               static_field: tuple[NDArray[np.float64], float, float, float],
               sample_m: float = 0.2, taper_m: float = 1.5, clear_m: float = 0.05,
               ) -> tuple[NDArray[np.float64], list[Span]]:
    """The route moved into the right lane of each of ``spans`` (two-way passages of
    this route, narrow below ``pass_width_m``: :func:`planner.passages.narrow_spans`),
    and those of them it was moved for (module docstring). At every sample of the
    passage the lane is ``r + g`` from the wall on the right, whichever way the route
    crosses the passage; over a wider stretch within it (a bay) it runs straight on.
    The route's ends stay where they are."""
    return _move_over(route_xy_m, radius_m, spans, pass_width_m, static_field, sample_m,
                      taper_m, clear_m, centre=False)


def keep_centre(route_xy_m: NDArray[np.float64], radius_m: float, spans: Sequence[Span],
                pass_width_m: float,
                static_field: tuple[NDArray[np.float64], float, float, float],
                sample_m: float = 0.2, taper_m: float = 1.5,
                ) -> tuple[NDArray[np.float64], list[Span]]:
    """The route moved onto the middle of each of ``spans`` (single-track passages), and
    those of them it was moved for, as :func:`keep_right` moves it into a lane, where the
    moved stretch is nowhere closer to the walls than the route was. A route planned in
    the configuration space runs past a gap's corner at the least clearance, and
    turns there: flown so, the shield braked each vehicle at the mouth (bottleneck-2 of
    ``swarm stress``: its queue went through the gap one vehicle every 2.1 s, the
    median, against the timetable's headway of 1.4 s; down its middle, every 1.3 s)."""
    return _move_over(route_xy_m, radius_m, spans, pass_width_m, static_field, sample_m,
                      taper_m, 0.0, centre=True)


def _move_over(route_xy_m: NDArray[np.float64], radius_m: float, spans: Sequence[Span],
               pass_width_m: float,
               static_field: tuple[NDArray[np.float64], float, float, float],
               sample_m: float, taper_m: float, clear_m: float, centre: bool,
               ) -> tuple[NDArray[np.float64], list[Span]]:
    route = np.asarray(route_xy_m, dtype=np.float64)[:, :2].copy()
    done: list[Span] = []
    r = float(radius_m)
    # the last span first: moving a stretch over leaves the arc lengths before it alone
    for span in sorted(spans, key=lambda sp: -sp.s_in_m):
        # the disc's distance to the wall on its right: g beyond its radius
        g = 0.5 * (span.width_m - 2.0 * r) if centre else 0.25 * (span.width_m - 4.0 * r)
        if not (g > 0.0 and math.isfinite(g)):
            continue
        cum = _cum(route)
        total = float(cum[-1])
        s_in, s_out = span.s_in_m, span.s_out_m
        s, _, left, right = side_widths(route, sample_m, pass_width_m + 1.0, static_field)
        inside = (s >= s_in) & (s <= s_out)
        narrow = inside & (left + right < pass_width_m)
        if not narrow.any():
            continue
        lane_s = s[inside]
        # the wall's distance, sample by sample (a running median over a metre: the
        # traced distances jitter by a fraction of the field's cell)
        shift = 0.5 * (right[narrow] - left[narrow]) if centre else right[narrow] - (r + g)
        half = max(1, int(round(0.5 / sample_m)))
        shift = np.array([np.median(shift[max(0, k - half):k + half + 1])
                          for k in range(len(shift))])
        lane_shift = np.interp(lane_s, s[narrow], shift)
        if centre and float(np.max(np.abs(lane_shift))) < 0.02:
            continue  # on the middle already
        need = r + min(g, clear_m)
        for taper in (taper_m, 2.0 * taper_m, 4.0 * taper_m):
            lo, hi = max(s_in - taper, 0.0), min(s_out + taper, total)
            if lo + 0.5 * taper > s_in or hi - 0.5 * taper < s_out:
                break  # too close to the route's start or end to move over and back
            knots = np.concatenate([[lo], lane_s, [hi]])
            values = np.concatenate([[0.0], lane_shift, [0.0]])
            inner = cum[(cum > lo) & (cum < hi)]
            at = np.unique(np.concatenate([knots, inner]))
            moved = _simplify(_offset_points(route, cum, at, np.interp(at, knots, values)),
                              0.02)
            head = route[cum < lo]
            tail = route[cum > hi]
            if centre:  # nowhere closer to the walls than the route was
                was = np.vstack([head[-1:], _offset_points(route, cum, at, 0.0 * at),
                                 tail[:1]])
                need = _least_clearance(was, static_field) - 1e-6
            # the stretch moved over, and its joins to the rest (which stays as it was)
            if _clear(np.vstack([head[-1:], moved, tail[:1]]), need, static_field):
                route = np.vstack([head, moved, tail])
                done.append(span)
                break
    return route, sorted(done, key=lambda sp: sp.s_in_m)
