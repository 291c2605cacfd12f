"""gcs.table_store: JPS+ tables kept on disk, keyed by the map's content."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.table_store import DiskTableStore
from planner.grid import load_movingai
from planner.jps import JpsPlanner, table_key

MAPS = Path(__file__).resolve().parents[1] / "data" / "movingai"


class CountingStore(DiskTableStore):
    def __init__(self, directory: Path) -> None:
        super().__init__(directory)
        self.hits = self.misses = 0

    def load(self, key: str) -> dict[str, np.ndarray] | None:
        got = super().load(key)
        self.hits += got is not None
        self.misses += got is None
        return got


def test_a_second_process_loads_the_tables_and_plans_the_same(tmp_path: Path) -> None:
    grid = load_movingai(MAPS / "arena.map")
    first = CountingStore(tmp_path)
    a = JpsPlanner(landmarks=4, table_store=first).plan(grid, (3, 3), (45, 40))
    assert (first.hits, first.misses) == (0, 1)
    assert len(list(tmp_path.glob("*.npz"))) == 1
    second = CountingStore(tmp_path)  # a fresh planner, as in a new process
    b = JpsPlanner(landmarks=4, table_store=second).plan(grid, (3, 3), (45, 40))
    assert (second.hits, second.misses) == (1, 0)
    assert np.array_equal(a.waypoints_m, b.waypoints_m)
    assert a.expanded_nodes == b.expanded_nodes


def test_another_map_or_landmark_count_never_reads_these_tables() -> None:
    occ = np.zeros((8, 8), dtype=bool)
    other = occ.copy()
    other[3, 3] = True
    assert table_key(occ, 0) != table_key(other, 0)
    assert table_key(occ, 0) != table_key(occ, 4)
    assert table_key(occ, 0) != table_key(occ.reshape(4, 16), 0)
    assert table_key(occ, 0) == table_key(occ.copy(), 0)


def test_a_damaged_file_is_rebuilt_not_trusted(tmp_path: Path) -> None:
    grid = load_movingai(MAPS / "arena.map")
    store = CountingStore(tmp_path)
    ref = JpsPlanner(table_store=store).plan(grid, (3, 3), (45, 40))
    (path,) = tmp_path.glob("*.npz")
    path.write_bytes(b"not a zip file")
    assert store.load(path.stem) is None
    # a readable entry of the wrong shape is rebuilt too
    store.save(path.stem, {"table": np.zeros((3, 8), dtype=np.int16),
                           "lm": np.zeros((3, 0), dtype=np.uint16)})
    again = JpsPlanner(table_store=store).plan(grid, (3, 3), (45, 40))
    assert np.array_equal(ref.waypoints_m, again.waypoints_m)
    assert store.load(path.stem)["table"].shape == (grid.width * grid.height, 8)


def test_a_key_that_is_not_a_file_name_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not a plain file name"):
        DiskTableStore(tmp_path).load("../outside")
