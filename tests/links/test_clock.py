"""links.clock: which clocks the links treat as stepped (lockstep), and participants."""

from __future__ import annotations

import contextlib

from links.clock import ManualClock, MonotonicClock, participant, stepped
from links.streamer import ClockScheduler, SetpointStreamer
from planner.types import Setpoint
from sitl_fake.lockstep import LockstepClock


def test_only_a_lockstep_clock_is_stepped() -> None:
    assert stepped(MonotonicClock()) is None
    assert stepped(ManualClock()) is None
    clock = LockstepClock(0.02)
    assert stepped(clock) is clock


def test_participant_is_a_null_context_on_other_clocks() -> None:
    assert isinstance(participant(ManualClock()), contextlib.nullcontext)
    clock = LockstepClock(0.02)
    share = participant(clock)
    assert clock.busy == 1  # busy from its creation, before it is entered
    with share:
        assert clock.busy == 1
    assert clock.busy == 0


def test_a_clock_scheduler_sends_once_per_period_of_simulated_time() -> None:
    """Driven by hand here (no simulation): 20 Hz on 20 ms steps, from 0 to 0.5 s, is a
    send at the first step at or after each period (0.06, 0.10, 0.16, ...), and none
    once stopped."""
    clock = LockstepClock(0.02)
    sent: list[float] = []
    streamer = SetpointStreamer(lambda sp: sent.append(clock.now()), 20.0)
    streamer.set(Setpoint(time_s=0.0, velocity_ned_m_s=(1.0, 0.0, 0.0)))
    streamer.start(ClockScheduler(clock))
    for k in range(26):  # t = 0.00 .. 0.50
        clock.sim_advance(k * 0.02)
        clock.sim_fire_timers()
    streamer.stop()
    clock.sim_advance(0.6)
    clock.sim_fire_timers()
    assert [round(t, 2) for t in sent] == [0.0, 0.06, 0.1, 0.16, 0.2, 0.26, 0.3, 0.36,
                                          0.4, 0.46, 0.5]
