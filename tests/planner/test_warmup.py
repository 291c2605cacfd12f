"""planner.warmup: every kernel a mission uses is compiled by the warm-up, before flight."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import planner.warmup as warmup

REPO = Path(__file__).resolve().parents[2]

# In a fresh process: warm up, note every kernel's signatures, then plan and simulate
# real missions; print the signatures compiled (or loaded) after the warm-up.
AFTER_WARM_UP = """
import json, sys
from planner import warmup
warmup.warm_up()
needed = warmup.compilation_needed()
def sigs():
    return {f"{d.__module__}.{d.__name__}": set(map(str, d.signatures))
            for d in warmup.kernels()}
before = sigs()
from gcs.mission import load_mission
from gcs.routes import plan_routes
from gcs.sim import load_scenario, simulate
for path in sys.argv[1:]:
    plan_routes(load_mission(path))
    simulate(load_scenario(path))
new = {k: sorted(v - before[k]) for k, v in sigs().items() if v - before[k]}
print(json.dumps({"failures": warmup.failures, "needed_after": needed, "new": new}))
"""


def test_a_mission_compiles_nothing_the_warm_up_did_not() -> None:
    missions = [REPO / "examples" / "crossing3.toml", REPO / "scenarios" / "headon_2.toml"]
    proc = subprocess.run([sys.executable, "-c", AFTER_WARM_UP, *map(str, missions)],
                          capture_output=True, text=True, cwd=REPO, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.splitlines()[-1])
    assert out["failures"] == []  # every stage ran (no planner API changed under it)
    assert out["new"] == {}, "compiled after the warm-up (add them to planner/warmup.py)"
    assert out["needed_after"] is False  # every kernel of planner/ is covered


def test_an_empty_cache_needs_compiling(tmp_path: Path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, "-c", "from planner import warmup; "
         "print(len(warmup.kernels()), warmup.compilation_needed())"],
        capture_output=True, text=True, cwd=REPO, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    count, needed = proc.stdout.split()
    assert int(count) > 20 and needed == "True"


@pytest.mark.parametrize("needed", [True, False])
def test_the_message_is_printed_only_when_compiling(monkeypatch: pytest.MonkeyPatch,
                                                    needed: bool) -> None:
    monkeypatch.setattr(warmup, "_done", False)
    monkeypatch.setattr(warmup, "compilation_needed", lambda: needed)
    said: list[str] = []
    assert warmup.warm_up(said.append) is needed
    assert said == ([warmup.MESSAGE] if needed else [])
    # once per process
    assert warmup.warm_up(said.append) is False
    assert said.count(warmup.MESSAGE) == int(needed)
