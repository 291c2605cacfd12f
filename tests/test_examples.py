"""The runnable example of the Python API (examples/api_example.py) runs as documented:
it plans, flies crossing3 in lockstep over real UDP MAVLink to sitl_fake, and writes a
report that says every vehicle arrived."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_api_example_flies_and_writes_its_report(tmp_path):
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "api_example.py"),
                           str(REPO / "examples" / "crossing3.toml"), str(tmp_path)],
                          capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    lines = proc.stdout.splitlines()
    assert (report["swarm"]["arrived"], report["clock"],
            sum(line.startswith("vehicle ") for line in lines)) == (3, "lockstep", 3)
    assert lines[-1].startswith("3/3 arrived")


def _toml_blocks(doc: Path) -> list[str]:
    parts = doc.read_text().split("```toml\n")[1:]
    return [p.split("```", 1)[0] for p in parts]


def test_the_px4_and_ardupilot_missions_of_the_docs_load(tmp_path):
    """docs/px4-ardupilot.md's PX4 mission, and its ArduPilot vehicles on the same map,
    pass the mission checks (URLs, ids, geo_origin), with starts where the vehicles are."""
    from gcs.mission import load_mission

    px4, ardupilot = _toml_blocks(REPO / "docs" / "px4-ardupilot.md")[:2]
    head = px4.split("[[vehicles]]", 1)[0]
    loaded = []
    for k, text in enumerate((px4, head + ardupilot)):
        path = tmp_path / f"m{k}.toml"
        path.write_text(text)
        m = load_mission(path)
        loaded.append((m.geo_origin is not None, [v.connection for v in m.vehicles],
                       m.current_starts))
    assert loaded == [
        (True, ["udpin:127.0.0.1:14540", "udpin:127.0.0.1:14541"], (1, 2)),
        (True, ["tcp:127.0.0.1:5760", "tcp:127.0.0.1:5770"], (1, 2))]
