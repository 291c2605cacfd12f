"""A second OS process for the state-bus router test: an agent that echoes a neighbour.

It joins the bus as a zenoh client of a router and publishes vehicle ``--vehicle-id``
at 20 Hz. Once it hears vehicle ``--echo-of`` on the bus, its published position is
that vehicle's position plus 1 m north, with mode ``ECHO``: the parent process can
then tell that state flowed both ways through the router. Exits after ``--max-s``.
"""

from __future__ import annotations

import argparse
import sys
import time

from links.busconfig import BusConfig
from links.clock import MonotonicClock
from links.statebus import ZenohStateBus
from planner.types import VehicleState


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--mission", required=True)
    parser.add_argument("--connect", required=True, help="router endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--vehicle-id", type=int, required=True)
    parser.add_argument("--echo-of", type=int, required=True)
    parser.add_argument("--max-s", type=float, default=30.0)
    args = parser.parse_args(argv)

    clock = MonotonicClock()
    config = BusConfig(args.mission, mode="client", connect=(args.connect,))
    deadline = clock.now() + args.max_s
    with ZenohStateBus(config, [args.vehicle_id], clock) as bus:
        print("ready", flush=True)  # the parent waits for this line
        while clock.now() < deadline:
            heard = [
                n
                for n in bus.neighbours(args.vehicle_id)
                if n.state.vehicle_id == args.echo_of and not n.stale
            ]
            if heard:
                n, e, d = heard[0].state.position_ned_m
                own = VehicleState(args.vehicle_id, clock.now(), (n + 1.0, e, d), mode="ECHO")
            else:
                own = VehicleState(args.vehicle_id, clock.now(), (0.0, 0.0, 0.0), mode="WAITING")
            bus.publish(own)
            time.sleep(0.05)
    return 0


if __name__ == "__main__":
    sys.exit(main())
