"""Fly a mission: plan, connect, take off, run the control loop, land, report.

`MissionRunner.run()` is what `swarm run` does. The order is the safe one: every route is
planned before anything connects (an impossible route is a MissionError and nothing
flies); every vehicle must be healthy, and where the mission flies it from
(`gcs.preflight`: position, frame, the routes of ``start = "current"`` vehicles), before
any arms. During the flight one loop,
paced at the controller's period in mission time, reads each vehicle's telemetry,
feeds the shared `gcs.controller.SwarmController` (which publishes states and intents
on the zenoh bus and learns the others only from it), and hands the setpoints to each
link's streamer. A vehicle that reaches its goal is landed there.

Safety is counted from ground truth where there is one: every control tick the
positions of the airborne vehicles (sitl_fake's true ones when it runs in-process, else
their telemetry) feed a `gcs.safety_monitor.SafetyMonitor`, the same counters as
`swarm sim`: separation violations, static contacts, moving-obstacle contacts and
geofence exits, each counted once per entry into contact. Any one of them makes the
run fail (report ``ok`` false, exit 1).

With ``RunOptions(lockstep=True)`` (``swarm run --lockstep``, fake vehicles only) the
in-process sitl_fake runs in lockstep (`sitl_fake.lockstep`): its simulated clock is the
GCS's clock too (links, bus, gate, this loop), simulated time advances only while the
GCS waits on it, and the threads that act on the vehicles (this loop, the bring-up
workers, landings in the background) are its participants, so the same mission gives
the same figures whatever the machine's load. Otherwise the loop runs on the wall clock.

With ``RunOptions(vehicles=...)`` (``swarm run --vehicles``) this GCS flies only part of
the mission and perceives the rest on the bus (`gcs.fleetsplit`): it arms only once it
has heard every vehicle flown elsewhere, and never a vehicle another station on the bus
claims (`links.statebus` claim tokens: checked when the bus opens, while it waits, and
just before arming).

When anything goes wrong (Ctrl-C, a vehicle lost for longer than its presence timeout,
a refused command, the mission time limit) every vehicle still flying is commanded to
hold, then to land, and the report is written all the same.

Frames: the map's origin is the vehicles' common LOCAL_NED origin (sitl_fake spawns all
its vehicles in one frame; real autopilots must share an EKF origin), with
north = map y and east = map x. The pre-flight checks that they do share it, and says
so in the report.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from gcs.controller import SwarmController
from gcs.controller import VehicleSpec as ControlledVehicle
from gcs.fleet import Fleet, RunOptions
from gcs.fleetsplit import (
    BusRefused,
    NothingArmed,
    ReceiptTimes,
    StaleWatch,
    gate_for,
    ground_station_report,
    hold_for_neighbours,
    own_part,
    perceived_xyz,
    refuse_claimed,
)
from gcs.mission import Mission, bus_config, controller_params
from gcs.obstacles import ObstacleTrack, obstacles_at
from gcs.perception import NeighbourGate, finite_state
from gcs.preflight import PreflightRefused, run_preflight
from gcs.report import VehicleRecord, build_report, write_report
from gcs.routes import plan_routes
from gcs.safety_monitor import SafetyMonitor
from gcs.table_store import store_for
from links.clock import Clock, MonotonicClock, participant
from links.errors import GcsConflict
from planner.errors import ConfigError, SwarmError
from planner.global_planners import PLANNERS
from planner.types import Path, VehicleState

logger = logging.getLogger(__name__)

PHASES = ("connecting", "ready", "takeoff", "enroute", "landing", "landed", "holding", "failed")


class MissionAborted(SwarmError):
    """The mission stopped before every vehicle arrived (the reason says why)."""


class MissionRunner:
    """Runs one mission end to end; see the module docstring for the sequence."""

    def __init__(self, mission: Mission, options: RunOptions,
                 progress: Callable[[dict[str, Any]], None] | None = None) -> None:
        if options.lockstep and options.vehicles is not None:
            raise ConfigError("--lockstep cannot be shared between ground stations (each "
                              "process keeps its own clock); drop --lockstep or --vehicles")
        if options.lockstep and not mission.all_fake:
            raise ConfigError("lockstep needs every vehicle to be connection = \"fake\" (a "
                              "real autopilot runs on its own clock); drop --lockstep")
        self.world = mission
        """The whole swarm (every GCS plans and checks the same world)."""
        self.mission = own_part(mission, options.vehicles)
        """The vehicles this GCS flies (the whole mission unless ``--vehicles``)."""
        self.remote_ids = tuple(sorted({v.vehicle_id for v in mission.vehicles}
                                       - {v.vehicle_id for v in self.mission.vehicles}))
        self.stale_watch = StaleWatch(self.remote_ids)
        self.receipts = ReceiptTimes([v.vehicle_id for v in self.mission.vehicles],
                                     MonotonicClock())
        self.options = options
        self.progress = progress or (lambda event: None)
        self.records = {v.vehicle_id: VehicleRecord(v.vehicle_id)
                        for v in self.mission.vehicles}
        self.routes: dict[int, Path] = {}
        self.stop_event = threading.Event()
        self.abort_reason: str | None = None
        self.safety: SafetyMonitor | None = None
        self.safety_source = "telemetry"
        self.min_separation_m = math.inf
        self.min_separation_at: tuple[float, int, int, tuple[float, ...]] | None = None
        self.planning_time_s = 0.0
        self.controller: SwarmController | None = None
        self.mission_time_s = 0.0
        self.link_stats: dict[int, dict[str, Any]] = {}
        self.forward: dict[str, Any] | None = None
        """``--forward``: where the telemetry went and what came back (refused/passed)."""
        self.reengagements = 0
        self._reengage_at: dict[int, float] = {}
        self._workers: dict[int, threading.Thread] = {}
        self._stopping = threading.Event()
        self.gate: NeighbourGate | None = None
        self._bus: Any = None
        self._launched = False  # whether anything may have been commanded to arm
        self._claims_seen = 0
        self.bus_counters: dict[str, int] = {}
        self._last_good: dict[int, VehicleState] = {}
        self._last_bad_s: dict[int, float] = {}
        self.preflight: dict[str, Any] | None = None
        """The pre-flight outcome (gcs.preflight); ``refused`` lists why nothing armed."""
        self.not_armed: str | None = None
        """Why the run stopped before arming anything (bus not joined, others not heard)."""
        self.neighbours_waited_s: float | None = None
        self.flight_epoch_s: tuple[float, float] | None = None  # (clock at t=0, speedup)
        self.clock: Clock = MonotonicClock()  # the fleet's (sitl_fake's under lockstep)
        self.clock_used = "lockstep" if options.lockstep else "real-time"
        self.speedup_reached: float | None = None

    # ------------------------------------------------------------------ the sequence
    def run(self) -> dict[str, Any]:
        """Fly the mission and return the report (also written to out_dir)."""
        m = self.mission
        self.options.out_dir.mkdir(parents=True, exist_ok=True)
        from gcs.cli import stderr_line
        from planner.warmup import warm_up  # issue 12.2: compile before anything is armed

        warm_up(stderr_line)  # one line on stderr when the kernels have to be compiled
        t0 = time.perf_counter()
        self.routes = plan_routes(m, table_store=store_for(self.options.table_cache))
        self.planning_time_s = sum(r.planning_time_s for r in self.routes.values())
        logger.info("planned %d routes in %.3f s (incl. start-up)", len(self.routes),
                    time.perf_counter() - t0)
        params = controller_params(m)
        try:
            with contextlib.ExitStack() as stack:
                fleet = Fleet(m, self.options, stack)
                self.clock = fleet.clock
                # the safety counters see sitl_fake's true positions when it runs
                # in-process, else what the vehicles report (real autopilots: no other truth)
                self.safety_source = "ground truth (sitl_fake)" if fleet.swarm is not None \
                    else "telemetry"
                if self.remote_ids:  # issue 15: the others only as this GCS perceives them
                    self.safety_source += " (vehicles flown by other ground stations: as " \
                        "perceived on the state bus)"
                # From here on a vehicle may be in the air: every way out goes through
                # the safe stop (hold, then land), bring-up failures included.
                try:
                    # the bus first: a zenoh problem must show before anything takes off
                    bus = self._bus = self._open_bus(stack)
                    # a vehicle of ours another station already flies: refuse at once (the
                    # query ends when the router has answered; 3 s only bounds it)
                    self._refuse_claimed(bus, query_timeout_s=3.0)
                    self._wait_ready(fleet)
                    with participant(self.clock):  # its waits are on the links' clock
                        m = self._preflight(fleet)  # nothing is armed before it passed
                    # the controller believes only what the gate lets through: our own
                    # vehicles from our telemetry, the others if plausible (issue 10.2)
                    self.bus_counters = bus.counters
                    self.gate = self._make_gate(bus)
                    self.controller = SwarmController(
                        m.grid, self.routes,
                        [ControlledVehicle(v.vehicle_id, v.goal_m, v.altitude_m, v.radius_m,
                                           **v.own_limits()) for v in m.vehicles],
                        params, self.gate, planner=PLANNERS.create(m.planner),
                        plan_grid=m.planning_grid(max(v.radius_m for v in m.vehicles)))
                    if self.remote_ids:
                        self._wait_for_neighbours(fleet, bus)
                    self._refuse_claimed(bus, query_timeout_s=0.5)  # the last look
                    self._launch(fleet)
                    with participant(self.clock):  # the control loop holds time while it acts
                        self._fly(fleet, params.dwa.control_dt_s)
                except BaseException as exc:
                    if isinstance(exc, GcsConflict) and not self._launched:
                        exc = self._conflict_before_launch(exc)
                    self.abort_reason = self.abort_reason or _describe(exc)
                    if isinstance(exc, NothingArmed):
                        self.not_armed = str(exc)
                    elif not isinstance(exc, PreflightRefused):  # refused: nothing commanded
                        self._safe_stop(fleet)
                    if not isinstance(exc, (SwarmError, KeyboardInterrupt)):
                        raise
                finally:
                    for vid, link in fleet.links.items():
                        with contextlib.suppress(Exception):
                            self.link_stats[vid] = link.stream_stats()
                    if fleet.forward is not None:
                        self.forward = {"url": fleet.forward.url,
                                        "allow_commands": fleet.forward.allow_commands,
                                        **fleet.forward.counters}
        except SwarmError as exc:
            self.abort_reason = self.abort_reason or str(exc)
        finally:
            report = self.report()
            write_report(self, report, self.options.out_dir)
        return report

    def _preflight(self, fleet: Fleet) -> Mission:
        """Check that every vehicle is where the mission flies it from and plan the routes
        of the ``start = "current"`` ones; PreflightRefused (nothing armed) otherwise."""
        try:
            pre = run_preflight(self.mission, fleet.links, clock=self.clock)
        except PreflightRefused as exc:
            self.preflight = exc.report
            raise
        self.preflight = pre.report
        self.progress({"event": "preflight", **pre.report})
        self.mission = pre.mission
        self.routes.update(pre.routes)
        self.planning_time_s += sum(r.planning_time_s for r in pre.routes.values())
        return pre.mission

    def _wait_ready(self, fleet: Fleet) -> None:
        """Wait until every vehicle is healthy (nothing is commanded yet)."""
        opts = self.options

        def ready(vid: int) -> None:
            fleet.links[vid].wait_ready(opts.ready_timeout_s or self.mission.ready_timeout_s)
            self.records[vid].phase = "ready"

        self._parallel(ready, fleet)

    def _launch(self, fleet: Fleet) -> None:
        """Arm, take off and hand over control."""
        self._launched = True
        self.progress({"event": "ready", "vehicles": sorted(fleet.links)})
        alt = {v.vehicle_id: v.altitude_m for v in self.mission.vehicles}

        def launch(vid: int) -> None:
            link = fleet.links[vid]
            self.records[vid].phase = "takeoff"
            link.arm()
            link.takeoff(alt[vid])
            link.start_offboard()

        self._parallel(launch, fleet)

    def _parallel(self, fn: Callable[[int], None], fleet: Fleet) -> None:
        errors: list[str] = []
        conflict = False

        def joined(vid: int, share: Any) -> None:
            with share:
                fn(vid)

        # in lockstep one thread per vehicle: a participant queued behind others would
        # hold simulated time while they wait on it
        workers = len(fleet.links) if self.options.lockstep else min(16, len(fleet.links))
        # every worker is a participant before the first starts (and can wait on time)
        shares = {vid: participant(self.clock) for vid in fleet.links}
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = {vid: pool.submit(joined, vid, shares[vid]) for vid in fleet.links}
            for vid, fut in futures.items():
                try:
                    fut.result()
                except SwarmError as exc:
                    errors.append(f"vehicle {vid}: {exc}")
                    if isinstance(exc, GcsConflict) and not self._launched:
                        conflict = True  # refused: the vehicle was never commanded
                        continue
                    conflict = conflict or isinstance(exc, GcsConflict)
                    self.records[vid].phase = "failed"
                    self.records[vid].error = str(exc)
        if errors:
            # another GCS commanding one of ours stays a conflict (before anything was
            # armed, a refusal: the link's first commands, the message rates, meet it
            # while the vehicles get ready)
            raise (GcsConflict if conflict else MissionAborted)("; ".join(errors))

    def _make_gate(self, bus: Any) -> NeighbourGate:
        """The gate: our vehicles only from our telemetry, every other id of the whole
        mission believed when plausible (issue 10.2); remote samples re-timed."""
        return gate_for(self.world, [v.vehicle_id for v in self.mission.vehicles], bus,
                        self.receipts if self.remote_ids else None, self.clock)

    def _wait_for_neighbours(self, fleet: Fleet, bus: Any) -> None:
        """Before arming, hear every vehicle flown by another GCS (publishing ours)."""
        from gcs.cli import stderr_line

        assert self.gate is not None
        self.neighbours_waited_s = hold_for_neighbours(
            self.gate, fleet.links, self.receipts, self.remote_ids, self.clock,
            self.options.join_timeout_s, self.stop_event, stderr_line,
            claimed=bus.claimed_elsewhere, where=_bus_where(bus))

    def _conflict_before_launch(self, exc: GcsConflict) -> NothingArmed:
        """Another GCS commands one of our vehicles before this station armed anything:
        refused, with no safe stop of a vehicle it never commanded. As claimed when a
        station on the bus claims it (its claim can reach us after its commands do, on a
        loaded machine), else naming that GCS."""
        if self._bus is not None:
            try:
                self._refuse_claimed(self._bus, query_timeout_s=3.0)
            except NothingArmed as claimed:
                return claimed
        return NothingArmed(f"{exc}: give each station its own vehicles (nothing was armed)")

    def _refuse_claimed(self, bus: Any, query_timeout_s: float) -> None:
        """VehicleClaimed (nothing armed) when another station on the bus claims one of
        our vehicles (links.statebus: claim tokens)."""
        refuse_claimed(bus.claimed_elsewhere(query_timeout_s), _bus_where(bus))

    def _open_bus(self, stack: contextlib.ExitStack) -> Any:
        from links.statebus import StateBusError, ZenohStateBus

        m = self.mission
        # the configuration swarm check validated: [bus] with its credentials, plus the
        # --bus / --bus-mode overrides
        cfg = bus_config(m, connect=self.options.bus_connect, mode=self.options.bus_mode)
        ids = [v.vehicle_id for v in m.vehicles]
        # states of ids outside the mission never take a table entry (a flood of fake
        # ids cannot grow it); the gate checks the rest. We publish (and the access
        # control lets nobody else publish) only the vehicles we fly.
        try:
            return stack.enter_context(ZenohStateBus(
                cfg, ids, clock=self.clock,
                accept_ids=[v.vehicle_id for v in self.world.vehicles],
                on_receive=self.receipts.hook if self.remote_ids else None))
        except StateBusError as exc:
            raise BusRefused(f"{exc}; nothing was armed: check that the router runs there "
                             "(swarm bus --listen ...) and that [bus] credentials_file names "
                             "a user it admits") from None

    def _fly(self, fleet: Fleet, control_dt_s: float) -> None:
        """The control loop, until every vehicle has landed at its goal."""
        assert self.controller is not None
        m = self.mission
        clock = self.clock
        lockstep = self.options.lockstep
        speedup = 1.0 if lockstep else self.options.speedup or m.sitl.speedup
        period_wall_s = control_dt_s / speedup
        tracks = [ObstacleTrack(o) for o in m.obstacles]
        w = self.world  # the vehicles flown elsewhere count as perceived on the bus
        self.safety = SafetyMonitor(m.grid, [v.vehicle_id for v in w.vehicles],
                                    [v.radius_m for v in w.vehicles],
                                    [o.radius_m for o in m.obstacles],
                                    [o.obstacle_id for o in m.obstacles])
        wall0 = clock.now()
        self.receipts.start(wall0, speedup)
        self.flight_epoch_s = (wall0, speedup)
        real0 = time.monotonic()
        next_tick = wall0
        next_progress = 0.0
        for rec in self.records.values():
            rec.phase = "enroute"
            rec.enroute_s = 0.0
        while True:
            if self.stop_event.is_set():
                raise MissionAborted(self.abort_reason or "stopped")
            t = (clock.now() - wall0) * speedup
            self.mission_time_s = t
            self.speedup_reached = t / max(time.monotonic() - real0, 1e-9)
            if t > m.time_limit_s:
                raise MissionAborted(f"time limit of {m.time_limit_s:g} s reached before every "
                                     "vehicle arrived")
            states: dict[int, VehicleState] = {}
            for vid, link in fleet.links.items():
                rec = self.records[vid]
                if not link.present and rec.phase in ("enroute", "landing"):
                    # no heartbeat for the link's presence timeout: the vehicle is on its
                    # own failsafe now; stop the mission rather than fly around it
                    rec.error = "link lost"
                    raise MissionAborted(f"vehicle {vid}: link lost (no heartbeat for "
                                         f"{self.options.link_lost_s:g} s)")
                st = link.telemetry()
                if not finite_state(st):
                    # one bad sample must not stop the mission: fly on the last good one
                    # (seen as old), count it once, never record or publish it
                    if self._last_bad_s.get(vid) != st.time_s:
                        self._last_bad_s[vid] = st.time_s
                        rec.non_finite_samples += 1
                        if rec.non_finite_samples == 1:
                            logger.warning("vehicle %d: dropping a non-finite telemetry "
                                           "sample (counting further ones)", vid)
                    good = self._last_good.get(vid)
                    if good is not None:
                        states[vid] = good
                    continue
                # the state's time is when its telemetry arrived, on the mission clock, so
                # that a frozen position during a dropout is seen (and shared) as old
                states[vid] = self._last_good[vid] = dataclasses.replace(
                    st, vehicle_id=vid, time_s=(st.time_s - wall0) * speedup)
                self._record(rec, st, t, fleet.truth_xyz(vid))
            remote: dict[int, tuple[float, float, float]] = {}
            if self.remote_ids and self.gate is not None:
                self.gate.observe_time(t)
                perceived = self.gate.neighbours(-1)
                self.stale_watch.update(perceived, t, clock.now())
                remote = perceived_xyz(perceived, self.remote_ids)
            self._watch_claims(t)
            self._separation(t, fleet, remote)
            obstacles = obstacles_at(tracks, t)
            self._count_contacts(t, fleet, obstacles, remote)
            self._reengage(fleet, t)
            flying = {vid: s for vid, s in states.items() if self.records[vid].phase == "enroute"}
            setpoints = self.controller.tick(flying, t, obstacles) if flying else {}
            for vid, sp in setpoints.items():
                fleet.links[vid].stream(sp)
            for vid in flying:
                if self.controller.status[vid].arrived:
                    self.records[vid].phase = "landing"
                    self.records[vid].arrived_s = t
                    self._in_background(f"land-{vid}", fleet.links[vid].land, vid)
            for vid, rec in self.records.items():
                now_st = states.get(vid)
                if rec.phase == "landing" and now_st is not None and now_st.landed \
                        and rec.arrived_s is not None and t - rec.arrived_s > 0.5:
                    rec.phase = "landed"
                    rec.landed_s = t
            if t >= next_progress:
                self.progress(self._progress_event(t, states))
                next_progress = t + max(1.0, speedup)
            if all(r.phase == "landed" for r in self.records.values()):
                self.progress(self._progress_event(t, states))
                return
            next_tick += period_wall_s
            sleep_s = next_tick - clock.now()
            if lockstep:  # simulated time moves only while this loop waits on it
                clock.sleep(max(sleep_s, 1e-6))
            elif sleep_s > 0:
                self.stop_event.wait(sleep_s)
            elif sleep_s < -10 * period_wall_s:  # fell behind: do not try to catch up
                logger.warning("control loop fell behind by %.3f s", -sleep_s)
                next_tick = clock.now()

    def _watch_claims(self, t: float) -> None:
        """In flight, another station's claim of one of our vehicles changes nothing here
        (we fly it; the other refuses to arm): one warning the first time, then counted
        (report: swarm.perception.bus.claimed_elsewhere)."""
        seen = self.bus_counters.get("claimed_elsewhere", 0)
        if seen and not self._claims_seen:
            claimed = sorted(self._bus.claimed_ever) if self._bus is not None else []
            logger.warning("t=%.1f s: vehicles %s, which this station flies, are claimed by "
                           "another ground station on the bus; flying on (it must not arm "
                           "them; counting further claims)", t, claimed)
        self._claims_seen = seen

    def _in_background(self, name: str, fn: Callable[[], None], vid: int) -> None:
        """Run a blocking link command (land, re-engage) off the control loop, once at a
        time per vehicle, and never after the safe stop has begun."""
        busy = self._workers.get(vid)
        if busy is not None and busy.is_alive():
            return

        def work() -> None:
            if self._stopping.is_set():
                return
            try:
                fn()
            except SwarmError as exc:
                logger.warning("vehicle %d: %s failed: %s", vid, name, exc)
                self.records[vid].error = f"{name}: {exc}"

        share = participant(self.clock)  # busy from here, so that time waits for it

        def joined() -> None:
            with share:
                work()

        th = threading.Thread(target=joined, name=f"{name}", daemon=True)
        self._workers[vid] = th
        th.start()

    def _reengage(self, fleet: Fleet, t: float) -> None:
        """Hand control back after PX4's offboard-loss failsafe (HOLD when setpoints
        stopped for COM_OF_LOSS_T, e.g. across a link cut). Any other mode means a pilot
        or the vehicle's own failsafe took over (POSCTL, RTL, LAND, ...): that is never
        overridden, the mission stops instead."""
        for vid, link in fleet.links.items():
            rec = self.records[vid]
            if rec.phase != "enroute" or not link.present or not link.armed:
                continue
            ap = link.autopilot
            if link.mode == ap.offboard_mode:
                continue
            if not (link.flavour == "px4" and link.mode == ap.hold_mode):
                rec.error = f"vehicle switched to {link.mode} (pilot or failsafe)"
                raise MissionAborted(f"vehicle {vid}: switched to {link.mode} outside the GCS "
                                     "(pilot or failsafe); stopping the mission")
            last = self._reengage_at.get(vid, -math.inf)
            if self.clock.now() - last < 1.0:
                continue
            self._reengage_at[vid] = self.clock.now()
            logger.warning("vehicle %d fell back to %s at t=%.1f s: re-engaging %s", vid,
                           link.mode, t, ap.offboard_mode)
            self.reengagements += 1
            self._in_background(f"reengage-{vid}", link.start_offboard, vid)

    def _safe_stop(self, fleet: Fleet) -> None:
        """Every vehicle still in the air is told to hover, then to hold, then to land
        (bounded in time); what could not be done is written into the report."""
        self._stopping.set()
        for th in list(self._workers.values()):
            th.join(timeout=5.0)
        for link in fleet.links.values():
            if link.streamer.running:
                link.stream_zero_velocity()
        flying = [vid for vid, r in self.records.items() if r.phase != "landed"]
        logger.warning("stopping safely (%s): hold, then land %s", self.abort_reason, flying)
        clock = self.clock
        deadline = clock.now() + self.options.land_timeout_s

        def hold_land(vid: int) -> None:
            link = fleet.links[vid]
            rec = self.records[vid]
            if not link.present and not heard_from(link):
                # never heard from: nothing to land, and no reason to expect it now
                rec.never_heard_from = True
                rec.error = (rec.error + "; " if rec.error else "") + \
                    "never heard from (no heartbeat); not waited for in the safe stop"
                logger.warning("vehicle %d was never heard from: not waiting for it", vid)
                return
            try:
                # a lost vehicle may come back: keep trying until the deadline
                while not link.present and clock.now() < deadline:
                    clock.sleep(0.2)
                if not link.present:
                    rec.error = (rec.error + "; " if rec.error else "") + \
                        "not reachable for the safe stop (its own failsafe applies)"
                    return
                if not link.armed:
                    return
                ap = link.autopilot
                if rec.phase != "landing" and link.mode not in (ap.land_mode, ap.rtl_mode):
                    link.hold()
                    rec.phase = "holding"
                if link.mode != ap.rtl_mode:
                    link.land()
                link.wait_landed(max(1.0, deadline - clock.now()))
                rec.phase = "landed"
            except SwarmError as exc:
                rec.error = (rec.error + "; " if rec.error else "") + f"safe stop: {exc}"
                logger.error("vehicle %d: safe stop failed: %s", vid, exc)

        with ThreadPoolExecutor(max_workers=max(1, min(16, len(flying)))) as pool:
            list(pool.map(hold_land, flying))

    # ------------------------------------------------------------------ bookkeeping
    def _record(self, rec: VehicleRecord, st: VehicleState, t: float,
                truth: tuple[float, float, float] | None) -> None:
        n, e, d = st.position_ned_m
        rec.t.append(t)
        rec.xyz.append((e, n, -d))
        rec.speed.append(math.hypot(*st.velocity_ned_m_s[:2]))
        if truth is not None:
            rec.truth_xyz.append(truth)

    def _separation(self, t: float, fleet: Fleet,
                    remote: dict[int, tuple[float, float, float]]) -> None:
        """Pairwise 3-D distances of airborne vehicles (ground truth when sitl_fake runs
        in-process, else telemetry; ``remote``: those flown elsewhere, as perceived):
        each vehicle's and the swarm's closest approach (the violations are counted by
        :meth:`_count_contacts`)."""
        ids = [vid for vid, r in self.records.items() if r.phase in ("enroute", "landing")]
        if len(ids) + len(remote) < 2 or not ids:
            return
        use_truth = fleet.swarm is not None
        pts = np.array([(self.records[v].truth_xyz if use_truth else self.records[v].xyz)[-1]
                        for v in ids] + list(remote.values())).reshape(-1, 3)
        ids = ids + list(remote)
        d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
        np.fill_diagonal(d, np.inf)
        for a, va in enumerate(ids):
            rec = self.records.get(va)
            if rec is not None:
                rec.min_separation_m = min(rec.min_separation_m, float(d[a].min()))
            for b in range(a + 1, len(ids)):
                vb = ids[b]
                if d[a, b] < self.min_separation_m:
                    self.min_separation_m = float(d[a, b])
                    self.min_separation_at = (t, va, vb, tuple((pts[a] + pts[b]) / 2))

    def _count_contacts(self, t: float, fleet: Fleet, obstacles: list[Any],
                        remote: dict[int, tuple[float, float, float]]) -> None:
        """Feed the safety counters this tick's positions of the airborne vehicles (the
        source :attr:`safety_source` names; ``remote``: those flown elsewhere, as
        perceived on the bus) and of the moving obstacles."""
        assert self.safety is not None
        vehicles = self.world.vehicles
        xyz = np.zeros((len(vehicles), 3))
        active = np.zeros(len(vehicles), dtype=bool)
        for k, v in enumerate(vehicles):
            rec = self.records.get(v.vehicle_id)
            if rec is None:
                p = remote.get(v.vehicle_id)
                if p is not None:
                    xyz[k], active[k] = p, True
                continue
            if rec.phase not in ("enroute", "landing"):
                continue
            truth = fleet.truth_xyz(v.vehicle_id)
            p = truth if truth is not None else (rec.xyz[-1] if rec.xyz else None)
            if p is not None:
                xyz[k], active[k] = p, True
        ob = np.array([o.position_m for o in obstacles], dtype=float).reshape(-1, 2)
        self.safety.step(t, xyz, ob, active)

    @property
    def violation_events(self) -> int:
        """Separation violations counted (a pair entering r1 + r2; again after leaving)."""
        return self.safety.count("separation") if self.safety is not None else 0

    def _progress_event(self, t: float, states: dict[int, VehicleState]) -> dict[str, Any]:
        vehicles = []
        for v in self.mission.vehicles:
            rec = self.records[v.vehicle_id]
            st = states.get(v.vehicle_id)
            if st is None:
                continue
            n, e, _ = st.position_ned_m
            vehicles.append({
                "id": v.vehicle_id, "phase": rec.phase,
                "to_goal_m": round(math.hypot(e - v.goal_m[0], n - v.goal_m[1]), 2),
                "speed_m_s": round(st.speed_m_s, 2),
                "nearest_m": round(rec.min_separation_m, 2) if rec.t else None,
                "nearest_now_m": _nearest_now(v.vehicle_id, states),
            })
        return {"event": "progress", "t_s": round(t, 2), "vehicles": vehicles}

    @property
    def autopilot(self) -> str | None:
        """The ``--autopilot`` override, if any (the report names the firmware flown)."""
        return self.options.autopilot

    def report(self) -> dict[str, Any]:
        report = build_report(self)
        if self.remote_ids or self.not_armed:  # issue 15: which part this station flew
            report["ground_station"] = ground_station_report(
                [v.vehicle_id for v in self.mission.vehicles], self.remote_ids,
                self.neighbours_waited_s, self.not_armed, self.flight_epoch_s,
                self.stale_watch,
                self.controller.agreements.as_json() if self.controller is not None
                else None)
        return report


def _bus_where(bus: Any) -> str:
    """Where the bus meets the other stations, for a message: its router or peers."""
    cfg = bus.config
    return ", ".join(cfg.connect) if cfg.connect else f"this machine ({cfg.mode} mode)"


def heard_from(link: Any) -> bool:
    """Whether ``link``'s vehicle ever sent a heartbeat on its connection."""
    return bool(link.sysid in link.conn.seen_systems())


def _nearest_now(vid: int, states: dict[int, VehicleState]) -> float | None:
    me = states[vid].position_ned_m
    d = [math.dist(me, s.position_ned_m) for k, s in states.items() if k != vid]
    return round(min(d), 2) if d else None


def _describe(exc: BaseException) -> str:
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (Ctrl-C)"
    return str(exc) or type(exc).__name__
