"""Lockstep: one simulated clock shared by sitl_fake and the GCS, so a run repeats exactly.

The MAVLink traffic stays real (UDP on 127.0.0.1); only the clock is shared, in-process.
The design choice: **every wait of the GCS is on simulated time, and simulated time
advances only while the GCS waits.** The GCS's threads that act on the vehicles (the
control loop, the bring-up workers, a landing in the background) are *participants*
(:meth:`LockstepClock.participant`); while any participant is busy, simulated time stands
still, and it moves on, one physics step at a time, only when every participant sleeps on
the clock (:meth:`LockstepClock.sleep`, which the links' waits use). So a COMMAND_LONG/ACK
round trip needs no special case: the worker sends, then sleeps its poll interval on the
clock; the simulation reads the command in its turn, answers, steps, and wakes the worker
when its time comes. "The GCS's setpoints for this period have been received" is then
exact for any number of vehicles, in offboard or not: a step is taken only once every
datagram the GCS has sent (counted on both sides, per GCS address) has been read by the
simulation, and a sleeper is woken only once every datagram the simulation has sent has
been read by the GCS. Periodic GCS traffic (setpoint streams, the GCS heartbeat) runs as
timers on the clock (:meth:`LockstepClock.every`), fired by the simulation at their due
step after the participants have gone back to sleep.

One cycle of the simulation thread, at simulated time t:

1. wait until no participant is busy (the GCS's turn at t is over) and someone sleeps
   on the clock; while nobody does, nothing wants time: hold, doing nothing at all;
2. fire the timers due at t (setpoints, heartbeats go out over UDP);
3. read every datagram the GCS has sent (until the counts agree), answer (ACKs), and
   wait until the GCS has read the answers;
4. step the physics to t + dt (telemetry goes out);
5. wait until the GCS has read every datagram sent to it;
6. wake the sleepers due at t + dt (their participants count as busy again).

Nothing can deadlock silently: every wait is bounded in real time. A sleeper raises
``error_type`` (``stall_timeout_s`` without a step, or at once when the simulation has
stopped); the simulation stops with a clear error when a participant stays busy longer
than ``stall_timeout_s``; a datagram that never arrives (a kernel drop) costs at most
``packet_timeout_s`` and is then written off (counted in ``resyncs``, logged). In
lockstep neither side sends before the other has read, so the buffers never fill and a
drop is all but impossible: the limit is long (10 s), because writing off a datagram
that was only late (a receive thread starved on a loaded machine) would break the
repeatability. A thread that
sleeps on the clock without being a participant is served too, but does not hold time
(so code that does not join the lockstep still runs, only not repeatably).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from sitl_fake.errors import SitlRuntimeError

log = logging.getLogger(__name__)

Address = tuple[str, int]
_EPS_S = 1e-9  # simulated times are sums of steps: compare with a little slack


class LockstepError(SitlRuntimeError):
    """The other side of the lockstep is gone or stuck (the message says which)."""


class _Sleeper:
    __slots__ = ("wake_s", "participant", "woken")

    def __init__(self, wake_s: float, participant: Participant | None) -> None:
        self.wake_s = wake_s
        self.participant = participant
        self.woken = False


class Participant:
    """A GCS thread's share in the lockstep: counted busy from its creation (so a thread
    being started already holds time) until its ``with`` block ends; asleep only while
    it sleeps on the clock. Create it in the spawning thread, enter it in the worker."""

    def __init__(self, clock: LockstepClock) -> None:
        self._clock = clock
        self._previous: Participant | None = None
        self._done = False
        with clock._cond:
            clock._busy += 1

    def __enter__(self) -> Participant:
        local = self._clock._local
        self._previous = getattr(local, "participant", None)
        local.participant = self
        return self

    def __exit__(self, *exc: object) -> None:
        self._clock._local.participant = self._previous
        self.leave()

    def leave(self) -> None:
        """No longer take part (idempotent; ``__exit__`` calls it)."""
        clock = self._clock
        with clock._cond:
            if not self._done:
                self._done = True
                clock._release()


class _Timer:
    __slots__ = ("period_s", "due_s", "fn", "cancelled")

    def __init__(self, period_s: float, due_s: float, fn: Callable[[], None]) -> None:
        self.period_s = period_s
        self.due_s = due_s
        self.fn = fn
        self.cancelled = False

    def cancel(self) -> None:
        self.cancelled = True


class LockstepClock:
    """Simulated time in steps of ``dt_s``; see the module docstring for the protocol.

    The GCS side uses :meth:`now`, :meth:`sleep` (the links' ``Clock``), :meth:`participant`,
    :meth:`every`, :meth:`attach`/:meth:`detach` of its UDP addresses and
    :meth:`note_gcs_sent`/:meth:`note_gcs_received`; the simulation thread drives it with
    the ``sim_*`` methods (:class:`sitl_fake.FakeSwarm` with ``lockstep=True`` does).
    """

    def __init__(self, dt_s: float, *, stall_timeout_s: float = 30.0,
                 packet_timeout_s: float = 10.0,
                 error_type: type[Exception] = LockstepError) -> None:
        if not dt_s > 0:
            raise SitlRuntimeError(f"lockstep dt_s must be > 0, got {dt_s!r}")
        self.dt_s = float(dt_s)
        self.stall_timeout_s = float(stall_timeout_s)
        self.packet_timeout_s = float(packet_timeout_s)
        self.error_type = error_type
        # one lock, two conditions: the simulation's waits (busy, counts) and the sleepers'
        # (woken only by a step), so a datagram count never wakes a hundred sleepers
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._wake = threading.Condition(self._lock)
        self._local = threading.local()
        self._t = 0.0
        self._busy = 0
        self._sleepers: list[_Sleeper] = []
        self._timers: list[_Timer] = []
        # per attached GCS address: [gcs_sent, sim_received, sim_sent, gcs_received], and
        # per direction (sent column) the datagrams not read yet, summed over addresses
        self._counts: dict[Address, list[int]] = {}
        self._unread = {0: 0, 2: 0}
        self._stopped: str | None = None
        self._shutdown = False
        self.resyncs = 0
        self.steps = 0

    # ------------------------------------------------------------------ GCS side
    def now(self) -> float:
        """Simulated seconds since the simulation started."""
        return self._t

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of simulated time (a participant is asleep meanwhile); raises
        ``error_type`` when the simulation has stopped or makes no step for
        ``stall_timeout_s`` real seconds."""
        if seconds <= 0:
            return
        participant: Participant | None = getattr(self._local, "participant", None)
        with self._cond:
            sleeper = _Sleeper(self._t + seconds, participant)
            self._sleepers.append(sleeper)
            if participant is not None:
                self._release()
            else:
                self._cond.notify_all()  # someone wants time now (the simulation may hold)
            try:
                last_t = self._t
                deadline = time.monotonic() + self.stall_timeout_s
                while not sleeper.woken:
                    if self._stopped is not None:
                        raise self.error_type(f"lockstep: the simulation stopped "
                                              f"({self._stopped})")
                    now = time.monotonic()
                    if self._t != last_t:
                        last_t, deadline = self._t, now + self.stall_timeout_s
                    elif now >= deadline:
                        raise self.error_type(
                            f"lockstep: simulated time stood still at {self._t:.2f} s for "
                            f"{self.stall_timeout_s:g} s (the simulation is stuck)")
                    self._wake.wait(min(deadline - now, 0.5))
            finally:
                if not sleeper.woken:
                    self._sleepers.remove(sleeper)
                    if participant is not None:
                        self._busy += 1
                # a woken participant was counted busy again by the simulation thread

    @property
    def busy(self) -> int:
        """Participants busy now (simulated time stands still while this is > 0)."""
        return self._busy

    def _release(self) -> None:
        """One participant fewer is busy (the lock is held)."""
        self._busy -= 1
        if self._busy == 0:
            self._cond.notify_all()

    def participant(self) -> Participant:
        """A new participant, busy from now on (see :class:`Participant`)."""
        return Participant(self)

    def every(self, period_s: float, fn: Callable[[], None]) -> _Timer:
        """Call ``fn()`` on the simulation thread every ``period_s`` simulated seconds,
        the first time at the next step; ``.cancel()`` the returned handle to stop."""
        if not period_s > 0:
            raise SitlRuntimeError(f"lockstep timer period must be > 0, got {period_s!r}")
        timer = _Timer(float(period_s), self._t, fn)
        with self._cond:
            self._timers.append(timer)
        return timer

    def attach(self, address: Address) -> None:
        """Count the datagrams between the simulation and the GCS socket at ``address``."""
        with self._cond:
            self._counts.setdefault((address[0], int(address[1])), [0, 0, 0, 0])

    def detach(self, address: Address) -> None:
        """Stop counting ``address`` (its socket is closing: nothing more is read there)."""
        with self._cond:
            c = self._counts.pop((address[0], int(address[1])), None)
            if c is not None:
                for sent in self._unread:
                    self._unread[sent] -= max(0, c[sent] - c[sent + 1])
            self._cond.notify_all()

    def note_gcs_sent(self, address: Address, n: int = 1) -> None:
        self._add(address, 0, n)

    def note_gcs_received(self, address: Address, n: int = 1) -> None:
        self._add(address, 3, n)

    # ------------------------------------------------------------------ simulation side
    def note_sim_received(self, source: Address) -> None:
        self._add(source, 1, 1)

    def note_sim_sent(self, dest: Address) -> None:
        self._add(dest, 2, 1)

    def _add(self, address: Any, col: int, n: int) -> None:
        with self._cond:
            c = self._counts.get(address)
            if c is None:
                return
            sent = col - col % 2
            before = max(0, c[sent] - c[sent + 1])
            c[col] += n
            after = max(0, c[sent] - c[sent + 1])
            if after != before:
                self._unread[sent] += after - before
                if self._unread[sent] == 0:
                    self._cond.notify_all()

    def sim_wait_turn(self, hold_s: float) -> bool:
        """Step 1: until no participant is busy and someone sleeps on the clock (True).
        False after ``hold_s`` when nobody is busy but nobody waits for time either: the
        simulation then holds, doing nothing at all (a GCS thread acting outside the
        lockstep, e.g. between bring-up and the control loop, must not race with it).
        Raises LockstepError when a participant stays busy ``stall_timeout_s``."""
        hold_until = time.monotonic() + hold_s
        busy_since: float | None = None
        with self._cond:
            while not self._shutdown:
                now = time.monotonic()
                if self._busy > 0:
                    busy_since = now if busy_since is None else busy_since
                    deadline = busy_since + self.stall_timeout_s
                    if now >= deadline:
                        raise LockstepError(
                            f"lockstep: a GCS participant stayed busy for "
                            f"{self.stall_timeout_s:g} s at simulated time {self._t:.2f} s "
                            "without waiting on the clock")
                    self._cond.wait(min(deadline - now, 0.5))
                    continue
                busy_since = None
                if self._sleepers:
                    return True
                if now >= hold_until:
                    return False
                self._cond.wait(hold_until - now)
            return False

    def sim_fire_timers(self) -> None:
        """Step 2: the timers due now, in the order they were created."""
        t = self._t
        with self._cond:
            self._timers = [tm for tm in self._timers if not tm.cancelled]
            due = [tm for tm in self._timers if tm.due_s <= t + _EPS_S]
        for tm in due:
            if tm.cancelled:
                continue
            tm.due_s += tm.period_s
            if tm.due_s <= t + _EPS_S:  # a period shorter than a step: once per step
                tm.due_s = t + tm.period_s
            try:
                tm.fn()
            except Exception:  # one failing timer must not stop the simulation
                log.exception("lockstep timer failed")

    def sim_wait_counts(self, sent_col: int, read: Callable[[float], None] | None,
                        what: str) -> None:
        """Wait until every datagram counted in ``sent_col`` (0: sent by the GCS, 2: by
        the simulation) has been read at the other end, for every attached address;
        ``read(timeout)`` (the simulation's socket poll) runs in between when given, else
        the condition is awaited (the GCS's receive threads notify it)."""
        deadline = time.monotonic() + self.packet_timeout_s
        while True:
            with self._cond:
                if self._unread[sent_col] <= 0 or self._shutdown:
                    return
                now = time.monotonic()
                if now >= deadline:
                    behind = {a: c[sent_col] - c[sent_col + 1] for a, c in self._counts.items()
                              if c[sent_col + 1] < c[sent_col]}
                    for a in behind:
                        self._counts[a][sent_col + 1] = self._counts[a][sent_col]
                    self._unread[sent_col] = 0
                    self.resyncs += 1
                    log.warning("lockstep: %s %s after %g s; written off", what, behind,
                                self.packet_timeout_s)
                    return
                if read is None:
                    self._cond.wait(min(deadline - now, 0.5))
                    continue
            read(min(deadline - now, 0.01))

    def sim_advance(self, t_s: float) -> None:
        """Step 4, before the physics step sends anything: simulated time is now ``t_s``
        (what the GCS's receive threads stamp the step's telemetry with)."""
        with self._cond:
            self._t = t_s
            self.steps += 1

    def sim_wake(self) -> None:
        """Step 6: wake the sleepers due; their participants count as busy before this
        returns, so step 1 waits for them."""
        with self._cond:
            t_s = self._t
            keep = []
            for s in self._sleepers:
                if s.wake_s <= t_s + _EPS_S:
                    s.woken = True
                    if s.participant is not None:
                        self._busy += 1
                else:
                    keep.append(s)
            self._sleepers = keep
            self._wake.notify_all()

    def shutdown(self) -> None:
        """The simulation is closing: its waits return at once (called from any thread)."""
        with self._cond:
            self._shutdown = True
            self._cond.notify_all()
            self._wake.notify_all()

    def sim_stopped(self, reason: str) -> None:
        """The simulation thread ended: every sleeper raises from now on."""
        with self._cond:
            self._stopped = reason
            self._cond.notify_all()
            self._wake.notify_all()
