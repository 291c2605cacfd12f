"""State-bus benchmark: N vehicles x R Hz through zenoh, congestion control BLOCK vs DROP.

One publisher bus (the GCS pattern: one session publishing for every vehicle, each with
its own declared publisher and liveliness token) and one subscriber bus (an agent), both
:class:`links.statebus.ZenohStateBus` peers on 127.0.0.1. Every message is a real
encoded state plus a 10-point intent. Reports sent, delivered, dropped, delivery rate and
end-to-end latency (publish call to decoded on the subscriber), then a JSON line.

``--publisher-sessions K`` splits the vehicles over K publishing buses in this one
process. Each is a full bus that also receives and decodes everyone else's states (the
all-to-all pattern of K agents), so it measures fan-out cost on this host, not zenoh's
delivery alone. ``lease_expiries`` counts publishers seen leaving mid-run: a link lease
that expired under load, which loses messages whatever the congestion control.

    .venv/bin/python bench/statebus_bench.py [--vehicles 64 128 256] [--rate-hz 20]
        [--duration-s 3] [--congestion block drop] [--publisher-sessions 1 8]

:func:`run` is the importable core (``bench/swarm_link_bench.py`` uses it).
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import sys
import threading
import time
import uuid
from typing import Any

import numpy as np

from links.busconfig import BusConfig, Congestion, free_local_endpoint
from links.clock import MonotonicClock
from links.statebus import ZenohStateBus
from planner.types import Intent, VehicleState

INTENT_POINTS = 10


class _Recorder:
    """Collects per-message latencies on the subscriber's zenoh thread."""

    def __init__(self, n_vehicles: int) -> None:
        self.lock = threading.Lock()
        self.latencies_s: list[float] = []
        self.per_vehicle = np.zeros(n_vehicles, dtype=np.int64)

    def __call__(self, state: VehicleState, intent: Intent | None, now_s: float) -> None:
        with self.lock:
            self.latencies_s.append(now_s - state.time_s)
            self.per_vehicle[state.vehicle_id] += 1

    def delivered(self) -> int:
        with self.lock:
            return len(self.latencies_s)


def run(
    n_vehicles: int,
    rate_hz: float = 20.0,
    duration_s: float = 3.0,
    congestion: Congestion = "block",
    drain_s: float = 3.0,
    publisher_sessions: int = 1,
) -> dict[str, Any]:
    """Publish ``n_vehicles`` states at ``rate_hz`` for ``duration_s``; measure delivery.

    Vehicles are split round-robin over ``publisher_sessions`` publishing buses (1 = the
    GCS pattern; more = several agents' sessions). Returns sent, delivered, dropped
    (sent - delivered after up to ``drain_s`` of draining), delivery_rate, latency
    p50/p99/max in ms, the achieved tick rate, and the process's CPU share (publishers
    and subscriber together, in cores).
    """
    if n_vehicles < 1 or rate_hz <= 0 or duration_s <= 0 or publisher_sessions < 1:
        raise ValueError("n_vehicles, publisher_sessions >= 1, rate_hz, duration_s > 0 required")
    clock = MonotonicClock()
    mission = f"bench{uuid.uuid4().hex[:8]}"
    endpoint = free_local_endpoint()
    recorder = _Recorder(n_vehicles)
    ids = range(n_vehicles)
    traj = np.column_stack(
        [
            np.linspace(0.0, 5.0, INTENT_POINTS),
            np.zeros(INTENT_POINTS),
            np.full(INTENT_POINTS, -10.0),
        ]
    )
    intents = [Intent(v, 0.0, 0.2, traj, speed_m_s=2.0, radius_m=0.5, priority=v) for v in ids]
    sub_cfg = BusConfig(mission, listen=(endpoint,), congestion=congestion)
    pub_cfg = BusConfig(mission, connect=(endpoint,), congestion=congestion)
    n_pub = min(publisher_sessions, n_vehicles)
    with contextlib.ExitStack() as stack:
        sub = stack.enter_context(ZenohStateBus(sub_cfg, [], clock, on_receive=recorder))
        pubs = [
            stack.enter_context(ZenohStateBus(pub_cfg, ids[i::n_pub], clock)) for i in range(n_pub)
        ]
        owner = [pubs[v % n_pub] for v in ids]
        # Wait (bounded) until the subscriber's routes reach every publisher.
        deadline = clock.now() + 10.0
        while clock.now() < deadline:
            for i, bus in enumerate(pubs):
                bus.publish(VehicleState(i, clock.now(), (0.0, 0.0, 0.0)))
            time.sleep(0.01)
            with recorder.lock:
                if np.all(recorder.per_vehicle[:n_pub] > 0):
                    break
        else:
            raise RuntimeError("subscriber never heard every publisher")
        time.sleep(0.2)
        with recorder.lock:
            recorder.latencies_s.clear()
            recorder.per_vehicle[:] = 0
        malformed_before = sub.counters["malformed"]
        sub.presence_events()

        period_s = 1.0 / rate_hz
        ticks = int(round(duration_s * rate_hz))
        sent = 0
        cpu0, t0 = time.process_time(), clock.now()
        for k in range(ticks):
            target = t0 + k * period_s
            delay = target - clock.now()
            if delay > 0:
                time.sleep(delay)
            for v in ids:
                now = clock.now()
                owner[v].publish(
                    VehicleState(v, now, (0.1 * k, float(v), -10.0), (2.0, 0.0, 0.0)), intents[v]
                )
                sent += 1
        wall_s = clock.now() - t0
        cpu_s = time.process_time() - cpu0

        # Drain: stop once all arrived or nothing new came for 0.5 s.
        drain_end = clock.now() + drain_s
        last, last_change = recorder.delivered(), clock.now()
        while recorder.delivered() < sent and clock.now() < drain_end:
            time.sleep(0.02)
            got = recorder.delivered()
            if got != last:
                last, last_change = got, clock.now()
            elif clock.now() - last_change > 0.5:
                break
        malformed = sub.counters["malformed"] - malformed_before
        # A publisher seen leaving mid-run means a lease expired under load (a false alarm).
        lease_expiries = sum(1 for e in sub.presence_events() if e.kind == "left")
    with recorder.lock:
        lat_ms = np.asarray(recorder.latencies_s) * 1e3
        per_vehicle_min = int(recorder.per_vehicle.min())
    delivered = int(lat_ms.size)
    return {
        "n_vehicles": n_vehicles,
        "rate_hz": rate_hz,
        "duration_s": duration_s,
        "congestion": congestion,
        "publisher_sessions": n_pub,
        "sent": sent,
        "delivered": delivered,
        "dropped": sent - delivered,
        "delivery_rate": delivered / sent if sent else 0.0,
        "latency_p50_ms": float(np.percentile(lat_ms, 50)) if delivered else None,
        "latency_p99_ms": float(np.percentile(lat_ms, 99)) if delivered else None,
        "latency_max_ms": float(lat_ms.max()) if delivered else None,
        "achieved_rate_hz": ticks / wall_s / 1.0 if wall_s > 0 else 0.0,
        "min_delivered_per_vehicle": per_vehicle_min,
        "malformed": malformed,
        "lease_expiries": lease_expiries,
        "cpu_share": cpu_s / wall_s if wall_s > 0 else 0.0,
    }


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--rate-hz", type=float, default=20.0)
    parser.add_argument("--duration-s", type=float, default=3.0)
    parser.add_argument("--publisher-sessions", type=int, nargs="+", default=[1])
    parser.add_argument(
        "--congestion", nargs="+", default=["block", "drop"], choices=["block", "drop"]
    )
    args = parser.parse_args(argv)

    results = []
    header = (
        f"{'vehicles':>8} {'pubs':>4} {'cc':>5} {'sent':>7} {'deliv':>7} {'drop':>5} "
        f"{'rate':>9} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'tick Hz':>7} {'cpu':>5}"
    )
    print(f"zenoh state bus, {args.rate_hz:g} Hz x {args.duration_s:g} s, {os.cpu_count()} CPUs")
    print(header)
    for n in args.vehicles:
        for sessions, cc in itertools.product(args.publisher_sessions, args.congestion):
            r = run(n, args.rate_hz, args.duration_s, cc, publisher_sessions=sessions)
            results.append(r)
            print(
                f"{n:>8} {r['publisher_sessions']:>4} {cc:>5} {r['sent']:>7} "
                f"{r['delivered']:>7} {r['dropped']:>5} {r['delivery_rate']:>9.4%} "
                f"{_fmt(r['latency_p50_ms'], '7.2f')} {_fmt(r['latency_p99_ms'], '7.2f')} "
                f"{_fmt(r['latency_max_ms'], '7.1f')} {r['achieved_rate_hz']:>7.2f} "
                f"{r['cpu_share']:>5.0%}",
                flush=True,
            )
    print(json.dumps({"bench": "statebus", "results": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
