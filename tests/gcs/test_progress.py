"""`swarm run`'s terminal output: the progress line stays compact (one cell per vehicle
up to three, counts past that, never over 120 characters, never "None"), the last line
is not printed twice, and the summary says in words what a run has no figure for."""

from __future__ import annotations

import argparse

import pytest

from gcs.cli.run import RunDisplay
from gcs.progress import MAX_LINE, progress_line, summary_line


def _event(n: int, *, t_s: float = 12.0, ids_from: int = 1, phase: str = "enroute",
           nearest: bool = True) -> dict:
    return {"event": "progress", "t_s": t_s, "vehicles": [
        {"id": ids_from + k, "phase": phase, "to_goal_m": 10.0 * (k + 1) + 0.25,
         "speed_m_s": 1.5 + 0.1 * k, "nearest_m": None,
         "nearest_now_m": (2.0 + max(k - 1, 0)) if nearest and n > 1 else None}
        for k in range(n)]}


@pytest.mark.parametrize("n", [1, 2, 3, 4, 8, 100, 1000])
def test_progress_line_fits_120_columns_and_never_says_none(n):
    line = progress_line(_event(n, ids_from=997, phase="connecting"))
    assert (len(line) <= MAX_LINE, "None" in line) == (True, False), line


def test_three_vehicles_get_a_cell_each():
    line = progress_line(_event(3))
    assert [f"v{k}" in line for k in (1, 2, 3)] == [True, True, True], line


def test_four_vehicles_are_counted_not_listed():
    line = progress_line(_event(4))
    assert ("4 vehicles: enroute 4" in line, "v3 enroute" in line) == (True, False), line


def test_the_closest_pair_now_is_named():
    line = progress_line(_event(8))
    assert "closest 2.00 m (v1-v2)" in line, line


def test_a_single_vehicle_has_no_closest_and_no_none():
    line = progress_line(_event(1))
    assert ("closest" in line, "None" in line) == (False, False), line


def test_the_final_repeated_progress_event_prints_once(capsys):
    display = RunDisplay(argparse.Namespace(json=False, quiet=False))
    for event in (_event(3, t_s=11.0), _event(3, t_s=12.0), _event(3, t_s=12.0)):
        display(event)
    lines = capsys.readouterr().out.splitlines()
    assert [line.startswith("t=  12.0 s") for line in lines] == [False, True], lines


def test_summary_of_a_single_unfinished_vehicle_says_why_figures_are_missing():
    swarm = {"arrived": 0, "vehicles": 1, "min_separation_m": None, "makespan_s": None,
             "separation_violations": 0, "static_contacts": 0, "geofence_exits": 0}
    line = summary_line("single", swarm, "out/report.json")
    assert ("None" in line, "n/a (one vehicle)" in line, "n/a (not all arrived)" in line) == \
        (False, True, True), line
