"""``swarm experiment paper``: the report, the claims and the exit status."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import pytest

from gcs import experiment
from gcs.cli import experiment as experimentcmd
from gcs.plot import vehicle_colour
from tests.images import assert_png_shows


def args(tmp_path: Path, only: list[str] | None, seeds: int | None = None
         ) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    experimentcmd.add_arguments(parser)
    extra = [] if only is None else ["--only", *only]
    extra += [] if seeds is None else ["--seeds", str(seeds)]
    return parser.parse_args(["paper", "--out", str(tmp_path), *extra])


SUBSET = ["single_30", "headon_2", "crossing3_29"]


def test_a_subset_holds_the_papers_claims_and_shows_the_published_numbers(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A subset of the suite with the fewest seeds a sign test can decide with (about
    twenty seconds): with the rules the head-on and the 29 m crossing arrive without a
    violation or deadlock in every run and beat the paper's dwa-jps in every seed;
    JPS+LOS is the shortest and expands fewer nodes than A*. (Whether it also plans
    faster is a timing, reported but not asserted here; the exit status follows it.)"""
    import json

    status = experimentcmd.run(args(tmp_path, SUBSET, seeds=6))
    out = capsys.readouterr().out
    report = (tmp_path / "report.md").read_text()
    assert "| single_30 | jps-los |" in report and "| headon_2 | dwa-jps | 6 |" in report
    assert "| the upward option (head-on: one climbs over) | off (climb_m = 0" in report
    assert "| Eq. 6: V_safe with DS the closest distance between arc and obstacle | on |" \
        in report
    # each of the paper's figures has its plot beside its table
    assert "![Table II table2.png](table2.png)" in report
    assert "![Fig. 8 planners.png](planners.png)" in report
    # each figure at its size (inches x dpi) and a drawing, the maps with their tracks in
    # their vehicle colours (gcs.plot: a square map is 890 x 710 px at 100 dpi)
    first, second = vehicle_colour(0), vehicle_colour(1)
    for png, size, colours in (
            ("planners.png", (1540, 374), ()),
            ("table2.png", (1320, 396), ()),
            ("single_30.png", (890, 710), (first,)),
            ("headon_2-conflict.png", (890, 710), (first, second)),
            ("headon_2-dwa-jps.png", (890, 710), (first, second))):
        assert_png_shows(tmp_path / png, size, colours)
    results = json.loads((tmp_path / "results.json").read_text())
    claims = experiment.claims(results)
    multi = [(line, ok) for line, ok in claims if "with rules" in line]
    assert len(multi) == 2 and all(ok for _, ok in multi), out
    assert all("the rules do better (the rules are faster in 6, slower in 0 of 6" in line
               for line, _ in multi)
    planners = [line for line, _ in claims if "JPS+LOS route" in line]
    assert len(planners) == 1
    assert all("is the shortest" in line and "expands fewer" in line for line in planners)
    timing = [line for line, _ in claims if "plans" in line]
    assert len(timing) == 2 and "warm" in timing[0] and "first query" in timing[1]
    assert status == (0 if all(ok for _, ok in claims) else 1)


def test_every_published_number_is_in_the_report_beside_ours(tmp_path: Path) -> None:
    """Each number of gcs.paper_numbers appears, as printed there, in a row of the
    report's "paper (published)" column, with ours (or "-") beside it."""
    from gcs.paper_compare import _value, published_section
    from gcs.paper_numbers import DOUBTS, PUBLISHED

    results = {"planners": [{"map": "single_30", "planner": "jps", "length_m": 46.4,
                             "expanded_nodes": 42, "cold_ms": 0.7, "warm_ms": 0.03}],
               "single": [], "dynamic": [], "multi": [], "per_vehicle": []}
    md = "\n".join(published_section(results))
    assert "| quantity | subject | paper (published) | ours (measured) | note |" in md
    rows = [line.split(" | ") for line in md.splitlines() if line.startswith("| ")]
    for p in PUBLISHED:
        printed = "not transcribed" if p.value is None else _value(p.value, p.unit)
        match = [r for r in rows if r[0] == f"| {p.quantity}" and r[1] == p.subject]
        assert len(match) == 1, p
        assert match[0][2] == printed
    jps_length = next(r for r in rows if r[0] == "| route length" and r[1] == "JPS")
    assert jps_length[2:4] == ["49.85 m", "46.4 m"]
    assert "| expanded nodes | A* | 124.5 | - |" in md  # no A* run: nothing invented
    for _, text in DOUBTS:
        assert text in md
    assert len([p for p in PUBLISHED if p.ref == "Table II"]) == 18


def test_the_published_table_ii_numbers_are_the_papers() -> None:
    """The transcription itself: Table II's 10 m and average rows, Figs. 8, 9 and 11."""
    from gcs.paper_numbers import PUBLISHED

    value = {(p.ref, p.quantity, p.subject): p.value for p in PUBLISHED}
    assert value[("Table II", "flight time", "10 m, UAV 3, DWA-JPS")] == 12.8
    assert value[("Table II", "flight time", "38 m, UAV 2, Ours")] == 63.8
    assert value[("Table II", "flight time", "average, UAV 1, DWA-JPS")] == 39.0
    assert value[("Fig. 8", "route length", "JPS")] == 49.85
    assert value[("Fig. 8", "expanded nodes", "Ours, multi-obstacle")] == 128.5
    assert value[("Fig. 9b", "flown length (moving obstacles, 38 m)", "Ours")] == 63.28
    assert value[("Fig. 11", "expanded nodes, UAV 2", "DWA-JPS")] == 501.0


def _runs(mode: str, times: list[float], arrival: float = 1.0) -> list[dict[str, Any]]:
    return [{"scenario": "x", "mode": mode, "seed": k, "arrival_rate": arrival,
             "violations": 0, "deadlocked": 0, "static_contacts": 0, "obstacle_contacts": 0,
             "penalised_mean_time_s": t} for k, t in enumerate(times)]


@pytest.mark.parametrize(("rules", "base", "holds", "says"), [
    (_runs("conflict", [10.0] * 6), _runs("dwa-jps", [12.0] * 6), True, "do better"),
    # five seeds, all better: p = 2/32 = 0.0625, just outside; six: 2/64, just inside
    (_runs("conflict", [10.0] * 5), _runs("dwa-jps", [12.0] * 5), False, "no difference"),
    (_runs("conflict", [10.0] * 6), _runs("dwa-jps", [10.0] * 5 + [12.0]), False,
     "no difference"),  # one seed apart, the others tied: within the noise
    (_runs("conflict", [10, 12, 10, 12, 10, 12]), _runs("dwa-jps", [11.0] * 6), False,
     "no difference"),  # half the seeds each way
    (_runs("conflict", [13.0] * 6), _runs("dwa-jps", [12.0] * 6), False, "do WORSE"),
    (_runs("conflict", [10.0] * 6, arrival=0.5), _runs("dwa-jps", [12.0] * 6), False,
     "NOT all safe"),
])
def test_a_claim_holds_only_beyond_the_noise_and_the_command_says_so(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        rules: list[dict[str, Any]], base: list[dict[str, Any]], holds: bool,
        says: str) -> None:
    results = {"planners": [], "single": [], "multi": rules + base, "per_vehicle": [],
               "wall_s": 0.0, "seeds": len(rules)}
    monkeypatch.setattr(experimentcmd, "run_experiments", lambda out, names, seeds: results)
    assert experimentcmd.run(args(tmp_path, ["x"])) == (0 if holds else 1)
    captured = capsys.readouterr()
    assert ("claims do not hold" in captured.err) != holds
    (line,) = [ln for ln in captured.out.splitlines() if ln.startswith("- x:")]
    assert says in line
    assert (tmp_path / "report.md").exists()  # the report is written either way


def test_sign_test_exact_values() -> None:
    assert experiment.sign_test([1.0] * 6) == (6, 0, 0.03125)
    assert experiment.sign_test([1.0] * 5) == (5, 0, 0.0625)
    assert experiment.sign_test([1.0, -1.0, 0.0]) == (1, 1, 1.0)  # the tie is dropped
    assert experiment.sign_test([]) == (0, 0, 1.0)


def test_bad_seeds_give_one_line_and_exit_2(tmp_path: Path) -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "gcs", "experiment", "paper", "--out",
                           str(tmp_path / "o"), "--seeds", "0"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip().splitlines() == [
        "swarm experiment: error: --seeds must be a whole number >= 1, got 0"]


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
        pts = np.concatenate([np.linspace(a, b, 200) for a, b in zip(wp[:-1], wp[1:], strict=True)])
        gaps = np.hypot(*(pts - centre).T)
        k = int(np.argmin(gaps))
        assert gaps[k] < 0.25
        to_centre.append(float(np.sum(np.hypot(*np.diff(pts[:k + 1], axis=0).T))))
    assert len(to_centre) == 3 and max(to_centre) - min(to_centre) < 0.4


def test_fig7_is_measured_through_sitl_fake_with_a_real_z_error(tmp_path: Path) -> None:
    """Flown over UDP MAVLink to sitl_fake (take-off, climb, turns): the UAV arrives,
    the Z error is no longer 0 by construction but small (the autopilot holds its
    altitude), X and Y stay within a metre and a half of the planned route."""
    from gcs.paper_fig7 import fly_fig7

    (row,) = fly_fig7(experiment.SCENARIO_DIR / "single_38.toml", ("jps-los",), tmp_path)
    assert row["arrived"] and row["samples"] > 100
    assert 0.0 < row["max_z_m"] < 0.5
    assert row["max_x_m"] < 1.5 and row["max_y_m"] < 1.5
    assert_png_shows(tmp_path / "fig7-jps-los.png", (770, 660), ())


@pytest.mark.parametrize("ours, theirs, verdict", [
    ([1.0, 1.1, 1.2, 1.3, 1.4], [1.5, 1.6, 1.7, 1.8, 1.9], "faster"),
    ([1.5, 1.6, 1.7, 1.8, 1.9], [1.0, 1.1, 1.2, 1.3, 1.4], "slower"),
    # one sample of five inside the other's range: within noise, whatever the medians say
    ([1.0, 1.1, 1.2, 1.3, 1.55], [1.5, 1.6, 1.7, 1.8, 1.9], "no difference"),
])
def test_a_timing_claim_needs_samples_that_do_not_overlap(ours: list[float],
                                                          theirs: list[float],
                                                          verdict: str) -> None:
    from gcs.experiment import time_verdict

    said, why = time_verdict(ours, theirs)
    assert said == verdict
    assert ("p = 0.008" in why) == (verdict != "no difference")
