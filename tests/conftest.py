"""Shared fixtures: where the benchmark data lives (tests/data, inside the repository)."""

from __future__ import annotations

from pathlib import Path

import pytest

MOVINGAI = Path(__file__).resolve().parent / "data" / "movingai"


@pytest.fixture(scope="session")
def movingai_dir() -> Path:
    if not MOVINGAI.is_dir():
        pytest.fail(f"benchmark data not found at {MOVINGAI} (it ships with the repository)")
    return MOVINGAI
