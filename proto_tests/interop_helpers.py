"""Helpers of the interoperability tests (MAVProxy, MAVSDK-Python, QGroundControl's connect sequence).

Everything runs on loopback. Each helper starts one subprocess and stops exactly that one, by its
PID (MAVProxy and sitl-quad are started in a session of their own, so their process group id is
their PID and a helper process they might fork goes with them). Nothing here sleeps to
synchronise: `Proc.wait_for` waits for an output line and `RawGcs.wait` for a message, each with
a deadline.
"""

from __future__ import annotations

import os
import re
import select
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Iterable, Sequence

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

REPO = Path(__file__).resolve().parents[1]

LINK_UDP_RE = re.compile(r"^link udp ([\d.]+):(\d+) -> ([\w.\-]+):(\d+)\s*$")
LINK_TCP_RE = re.compile(r"^link tcp listening ([\d.]+):(\d+)\s*$")

# QGroundControl's own ids (MAV_COMP_ID_MISSIONPLANNER) and MAVSDK-Python's default ids.
QGC_SYSID, QGC_COMPID = 255, 190


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port that was free a moment ago (bind to port 0, read it back, close)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def script(name: str) -> str | None:
    """A console script of this interpreter's environment (the venv), else one on PATH."""
    here = Path(sys.executable).with_name(name)
    if here.exists():
        return str(here)
    return shutil.which(name)


def sitl_command() -> list[str]:
    found = script("sitl-quad")
    return [found] if found else [sys.executable, "-m", "sitl.cli"]


def child_env(**extra: str) -> dict[str, str]:
    """The environment of a child: unbuffered Python, one BLAS thread, no forced MAVLink version
    (each tool must pick MAVLink 2 by itself, as it would for a user)."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env["OPENBLAS_NUM_THREADS"] = "1"
    env.pop("MAVLINK20", None)
    env.pop("MAVLINK_DIALECT", None)
    env.update(extra)
    return env


class ProcDied(AssertionError):
    pass


class Proc:
    """One subprocess whose stdout and stderr lines are collected (with their wall time) by a thread."""

    def __init__(self, cmd: Sequence[str], *, name: str, cwd: Path | str | None = None,
                 env: dict[str, str] | None = None):
        self.name = name
        self.cmd = list(cmd)
        self.t0 = time.monotonic()
        self.lines: list[tuple[float, str]] = []
        self.last_index = -1
        """Index of the line the last successful wait_for matched."""
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1,
                                     cwd=str(cwd or REPO), env=env or child_env(),
                                     start_new_session=True)
        self._thread = threading.Thread(target=self._read, name=f"{name}-stdout", daemon=True)
        self._thread.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _read(self) -> None:
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append((time.monotonic() - self.t0, line.rstrip("\n")))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def mark(self) -> int:
        """Index of the next line: pass it as `since` to wait for output that comes after now."""
        with self._cond:
            return len(self.lines)

    def tail(self, n: int = 40) -> str:
        with self._cond:
            return "\n".join(f"{t:7.2f} {line}" for t, line in self.lines[-n:])

    def wait_for(self, pattern: str, timeout: float, since: int = 0) -> tuple[float, re.Match]:
        """The first line at index >= since that matches the regex (re.search): (its time, match)."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        i = since
        with self._cond:
            while True:
                while i < len(self.lines):
                    t, line = self.lines[i]
                    i += 1
                    m = rx.search(line)
                    if m:
                        self.last_index = i - 1
                        return t, m
                if self.proc.poll() is not None and not self._thread.is_alive():
                    raise ProcDied(f"{self.name} (pid {self.pid}) exited with {self.proc.returncode} "
                                   f"before printing /{pattern}/; its last lines:\n{self.tail()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"{self.name} (pid {self.pid}) printed no line matching /{pattern}/ "
                                       f"within {timeout} s; its last lines:\n{self.tail()}")
                self._cond.wait(min(left, 0.5))

    def line(self, index: int) -> str:
        with self._cond:
            return self.lines[index][1]

    def matching(self, pattern: str, since: int = 0) -> list[re.Match]:
        rx = re.compile(pattern)
        with self._cond:
            return [m for _, line in self.lines[since:] if (m := rx.search(line))]

    def send(self, line: str) -> int:
        """Write one line to its stdin; returns the mark before it (to wait for the answer)."""
        mark = self.mark()
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return mark

    def stop(self, timeout: float = 5.0) -> None:
        """SIGTERM its process group (whose id is its PID), then SIGKILL if still there. Idempotent.

        The group is signalled only while the child is unreaped, so its PID cannot have been reused."""
        if self.proc.poll() is None:
            for sig in (signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(timeout=timeout)
                    break
                except subprocess.TimeoutExpired:
                    continue
        for s in (self.proc.stdin, self.proc.stdout):
            try:
                s.close()
            except Exception:
                pass
        self._thread.join(timeout=2)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


class Sitl(Proc):
    """A real-time sitl-quad: `Sitl(udp=[port], speed=1.0)`; ready when it has printed `ready`."""

    def __init__(self, *args: str, udp: Iterable[int] = (), tcp: Iterable[int] = (),
                 start_timeout: float = 30.0):
        cmd = sitl_command()
        for p in udp:
            cmd += ["--udp", str(p)]
        for p in tcp:
            cmd += ["--tcp", str(p)]
        cmd += list(args)
        super().__init__(cmd, name="sitl-quad")
        self.udp_links: list[tuple[tuple[str, int], tuple[str, int]]] = []
        try:
            self.wait_for(r"^ready$", start_timeout)
        except BaseException:
            self.stop()
            raise
        for _, line in self.lines:
            m = LINK_UDP_RE.match(line.strip())
            if m:
                self.udp_links.append(((m.group(1), int(m.group(2))), (m.group(3), int(m.group(4)))))


class MavProxy(Proc):
    """mavproxy.py on one master, interactive on a pipe (commands are lines written to its stdin).

    HOME is the test's own folder, so no ~/.mavproxyrc, ~/.mavproxy/ or ~/.pymavlink/ of the user
    changes what it does; its logs and parameter file go to `state_dir`.
    """

    def __init__(self, master: str, state_dir: Path, *extra: str):
        exe = script("mavproxy.py")
        if exe is None:
            raise FileNotFoundError("mavproxy.py is not installed")
        state_dir.mkdir(parents=True, exist_ok=True)
        cmd = [exe, "--master", master, "--state-basedir", str(state_dir), *extra]
        super().__init__(cmd, name="mavproxy.py", cwd=state_dir, env=child_env(HOME=str(state_dir)))
        self.state_dir = state_dir

    def stop(self, timeout: float = 5.0) -> None:
        """End of input first (MAVProxy then unloads its modules and exits; SIGTERM alone leaves it
        blocked reading stdin), then the process group by signal if it is still there."""
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
                self.proc.wait(timeout=timeout)
            except (OSError, ValueError, subprocess.TimeoutExpired):
                pass
        super().stop(timeout)

    PROMPT_RE = re.compile(r"^((?:[A-Za-z0-9_()]+> )+)")

    def prompt_at(self, index: int) -> str | None:
        """The mode name in MAVProxy's prompt ("LOITER> ") as of output line `index`: MAVProxy
        re-prints the prompt in front of the first line after it changed."""
        with self._cond:
            for _, line in reversed(self.lines[:index + 1]):
                m = self.PROMPT_RE.match(line)
                if m:
                    return m.group(1).split("> ")[-2]
        return None

    def command(self, line: str, expect: str, timeout: float = 10.0) -> tuple[float, re.Match]:
        """Type a command and wait for the line that answers it."""
        mark = self.send(line)
        return self.wait_for(expect, timeout, since=mark)


class RawGcs:
    """A bare ground station: one UDP socket bound on loopback, pymavlink's MAVLink 2 codec.

    It answers the address it first hears from (the vehicle sends from an ephemeral port), like
    QGroundControl's UDP link does. Every message received is kept in `log` as (wall time, msg).
    """

    def __init__(self, port: int, sysid: int = QGC_SYSID, compid: int = QGC_COMPID,
                 heartbeat_period: float | None = 1.0):
        self.heartbeat_period = heartbeat_period
        self._last_heartbeat = -1e9
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.log: list[tuple[float, object]] = []
        self.bad: list[object] = []

    def close(self) -> None:
        self.sock.close()

    def _pump(self, timeout: float) -> None:
        if (self.heartbeat_period is not None and self.peer is not None
                and time.monotonic() - self._last_heartbeat >= self.heartbeat_period):
            self.heartbeat()  # QGC sends its own heartbeat at 1 Hz from the first vehicle heartbeat on
            timeout = min(timeout, self.heartbeat_period)
        elif self.heartbeat_period is not None and self.peer is not None:
            timeout = min(timeout, self._last_heartbeat + self.heartbeat_period - time.monotonic())
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        if not ready:
            return
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            if self.peer is None:
                self.peer = addr
            now = time.monotonic()
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    self.bad.append(msg)
                else:
                    self.log.append((now, msg))

    def mark(self) -> int:
        return len(self.log)

    def wait(self, pred: Callable[[object], bool], timeout: float, since: int = 0,
             what: str = "a message") -> tuple[float, object]:
        """The first message at log index >= since with pred(msg): (its receive time, msg)."""
        return self.collect(pred, lambda got: True, timeout, since, what)[0]

    def collect(self, pred: Callable[[object], bool], until: Callable[[list], bool], timeout: float,
                since: int = 0, what: str = "messages") -> list[tuple[float, object]]:
        """All messages from `since` with pred(msg), until until(list_so_far) is true."""
        got: list[tuple[float, object]] = []
        deadline = time.monotonic() + timeout
        i = since
        while True:
            while i < len(self.log):
                t, msg = self.log[i]
                i += 1
                if pred(msg):
                    got.append((t, msg))
                    if until(got):
                        return got
            left = deadline - time.monotonic()
            if left <= 0:
                seen = sorted({m.get_type() for _, m in self.log[since:]})
                raise TimeoutError(f"{what}: only {len(got)} within {timeout} s (received meanwhile: {seen})")
            self._pump(min(left, 0.2))

    def send(self, msg) -> float:
        """Send to the vehicle (its address must be known: wait for a message first); returns the time."""
        assert self.peer is not None, "the vehicle has not been heard from yet"
        self.sock.sendto(msg.pack(self.mav), self.peer)
        return time.monotonic()

    def command_long(self, target: tuple[int, int], command: int, *params: float) -> float:
        p = list(params) + [0.0] * (7 - len(params))
        return self.send(self.mav.command_long_encode(target[0], target[1], command, 0, *p))

    def heartbeat(self) -> float:
        """QGroundControl's own heartbeat: GCS, autopilot INVALID, MANUAL_ARMED, ACTIVE."""
        self._last_heartbeat = time.monotonic()
        return self.send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID,
                                                   mavlink2.MAV_MODE_MANUAL_ARMED, 0,
                                                   mavlink2.MAV_STATE_ACTIVE))
