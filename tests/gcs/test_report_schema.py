"""The reports hold to their documented schema (docs/report.schema.json, docs/report.md):
real reports of `swarm run --lockstep` (fake vehicles over real UDP MAVLink) and of
`swarm sim`, with the fields a reader needs (when, the separation threshold, radii,
start and goal) and their values rounded."""

from __future__ import annotations

import json
import re

import jsonschema
import pytest

from gcs.cli import main
from tests.gcs.test_run import REPO, swarm_run

SCHEMA = json.loads((REPO / "docs" / "report.schema.json").read_text())
DOC = (REPO / "docs" / "report.md").read_text()


def validator(kind: str) -> jsonschema.Draft202012Validator:
    """The schema restricted to one kind of report (``run`` or ``sim``)."""
    return jsonschema.Draft202012Validator({**SCHEMA, "oneOf": [{"$ref": f"#/$defs/{kind}"}]})


def errors(kind: str, report: dict) -> list[str]:
    return [f"{list(e.absolute_path)}: {e.message}" for e in validator(kind).iter_errors(report)]


def decimals(value: object, key: str = "") -> int:
    """The most decimals of any number in ``value`` (nested); degrees (keys ending in
    ``_deg``, 8 decimals: a millimetre) count as 2 fewer, so that one limit serves all."""
    if isinstance(value, dict):
        return max((decimals(v, k) for k, v in value.items()), default=0)
    if isinstance(value, list):
        return max((decimals(v, key) for v in value), default=0)
    if isinstance(value, float):
        text = repr(value)
        places = len(text.split(".")[1]) if "." in text and "e" not in text else 0
        return places - 2 if key.endswith("_deg") else places
    return 0


def test_the_schema_is_a_valid_2020_12_schema():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)


@pytest.fixture(scope="module")
def run_report(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("run") / "out"
    proc, report, _ = swarm_run(REPO / "examples" / "crossing3.toml", out, "--lockstep")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return report


@pytest.fixture(scope="module")
def sim_report(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("sim")
    assert main(["sim", str(REPO / "scenarios" / "crossing3_19.toml"), "--out", str(out)]) == 0
    (path,) = out.glob("*.json")
    return json.loads(path.read_text())


def test_a_swarm_run_report_validates(run_report):
    assert errors("run", run_report) == []


def test_a_swarm_sim_report_validates(sim_report):
    assert errors("sim", sim_report) == []


def test_a_report_missing_a_field_or_with_a_stray_one_is_refused(run_report):
    missing = {k: v for k, v in run_report.items() if k != "created_utc"}
    stray = {**run_report, "vehicles": [{**run_report["vehicles"][0], "colour": "red"}]}
    as_sim = errors("sim", run_report)  # the two kinds are told apart
    assert (bool(errors("run", missing)), bool(errors("run", stray)), bool(as_sim)) == \
        (True, True, True)


def test_run_report_carries_threshold_radii_start_goal_and_time(run_report):
    from gcs.mission import load_mission

    mission = load_mission(REPO / "examples" / "crossing3.toml")
    got = [(v["id"], v["radius_m"], tuple(v["start_m"]), tuple(v["goal_m"]))
           for v in run_report["vehicles"]]
    want = [(v.vehicle_id, v.radius_m, tuple(v.start_m), tuple(v.goal_m))
            for v in mission.vehicles]
    radii = sorted(v.radius_m for v in mission.vehicles)
    assert (got, run_report["swarm"]["separation_threshold_m"]) == (want, radii[0] + radii[1])
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", run_report["created_utc"])


def test_run_report_values_are_rounded(run_report):
    """Nothing past micro-units (e.g. setpoint jitter used to show 0.009999999999999967)."""
    assert decimals(run_report) <= 6


def test_sim_report_values_are_rounded(sim_report):
    assert decimals(sim_report) <= 6


def _fields(schema: dict) -> set[str]:
    names: set[str] = set()
    if isinstance(schema, dict):
        for k, v in schema.get("properties", {}).items():
            names.add(k)
            names |= _fields(v)
        for v in schema.values():
            if isinstance(v, (dict, list)):
                names |= _fields(v)
    elif isinstance(schema, list):
        for v in schema:
            names |= _fields(v)
    return names


def test_every_schema_field_is_documented():
    undocumented = sorted(f for f in _fields(SCHEMA) if f"`{f}`" not in DOC)
    assert undocumented == []
