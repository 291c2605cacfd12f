"""``swarm experiment paper``: the report, the claims and the exit status."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import pytest

from gcs import experiment
from tests.images import assert_png_shows


def args(tmp_path: Path, only: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    experiment.add_arguments(parser)
    extra = [] if only is None else ["--only", *only]
    return parser.parse_args(["paper", "--out", str(tmp_path), *extra])


def test_every_scenario_holds_the_papers_claims(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The whole suite (about half a minute): with the rules every multi-UAV scenario
    arrives without a violation or deadlock and does no worse than dwa-jps; JPS+LOS is
    the shortest and JPS expands fewer nodes than A*. (Whether JPS+LOS also plans faster
    than A* is a timing, reported but not asserted here; the exit status follows it.)"""
    import json

    status = experiment.run(args(tmp_path, None))
    out = capsys.readouterr().out
    report = (tmp_path / "report.md").read_text()
    assert "| single_30 | jps-los |" in report and "| headon_2 | dwa-jps |" in report
    # each figure at its size (inches x 110 dpi) and a drawing, the maps with their tracks
    # (tab20 colours: one vehicle draws tab20(0), two draw tab20(0) and tab20(1.0))
    tab20 = plt.cm.tab20
    for png, size, colours in (
            ("planners.png", (1210, 374), ()),
            ("single_30.png", (770, 770), (tab20(0.0),)),
            ("headon_2-conflict.png", (770, 770), (tab20(0.0), tab20(1.0))),
            ("headon_2-dwa-jps.png", (770, 770), (tab20(0.0), tab20(1.0))),
            ("dynamic_38-tracking.png", (770, 660), ())):
        assert_png_shows(tmp_path / png, size, colours)
    claims = experiment._claims(json.loads((tmp_path / "results.json").read_text()))
    multi = [(line, ok) for line, ok in claims if "with rules" in line]
    assert len(multi) == len(experiment.MULTI) and all(ok for _, ok in multi), out
    planners = [line for line, _ in claims if "JPS+LOS route" in line]
    assert len(planners) == 2
    assert all("is the shortest" in line and "expands fewer" in line for line in planners)
    assert status == (0 if all(ok for _, ok in claims) else 1)


def _multi(mode: str, makespan: float, arrival: float = 1.0) -> dict[str, Any]:
    return {"scenario": "x", "mode": mode, "arrival_rate": arrival, "violations": 0,
            "deadlocked": 0, "static_contacts": 0, "obstacle_contacts": 0,
            "makespan_s": makespan, "sum_path_length_m": 10.0}


@pytest.mark.parametrize(("rows", "holds"), [
    ([_multi("conflict", 10.0), _multi("dwa-jps", 12.0)], True),
    ([_multi("conflict", 13.0), _multi("dwa-jps", 12.0)], False),  # rules slower
    ([_multi("conflict", 10.0, arrival=0.5), _multi("dwa-jps", 12.0)], False),
])
def test_a_claim_that_does_not_hold_fails_the_command(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        rows: list[dict[str, Any]], holds: bool) -> None:
    results = {"planners": [], "single": [], "multi": rows, "per_vehicle": [], "wall_s": 0.0}
    monkeypatch.setattr(experiment, "run_experiments", lambda out, names: results)
    assert experiment.run(args(tmp_path, ["x"])) == (0 if holds else 1)
    err = capsys.readouterr().err
    assert ("claims do not hold" in err) != holds
    assert (tmp_path / "report.md").exists()  # the report is written either way


@pytest.mark.parametrize("name", ["crossing3_29", "crossing3_30", "crossing3_38"])
def test_the_three_uavs_reach_the_intersection_together(name: str) -> None:
    """Each planned route passes through the map's centre, the same distance (within a
    vehicle radius) from its start: flown at one speed, the three would meet there."""
    import numpy as np

    from gcs.sim import load_scenario, plan_routes

    sc = load_scenario(experiment.SCENARIO_DIR / f"{name}.toml")
    centre = np.array(sc.grid.size_m) / 2.0
    to_centre = []
    for path in plan_routes(sc)[0].values():
        wp = np.asarray(path.waypoints_m)[:, :2]
        pts = np.concatenate([np.linspace(a, b, 200) for a, b in zip(wp[:-1], wp[1:])])
        gaps = np.hypot(*(pts - centre).T)
        k = int(np.argmin(gaps))
        assert gaps[k] < 0.25
        to_centre.append(float(np.sum(np.hypot(*np.diff(pts[:k + 1], axis=0).T))))
    assert len(to_centre) == 3 and max(to_centre) - min(to_centre) < 0.4
