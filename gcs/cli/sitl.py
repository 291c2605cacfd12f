"""`swarm sitl`: simulated vehicles for any MAVLink client (`sitl_fake`), laid out by hand
(``--vehicles N --port P``: vehicle i on P+i, system id i+1, east = i x spacing) or by a
mission (``--mission MISSION.toml``).

With ``--mission`` each vehicle spawns at its mission start, with its mission id as system
id, listening on the port its ``connection`` names: ``udpout:127.0.0.1:PORT`` on the GCS
side means the simulated vehicle listens on 127.0.0.1:PORT. So ``swarm run`` against it
passes the pre-flight position check (`gcs.preflight`) with nothing edited. A vehicle with
``start = "current"`` spawns where ``--spacing`` puts vehicle k by default. A geographic
mission (``[map] geo_origin``) puts the shared LOCAL_NED origin there (instead of
``--home``), at ``[sitl] home``'s altitude. The mission is
read here, in `gcs`; `sitl_fake` is handed plain numbers (it must not import `gcs`).
"""

from __future__ import annotations

import argparse
from typing import Any

from gcs.mission import Mission, MissionError, load_mission
from sitl_fake import cli as sitl_cli

LOOPBACK = ("127.0.0.1", "localhost")


def add_arguments(p: argparse.ArgumentParser) -> None:
    sitl_cli.add_arguments(p)
    p.add_argument("--mission", metavar="MISSION.toml", help="spawn one vehicle per "
                   "[[vehicles]] table at its start, with its id as system id and the port of "
                   "its connection (udpout:127.0.0.1:PORT); replaces --vehicles and --port")


def mission_layout(mission: Mission, spacing_m: float) -> dict[str, Any]:
    """``ports``, ``system_ids`` and ``starts_ned`` for `sitl_fake.cli.run` from a mission
    whose vehicles each reach 127.0.0.1 on a port of their own (MissionError otherwise)."""
    ports: dict[int, int] = {}
    for k, v in enumerate(mission.vehicles):
        scheme, _, rest = v.connection.partition(":")
        host, _, port = rest.rpartition(":")
        where: dict[str, Any] = dict(path=str(mission.path), table=f"[[vehicles]] #{k + 1}",
                                     field_name="connection")
        if scheme != "udpout" or host not in LOOPBACK:
            raise MissionError(f"vehicle {v.vehicle_id}: swarm sitl --mission serves vehicles "
                               "the GCS reaches as udpout:127.0.0.1:PORT, not "
                               f"{v.connection!r}", **where)
        other = next((vid for vid, p in ports.items() if p == int(port)), None)
        if other is not None:
            raise MissionError(f"vehicle {v.vehicle_id}: port {port} is vehicle {other}'s "
                               "too; a simulated vehicle needs a port of its own", **where)
        ports[v.vehicle_id] = int(port)
    return {"ports": list(ports.values()), "system_ids": list(ports),
            "starts_ned": mission.sitl_starts_ned(spacing_m)}


def run(args: argparse.Namespace) -> int:
    if args.mission is None:
        return sitl_cli.run(args)
    mission = load_mission(args.mission)
    if mission.geo_origin is not None:
        args.home = ",".join(repr(x) for x in mission.sitl_home)
    try:
        spacing_m = float(args.spacing)
    except ValueError:
        spacing_m = float("nan")  # refused by sitl_fake's own check, with its message
    return sitl_cli.run(args, **mission_layout(mission, spacing_m))
