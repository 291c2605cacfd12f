"""Every figure follows one convention (gcs/plot.py): x east, y north up, "(m)", a legend
for start, goal, route, track and closest approach outside the map, vehicle ids, the
closest approach marked. Checked on the written images' pixels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gcs import sim
from gcs.cli.plan import plan_title
from gcs.plot import CLOSEST_COLOUR, map_axes, plan_figure, save, vehicle_colour
from planner.global_planners import PLANNERS
from planner.grid import load_map
from tests.images import load_rgb

REPO = Path(__file__).resolve().parents[2]
ARENA = REPO / "tests" / "data" / "movingai" / "arena.map"
TAB_RED, TAB_GREEN = (0.839, 0.153, 0.157), (0.173, 0.627, 0.173)
LEGEND = {"start", "goal", "planned route", "flown track", "closest approach"}


def pixel_of(grid, xy: tuple[float, float]) -> tuple[int, int]:
    """(row, column) of map point ``xy`` in a figure drawn on gcs.plot.map_axes(grid)."""
    fig, ax = map_axes(grid, "")
    fig.canvas.draw()
    x, y = ax.transData.transform(xy)
    height = fig.canvas.get_width_height()[1]
    import matplotlib.pyplot as plt

    plt.close(fig)
    return int(round(height - y)), int(round(x))


def near(rgb: np.ndarray, colour, tol: float = 0.03) -> np.ndarray:
    return np.abs(rgb - np.asarray(colour[:3])).max(axis=-1) < tol


def colour_at(rgb: np.ndarray, rc: tuple[int, int], colour, radius: int = 1,
              tol: float = 0.03) -> bool:
    r, c = rc
    return bool(near(rgb[r - radius:r + radius + 1, c - radius:c + radius + 1], colour,
                     tol).any())


@pytest.fixture(scope="module")
def plan_png(tmp_path_factory):
    grid = load_map(ARENA)
    planner = PLANNERS.create("jps-los")
    path = planner.plan(grid, (2, 2), (40, 40))
    out = tmp_path_factory.mktemp("plan") / "plan.png"
    fig, ax = plan_figure(grid, path, np.zeros((0, 2)), plan_title(str(ARENA), "jps-los", path))
    legend = ax.get_legend().get_window_extent(fig.canvas.get_renderer())
    map_box = ax.get_window_extent(fig.canvas.get_renderer())
    save(fig, out)
    return grid, path, load_rgb(out), legend, map_box


def test_plan_png_has_y_north_up(plan_png):
    """The start (2, 2) is south-west of the goal (40, 40): its green dot is lower on the
    image (a larger row) and further left than the red goal star."""
    _, _, rgb, _, _ = plan_png
    green = np.argwhere(near(rgb, TAB_GREEN)).mean(axis=0)
    red = np.argwhere(near(rgb, TAB_RED)).mean(axis=0)
    assert (green[0] > red[0] + 100, green[1] < red[1] - 100) == (True, True), (green, red)


def test_plan_png_shows_the_goal_star_at_the_goal(plan_png):
    grid, path, rgb, _, _ = plan_png
    assert colour_at(rgb, pixel_of(grid, tuple(path.waypoints_m[-1])), TAB_RED)


def test_plan_legend_is_outside_the_map(plan_png):
    _, _, _, legend, map_box = plan_png
    assert legend.x0 > map_box.x1


def test_plan_title_names_the_map():
    grid = load_map(ARENA)
    path = PLANNERS.create("jps").plan(grid, (2, 2), (40, 40))
    assert plan_title(str(ARENA), "jps", path).startswith("arena.map: jps, ")


@pytest.fixture(scope="module")
def sim_run():
    scenario = sim.load_scenario(REPO / "scenarios" / "crossing3_19.toml")
    return scenario, sim.simulate(scenario)


def test_sim_png_legend_ids_and_axes(sim_run):
    scenario, result = sim_run
    fig, ax = sim.png_figure(result, scenario)
    labels = {t.get_text() for t in ax.get_legend().get_texts()}
    ids = {t.get_text() for t in ax.texts}
    axes = (ax.get_xlabel(), ax.get_ylabel(), ax.yaxis_inverted())
    import matplotlib.pyplot as plt

    plt.close(fig)
    assert (LEGEND <= labels, {"1", "2", "3"} <= ids, axes) == \
        (True, True, ("x east (m)", "y north (m)", False))


def test_sim_png_marks_the_closest_approach_and_the_goals(sim_run, tmp_path):
    from gcs.plot import closest_of

    scenario, result = sim_run
    out = tmp_path / "sim.png"
    sim.plot_png(result, scenario, out)
    rgb = load_rgb(out)
    closest = closest_of(result.times_s, result.vehicle_ids, result.positions)
    goals = [colour_at(rgb, pixel_of(scenario.grid, v.goal_xy_m), vehicle_colour(k), 2)
             for k, v in enumerate(scenario.vehicles)]
    assert (colour_at(rgb, pixel_of(scenario.grid, closest.at_m), CLOSEST_COLOUR, 2),
            goals) == (True, [True] * len(goals))
    assert abs(closest.distance_m - result.min_separation_m) < 0.05


def test_sim_gif_draws_trails_and_goals(sim_run, tmp_path):
    """The first frame shows every goal star; the last frame shows each vehicle's trail
    (many more pixels of its colour than its disc alone in the first frame)."""
    scenario, result = sim_run
    out = tmp_path / "sim.gif"
    sim.plot_gif(result, scenario, out)
    gif = Image.open(out)
    frames = []
    for k in range(gif.n_frames):
        gif.seek(k)
        frames.append(np.asarray(gif.convert("RGB"), dtype=float) / 255)
    first, last = frames[0], frames[-1]
    trail = [(int(near(last, vehicle_colour(k), 0.08).sum()),
              int(near(first, vehicle_colour(k), 0.08).sum())) for k in range(3)]
    assert all(a > b + 200 for a, b in trail), trail
    assert len(frames) > 5


def test_run_trajectories_png_marks_closest_approach_and_goals(tmp_path):
    """swarm run --lockstep (fake vehicles over real UDP MAVLink): trajectories.png shows
    the red cross where report.json says the closest approach was, and each goal star."""
    from gcs.mission import load_mission
    from tests.gcs.test_run import swarm_run

    mission = load_mission(REPO / "examples" / "crossing3.toml")
    proc, report, _ = swarm_run(REPO / "examples" / "crossing3.toml", tmp_path / "out",
                                "--lockstep")
    assert proc.returncode == 0, proc.stderr[-2000:]
    rgb = load_rgb(tmp_path / "out" / "trajectories.png")
    at = tuple(report["swarm"]["closest_approach"]["at_xyz_m"][:2])
    goals = [colour_at(rgb, pixel_of(mission.grid, v.goal_m), vehicle_colour(k), 2)
             for k, v in enumerate(mission.vehicles)]
    assert (colour_at(rgb, pixel_of(mission.grid, at), CLOSEST_COLOUR, 2), goals) == \
        (True, [True] * len(goals))
