"""The real `sitl-quad --count N --streams fleet` process watched on every network port: the
helpers of benchmarks/bench_fleet.py's --process / --lockstep modes and benchmarks/soak_fleet.py.

A listener thread binds one UDP socket per network (vehicle i is in network i // NETWORK_SIZE,
network k's ground-station port is --udp port + k), reads every datagram, splits it into MAVLink 2
frames and keeps, per (network, system id), the time_boot_ms of its latest ATTITUDE with the
wall time it arrived, and the first one after `mark()`. The process's CPU comes from
/proc/PID/stat (utime + stime), its resident memory from /proc/PID/status (VmRSS).
"""

from __future__ import annotations

import math
import os
import selectors
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
NETWORK_SIZE = 254
"""Vehicles per network (sitl-quad's default --network-size)."""
ATTITUDE_ID = 30
HEARTBEAT_ID = 0
_BOOT_MS = struct.Struct("<I")


def network_count(n: int, size: int = NETWORK_SIZE) -> int:
    return math.ceil(n / size)


def free_port_run(count: int, start: int = 24550, stop: int = 60000) -> tuple[int, list[socket.socket]]:
    """`count` consecutive free UDP ports on 127.0.0.1 from the first base that has them, bound."""
    base = start
    while base + count < stop:
        socks = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
        except OSError:
            for s in socks:
                s.close()
            base += count + 7
            continue
        return base, socks
    raise RuntimeError(f"no {count} consecutive free UDP ports in [{start}, {stop})")


class Listener(threading.Thread):
    """Reads every network port (bound sockets `socks`, network k on socks[k]) until stop()."""

    def __init__(self, socks: list[socket.socket]):
        super().__init__(daemon=True)
        self.socks = socks
        self.lock = threading.Lock()
        self.latest: dict[tuple[int, int], tuple[float, int]] = {}
        """(network, sysid) -> (wall s, time_boot_ms) of its latest ATTITUDE."""
        self.first: dict[tuple[int, int], tuple[float, int]] = {}
        """(network, sysid) -> the first ATTITUDE after mark()."""
        self.frames = 0
        self.datagrams = 0
        self.bad = 0
        """Datagrams that did not split into whole MAVLink 2 frames."""
        self._halt = threading.Event()
        self._selector = selectors.DefaultSelector()
        for k, s in enumerate(socks):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            s.setblocking(False)
            self._selector.register(s, selectors.EVENT_READ, k)

    def mark(self) -> None:
        with self.lock:
            self.first = {}

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5)
        self._selector.close()

    def run(self) -> None:
        while not self._halt.is_set():
            for key, _ in self._selector.select(0.2):
                k, sock = key.data, key.fileobj
                while True:
                    try:
                        data = sock.recv(65535)
                    except BlockingIOError:
                        break
                    self._datagram(k, data, time.monotonic())

    def _datagram(self, k: int, data: bytes, now: float) -> None:
        self.datagrams += 1
        i, n = 0, len(data)
        with self.lock:
            while i + 12 <= n:
                if data[i] != 253:
                    self.bad += 1
                    return
                length = data[i + 1]
                end = i + 12 + length + (13 if data[i + 2] & 1 else 0)
                self.frames += 1
                if data[i + 7] == ATTITUDE_ID and data[i + 8] == 0 and data[i + 9] == 0:
                    payload = data[i + 10:i + 10 + length] + bytes(4)
                    key = (k, data[i + 5])
                    sample = (now, _BOOT_MS.unpack_from(payload)[0])
                    self.latest[key] = sample
                    self.first.setdefault(key, sample)
                i = end
            if i != n:
                self.bad += 1

    def ratios(self) -> dict[tuple[int, int], float]:
        """Per vehicle heard since mark(): its ATTITUDE clock's advance over the wall time between
        its first and latest ATTITUDE since then (1.0: real time)."""
        out = {}
        with self.lock:
            for key, (t0, ms0) in self.first.items():
                t1, ms1 = self.latest[key]
                if t1 - t0 > 1.0:
                    out[key] = (ms1 - ms0) / 1000.0 / (t1 - t0)
        return out


def expected_vehicles(n: int, first_sysid: int = 1, size: int = NETWORK_SIZE) -> list[tuple[int, int]]:
    """(network, sysid) of vehicles 0..n-1: network i // size, ids from first_sysid in each."""
    return [(i // size, first_sysid + i % size) for i in range(n)]


def cpu_seconds(pid: int) -> float:
    """utime + stime of the process (s), from /proc/PID/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


class Fleet:
    """`sitl-quad --count n --streams fleet` (real time, or lock-step) with a Listener on every
    network port; its stderr goes to a file (error_lines() reads it)."""

    def __init__(self, n: int, lockstep: bool = False, extra: list[str] | None = None, tree: Path = REPO):
        """tree: the source tree whose sitl-quad runs (another checkout: a baseline in the same run)."""
        self.n = n
        self.networks = network_count(n)
        self.port, socks = free_port_run(self.networks)
        api_base, api_socks = free_port_run(n, start=self.port + self.networks + 100)
        for s in api_socks:  # only to find a free run: nobody listens on the API ports
            s.close()
        self.listener = Listener(socks)
        self.listener.start()
        self.stderr = tempfile.NamedTemporaryFile("w+", prefix="sitl-fleet-", suffix=".log", delete=False)
        cmd = [sys.executable, "-m", "sitl.cli", "--count", str(n), "--streams", "fleet", "--udp", str(self.port),
               "--api-port-base", str(api_base), *(["--lockstep"] if lockstep else []), *(extra or [])]
        self.cmd = cmd
        self.lockstep = lockstep
        env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1")
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.stderr,
                                     text=True, cwd=tree, env=env)
        self.started = time.monotonic()
        while True:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError(f"sitl-quad exited before ready: {' '.join(cmd)}\n"
                                   f"{self.error_lines(all_lines=True)}")
            if line.strip() == "ready":
                break
        self.ready_s = time.monotonic() - self.started

    def step(self, periods: int) -> float:
        """Lock-step: run `periods` periods; returns the simulated time (s) the process reports."""
        self.proc.stdin.write(f"step {periods}\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line.startswith("stepped"):
            raise RuntimeError(f"unexpected answer to step: {line!r}")
        return float(line.split("t=")[1])

    def error_lines(self, all_lines: bool = False) -> list[str]:
        self.stderr.flush()
        text = Path(self.stderr.name).read_text()
        lines = text.splitlines()
        if all_lines:
            return lines
        return [ln for ln in lines if " ERROR: " in ln or " CRITICAL: " in ln or ln.startswith("Traceback")]

    def warning_lines(self) -> list[str]:
        return [ln for ln in self.error_lines(all_lines=True) if " WARNING: " in ln]

    def close(self) -> int | None:
        try:
            if self.proc.poll() is None:
                if self.lockstep:
                    try:
                        self.proc.stdin.write("quit\n")
                        self.proc.stdin.flush()
                        self.proc.stdin.close()
                    except (BrokenPipeError, OSError):
                        pass
                else:
                    self.proc.send_signal(signal.SIGINT)  # the paced loop runs until Ctrl-C
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.terminate()
                    try:
                        self.proc.wait(timeout=10)
                    except subprocess.TimeoutExpired:
                        self.proc.kill()
                        self.proc.wait()
        finally:
            self.listener.stop()
            for s in self.listener.socks:
                s.close()
        return self.proc.returncode
