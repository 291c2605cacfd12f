"""`swarm run`'s output folder: one run per folder, and a new folder unless asked to
overwrite (issue 10, item 7)."""

from __future__ import annotations

import argparse
import fcntl
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs.cli import main
from gcs.cli.run import LOCK_NAME, OutDirError, _out_dir, claim_out_dir

REPO = Path(__file__).resolve().parents[2]
SINGLE = REPO / "examples" / "single.toml"
SWARM = shutil.which("swarm", path=str(Path(sys.executable).parent)) or "swarm"


def run_code(argv: list[str]) -> int:
    return main(["run", str(SINGLE), *argv])


def test_out_naming_an_existing_file_is_refused(tmp_path):
    f = tmp_path / "report.txt"
    f.write_text("keep me")
    assert run_code(["--out", str(f)]) == 2


def test_out_naming_an_existing_file_leaves_it_alone(tmp_path):
    f = tmp_path / "report.txt"
    f.write_text("keep me")
    run_code(["--out", str(f)])
    assert f.read_text() == "keep me"


def test_a_folder_holding_a_run_is_refused_in_one_line(tmp_path, capsys):
    (tmp_path / "report.json").write_text("{}")
    run_code(["--out", str(tmp_path)])
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "already holds a run" in lines[0] and "--overwrite" in lines[0]


def test_a_folder_holding_a_run_keeps_its_report(tmp_path):
    (tmp_path / "report.json").write_text("{}")
    run_code(["--out", str(tmp_path)])
    assert (tmp_path / "report.json").read_text() == "{}"


def test_overwrite_accepts_a_folder_holding_a_run(tmp_path):
    (tmp_path / "report.json").write_text("{}")
    with claim_out_dir(tmp_path, overwrite=True) as out:
        assert out == tmp_path


def test_an_empty_existing_folder_is_accepted(tmp_path):
    with claim_out_dir(tmp_path) as out:
        assert out == tmp_path


def test_a_held_folder_is_refused_even_with_overwrite(tmp_path):
    with claim_out_dir(tmp_path), pytest.raises(OutDirError, match="in use by another swarm run"):
        with claim_out_dir(tmp_path, overwrite=True):
            pass


def test_the_lock_is_released_when_the_run_ends(tmp_path):
    with claim_out_dir(tmp_path):
        pass
    fd = os.open(tmp_path / LOCK_NAME, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # raises while still held
    finally:
        os.close(fd)


def test_a_folder_locked_by_another_process_is_refused(tmp_path, capsys):
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import fcntl, os, sys, time\n"
         f"fd = os.open({str(tmp_path / LOCK_NAME)!r}, os.O_RDWR | os.O_CREAT)\n"
         "fcntl.flock(fd, fcntl.LOCK_EX)\nos.write(fd, b'4242')\nprint('held', flush=True)\n"
         "time.sleep(60)\n"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        run_code(["--out", str(tmp_path), "--overwrite"])
    finally:
        holder.kill()
        holder.wait()
    err = capsys.readouterr().err
    assert "is in use by another swarm run (pid 4242)" in err


def test_default_folders_are_new_for_each_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = argparse.Namespace(out=None)
    first, second = _out_dir(args, None, "m"), _out_dir(args, None, "m")
    assert first != second and first.is_dir() and second.is_dir()


def test_two_runs_into_one_folder_the_second_is_refused(tmp_path):
    """The issue's case: two runs with the same --out both flew and corrupted the tlogs."""
    out = tmp_path / "out"
    first = subprocess.Popen([SWARM, "run", str(SINGLE), "--out", str(out), "--quiet",
                              "--speedup", "4"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (out / LOCK_NAME).exists() or not (out / LOCK_NAME).read_text().strip():
            assert time.monotonic() < deadline and first.poll() is None, "first run not started"
            time.sleep(0.05)
        second = subprocess.run([SWARM, "run", str(SINGLE), "--out", str(out), "--quiet",
                                 "--overwrite", "--speedup", "4"],
                                capture_output=True, text=True, timeout=120)
    finally:
        first.communicate(timeout=240)
    assert (second.returncode, first.returncode) == (2, 0), second.stderr + first.stderr


def test_a_refused_folder_gets_no_lock_file(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    run_code(["--out", str(tmp_path)])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
