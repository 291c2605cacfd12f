"""Injected time, so links, the control loop and tests can run on virtual time (and, with
a :class:`SteppedClock`, in lockstep with sitl_fake)."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on a monotonic time line."""
        ...

    def sleep(self, seconds: float) -> None: ...


class MonotonicClock:
    """Wall-clock monotonic time; the default outside tests."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class ManualClock:
    """A clock that moves only when told to; ``sleep`` advances it instantly."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = start_s

    def now(self) -> float:
        return self._t

    def advance(self, seconds: float) -> None:
        self._t += seconds

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self._t += seconds


class Timer(Protocol):
    def cancel(self) -> None: ...


class SteppedClock(Clock, Protocol):
    """A clock that advances only while its users wait on it (sitl_fake's lockstep clock:
    ``sitl_fake.lockstep.LockstepClock``). Links recognise it by :func:`stepped` and then
    send their periodic traffic from its timers and count their datagrams, so that the
    simulation steps only once it has read what the GCS sent, and the GCS is woken only
    once it has read what the simulation sent."""

    def every(self, period_s: float, fn: Callable[[], None]) -> Timer: ...

    def participant(self) -> AbstractContextManager[object]: ...

    def attach(self, address: tuple[str, int]) -> None: ...

    def detach(self, address: tuple[str, int]) -> None: ...

    def note_gcs_sent(self, address: tuple[str, int], n: int = 1) -> None: ...

    def note_gcs_received(self, address: tuple[str, int], n: int = 1) -> None: ...


def stepped(clock: Clock) -> SteppedClock | None:
    """``clock`` as a :class:`SteppedClock` when it is one, else None."""
    if all(callable(getattr(clock, name, None)) for name in
           ("every", "participant", "attach", "detach", "note_gcs_sent", "note_gcs_received")):
        return clock  # type: ignore[return-value]
    return None


def participant(clock: Clock) -> AbstractContextManager[object]:
    """A new participant of a stepped clock (busy from now on: create it in the thread
    that starts the worker, enter it in the worker), or a null context for any other
    clock. While a participant is busy, a stepped clock does not advance."""
    s = stepped(clock)
    return s.participant() if s is not None else contextlib.nullcontext()
