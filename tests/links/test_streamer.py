"""SetpointStreamer and StreamScheduler with in-memory send functions (no timing asserts)."""

from __future__ import annotations

import functools
import threading
import time

import pytest

from links.streamer import SetpointStreamer, StreamScheduler
from planner.errors import ConfigError
from planner.types import Setpoint
from tests.polling import wait_until


def _sp(vn: float) -> Setpoint:
    return Setpoint(time_s=0.0, velocity_ned_m_s=(vn, 0.0, 0.0))


_wait = functools.partial(wait_until, step_s=0.005)


def _scheduler_threads(name: str) -> int:
    return sum(1 for t in threading.enumerate() if t.name == name and t.is_alive())


@pytest.mark.parametrize("rate", [0.0, -5.0, float("inf"), float("nan")])
def test_rejects_bad_rates(rate: float) -> None:
    with pytest.raises(ConfigError):
        SetpointStreamer(lambda sp: None, rate)


def test_sends_nothing_until_a_setpoint_then_holds_the_latest() -> None:
    sent: list[Setpoint] = []
    sched = StreamScheduler(name="t-latest")
    s = SetpointStreamer(sent.append, 100.0)
    beats: list[Setpoint] = []  # a streamer on the same thread: its sends count the ticks
    metronome = SetpointStreamer(beats.append, 100.0)
    metronome.set(_sp(0.0))
    s.start(sched)
    metronome.start(sched)
    assert _wait(lambda: len(beats) >= 10)
    metronome.stop()
    assert sent == [] and s.sent == 0  # ticked all along, with nothing to send
    s.set(_sp(1.0))
    assert _wait(lambda: len(sent) >= 3)
    s.set(_sp(2.0))
    assert _wait(lambda: sent[-1].velocity_ned_m_s[0] == 2.0)
    n = len(sent)
    assert _wait(lambda: len(sent) >= n + 3)  # the same latest setpoint keeps going out
    assert all(sp.velocity_ned_m_s[0] == 2.0 for sp in sent[n:])
    s.stop()
    assert s.sent == len(sent)


def test_one_thread_serves_many_streamers_and_stops_with_the_last() -> None:
    name = "t-many"
    sched = StreamScheduler(name=name)
    counts = [0] * 30

    def sender(i: int):  # type: ignore[no-untyped-def]
        def send(_sp: Setpoint) -> None:
            counts[i] += 1
        return send

    streamers = [SetpointStreamer(sender(i), 50.0) for i in range(30)]
    for s in streamers:
        s.set(_sp(0.5))
        s.start(sched)
    assert _scheduler_threads(name) == 1 and sched.active == 30
    assert _wait(lambda: min(counts) >= 5)
    for s in streamers[:-1]:
        s.stop()
    assert _scheduler_threads(name) == 1
    frozen = list(counts[:-1])
    last_before = counts[-1]
    assert _wait(lambda: counts[-1] >= last_before + 5)
    # stopped streamers send nothing more (one tick may have been in flight)
    assert all(c - f <= 1 for c, f in zip(counts[:-1], frozen, strict=True))
    streamers[-1].stop()
    assert _wait(lambda: _scheduler_threads(name) == 0, 3.0)
    assert sched.active == 0
    # restarting after the thread stopped brings up a new single thread
    streamers[0].start(sched)
    assert _wait(lambda: counts[0] >= frozen[0] + 3)
    assert _scheduler_threads(name) == 1
    streamers[0].stop()


def test_a_failing_sender_is_counted_and_does_not_stop_the_others() -> None:
    sched = StreamScheduler(name="t-fail")
    good: list[Setpoint] = []

    def bad(_sp: Setpoint) -> None:
        raise OSError("network is down")

    broken = SetpointStreamer(bad, 100.0, name="broken")
    healthy = SetpointStreamer(good.append, 100.0, name="healthy")
    for s in (broken, healthy):
        s.set(_sp(1.0))
        s.start(sched)
    assert _wait(lambda: broken.send_errors >= 5 and len(good) >= 5)
    assert broken.sent == 0
    for s in (broken, healthy):
        s.stop()


def test_stats_are_consistent_with_what_was_sent() -> None:
    sched = StreamScheduler(name="t-stats")
    calls: list[float] = []
    s = SetpointStreamer(lambda sp: calls.append(time.monotonic()), 50.0)
    s.set(_sp(1.0))
    s.start(sched)
    assert _wait(lambda: len(calls) >= 20)
    s.stop()
    st = s.stats()
    assert st["sent"] == len(calls)
    assert st["intervals"] == len(calls) - 1
    assert st["rate_hz"] == 50.0
    assert st["achieved_rate_hz"] > 0
    assert 0 <= st["jitter_p50_s"] <= st["jitter_p99_s"] <= st["jitter_max_s"]
    intervals = s.intervals_s()
    assert len(intervals) == len(calls) - 1 and all(i > 0 for i in intervals)
    # a pause (stop, start) is not counted as an inter-send interval
    n_before = len(calls)
    s.start(sched)
    assert _wait(lambda: s.sent >= n_before + 3)
    s.stop()
    assert len(s.intervals_s()) == s.sent - 2


def test_reset_stats_starts_a_fresh_window() -> None:
    """Driven tick by tick on a virtual clock (no tick can race the reset)."""
    s = SetpointStreamer(lambda sp: None, 100.0)
    s.set(_sp(1.0))
    for k in range(5):
        s._tick(0.01 * k)
    assert (s.stats()["sent"], s.stats()["intervals"]) == (5, 4)
    s.reset_stats()
    st = s.stats()
    assert (st["sent"], st["intervals"], st["achieved_rate_hz"]) == (0, 0, 0.0)
    for k in range(5, 8):
        s._tick(0.01 * k)
    st = s.stats()
    # the first send after the reset starts the window; it closes no interval
    assert (st["sent"], st["intervals"]) == (3, 2)
    assert s.intervals_s() == pytest.approx([0.01, 0.01])
    assert st["achieved_rate_hz"] == pytest.approx(100.0)


def test_scheduler_nice_is_validated() -> None:
    with pytest.raises(ConfigError):
        StreamScheduler(nice=40)


def test_a_setpoint_not_renewed_turns_into_a_hover() -> None:
    """Driven tick by tick on a virtual clock: the last velocity goes out until it is
    stale_after_s old, then zero velocity does (and a fresh setpoint resumes)."""
    sent: list[Setpoint] = []
    s = SetpointStreamer(sent.append, 20.0, stale_after_s=1.0)
    s.set(Setpoint(0.0, (2.0, -1.0, 0.0), yaw_rate_rad_s=0.3))
    for t in (10.0, 10.5, 11.0):
        s._tick(t)
    assert [sp.velocity_ned_m_s for sp in sent] == [(2.0, -1.0, 0.0)] * 3
    s._tick(11.05)
    assert sent[-1].velocity_ned_m_s == (0.0, 0.0, 0.0) and sent[-1].yaw_rate_rad_s == 0.0
    assert s.stats()["stale_ticks"] == 1
    s.set(_sp(1.5))
    s._tick(11.1)
    s._tick(12.0)
    assert [sp.velocity_ned_m_s[0] for sp in sent[-2:]] == [1.5, 1.5]
    never = SetpointStreamer(sent.append, 20.0, stale_after_s=None)
    never.set(_sp(3.0))
    never._tick(0.0)
    never._tick(100.0)
    assert sent[-1].velocity_ned_m_s[0] == 3.0
    with pytest.raises(ConfigError):
        SetpointStreamer(sent.append, 20.0, stale_after_s=0.0)
