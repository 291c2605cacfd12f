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


@pytest.mark.slow
def test_mavproxy_shows_mode_switches_to_guided_and_arms(tmp_path: Path) -> None:
    ports = free_udp_ports(1)
    with FakeSwarm(n=1, base_port=ports[0], autopilot="ardupilot") as sw:
        proc = subprocess.Popen(
            [sys.executable, _mavproxy(), f"--master=udpout:127.0.0.1:{ports[0]}",
             "--default-modules=mode,arm,cmdlong", "--nowait"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, cwd=tmp_path,
        )
        lines: queue.Queue[str] = queue.Queue()
        seen: list[str] = []

        def reader() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                lines.put(line)

        threading.Thread(target=reader, daemon=True).start()

        def wait_for(text: str, timeout_s: float) -> bool:
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                if any(text in s for s in seen):
                    return True
                try:
                    seen.append(lines.get(timeout=0.1))
                except queue.Empty:
                    pass
            return False

        def send(cmd: str) -> None:
            assert proc.stdin is not None
            proc.stdin.write(cmd + "\n")
            proc.stdin.flush()

        try:
            assert wait_for("online system 1", 30.0), "".join(seen)
            assert wait_for("STABILIZE>", 10.0), "".join(seen)  # shows the current mode
            send("mode GUIDED")
            assert wait_for("DO_SET_MODE: ACCEPTED", 10.0), "".join(seen)
            assert wait_until(lambda: sw.truth(0).mode == "GUIDED", 5.0)
            send("arm throttle")
            assert wait_for("COMPONENT_ARM_DISARM: ACCEPTED", 10.0), "".join(seen)
            assert wait_until(lambda: sw.truth(0).armed, 5.0)
            assert wait_for("GUIDED>", 5.0)
            send("exit")
            try:  # MAVProxy does not always leave promptly on exit; the finally ends it
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=5.0)
