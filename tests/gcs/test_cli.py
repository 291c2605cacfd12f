"""The CLI's refusals: `swarm check` and `swarm run` refuse the same bad missions, and a
bad `swarm run` option is one line and exit 2 with nothing flown (issue 10, items 5, 10).

Run in-process through `gcs.cli.main`: every case here is refused before anything
starts, so no vehicle, socket or output folder is ever made.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gcs.cli import main
from tests.gcs.test_mission import BAD_INPUTS, BASE, write

REPO = Path(__file__).resolve().parents[2]
SINGLE = REPO / "examples" / "single.toml"
SWARM = shutil.which("swarm", path=str(Path(sys.executable).parent)) or "swarm"


def bad_mission(tmp_path: Path, replace: tuple[str, str]) -> Path:
    return write(tmp_path, BASE.replace(*replace))


@pytest.mark.parametrize(("replace", "expected"), BAD_INPUTS.values(), ids=BAD_INPUTS.keys())
def test_check_and_run_refuse_alike(tmp_path, replace, expected):
    p = bad_mission(tmp_path, replace)
    codes = (main(["check", str(p)]), main(["run", str(p), "--out", str(tmp_path / "out")]))
    assert codes == (2, 2)


@pytest.mark.parametrize(("replace", "expected"), BAD_INPUTS.values(), ids=BAD_INPUTS.keys())
def test_run_refuses_in_one_line_and_writes_nothing(tmp_path, capsys, replace, expected):
    out = tmp_path / "out"
    main(["run", str(bad_mission(tmp_path, replace)), "--out", str(out)])
    lines = capsys.readouterr().err.splitlines()
    assert (len(lines), lines[0].startswith("swarm run: error: "), out.exists()) == \
        (1, True, False)


USAGE = {
    "--bus garbage": (["--bus", "garbage"], "--bus 'garbage' is not a zenoh endpoint"),
    "--bus port out of range": (["--bus", "tcp/127.0.0.1:99999"],
                                "--bus 'tcp/127.0.0.1:99999': port 99999 is not in 1..65535"),
    "--bus port 0": (["--bus", "tcp/127.0.0.1:0"], "port 0 is not in 1..65535"),
    "--bus-mode client without an endpoint": (
        ["--bus-mode", "client"], "--bus-mode client needs the zenoh router to connect to"),
    "--speedup inf": (["--speedup", "inf"], "--speedup must be in [0.01, 100], got inf"),
    "--speedup nan": (["--speedup", "nan"], "--speedup must be in [0.01, 100], got nan"),
    "--speedup 0": (["--speedup", "0"], "--speedup must be in [0.01, 100], got 0.0"),
    "--speedup 1e9": (["--speedup", "1e9"], "--speedup must be in [0.01, 100], got 1000000000.0"),
    "--speedup not a number": (["--speedup", "fast"], "argument --speedup: invalid float"),
}


@pytest.mark.parametrize(("extra", "expected"), USAGE.values(), ids=USAGE.keys())
def test_bad_run_option_exits_2(tmp_path, extra, expected):
    assert _main_code(["run", str(SINGLE), "--out", str(tmp_path / "out"), *extra]) == 2


@pytest.mark.parametrize(("extra", "expected"), USAGE.values(), ids=USAGE.keys())
def test_bad_run_option_is_one_line_naming_it(tmp_path, capsys, extra, expected):
    _main_code(["run", str(SINGLE), "--out", str(tmp_path / "out"), *extra])
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and expected in lines[0], lines


@pytest.mark.parametrize(("extra", "expected"), USAGE.values(), ids=USAGE.keys())
def test_bad_run_option_flies_nothing(tmp_path, extra, expected):
    out = tmp_path / "out"
    _main_code(["run", str(SINGLE), "--out", str(out), *extra])
    assert not out.exists()


def _main_code(argv: list[str]) -> int:
    """main's exit code, also when argparse exits (SystemExit) for a malformed value."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


def test_nan_obstacle_box_gives_one_stderr_line_and_no_warning(tmp_path):
    """shapely's RuntimeWarnings used to come first on stderr (NaN reached GEOS)."""
    p = bad_mission(tmp_path, ("box = [9, 0, 11, 7]", "box = [nan, 0, 11, 7]"))
    proc = subprocess.run([SWARM, "check", str(p)], capture_output=True, text=True,
                          timeout=120)
    assert len(proc.stderr.splitlines()) == 1, proc.stderr


def test_version_prints_the_installed_version():
    from importlib.metadata import version

    proc = subprocess.run([SWARM, "--version"], capture_output=True, text=True, timeout=60)
    assert (proc.returncode, proc.stdout.strip()) == (0, f"swarm {version('swarm-gcs')}")


def test_vv_shows_our_debug_lines_but_no_matplotlib_font_manager(tmp_path):
    """-vv is debug for our loggers only: drawing the plan PNG used to flood stderr with
    matplotlib's font-manager DEBUG lines."""
    png = tmp_path / "plan.png"
    proc = subprocess.run([SWARM, "-vv", "plan", str(REPO / "tests/data/movingai/arena.map"),
                           "--start", "2,2", "--goal", "40,40", "--png", str(png)],
                          capture_output=True, text=True, timeout=120)
    assert (proc.returncode, "matplotlib" in proc.stderr, png.exists()) == (0, False, True), \
        proc.stderr[-2000:]


def test_log_level_names_another_library_when_asked(tmp_path):
    png = tmp_path / "plan.png"
    proc = subprocess.run([SWARM, "--log-level", "matplotlib=debug", "plan",
                           str(REPO / "tests/data/movingai/arena.map"), "--start", "2,2",
                           "--goal", "40,40", "--png", str(png)],
                          capture_output=True, text=True, timeout=120)
    assert (proc.returncode, "DEBUG matplotlib" in proc.stderr) == (0, True), proc.stderr[-2000:]


def test_log_level_info_shows_our_info_lines_and_no_debug(capsys):
    import logging

    from gcs.cli import configure_logging

    configure_logging(0, [(None, logging.INFO)])
    ours, theirs = logging.getLogger("gcs.runner"), logging.getLogger("matplotlib.font_manager")
    assert (ours.isEnabledFor(logging.INFO), ours.isEnabledFor(logging.DEBUG),
            theirs.isEnabledFor(logging.INFO)) == (True, False, False)


@pytest.mark.parametrize("bad", ["loud", "matplotlib=", "=debug"])
def test_bad_log_level_is_one_line_and_exit_2(capsys, bad):
    code = _main_code(["--log-level", bad, "check", str(SINGLE)])
    lines = capsys.readouterr().err.splitlines()
    assert (code, len(lines), "--log-level" in lines[0]) == (2, 1, True), lines


def test_log_level_before_the_command_still_finds_the_command(capsys):
    assert main(["--log-level", "info", "check", str(SINGLE)]) == 0
