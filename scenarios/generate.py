"""Writes the experiment scenarios (mission TOML files) into this directory.

The paper's maps are described only in words (sizes, "static obstacles", three UAVs
crossing), so these are rebuilt as closely as the text allows: same map sizes, block
obstacles, the same encounter geometries. Run ``python scenarios/generate.py`` to
rebuild them; the files are committed so that runs are reproducible without it.
"""

from __future__ import annotations

import math
import random
from pathlib import Path

HERE = Path(__file__).resolve().parent

LIMITS = """[limits]
max_speed_m_s = 1.5
max_accel_m_s2 = 2.0
max_yaw_rate_rad_s = 1.5
max_climb_m_s = 1.0
"""

MAPS: dict[int, list[str]] = {
    10: ['{ box = [2, 7, 3.5, 8.5] }', '{ box = [6.5, 1.5, 8, 3] }'],
    19: ['{ box = [3, 3, 6, 6] }', '{ box = [13, 3, 16, 6] }', '{ box = [3, 13, 6, 16] }',
         '{ box = [13, 13, 16, 16] }'],
    29: ['{ box = [4, 4, 9, 9] }', '{ box = [20, 4, 25, 9] }', '{ box = [4, 20, 9, 25] }',
         '{ box = [20, 20, 25, 25] }', '{ center = [14.5, 5], radius_m = 1.5 }'],
    30: ['{ box = [5, 3, 8, 14] }', '{ box = [12, 10, 16, 13] }', '{ box = [12, 17, 15, 27] }',
         '{ box = [19, 4, 23, 11] }', '{ box = [20, 15, 27, 18] }',
         '{ center = [8, 21], radius_m = 2.5 }', '{ box = [23, 22, 26, 28] }'],
    38: ['{ box = [4, 4, 9, 12] }', '{ box = [13, 2, 16, 10] }', '{ box = [20, 6, 27, 9] }',
         '{ box = [30, 3, 34, 13] }', '{ box = [5, 17, 12, 20] }', '{ box = [16, 14, 19, 24] }',
         '{ box = [23, 15, 31, 18] }', '{ center = [8, 29], radius_m = 3 }',
         '{ box = [14, 29, 24, 32] }', '{ box = [28, 23, 31, 34] }'],
}


# The three-way crossings (29, 30 and 38 m): UAV 1 west to east and UAV 2 south to north
# through the map's centre, UAV 3 from north-north-east to south-south-west through it
# (direction (a, 1), a = 9/26), all three starting the same distance from the centre, so
# that flown at one speed they reach it together (Table II, Figs. 11 and 12). The blocks
# of MAPS that lie on those three lines are left out and CROSSING_EXTRA put beside them.
CROSSING_SLOPE = 9.0 / 26.0
CROSSING_EXTRA: dict[int, list[str]] = {
    29: [],
    30: ['{ box = [5, 3, 8, 12] }', '{ box = [17, 8, 19, 12] }', '{ box = [10, 18, 13, 26] }',
         '{ box = [21, 16.5, 27, 19] }'],
    38: ['{ box = [12, 21, 16, 25] }', '{ box = [22, 11, 27, 15] }', '{ box = [8, 13, 14, 16] }',
         '{ box = [25, 24, 27, 28] }'],
}


def _shape(spec: str):  # type: ignore[no-untyped-def]
    import re

    from shapely.geometry import Point, box

    nums = [float(x) for x in re.findall(r"-?\d+\.?\d*", spec)]
    return box(*nums) if "box" in spec else Point(nums[0], nums[1]).buffer(nums[2])


def crossing(size: int, edge_m: float = 1.5) -> tuple[list[str], list[tuple[float, float]],
                                                      list[tuple[float, float]]]:
    """Obstacles, starts and goals of the three-way crossing on the ``size`` m map."""
    from shapely.geometry import LineString

    m = size / 2.0
    d = m - edge_m
    n = math.hypot(CROSSING_SLOPE, 1.0)
    ux, uy = CROSSING_SLOPE / n, 1.0 / n
    starts = [(edge_m, m), (m, edge_m), (m + d * ux, m + d * uy)]
    goals = [(size - edge_m, m), (m, size - edge_m), (m - d * ux, m - d * uy)]
    lines = [LineString([s, g]) for s, g in zip(starts, goals, strict=True)]
    kept = [o for o in MAPS[size] if all(_shape(o).distance(ln) >= 1.5 for ln in lines)]
    extra = CROSSING_EXTRA[size]
    assert all(_shape(o).distance(ln) >= 1.5 for o in extra for ln in lines)
    return kept + extra, starts, goals


def header(name: str, comment: str, size: float, obstacles: list[str], time_limit_s: float,
           extra: str = "") -> str:
    obs = ",\n  ".join(obstacles)
    obs_line = f"obstacles = [\n  {obs},\n]\n" if obstacles else ""
    return (f"# {comment}\n[mission]\nname = \"{name}\"\ntime_limit_s = {time_limit_s:g}\n"
            f"arrival_radius_m = 0.3\n\n[map]\nsize_m = [{size:g}, {size:g}]\n"
            f"resolution_m = 0.5\n{obs_line}\n{LIMITS}\n[planner]\nname = \"jps-los\"\n"
            f"margin_m = 0.3\n{extra}")


def vehicle(vid: int, start: tuple[float, float], goal: tuple[float, float],
            radius_m: float = 0.4, altitude_m: float = 5.0) -> str:
    return (f"\n[[vehicles]]\nid = {vid}\nstart = [{start[0]:.2f}, {start[1]:.2f}]\n"
            f"goal = [{goal[0]:.2f}, {goal[1]:.2f}]\naltitude_m = {altitude_m:g}\n"
            f"radius_m = {radius_m:g}\n")


def write(name: str, text: str) -> None:
    (HERE / f"{name}.toml").write_text(text)


def main() -> None:
    # single UAV, static obstacles (planner comparison, tracking error)
    write("single_30", header("single_30", "One UAV across the 30 x 30 m map with static "
                              "obstacles.", 30, MAPS[30], 120)
          + vehicle(1, (1.5, 1.5), (28.5, 28.5)))
    write("single_38", header("single_38", "One UAV across the 38 x 38 m map with static "
                              "obstacles.", 38, MAPS[38], 150)
          + vehicle(1, (1.5, 1.5), (36.5, 36.5)))
    # dynamic obstacles on the 38 m map: two crossing at constant velocity, one patrolling
    dyn = """
[[obstacles]]
id = "crosser1"
start = [12, 36]
velocity_m_s = [0.15, -0.45]
radius_m = 0.6

[[obstacles]]
id = "crosser2"
start = [36, 21]
velocity_m_s = [-0.5, 0.0]
radius_m = 0.6

[[obstacles]]
id = "patrol"
start = [20, 11.5]
waypoints = [[36, 11.5]]
speed_m_s = 0.8
radius_m = 0.6
"""
    write("dynamic_38", header("dynamic_38", "One UAV on the 38 x 38 m map with moving "
                               "obstacles (two at constant velocity, one patrolling).", 38,
                               MAPS[38], 150)
          + vehicle(1, (1.5, 1.5), (36.5, 36.5)) + dyn)
    # local conflicts
    write("headon_2", header("headon_2", "Two UAVs head-on on one line (the local conflict).",
                             24, [], 60)
          + vehicle(1, (2, 6), (22, 6)) + vehicle(2, (22, 6), (2, 6)))
    write("overtaking_2", header("overtaking_2", "UAV 2 stops on UAV 1's line ahead of it: "
                                 "1 must overtake the slower (then hovering) vehicle.", 30,
                                 [], 60)
          + vehicle(1, (2, 8), (28, 8)) + vehicle(2, (8, 8), (15, 8)))
    # three UAVs crossing (Table II maps; 19 and 29 are also the crossing figures)
    for size in (10, 19):
        m = size / 2.0
        e = 1.0 if size <= 10 else 1.5
        text = header(f"crossing3_{size}", f"Three UAVs whose routes cross in the middle of "
                      f"the {size} x {size} m map.", size, MAPS[size], 60 + 3 * size)
        text += vehicle(1, (e, m), (size - e, m))
        text += vehicle(2, (m, e), (m, size - e))
        text += vehicle(3, (size - e, size - e - 0.5), (e, e + 0.5))
        write(f"crossing3_{size}", text)
    for size in (29, 30, 38):  # the three meet at the centre (30: Fig. 11)
        obstacles, starts, goals = crossing(size)
        text = header(f"crossing3_{size}", f"Three UAVs reaching the centre of the {size} x "
                      f"{size} m map together (from the west, south and north-north-east).",
                      size, obstacles, 60 + 3 * size)
        for k, (s, g) in enumerate(zip(starts, goals, strict=True)):
            text += vehicle(k + 1, s, g)
        write(f"crossing3_{size}", text)
    # antipodal circles
    for n in (8, 16, 32, 64):
        radius = max(8.0, 0.4 * n)
        size = 2 * radius + 6
        c = size / 2
        text = header(f"antipodal_{n}", f"{n} UAVs on a circle of radius {radius:g} m swap "
                      "with the one opposite (antipodal).", size, [], 60 + 3 * radius)
        for k in range(n):
            a = 2 * math.pi * k / n
            s = (c + radius * math.cos(a), c + radius * math.sin(a))
            g = (c - radius * math.cos(a), c - radius * math.sin(a))
            text += vehicle(k + 1, s, g)
        write(f"antipodal_{n}", text)
    # random crossings among obstacles (seeded)
    rng = random.Random(7)
    text = header("random_12", "Twelve UAVs between random points on the 38 x 38 m map "
                  "(seed 7): random crossings among static obstacles.", 38, MAPS[38], 200)
    from shapely.geometry import Point, box

    blocks = [box(4, 4, 9, 12), box(13, 2, 16, 10), box(20, 6, 27, 9), box(30, 3, 34, 13),
              box(5, 17, 12, 20), box(16, 14, 19, 24), box(23, 15, 31, 18),
              Point(8, 29).buffer(3), box(14, 29, 24, 32), box(28, 23, 31, 34)]
    taken: list[tuple[float, float]] = []

    def free_point() -> tuple[float, float]:
        while True:
            p = (rng.uniform(1.5, 36.5), rng.uniform(1.5, 36.5))
            if all(b.distance(Point(p)) > 1.2 for b in blocks) and all(
                    math.dist(p, q) > 2.5 for q in taken):
                taken.append(p)
                return p

    for k in range(12):
        s = free_point()
        g = free_point()
        text += vehicle(k + 1, s, g)
    write("random_12", text)


if __name__ == "__main__":
    main()
