"""Per-map planner tables kept on disk between runs (`planner.jps.TableStore`).

One ``.npz`` file per key in a directory the caller chooses; a key names the tables'
format and the map's content (`planner.jps.table_key`), so a changed map never reads
another's tables. Writes go to a temporary file renamed into place, so a reader never
sees half a file; an unreadable or damaged file counts as missing (the planner rebuilds
and writes it again).
"""

from __future__ import annotations

import logging
import os
import re
import tempfile
import zipfile
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)
_KEY = re.compile(r"^[A-Za-z0-9_.-]{1,200}$")


class DiskTableStore:
    """Tables as ``DIRECTORY/KEY.npz`` (the directory is created on first save)."""

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory)

    def _path(self, key: str) -> Path:
        if not _KEY.match(key):
            raise ValueError(f"table key {key!r} is not a plain file name")
        return self.directory / f"{key}.npz"

    def load(self, key: str) -> dict[str, np.ndarray] | None:
        path = self._path(key)
        try:
            with np.load(path, allow_pickle=False) as data:
                return {name: data[name] for name in data.files}
        except FileNotFoundError:
            return None
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            log.warning("ignoring the damaged planner table %s: %s", path, exc)
            return None

    def save(self, key: str, arrays: dict[str, np.ndarray]) -> None:
        path = self._path(key)
        tmp = None
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.directory, suffix=".tmp")
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **arrays)  # type: ignore[arg-type]
            os.replace(tmp, path)
            tmp = None
        except OSError as exc:  # a read-only or full disk costs speed, not the route
            log.warning("cannot keep the planner table %s: %s", path, exc)
        finally:
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)
