"""The interactive screen driven in tmux: keys in with send-keys, the screen read with capture-pane.

A real sitl-quad and a real gcs-monitor (full screen, 120 x 40). A typo on the command line is
explained and sends nothing; the 'a' key arms the vehicle, which the screen shows and the tlog proves.
"""

from __future__ import annotations

import shlex
import shutil
import subprocess
import uuid

import pytest

from gcs_helpers import (REPO, free_port, monitor_command, monitor_env, processes,  # noqa: F401
                         read_tlog_messages, wait_until)
from sitl.mav import protocol

TMUX = shutil.which("tmux")
pytestmark = pytest.mark.skipif(TMUX is None, reason="tmux is not installed")
TIMEOUT_S = 30


def _tmux(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([TMUX, *args], capture_output=True, text=True, timeout=10)


class Screen:
    """One tmux session that this test created (and kills)."""

    def __init__(self, command: list[str], env: dict[str, str]):
        self.name = f"gcs-test-{uuid.uuid4().hex[:8]}"
        exports = " ".join(f"{k}={shlex.quote(v)}" for k, v in env.items()
                           if k in ("MAVLINK20", "OPENBLAS_NUM_THREADS", "PYTHONPATH", "NUMBA_CACHE_DIR"))
        shell = f"cd {shlex.quote(str(REPO))} && env {exports} {shlex.join(command)}"
        started = _tmux("new-session", "-d", "-s", self.name, "-x", "120", "-y", "40", shell)
        assert started.returncode == 0, started.stderr

    def text(self) -> str:
        return _tmux("capture-pane", "-p", "-t", self.name).stdout

    def keys(self, *keys: str) -> None:
        _tmux("send-keys", "-t", self.name, *keys)

    def wait_for(self, *words: str) -> str:
        return wait_until(lambda: (t := self.text()) and all(w in t for w in words) and t, TIMEOUT_S,
                          f"{words} on the screen; it shows:\n{self.text()}")

    def alive(self) -> bool:
        return _tmux("has-session", "-t", self.name).returncode == 0

    def kill(self) -> None:
        if self.alive():
            _tmux("kill-session", "-t", self.name)


def test_a_keystroke_arms_the_vehicle(processes, tmp_path):
    port = free_port()
    processes.sitl(port)
    tlog_path = tmp_path / "screen.tlog"
    screen = Screen(monitor_command() + ["--connect", f"udpin:127.0.0.1:{port}", "--tlog", str(tlog_path)],
                    monitor_env())
    try:
        screen.wait_for("disarmed", "system 1 component 1", "north m")
        screen.keys(":goto 1 1 1", "Enter")
        screen.wait_for("not sent: down (NED: negative is up) must be between -500 and 0 m, got 1")
        screen.keys("a")
        shown = screen.wait_for("ARMED", "ARM ", "ACCEPTED")
        (tmp_path / "armed-screen.txt").write_text(shown)
        screen.keys("q")
        wait_until(lambda: not screen.alive(), TIMEOUT_S, "the monitor to quit on 'q'")
    finally:
        screen.kill()
    messages = read_tlog_messages(tlog_path)
    ours = [m for m in messages if m.get_srcSystem() == protocol.GCS_SYSID and m.get_type() == "COMMAND_LONG"
            and m.command == 400]
    assert [m.param1 for m in ours] == [1.0], "exactly one ARM was sent, and no goto"
    armed = [m for m in messages if m.get_srcSystem() == 1 and m.get_type() == "HEARTBEAT" and m.base_mode & 128]
    assert armed, "the vehicle's own heartbeat says armed"
    assert not any(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" for m in messages)


def test_the_first_start_after_install_shows_the_vehicle_compiling_its_kernels(tmp_path):
    """The README's first command on an empty numba cache: the vehicle line comes at once, with
    the notice that the vehicle compiles its kernels under it; once they are compiled the notice
    goes (the vehicle said so) and the vehicle flies on."""
    notice = "vehicle compiling its kernels, first run after install"
    env = dict(monitor_env(), NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    screen = Screen(monitor_command() + ["--sitl", "--paper", "4.1"], env)
    try:
        shown = screen.wait_for(notice, "system 1 component 1", "ARMED")
        (tmp_path / "compiling-screen.txt").write_text(shown)
        wait_until(lambda: (t := screen.text()) and "system 1 component 1" in t and notice not in t, 600,
                   f"the compiled kernels in use; the screen shows:\n{screen.text()}")
        screen.wait_for("ARMED", "heartbeat 0.")
        screen.keys("q")
        wait_until(lambda: not screen.alive(), TIMEOUT_S, "the monitor to quit on 'q'")
    finally:
        screen.kill()
