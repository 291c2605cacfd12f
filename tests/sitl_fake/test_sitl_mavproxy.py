"""A scripted MAVProxy session (a real, independent GCS) on an ArduPilot-flavour vehicle.

Slow (MAVProxy takes seconds to start), so marked ``slow``: run with ``pytest -m slow``
after ``pip install -e '.[interop]'``; without MAVProxy the selected test fails.
"""

from __future__ import annotations

import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sitl_fake import FakeSwarm, free_udp_ports
from tests.polling import wait_until

INSTALL = "install the interop extra: pip install -e '.[interop]'"


def _mavproxy() -> str:
    """The mavproxy.py script. Only a test selected with ``-m slow`` gets here: there a
    missing MAVProxy is a failure (the slow job must install it), never a silent skip."""
    try:
        import MAVProxy  # noqa: F401
    except ImportError:
        pytest.fail(f"MAVProxy is not installed: {INSTALL}")
    beside = Path(sys.executable).with_name("mavproxy.py")
    found = str(beside) if beside.exists() else shutil.which("mavproxy.py")
    if found is None:
        pytest.fail(f"mavproxy.py not found beside {sys.executable} or on PATH: {INSTALL}")
    return found


class MavproxySession:
    """MAVProxy run on one vehicle port, its output read line by line (bounded waits)."""

    def __init__(self, port: int, modules: str, cwd: Path) -> None:
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen(
            [sys.executable, _mavproxy(), f"--master=udpout:127.0.0.1:{port}",
             f"--default-modules={modules}", "--nowait"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, cwd=cwd,
        )
        self.lines: queue.Queue[tuple[float, str]] = queue.Queue()
        self.seen: list[tuple[float, str]] = []  # (seconds since start, line)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put((time.monotonic() - self.t0, line))

    def wait_for(self, text: str, timeout_s: float) -> float | None:
        """When (seconds since start) a line holding ``text`` came, within ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while True:
            hit = next((t for t, s in self.seen if text in s), None)
            if hit is not None or time.monotonic() >= end:
                return hit
            try:
                self.seen.append(self.lines.get(timeout=0.1))
            except queue.Empty:
                pass

    def output(self) -> str:
        return "".join(s for _, s in self.seen)

    def send(self, cmd: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.send("exit")
            try:  # MAVProxy does not always leave promptly on exit
                self.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5.0)


@pytest.mark.slow
def test_mavproxy_shows_mode_switches_to_guided_and_arms(tmp_path: Path) -> None:
    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], autopilot="ardupilot") as sw:
        mp = MavproxySession(ports[0], "mode,arm,cmdlong", tmp_path)
        try:
            assert mp.wait_for("online system 1", 30.0) is not None, mp.output()
            # shows the current mode
            assert mp.wait_for("STABILIZE>", 10.0) is not None, mp.output()
            mp.send("mode GUIDED")
            assert mp.wait_for("DO_SET_MODE: ACCEPTED", 10.0) is not None, mp.output()
            assert wait_until(lambda: sw.truth(0).mode == "GUIDED", 5.0)
            mp.send("arm throttle")
            assert mp.wait_for("COMPONENT_ARM_DISARM: ACCEPTED", 10.0) is not None, mp.output()
            assert wait_until(lambda: sw.truth(0).armed, 5.0)
            assert mp.wait_for("GUIDED>", 5.0) is not None
        finally:
            mp.close()


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_mavproxy_sees_no_fence_breach_and_gets_the_parameters_at_once(
        tmp_path: Path, autopilot: str) -> None:
    """With the fence, param and ftp modules: no "fence breach" (the GEOFENCE health bit
    is reported), and the parameters arrive within 5 s of going online (the FTP download
    is refused at once; waiting out MAVProxy's FTP timeouts took 12 s)."""
    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], autopilot=autopilot):
        mp = MavproxySession(ports[0], "fence,param,ftp", tmp_path)
        try:
            online = mp.wait_for("online system 1", 30.0)
            assert online is not None, mp.output()
            params = mp.wait_for("parameters", 20.0)
            assert params is not None and params - online < 5.0, mp.output()
            mp.wait_for("fence breach", 2.0)  # give a late one time to show
            assert "fence breach" not in mp.output(), mp.output()
        finally:
            mp.close()
