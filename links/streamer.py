"""Steady-rate setpoint streaming: one scheduler thread per process serves every vehicle's
streamer, so 100 vehicles x 20 Hz stay on their beat without 100 sleeping threads.

Each :class:`SetpointStreamer` holds the latest setpoint and re-sends it on every tick
(PX4 leaves OFFBOARD and ArduPilot stops after a second or three without one), and
measures its own achieved rate and inter-send jitter. The scheduler runs on real
monotonic time: it is what keeps packets on the wire at the right moments.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import ClassVar

import numpy as np

from links.clock import SteppedClock, Timer
from planner.errors import ConfigError
from planner.types import Setpoint

log = logging.getLogger(__name__)

SendFn = Callable[[Setpoint], None]

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


class SetpointStreamer:
    """Re-sends the latest setpoint of one vehicle at ``rate_hz`` through ``send``.

    ``send`` runs on the scheduler thread; it must be quick and must not block.
    A setpoint older than ``stale_after_s`` (scheduler clock) is replaced by a zero
    velocity: if whatever feeds the streamer stalls, the vehicle stops and hovers instead
    of flying on at its last velocity (re-sending it would defeat the autopilot's own
    offboard-loss failsafe, which exists for exactly that case). ``None`` disables this.
    """

    def __init__(self, send: SendFn, rate_hz: float = 20.0, *, name: str = "",
                 stats_window: int = 4096, stale_after_s: float | None = 1.0) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ConfigError(f"setpoint rate_hz must be > 0, got {rate_hz!r}")
        if stale_after_s is not None and not (stale_after_s > 0 and math.isfinite(stale_after_s)):
            raise ConfigError(f"stale_after_s must be > 0 or None, got {stale_after_s!r}")
        self.stale_after_s = stale_after_s
        self._set_at_s: float | None = None
        self.stale_ticks = 0
        self.name = name
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self._send = send
        self._latest: Setpoint | None = None
        self._lock = threading.Lock()
        self._intervals_s: deque[float] = deque(maxlen=stats_window)
        self._send_times_s: deque[float] = deque(maxlen=stats_window)
        self._last_send_s: float | None = None
        self.sent = 0
        self.send_errors = 0
        self.skipped_ticks = 0
        self._scheduler: StreamScheduler | ClockScheduler | None = None

    # -- used by the owner ---------------------------------------------------------------
    def set(self, setpoint: Setpoint) -> None:
        """Replace the setpoint sent from the next tick on."""
        self._latest = setpoint
        self._set_at_s = None  # stamped by the next tick, on the scheduler's clock

    @property
    def latest(self) -> Setpoint | None:
        return self._latest

    @property
    def running(self) -> bool:
        return self._scheduler is not None

    def start(self, scheduler: StreamScheduler | ClockScheduler | None = None) -> None:
        """Join ``scheduler`` (the process-wide one by default); a no-op when running."""
        if self._scheduler is not None:
            return
        sched = scheduler if scheduler is not None else StreamScheduler.shared()
        self._scheduler = sched
        self._last_send_s = None  # a pause is not an inter-send interval
        sched.add(self)

    def stop(self) -> None:
        sched, self._scheduler = self._scheduler, None
        if sched is not None:
            sched.remove(self)

    def stats(self) -> dict[str, float | int]:
        """Sent count, achieved rate and |interval - period| percentiles, all in seconds."""
        with self._lock:
            intervals = np.asarray(self._intervals_s, dtype=float)
            times = np.asarray(self._send_times_s, dtype=float)
        achieved = 0.0
        if len(times) >= 2 and times[-1] > times[0]:
            achieved = (len(times) - 1) / float(times[-1] - times[0])
        jitter = np.abs(intervals - self.period_s) if len(intervals) else np.zeros(0)
        return {
            "sent": self.sent,
            "send_errors": self.send_errors,
            "skipped_ticks": self.skipped_ticks,
            "stale_ticks": self.stale_ticks,
            "rate_hz": self.rate_hz,
            "achieved_rate_hz": achieved,
            "intervals": int(len(intervals)),
            "jitter_p50_s": float(np.percentile(jitter, 50)) if len(jitter) else 0.0,
            "jitter_p99_s": float(np.percentile(jitter, 99)) if len(jitter) else 0.0,
            "jitter_max_s": float(jitter.max()) if len(jitter) else 0.0,
        }

    def reset_stats(self) -> None:
        """Forget past intervals and counts (e.g. to measure a steady-state window only)."""
        with self._lock:
            self._intervals_s.clear()
            self._send_times_s.clear()
            self._last_send_s = None
            self.sent = 0
            self.send_errors = 0
            self.skipped_ticks = 0

    def intervals_s(self) -> list[float]:
        """The recent inter-send intervals (for aggregate statistics across vehicles)."""
        with self._lock:
            return list(self._intervals_s)

    # -- called by the scheduler ------------------------------------------------------------
    def _tick(self, now_s: float) -> None:
        setpoint = self._latest
        if setpoint is None:
            return
        if self._set_at_s is None:
            self._set_at_s = now_s
        elif self.stale_after_s is not None and now_s - self._set_at_s > self.stale_after_s:
            if any(setpoint.velocity_ned_m_s) or setpoint.yaw_rate_rad_s:
                self.stale_ticks += 1
                setpoint = Setpoint(setpoint.time_s, (0.0, 0.0, 0.0), 0.0 if
                                    setpoint.yaw_rate_rad_s is not None else None,
                                    setpoint.yaw_rad)
        try:
            self._send(setpoint)
        except Exception:  # a failing socket must not stop the other vehicles' streams
            self.send_errors += 1
            if self.send_errors == 1 or self.send_errors % 1000 == 0:
                log.exception("streamer %s: send failed (%d so far)", self.name, self.send_errors)
            return
        with self._lock:
            self.sent += 1
            if self._last_send_s is not None:
                self._intervals_s.append(now_s - self._last_send_s)
            self._send_times_s.append(now_s)
            self._last_send_s = now_s


class ClockScheduler:
    """Fires streamers from a stepped clock's timers (``links.clock.SteppedClock``), on its
    simulated time: one send per period, at the step it falls due, from the clock's thread.
    What a MAVLink connection on a lockstep clock uses instead of a thread."""

    def __init__(self, clock: SteppedClock) -> None:
        self.clock = clock
        self._timers: dict[int, Timer] = {}
        self._lock = threading.Lock()

    @property
    def active(self) -> int:
        return len(self._timers)

    def add(self, streamer: SetpointStreamer) -> None:
        clock = self.clock
        with self._lock:
            if id(streamer) not in self._timers:
                self._timers[id(streamer)] = clock.every(
                    streamer.period_s, lambda: streamer._tick(clock.now()))

    def remove(self, streamer: SetpointStreamer) -> None:
        with self._lock:
            timer = self._timers.pop(id(streamer), None)
        if timer is not None:
            timer.cancel()


class StreamScheduler:
    """A single thread that fires every registered streamer on its own period.

    Streamers are kept in a heap by due time; phases are spread (golden-ratio offsets)
    so that vehicles do not all send in the same millisecond. The thread starts with
    the first streamer and stops when the last one leaves.
    """

    _shared: ClassVar[StreamScheduler | None] = None
    _shared_lock: ClassVar[threading.Lock] = threading.Lock()

    def __init__(self, name: str = "setpoint-scheduler", *, nice: int | None = None) -> None:
        """``nice``: an optional Linux nice value for the scheduler thread alone (negative
        values need CAP_SYS_NICE); it keeps the beat steady on a machine busy with others."""
        if nice is not None and not -20 <= nice <= 19:
            raise ConfigError(f"scheduler nice must be in -20..19, got {nice!r}")
        self.name = name
        self.nice = nice
        self._cond = threading.Condition()
        self._heap: list[tuple[float, int, SetpointStreamer]] = []
        self._members: set[int] = set()
        self._counter = itertools.count()
        self._phase_counter = itertools.count()
        self._thread: threading.Thread | None = None
        self._generation = 0  # a thread runs while this equals the value it was started with
        self.late_ticks = 0

    @classmethod
    def shared(cls) -> StreamScheduler:
        """The process-wide scheduler (one thread for all vehicles of the process)."""
        with cls._shared_lock:
            if cls._shared is None:
                cls._shared = StreamScheduler()
            return cls._shared

    @property
    def active(self) -> int:
        with self._cond:
            return len(self._members)

    def add(self, streamer: SetpointStreamer) -> None:
        now = time.monotonic()
        phase = (next(self._phase_counter) * _GOLDEN) % 1.0
        with self._cond:
            if id(streamer) in self._members:
                return
            self._members.add(id(streamer))
            due = now + phase * streamer.period_s
            heapq.heappush(self._heap, (due, next(self._counter), streamer))
            if self._thread is None:
                self._generation += 1
                self._thread = threading.Thread(
                    target=self._run, args=(self._generation,), name=self.name, daemon=True
                )
                self._thread.start()
            self._cond.notify()

    def remove(self, streamer: SetpointStreamer) -> None:
        thread = None
        with self._cond:
            self._members.discard(id(streamer))
            self._heap = [e for e in self._heap if e[2] is not streamer]
            heapq.heapify(self._heap)
            if not self._members and self._thread is not None:
                self._generation += 1
                thread = self._thread
                self._thread = None
            self._cond.notify()
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)

    def _run(self, generation: int) -> None:
        log.debug("%s started", self.name)
        if self.nice is not None:
            try:  # on Linux a nice value belongs to a thread, so this touches no other thread
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self.nice)
            except (OSError, AttributeError) as exc:
                log.warning("%s: cannot set nice %d: %s", self.name, self.nice, exc)
        while True:
            with self._cond:
                if self._generation != generation:
                    break
                if not self._heap:
                    self._cond.wait(0.5)
                    continue
                due, _, streamer = self._heap[0]
                wait_s = due - time.monotonic()
                if wait_s > 0:
                    # Condition.wait wakes on add/remove, so a new earlier due time is seen.
                    self._cond.wait(wait_s)
                    continue
                heapq.heappop(self._heap)
                now = time.monotonic()
                next_due = due + streamer.period_s
                if next_due <= now:
                    # Fell behind by a whole period: skip ahead instead of bursting.
                    missed = int((now - due) // streamer.period_s)
                    streamer.skipped_ticks += missed
                    self.late_ticks += 1
                    next_due = due + (missed + 1) * streamer.period_s
                heapq.heappush(self._heap, (next_due, next(self._counter), streamer))
            streamer._tick(now)
        log.debug("%s stopped", self.name)
