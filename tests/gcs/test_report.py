"""report.json is always JSON: no NaN or Infinity, whatever the numbers that fed it."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

from gcs.report import json_safe


def strict_loads(text: str) -> Any:
    def refuse(name: str) -> Any:
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_json_safe_turns_every_non_finite_number_into_null() -> None:
    raw = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": (np.float64("nan"), 2),
           "d": {"e": np.float32(3.0), "f": np.int64(4), 5: None}, "g": "NaN"}
    with pytest.raises(ValueError):
        strict_loads(json.dumps(raw, default=float))  # what the report used to write
    safe = json_safe(raw)
    back = strict_loads(json.dumps(safe, allow_nan=False))
    assert back == {"a": None, "b": [None, None, 1.5], "c": [None, 2],
                    "d": {"e": 3.0, "f": 4, "5": None}, "g": "NaN"}


def test_the_report_does_not_import_the_runner() -> None:
    """The runner imports the report, never the other way round (not even for types)."""
    import ast
    from pathlib import Path

    import gcs.report

    tree = ast.parse(Path(gcs.report.__file__).read_text())
    modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not {m for m in modules if m and m.startswith("gcs.run")}
