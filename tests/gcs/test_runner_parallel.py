"""MissionRunner._parallel: what a failing vehicle's stage turns into."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from gcs.runner import MissionAborted, MissionRunner
from links.clock import MonotonicClock
from links.errors import GcsConflict, LinkError


def runner(launched: bool) -> MissionRunner:
    r = MissionRunner.__new__(MissionRunner)
    r.options = SimpleNamespace(lockstep=False)  # type: ignore[assignment]
    r.clock = MonotonicClock()
    r.records = {1: SimpleNamespace(phase="connecting", error=None),  # type: ignore[assignment]
                 2: SimpleNamespace(phase="connecting", error=None)}
    r._launched = launched
    return r


def stage(error: Exception):  # type: ignore[no-untyped-def]
    def fn(vid: int) -> None:
        if vid == 2:
            raise error
    return fn


@pytest.mark.parametrize("launched", [False, True])
def test_another_gcs_met_while_getting_ready_stays_a_conflict(launched: bool) -> None:
    """Another GCS commanding vehicle 2 while the vehicles get ready (nothing armed):
    the stage raises the conflict itself (the runner then refuses, exit 2, no safe
    stop) and the vehicle is not marked failed; after launch it is marked failed."""
    r = runner(launched)
    fleet = SimpleNamespace(links={1: object(), 2: object()})
    with pytest.raises(GcsConflict, match="vehicle 2: another GCS"):
        r._parallel(stage(GcsConflict("another GCS (system 255) is commanding")),
                    fleet)  # type: ignore[arg-type]
    assert r.records[2].phase == ("failed" if launched else "connecting")
    assert r.records[1].phase == "connecting"


def test_any_other_link_failure_aborts_the_mission() -> None:
    r = runner(False)
    fleet = SimpleNamespace(links={1: object(), 2: object()})
    with pytest.raises(MissionAborted, match="vehicle 2: no heartbeat"):
        r._parallel(stage(LinkError("no heartbeat")), fleet)  # type: ignore[arg-type]
    assert r.records[2].phase == "failed"
