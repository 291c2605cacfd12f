"""`swarm check mission.toml`: validate the file and plan every route, without flying.

A vehicle with ``start = "current"`` has no route yet: where it starts is known only once
it reports its position to ``swarm run`` (`gcs.preflight` then checks that start and plans
its route). Its goal and everything else are checked here all the same."""

from __future__ import annotations

import argparse
import json
from typing import Any

from gcs.mission import load_mission
from gcs.routes import plan_routes

CURRENT_NOTE = ("start = current: known only after connecting; swarm run checks it is "
                "free, inside the map and has a route")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", help="mission file (TOML)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    routes = plan_routes(mission)
    vehicles: list[dict[str, Any]] = []
    for v in mission.vehicles:
        route = routes.get(v.vehicle_id)
        vehicles.append({
            "id": v.vehicle_id, "connection": v.connection,
            "start": "current" if v.start_m is None else list(v.start_m),
            "goal": list(v.goal_m),
            "route_length_m": round(route.length_m, 3) if route is not None else None,
            "waypoints": len(route.waypoints_m) if route is not None else None,
            "planning_time_s": route.planning_time_s if route is not None else None})
    summary = {
        "mission": mission.name,
        "map_cells": [mission.grid.width, mission.grid.height],
        "resolution_m": mission.grid.resolution_m,
        "planner": mission.planner,
        "start_tolerance_m": mission.start_tolerance_m,
        "vehicles": vehicles,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{args.mission}: ok — mission '{mission.name}', {len(mission.vehicles)} vehicles, "
              f"map {mission.grid.width} x {mission.grid.height} cells at "
              f"{mission.grid.resolution_m:g} m, planner {mission.planner}")
        for entry in vehicles:
            goal = entry["goal"]
            what = (f"route {entry['route_length_m']:.2f} m, {entry['waypoints']} waypoints"
                    if entry["route_length_m"] is not None
                    else f"goal {goal[0]:g},{goal[1]:g} m ok; {CURRENT_NOTE}")
            print(f"  vehicle {entry['id']}: {what} ({entry['connection']})")
    return 0
