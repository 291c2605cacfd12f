"""The paper's published numbers, each with the table or figure it comes from.

"UAV swarm path planning with an improved Jump Point Search" publishes these figures;
``swarm experiment paper`` prints them in a column "paper (published)" beside ours
("ours (measured)"), matched by :attr:`Published.key` (see :mod:`gcs.paper_compare`).
They are transcribed as printed, including the ones that cannot be physically right
(:data:`DOUBTS` says which and why): a reproduction shows where it differs, it does
not correct the original.

Key grammar (resolved by :func:`gcs.paper_compare.measured`):

* ``flight_time:<scenario>:<mode>:<vehicle>`` one UAV's flight time (s);
* ``flight_time_mean:<mode>:<vehicle>`` that UAV's mean over the four Table II maps;
* ``plan:<scenario>:<planner>:<metric>`` global planning (metric ``time_ms``,
  ``length_m``, ``expanded``), the scenario's first vehicle;
* ``dyn:<scenario>:<planner>:<metric>`` one UAV flown among moving obstacles with that
  planner's route (``length_m`` flown, ``conflicts``: contacts when the obstacles are
  not avoided, i.e. where the route meets them);
* ``fleet:<scenario>:<mode>:<metric>`` (``mean_time_s``, ``mean_length_m`` over the
  arrived UAVs) and ``expanded:<scenario>:<mode>:<vehicle>`` (expansions of every
  route that vehicle flew, replans included);
* ``track:<scenario>:<axis>`` RMS tracking error along x, y or z (m);
* ``None``: no measurement of ours corresponds (said in the note).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Published:
    """One published number: where it is printed, what it measures, its value."""

    ref: str
    quantity: str
    subject: str
    value: float | None
    unit: str
    key: str | None
    note: str = ""


def _table2() -> list[Published]:
    rows = []
    # Table II: flight time per map and UAV, DWA-JPS vs Ours (the 19 m and 29 m rows are
    # not transcribed here yet; only the rows below are)
    printed = {
        10: {"dwa-jps": (12.5, 11.6, 12.8), "conflict": (9.3, 9.7, 9.5)},
        38: {"dwa-jps": (69.5, 70.5, 69.2), "conflict": (62.8, 63.8, 62.8)},
    }
    label = {"dwa-jps": "DWA-JPS", "conflict": "Ours"}
    for size, modes in printed.items():
        for mode, times in modes.items():
            for vid, value in enumerate(times, start=1):
                rows.append(Published(
                    "Table II", "flight time", f"{size} m, UAV {vid}, {label[mode]}", value,
                    "s", f"flight_time:crossing3_{size}:{mode}:{vid}"))
    mean = {"dwa-jps": (39.0, 39.5, 39.6), "conflict": (34.3, 34.2, 34.0)}
    for mode, times in mean.items():
        for vid, value in enumerate(times, start=1):
            rows.append(Published(
                "Table II", "flight time", f"average, UAV {vid}, {label[mode]}", value, "s",
                f"flight_time_mean:{mode}:{vid}",
                "the average row; the paper's text calls it \"38 m\""))
    return rows


def _fig8() -> list[Published]:
    algos = (("A*", "astar"), ("JPS", "jps"), ("Ours", "jps-los"))
    rows = []
    one = "the paper's one-obstacle layout; our 30 m map has seven obstacles"
    for (name, algo), ms, length, expanded in zip(
            algos, (1401.0, 1002.0, 885.0), (58.054, 49.85, 15.25), (124.5, 124.0, 122.5),
            strict=True):
        key = None if algo == "jps-los" else f"plan:single_30:{algo}"
        note = one if algo == "jps-los" else ""
        rows += [
            Published("Fig. 8", "planning (\"crossing\") time", name, ms, "ms",
                      key and f"{key}:time_ms", note),
            Published("Fig. 8", "route length", name, length, "m",
                      key and f"{key}:length_m", note),
            Published("Fig. 8", "expanded nodes", name, expanded, "",
                      key and f"{key}:expanded", note),
        ]
    multi = "Ours on the multi-obstacle layout"
    rows += [
        Published("Fig. 8", "planning (\"crossing\") time", "Ours, multi-obstacle", 1002.0,
                  "ms", "plan:single_30:jps-los:time_ms", multi),
        Published("Fig. 8", "route length", "Ours, multi-obstacle", 17.85, "m",
                  "plan:single_30:jps-los:length_m", multi),
        Published("Fig. 8", "expanded nodes", "Ours, multi-obstacle", 128.5, "",
                  "plan:single_30:jps-los:expanded", multi),
    ]
    return rows


def _fig9() -> list[Published]:
    rows = []
    for (name, algo), static_m, dynamic_m in zip(
            (("A*", "astar"), ("JPS", "jps"), ("Ours", "jps-los")),
            (63.2, 61.2, 59.2), (70.2, 68.2, 63.28), strict=True):
        rows.append(Published("Fig. 9a", "route length (static, 38 m)", name, static_m, "m",
                              f"plan:single_38:{algo}:length_m"))
        rows.append(Published("Fig. 9b", "flown length (moving obstacles, 38 m)", name,
                              dynamic_m, "m", f"dyn:dynamic_38:{algo}:length_m"))
    for name, algo, conflicts in (("A*", "astar", 2.0), ("JPS", "jps", 1.0)):
        rows.append(Published("Fig. 9b", "conflict points", name, conflicts, "",
                              f"dyn:dynamic_38:{algo}:conflicts",
                              "ours: contacts when the moving obstacles are not avoided"))
    return rows


def _fig11() -> list[Published]:
    label = {"dwa-jps": "DWA-JPS", "conflict": "Ours"}
    rows = []
    for mode, t, length, expanded in (("dwa-jps", 55.2, 55.3, 501.0),
                                      ("conflict", 49.8, 29.3, 324.0)):
        rows += [
            Published("Fig. 11", "average flight time (30 m, 3 UAVs)", label[mode], t, "s",
                      f"fleet:crossing3_30:{mode}:mean_time_s"),
            Published("Fig. 11", "average path length (30 m, 3 UAVs)", label[mode], length,
                      "m", f"fleet:crossing3_30:{mode}:mean_length_m"),
            Published("Fig. 11", "expanded nodes, UAV 2", label[mode], expanded, "",
                      f"expanded:crossing3_30:{mode}:2"),
        ]
    return rows


def _fig7() -> list[Published]:
    note = "quoted in the paper's text; the value is not transcribed into this repository"
    return [Published("Fig. 7", f"control error {axis.upper()} (38 m, one UAV)", "Ours",
                      None, "m", f"track:single_38:{axis}", note) for axis in "xyz"]


PUBLISHED: tuple[Published, ...] = tuple(_table2() + _fig8() + _fig9() + _fig11() + _fig7())

# Published numbers that cannot be right as printed, and why (shown under the tables).
DOUBTS: tuple[tuple[str, str], ...] = (
    ("Fig. 8", "JPS 49.85 m then 15.25 m after shortening between the same end points: an "
     "8-connected shortest path is at most sqrt(4 - 2 sqrt 2) = 1.082 times the "
     "any-angle one (about 8 % longer), so line of sight can shorten 49.85 m to no less "
     "than about 46 m; 15.25 m is a third of it."),
    ("Fig. 8", "A* 58.054 m vs JPS 49.85 m: both return a shortest 8-connected path on the "
     "same grid, so their lengths must be equal (ours are); so must 63.2 vs 61.2 m in "
     "Fig. 9a."),
    ("Fig. 8", "JPS 124.0 vs A* 124.5 expanded nodes: JPS expands only jump points, "
     "typically a small fraction of A*'s expansions (ours: see the table); nearly equal "
     "counts suggest the paper counts something else (e.g. cells on the path)."),
    ("Fig. 8", "planning times of about a second on a 30 m map are three orders of "
     "magnitude above ours; we compare orderings, not milliseconds."),
)
