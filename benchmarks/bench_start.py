"""A real `sitl-quad` from its start: first HEARTBEAT on a cold and a warm numba cache, when the
compiled kernels take over, and whether its clock keeps to the wall clock from the first HEARTBEAT.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_start.py [--rounds 3] [--window 10]

Each round starts a cold run (a fresh, empty NUMBA_CACHE_DIR: every kernel compiles, in the
vehicle's background build) and then a warm one (the same directory again: every kernel loads).
The listener binds a free loopback UDP port and starts `sitl-quad --udp PORT` (paced, the default
streams); each process is ended by its own handle. Per run:

- first HEARTBEAT: seconds from Popen to the first HEARTBEAT datagram;
- compiled: seconds from Popen to the STATUSTEXT that says the compiled kernels are in use (cold
  runs; a warm run switches without a STATUSTEXT: its stderr line gives the seconds from the
  vehicle's start of its kernel build, a few tenths after Popen);
- clock gain: how far ATTITUDE.time_boot_ms ran ahead of the wall clock (ms) over the first
  WINDOW s after the first ATTITUDE, and over the next WINDOW s (cold: the WINDOW s either side
  of the switch instead). A vehicle that starts its clock before its loop is ready gains the
  delay back in a burst of periods early on.

Every figure is the median over the rounds, with min..max.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from sitl.mav import protocol

TIMEOUT_S = 600.0
SWITCH_LOG = re.compile(r"compiled kernels in use \(([0-9.]+) s after start\)")
"""The vehicle's log line at the switch (seconds from its kernel build's start)."""


def _command() -> list[str]:
    script = Path(sys.executable).with_name("sitl-quad")
    return [str(script)] if script.exists() else [sys.executable, "-m", "sitl.cli"]


def reap(proc: subprocess.Popen) -> None:
    """Wait for the process this benchmark started to end (killed after 10 s)."""
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


NEIGHBOURHOOD_S = 0.5
"""The vehicle's clock offset at a time is read off the ATTITUDEs received within this many
seconds of it, the least delayed one (socket and scheduling delays only ever add)."""


def _offset_ms(attitude: list[tuple[float, int]], at_s: float) -> float:
    """Wall clock (ms since Popen) minus time_boot_ms, at wall time at_s: the least of the ATTITUDEs
    received within NEIGHBOURHOOD_S of it."""
    near = [1000.0 * wall - boot for wall, boot in attitude if abs(wall - at_s) <= NEIGHBOURHOOD_S]
    return min(near)


def _gain_ms(attitude: list[tuple[float, int]], start_s: float | None, end_s: float) -> float:
    """time_boot_ms gained on the wall clock from wall time start_s (None: the first ATTITUDE, on
    its own, so that a burst right after it counts) to end_s (s since Popen)."""
    wall, boot = attitude[0]
    first = 1000.0 * wall - boot if start_s is None else _offset_ms(attitude, start_s)
    return first - _offset_ms(attitude, end_s)


def run(cache_dir: str, window_s: float, cold: bool) -> dict[str, float]:
    """One sitl-quad from Popen: its first HEARTBEAT, its switch (cold) and its clock gains."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
    sock.settimeout(0.5)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, OPENBLAS_NUM_THREADS="1")
    stderr = tempfile.TemporaryFile(mode="w+")
    start = time.perf_counter()
    proc = subprocess.Popen(_command() + ["--udp", str(sock.getsockname()[1])], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=stderr, env=env)
    heartbeat = compiled = None
    attitude: list[tuple[float, int]] = []
    try:
        while True:
            now = time.perf_counter() - start
            if now > TIMEOUT_S:
                raise RuntimeError(f"no {'switch' if cold else 'HEARTBEAT'} within {TIMEOUT_S} s")
            if attitude and not cold and now > attitude[0][0] + 2 * window_s + NEIGHBOURHOOD_S:
                break
            if compiled is not None and now > compiled + window_s + NEIGHBOURHOOD_S:
                break
            try:
                data = sock.recv(65535)
            except socket.timeout:
                if proc.poll() is not None:
                    raise RuntimeError(f"sitl-quad exited with {proc.returncode}") from None
                continue
            now = time.perf_counter() - start
            for m in parser.parse_buffer(data) or []:
                kind = m.get_type()
                if kind == "HEARTBEAT" and heartbeat is None:
                    heartbeat = now
                elif kind == "ATTITUDE":
                    attitude.append((now, m.time_boot_ms))
                elif kind == "STATUSTEXT" and m.text == protocol.COMPILED_TEXT:
                    compiled = now
    finally:
        proc.terminate()
        reap(proc)
        sock.close()
        stderr.seek(0)
        log = stderr.read()
        stderr.close()
    first = attitude[0][0]
    switched = SWITCH_LOG.search(log)
    out = {"heartbeat_s": heartbeat, "gain_first_ms": _gain_ms(attitude, None, first + window_s),
           "switch_log_s": float(switched.group(1)) if switched else math.nan}
    if cold:
        out["compiled_s"] = compiled
        out["gain_switch_ms"] = _gain_ms(attitude, compiled - window_s, compiled + window_s)
    else:
        out["gain_next_ms"] = _gain_ms(attitude, first + window_s, first + 2 * window_s)
    return out


def measure(rounds: int, window_s: float) -> dict[str, list[dict[str, float]]]:
    cold, warm = [], []
    for _ in range(rounds):
        with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
            cold.append(run(cache, window_s, cold=True))
            warm.append(run(cache, window_s, cold=False))
    return {"cold": cold, "warm": warm}


def _spread(runs: list[dict[str, float]], key: str, unit: str, digits: int) -> str:
    values = [r[key] for r in runs]
    return (f"{statistics.median(values):.{digits}f} {unit} "
            f"[{min(values):.{digits}f}..{max(values):.{digits}f}]")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3, help="rounds of one cold and one warm start")
    ap.add_argument("--window", type=float, default=10.0, help="seconds of each clock-gain window")
    args = ap.parse_args()
    r = measure(args.rounds, args.window)
    cold, warm, w = r["cold"], r["warm"], f"{args.window:g}"
    print(f"sitl-quad from Popen, median [min..max] of {args.rounds} rounds, {os.cpu_count()} cores")
    print(f"cold numba cache: first HEARTBEAT {_spread(cold, 'heartbeat_s', 's', 2)}; compiled kernels in use "
          f"{_spread(cold, 'compiled_s', 's', 1)}")
    print(f"                  clock gain on the wall: first {w} s {_spread(cold, 'gain_first_ms', 'ms', 1)}, "
          f"{w} s either side of the switch {_spread(cold, 'gain_switch_ms', 'ms', 1)}")
    print(f"warm numba cache: first HEARTBEAT {_spread(warm, 'heartbeat_s', 's', 2)}; compiled kernels in use "
          f"{_spread(warm, 'switch_log_s', 's', 1)} after the build's start (stderr)")
    print(f"                  clock gain on the wall: first {w} s {_spread(warm, 'gain_first_ms', 'ms', 1)}, "
          f"next {w} s {_spread(warm, 'gain_next_ms', 'ms', 1)}")


if __name__ == "__main__":
    main()
