"""Shared fixtures: where the benchmark data lives (tests/data, inside the repository);
the planner kernels compiled once before the session (see pytest_configure)."""

from __future__ import annotations

from pathlib import Path

import pytest

MOVINGAI = Path(__file__).resolve().parent / "data" / "movingai"


@pytest.fixture(scope="session")
def movingai_dir() -> Path:
    if not MOVINGAI.is_dir():
        pytest.fail(f"benchmark data not found at {MOVINGAI} (it ships with the repository)")
    return MOVINGAI


def pytest_configure(config: pytest.Config) -> None:
    """Compile the planner kernels once, into numba's on-disk cache, before any test runs:
    with pytest-xdist in the controller, before the workers start, so that the workers
    and the `swarm` subprocesses the tests start load them instead of each compiling the
    same kernels again on a fresh clone (a minute of CPU per process)."""
    if hasattr(config, "workerinput"):  # an xdist worker: the controller did it
        return
    from planner.warmup import warm_up

    warm_up()
