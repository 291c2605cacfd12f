"""A TOML document read with its locations: `TableReader` takes a table's keys and values
(strings, numbers within their `Bound`, booleans) and turns every bad one into one
`MissionError` naming the file, the line, the table and the key (`Locator` finds the
line in the text).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path as FsPath
from typing import Any

from gcs.mission_model import (
    COORD,
    MAX_STRING,
    RANGES,
    Bound,
    MissionError,
    short_value,
)


class Locator:
    """Finds the line of a table or field in the TOML text, for error messages."""

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()

    def _headers(self, table: str) -> list[int]:
        pattern = re.compile(r"^\s*\[\[?\s*" + re.escape(table) + r"\s*\]\]?\s*(#.*)?$")
        return [i for i, ln in enumerate(self.lines) if pattern.match(ln)]

    def line(self, table: str | None, field_name: str | None = None, index: int = 0) -> int | None:
        start = 0
        if table and field_name:
            # an array of tables under a field: [[sitl.faults]]
            sub = self._headers(f"{table}.{field_name}")
            if sub:
                return sub[min(index, len(sub) - 1)] + 1
        if table:
            hits = self._headers(table)
            if hits:
                start = hits[min(index, len(hits) - 1)]
            elif field_name is None:
                return None
        if field_name is None:
            return start + 1
        fpat = re.compile(r"^\s*" + re.escape(field_name) + r"\s*=")
        for i in range(start, len(self.lines)):
            if i > start and table and re.match(r"^\s*\[", self.lines[i]):
                break
            if fpat.match(self.lines[i]):
                return i + 1
        return start + 1 if table else None


class TableReader:
    """Typed access to TOML tables with errors that say where."""

    def __init__(self, path: FsPath, text: str) -> None:
        self.path = path
        self.loc = Locator(text)

    def fail(self, message: str, table: str | None = None, field_name: str | None = None,
             index: int = 0, label: str | None = None) -> MissionError:
        return MissionError(message, path=str(self.path),
                            line=self.loc.line(table, field_name, index),
                            table=label or table, field_name=field_name)

    def table(self, doc: Mapping[str, Any], name: str, known: set[str]) -> Mapping[str, Any]:
        t = doc.get(name, {})
        if not isinstance(t, dict):
            raise self.fail(f"must be a table, got {type(t).__name__}", name)
        unknown = sorted(set(t) - known)
        if unknown:
            raise self.fail(f"unknown field (known: {', '.join(sorted(known))})", name, unknown[0])
        return t

    def entry(self, raw: Any, name: str, index: int, known: set[str]) -> str:
        """Check entry ``index`` of the array of tables ``[[name]]`` (a table, with only
        ``known`` keys) and return its label for later messages, ``[[name]] #n``."""
        label = f"[[{name}]] #{index + 1}"
        if not isinstance(raw, dict):
            raise self.fail("must be a table", name, index=index, label=label)
        unknown = sorted(set(raw) - known)
        if unknown:
            raise self.fail(f"unknown field (known: {', '.join(sorted(known))})", name,
                            unknown[0], index, label)
        return label

    def number(self, t: Mapping[str, Any], key: str, table: str, default: float | None = None,
               *, index: int = 0, label: str | None = None, bound: Bound | None = None) -> float:
        """``t[key]`` (or ``default``), which must lie in ``RANGES['table.key']``."""
        if key not in t:
            if default is None:
                raise self.fail("is required", table, key, index, label)
            return default
        problem = (bound or RANGES[f"{table}.{key}"]).problem(t[key])
        if problem:
            raise self.fail(problem, table, key, index, label)
        return float(t[key])

    def point(self, t: Mapping[str, Any], key: str, table: str, *, index: int = 0,
              label: str | None = None, required: bool = True,
              bound: Bound | None = None) -> tuple[float, float] | None:
        if key not in t:
            if required:
                raise self.fail("is required (write [x, y] in metres)", table, key, index, label)
            return None
        b = bound or RANGES.get(f"{table}.{key}", COORD)
        v = t[key]
        if not isinstance(v, list) or len(v) != 2:
            raise self.fail(f"must be [x, y] in metres, got {short_value(v)}", table, key, index,
                            label)
        if any(b.problem(c) for c in v):
            raise self.fail(f"must be [x, y] with each coordinate in {b.text()}, got "
                            f"{short_value(v)}", table, key, index, label)
        return (float(v[0]), float(v[1]))

    def string(self, t: Mapping[str, Any], key: str, table: str, default: str | None = None,
               *, choices: tuple[str, ...] | None = None, index: int = 0,
               label: str | None = None, max_len: int = MAX_STRING) -> str:
        if key not in t:
            if default is None:
                raise self.fail("is required", table, key, index, label)
            return default
        v = t[key]
        if not isinstance(v, str):
            raise self.fail(f"must be a string, got {short_value(v)}", table, key, index, label)
        if choices and v not in choices:
            raise self.fail(f"must be one of {', '.join(choices)}; got {short_value(v)}",
                            table, key, index, label)
        if len(v) > max_len:
            raise self.fail(f"must be at most {max_len} characters, got {len(v)}", table, key,
                            index, label)
        if "\x00" in v:
            raise self.fail("must not contain a NUL character", table, key, index, label)
        return v

    def boolean(self, t: Mapping[str, Any], key: str, table: str, default: bool, *,
                index: int = 0, label: str | None = None) -> bool:
        v = t.get(key, default)
        if not isinstance(v, bool):
            raise self.fail(f"must be true or false, got {short_value(v)}", table, key, index,
                            label)
        return v
