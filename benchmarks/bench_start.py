"""Time from starting a real `sitl-quad` to its first HEARTBEAT on UDP, cold and warm numba cache.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_start.py [--warm 3]

Cold: a fresh, empty NUMBA_CACHE_DIR, so every kernel is compiled. Warm: the same directory
again, so every kernel is loaded from the cache. The listener binds a free loopback UDP port and
starts `sitl-quad --udp PORT`; the process is ended by its own handle.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

TIMEOUT_S = 120.0


def _command() -> list[str]:
    script = Path(sys.executable).with_name("sitl-quad")
    return [str(script)] if script.exists() else [sys.executable, "-m", "sitl.cli"]


def first_heartbeat_s(cache_dir: str) -> float:
    """Seconds from Popen to the first HEARTBEAT datagram received."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(1.0)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, OPENBLAS_NUM_THREADS="1")
    start = time.perf_counter()
    proc = subprocess.Popen(_command() + ["--udp", str(sock.getsockname()[1])], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        while time.perf_counter() - start < TIMEOUT_S:
            try:
                data = sock.recv(65535)
            except socket.timeout:
                if proc.poll() is not None:
                    raise RuntimeError(f"sitl-quad exited with {proc.returncode} before a HEARTBEAT")
                continue
            msgs = parser.parse_buffer(data) or []
            if any(m.get_type() == "HEARTBEAT" for m in msgs):
                return time.perf_counter() - start
        raise RuntimeError(f"no HEARTBEAT within {TIMEOUT_S} s")
    finally:
        proc.terminate()
        reap(proc)
        sock.close()


def reap(proc: subprocess.Popen) -> None:
    """Wait for the process this benchmark started to end (killed after 10 s)."""
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def measure(warm: int) -> dict[str, object]:
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        cold = first_heartbeat_s(cache)
        warms = [first_heartbeat_s(cache) for _ in range(warm)]
    return {"cold_s": cold, "warm_s": warms}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--warm", type=int, default=3, help="warm starts after the cold one")
    r = measure(ap.parse_args().warm)
    print(f"first HEARTBEAT, cold numba cache: {r['cold_s']:.2f} s")
    print(f"first HEARTBEAT, warm numba cache: median {statistics.median(r['warm_s']):.2f} s "
          f"(min {min(r['warm_s']):.2f}, max {max(r['warm_s']):.2f})")


if __name__ == "__main__":
    main()
