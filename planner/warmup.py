"""Compile every planner kernel before a mission starts (issue 12.2).

The planner's hot loops are numba kernels compiled on first call (``@njit(cache=True)``:
numba keeps the machine code on disk, next to the sources or under ``NUMBA_CACHE_DIR``).
On a cold cache the first ``swarm run`` used to compile them one by one *during* the
flight, ~60 s of silence and a control loop that fell behind. :func:`warm_up` calls
every kernel once on tiny inputs of the same types (dtypes, dimensions, layouts and
read-only flags) as the controller's, so that everything is compiled, or loaded from
the cache, before anything is armed; it tells its caller in one line when compiling
is actually needed (:func:`compilation_needed`). When it is, on more than one core, a
helper process compiles the grid searches meanwhile (numba compiles on one core).

This module only *calls* the planner modules' public functions; it changes nothing in
them. ``tests/planner/test_warmup.py`` checks that a whole controller run compiles
nothing that :func:`warm_up` did not.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import logging
import math
import os
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

#: the modules that hold numba kernels
KERNEL_MODULES = (
    "planner._search",
    "planner._jpsplus",
    "planner._landmarks",
    "planner.anyangle",
    "planner.los",
    "planner.cspace",
    "planner.dwa",
    "planner.gaps",
    "planner.conflict",
    "planner.safety",
    "planner.passages",
    "planner.jitter",
    "planner.recovery",
    "planner.lanes",
    "planner.separation",
)

MESSAGE = "compiling planner kernels (first run only)"

logger = logging.getLogger(__name__)
_lock = threading.Lock()
_done = False
failures: list[str] = []
"""What the last warm-up could not do (one line per failed stage); empty when all ran."""


def kernels() -> list[Any]:
    """Every numba dispatcher defined in :data:`KERNEL_MODULES` (imports them)."""
    from numba.core.registry import CPUDispatcher

    out = []
    for name in KERNEL_MODULES:
        mod = importlib.import_module(name)
        for obj in vars(mod).values():
            if isinstance(obj, CPUDispatcher) and obj.__module__ == name:
                out.append(obj)
    return out


def _cached(dispatcher: Any) -> bool:
    """Whether numba's on-disk cache holds a fresh entry for this kernel's current code
    (any signature). Uses numba's cache internals; anything unexpected counts as not
    cached."""
    if dispatcher.signatures:
        return True  # already compiled or loaded in this process
    if dispatcher.targetoptions.get("inline") == "always":
        return True  # inlined into its callers, never compiled on its own
    try:
        cache = dispatcher._cache
        index = cache._cache_file._load_index()  # {} when missing or stale
        if not index:
            return False
        current = cache._index_key(None, dispatcher.targetctx.codegen())[1:]
        return any(tuple(key[1:]) == tuple(current) for key in index)
    except Exception:
        return False


def compilation_needed() -> bool:
    """True when some planner kernel is neither loaded nor in numba's on-disk cache."""
    return not all(_cached(d) for d in kernels())


def warm_up(announce: Callable[[str], None] | None = None) -> bool:
    """Compile (or load from numba's cache) every planner kernel, once per process.

    Calls ``announce`` with :data:`MESSAGE` first when something has to be compiled (the
    CLI shows it on stderr; the planner does no output of its own). Returns whether
    compiling was needed."""
    global _done
    with _lock:
        if _done:
            return False
        needed = compilation_needed()
        if needed and announce is not None:
            announce(MESSAGE)
        _run_stages(parallel=needed)
        _done = True
        return needed


# --------------------------------------------------------------------------- the inputs

def _tiny_grid() -> Any:
    """A 12 m x 8 m map, 0.5 m cells, with a 2 m wide corridor through a wall at x = 6 m
    (a narrow passage for two vehicles flying towards each other)."""
    from planner.types import Grid

    occ = np.zeros((16, 24), dtype=bool)
    occ[:, 11:13] = True
    occ[6:10, 11:13] = False
    return Grid(occ, 0.5)


def _warm_grid_search() -> None:
    """A*, JPS, the JPS+ tables and landmarks (``planner._gridrun.warm_up``)."""
    from planner._gridrun import warm_up as warm_grid_search

    warm_grid_search()


def _warm_shortening() -> None:
    """Line-of-sight shortening and any-angle tautening (``planner.los``,
    ``planner.anyangle``), with and without the optional corridor, on a 3 x 3 map."""
    from planner.los import LosShortener, path_free, segment_free
    from planner.types import Grid

    tiny = Grid(np.array([[False, False, False], [False, True, False], [False] * 3]))
    cells = np.array([[0.5, 0.5], [0.5, 2.5], [2.5, 2.5]])
    for shortener in (LosShortener(), LosShortener(corridor_cells=2)):
        shortener.shorten_cells(tiny, cells)
    (x0, y0), (x1, y1) = tiny.world_to_cells(np.array([(0.5, 0.5), (2.5, 0.5)]))
    segment_free(tiny.occupancy, x0, y0, x1, y1)
    path_free(tiny.occupancy, cells)


def _warm_search() -> None:
    """Every global planner on the tiny map, inflated as missions inflate it, and the
    segment check of the route ends (``gcs.routes``)."""
    from planner.cspace import path_clear
    from planner.global_planners import PLANNERS
    from planner.los import path_free, segment_free

    _warm_grid_search()
    plan_grid = _tiny_grid().inflated(0.5)
    start, goal = plan_grid.world_to_cell((2.0, 4.0)), plan_grid.world_to_cell((10.0, 4.0))
    for name in PLANNERS.names():
        planner = PLANNERS.create(name)
        path = planner.plan(plan_grid, start, goal)
        one_off = getattr(planner, "for_one_off_grids", None)
        if callable(one_off):
            one_off().plan(plan_grid, start, goal)
    (x0, y0), (x1, y1) = plan_grid.world_to_cells(np.array([(2.0, 4.0), (10.0, 4.0)]))
    segment_free(plan_grid.occupancy, x0, y0, x1, y1)
    path_free(plan_grid.occupancy, plan_grid.world_to_cells(path.waypoints_m[:, :2]))
    # the configuration space's exact clearance checks (route ends, shortening, tests)
    plan_grid.segment_clear_cells(float(x0), float(y0), float(x1), float(y1))
    assert plan_grid.clearance_obstacles is not None
    path_clear(plan_grid.clearance_obstacles, plan_grid.clearance_radius_cells,
               plan_grid.world_to_cells(path.waypoints_m[:, :2]), True)


class _Fleet:
    """Two vehicles meeting head-on in the tiny map's corridor, with the arrays built the
    way ``gcs.controller`` builds them (shared by the local stages below)."""

    def __init__(self) -> None:
        from planner.conflict import ConflictParams
        from planner.dwa import DwaBatch, DwaParams
        from planner.tracking import route_intents, track_routes
        from planner.types import Path

        self.grid = _tiny_grid()
        self.p = p = DwaParams()
        self.dwa = DwaBatch(self.grid, p)
        self.routes = [Path(np.array([[2.0, 4.0], [10.0, 4.0]]), 0, 0.0).waypoints_m,
                       Path(np.array([[10.0, 4.2], [2.0, 4.2]]), 0, 0.0).waypoints_m]
        n = self.n = len(self.routes)
        self.x, self.y = np.array([5.0, 7.0]), np.array([4.0, 4.2])
        self.th, self.v0 = np.array([0.0, math.pi]), np.array([1.0, 1.0])
        self.w0, self.alt = np.zeros(n), np.array([5.0, 5.0])
        self.radius = np.array([0.5, 0.5])
        self.vel = np.column_stack([self.v0 * np.cos(self.th), self.v0 * np.sin(self.th)])
        seg = np.zeros(n, dtype=np.int64)
        self.track = track_routes(self.routes, seg, self.x, self.y, p.lookahead_m,
                                  self.radius, self.dwa.field)
        self.conflict = ConflictParams()
        isteps = max(1, int(math.ceil(self.conflict.horizon_s / p.predict_dt_s)))
        self.intents = route_intents(self.routes, self.track[:, 2].astype(np.int64), self.x,
                                     self.y, self.v0, isteps, p.predict_dt_s)


def _warm_conflict(f: _Fleet) -> None:
    from planner.conflict import FleetSnapshot, resolve

    snap = FleetSnapshot(np.array([1, 2], dtype=np.int64), np.column_stack([f.x, f.y]),
                         f.th, f.radius, f.alt, f.intents, f.p.predict_dt_s,
                         np.zeros(f.n, dtype=bool))
    resolve(snap, f.conflict, f.p.max_speed_m_s, {})


def _warm_passages(f: _Fleet) -> None:
    from planner.passages import PassageParams, clamp_offsets, narrow_spans

    pp = PassageParams()
    for route in f.routes:
        narrow_spans(route, 0.5, pp.width_for(0.5), f.dwa.field, pp.sample_m)
    tx, ty = f.track[:, 0].copy(), f.track[:, 1].copy()
    clamp_offsets(f.x, f.y, tx, ty, np.array([0.3, -0.3]), f.radius, f.dwa.field)


def _warm_dwa(f: _Fleet) -> None:
    from planner.dwa import DwaInput

    p = f.p
    xy = np.column_stack([f.x, f.y])
    t = np.arange(p.steps + 1) * p.predict_dt_s
    moving = xy[:, None, :] + np.array([[1.0, 0.0], [-1.0, 0.0]])[:, None, :] * t[None, :, None]
    f.dwa.choose(DwaInput(
        x_m=f.x, y_m=f.y, theta_rad=f.th, speed_m_s=f.v0, omega_rad_s=f.w0,
        radius_m=f.radius, speed_cap_m_s=np.full(f.n, np.inf),
        side=np.array([1, -1], dtype=np.int64), target_x_m=f.track[:, 0].copy(),
        target_y_m=f.track[:, 1].copy(), obstacle_xy_m=moving, obstacle_radius_m=f.radius,
        obstacle_ptr=np.array([0, 1, 2], dtype=np.int64),
        obstacle_index=np.array([1, 0], dtype=np.int64),
        obstacle_cooperative=np.ones(f.n, dtype=bool)))


def _warm_gaps(f: _Fleet) -> None:
    from planner.gaps import nearest_lists, obstacle_gaps

    xy = np.column_stack([f.x, f.y])
    gaps = obstacle_gaps(f.x, f.y, f.radius, f.alt, [1, 2], xy, f.radius,
                         np.array([1, 2], dtype=np.int64), f.alt, 1.0, 7.0)
    nearest_lists(gaps, 1)


def _warm_safety(f: _Fleet) -> None:
    from planner.fields import fine_distance_field
    from planner.safety import ShieldParams, StaticField, shield

    p = f.p
    dfield, cell_m = fine_distance_field(f.grid, max_cell_m=0.04)
    field = StaticField(dfield, cell_m, f.grid.origin_m, f.grid.size_m)
    sp = ShieldParams(command_period_s=p.control_dt_s, brake_accel_m_s2=p.brake_accel_m_s2)
    cmd = np.column_stack([np.cos(f.th + 0.5), np.sin(f.th + 0.5)])
    shield(field, sp, p.max_speed_m_s, np.column_stack([f.x, f.y]), f.vel, cmd, f.radius)


def _warm_jitter(f: _Fleet) -> None:
    from planner.jitter import ReportSmoother

    sm = ReportSmoother()
    for k in range(2):  # a first report, then a step
        sm.update([1, 2], np.full(f.n, 0.1 * k), np.column_stack([f.x, f.y]),
                  np.column_stack([f.v0, f.w0]))
    sm.steady_sigma_m(0.05, 0.05, f.p.control_dt_s)


def _warm_recovery(f: _Fleet) -> None:
    from planner.lanes import sub_polyline
    from planner.recovery import Response, escape_fan, straight_escape

    for route in f.routes:
        sub_polyline(route, 1.0, 5.0)
        sub_polyline(route, 3.0, 3.0)

    p = f.p
    t = np.arange(p.steps + 1) * p.predict_dt_s
    ahead = np.column_stack([f.x + 1.0, f.y])[:, None, :] + np.array([1.0, 0.0]) * t[:, None]
    for response in (None, Response((1.0, 0.0), p.brake_accel_m_s2, 0.3)):
        straight_escape(float(f.x[0]), float(f.y[0]), 10.0, 4.0, 1.0, 0.5, ahead, f.radius,
                        p.predict_dt_s, 0.15, ignore_behind=True, response=response)
        escape_fan(float(f.x[0]), float(f.y[0]), 1.0, 0.0, 1.0, 0.5, ahead, f.radius,
                   p.predict_dt_s, 0.15, response=response)


def _warm_separation(f: _Fleet) -> None:
    from planner.separation import PairBarrier

    xy = np.column_stack([f.x, f.y])
    ids = np.array([1, 2], dtype=np.int64)
    barrier = PairBarrier()
    for _ in range(2):  # a first estimate, then one moved on
        barrier.apply(ids, xy, f.vel, -f.vel, f.radius, ids, xy, f.vel, f.radius,
                      np.ones(f.n, dtype=bool), np.array([0, 1, 2], dtype=np.int64),
                      np.array([1, 0], dtype=np.int64), f.p.control_dt_s, 0.05, 2.0)


_LOCAL_STAGES = (_warm_dwa, _warm_gaps, _warm_conflict, _warm_passages, _warm_safety,
                 _warm_jitter, _warm_recovery, _warm_separation)


def _grid_search_helper() -> subprocess.Popen[bytes] | None:
    """On a machine with more than one core, a child process that compiles the grid
    search kernels (the largest share) meanwhile; they reach this process through
    numba's on-disk cache. None on one core, or when it cannot be started."""
    if (os.cpu_count() or 1) < 2:
        return None
    root = str(Path(__file__).resolve().parents[1])
    path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
    try:
        return subprocess.Popen(
            [sys.executable, "-c", "from planner.warmup import _warm_grid_search as w; w()"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env={**os.environ, "PYTHONPATH": path})
    except OSError:
        return None


def _run_stages(parallel: bool = False) -> None:
    """Every stage, each on its own: one that fails (a planner API changed under it) is
    logged and recorded in :data:`failures`, and the rest still run; its kernels then
    compile on first use, as without a warm-up. With ``parallel`` the grid searches
    compile in a helper process while this one compiles the rest."""
    failures.clear()

    def attempt(name: str, fn: Callable[[], None]) -> None:
        try:
            fn()
        except Exception as exc:
            failures.append(f"{name}: {exc!r}")
            logger.warning("planner warm-up %s failed (its kernels compile on first use): %r",
                           name, exc)

    helper = _grid_search_helper() if parallel else None
    try:
        attempt("shortening", _warm_shortening)
        fleet: list[_Fleet] = []
        attempt("fleet", lambda: fleet.append(_Fleet()))
        for stage in _LOCAL_STAGES if fleet else ():
            attempt(stage.__name__.removeprefix("_warm_"), functools.partial(stage, fleet[0]))
        if helper is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                helper.wait(timeout=600)
    finally:
        if helper is not None and helper.poll() is None:
            helper.kill()
            helper.wait()
    # loads what the helper compiled (or compiles it, if the helper could not)
    attempt("search", _warm_search)
