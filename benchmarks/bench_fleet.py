"""How many vehicles one sitl-quad process keeps in real time (T = 0.02 s, one core).

In process: a Fleet and its FleetServer with real sockets: the shared ground-station endpoint
sends to a live UDP listener on loopback (bound, not read: the kernel takes every datagram and
drops what overflows its buffer, so each sendto costs what it costs against QGroundControl), and
every vehicle's API endpoint sends to a port nobody listens on (quiet: HEARTBEAT only, as until a
MAVSDK speaks). Every vehicle is armed and hovering at 2 m after a takeoff. Periods run back to
back; a fleet keeps real time when its median period (of interleaved rounds) is shorter than T.

The heap is frozen before timing (gc.freeze, as `sitl-quad --count` does at start).
Baseline in the same run: one vehicle's Server.period() (the single-vehicle path, same streams),
so the per-vehicle cost of the fleet is printed as a ratio to it. Then the real process:
`sitl-quad --count 100 --lockstep` timed over `step` lines (simulated seconds per wall second).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_fleet.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sitl import params  # noqa: E402
from sitl.flight.vehicle import fleet_of  # noqa: E402
from sitl.fleetcli import freeze_heap  # noqa: E402
from sitl.mav import protocol  # noqa: E402
from sitl.mav.fleetserver import grid_homes, open_fleet  # noqa: E402
from sitl.mav.context import Identity  # noqa: E402
from sitl.mav.link import open_link  # noqa: E402
from sitl.mav.scheduler import StreamScheduler  # noqa: E402
from sitl.mav.server import Server, home_from_text  # noqa: E402
from sitl.flight.vehicle import Vehicle  # noqa: E402

T = 0.02
HOME = home_from_text("47.397742,8.545594,488.0")
REPO = Path(__file__).resolve().parents[1]


def _listener() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _fly(v: Vehicle) -> None:
    v.arm()
    v.takeoff(2.0)


def build_fleet(n: int, profile: str, gcs_port: int, api_base: int):
    p = params.with_overrides(params.defaults(), {"dt": T, "ground": 1})
    fleet = fleet_of([dict(p) for _ in range(n)], [np.random.default_rng(i) for i in range(n)])
    homes = grid_homes(HOME, n, 5.0)
    idents = [Identity(1 + i % 254, protocol.VEHICLE_COMPID, 12, homes[i]) for i in range(n)]  # 12: PX4
    server = open_fleet(fleet, idents, [(gcs_port, 0)], api_base, "127.0.0.1", protocol.STREAM_PROFILES[profile])
    for v in fleet.vehicles:
        _fly(v)
    return server


def build_single(profile: str, gcs_port: int, api_port: int):
    p = params.with_overrides(params.defaults(), {"dt": T, "ground": 1})
    v = Vehicle(p, np.random.default_rng(0))
    link = open_link([(gcs_port, 0), (api_port, 0)], "127.0.0.1", [], 1, 1)
    server = Server(v, link, Identity(1, 1, 12, HOME), StreamScheduler(protocol.STREAM_PROFILES[profile]))
    _fly(v)
    return server


def time_periods(server, periods: int) -> float:
    """Wall seconds per period, back to back."""
    t0 = time.perf_counter()
    for _ in range(periods):
        server.period()
    return (time.perf_counter() - t0) / periods


def measure(ns: list[int], profile: str, rounds: int, periods: int, gcs_port: int) -> dict[int, float]:
    """Median seconds per period for each fleet size (interleaved rounds), and the single baseline (key 0)."""
    servers = {0: build_single(profile, gcs_port, 1)}
    base = 30000
    for n in ns:
        servers[n] = build_fleet(n, profile, gcs_port, base)
        base += n
    for s in servers.values():
        for _ in range(150):  # takeoff done, streams in their steady state
            s.period()
    freeze_heap()  # as sitl-quad --count does before its first period
    samples: dict[int, list[float]] = {n: [] for n in servers}
    for _ in range(rounds):
        for n, s in servers.items():
            samples[n].append(time_periods(s, periods if n else periods * 20))
    for s in servers.values():
        if hasattr(s, "close"):
            s.close()
        else:
            s.link.close()
    return {n: statistics.median(v) for n, v in samples.items()}


def report(title: str, result: dict[int, float]) -> int:
    single = result.pop(0)
    print(f"\n{title}")
    print(f"  single vehicle (Server.period): {single * 1e6:8.1f} us per period (baseline)")
    print(f"  {'N':>6} {'ms/period':>10} {'x real time':>12} {'vehicle-periods/s':>18} {'us/vehicle':>11} "
          f"{'vs single':>10}")
    best = 0
    for n, sec in sorted(result.items()):
        per = sec / n
        print(f"  {n:>6} {sec * 1e3:>10.2f} {T / sec:>12.2f} {n / sec:>18.0f} {per * 1e6:>11.1f} "
              f"{single / per:>9.1f}x")
        if sec < T:
            best = n
    print(f"  largest N in real time (T = {T} s): {best}")
    return best


def lockstep_speed(n: int, steps: int) -> float:
    """Simulated seconds per wall second of the real `sitl-quad --count n --lockstep` process."""
    gcs = _listener()
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    cmd = [sys.executable, "-m", "sitl.cli", "--count", str(n), "--lockstep", "--udp", str(gcs.getsockname()[1]),
           "--api-port-base", "40000", "--streams", "fleet"]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        while proc.stdout.readline().strip() != "ready":
            pass
        proc.stdin.write("step 50\n")
        proc.stdin.flush()
        proc.stdout.readline()
        t0 = time.perf_counter()
        proc.stdin.write(f"step {steps}\n")
        proc.stdin.flush()
        proc.stdout.readline()
        wall = time.perf_counter() - t0
        proc.stdin.write("quit\n")
        proc.stdin.flush()
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        gcs.close()
    return steps * T / wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer sizes and rounds")
    args = ap.parse_args()
    rounds, periods = (3, 50) if args.quick else (5, 100)
    gcs = _listener()
    port = gcs.getsockname()[1]
    print(f"load average {os.getloadavg()[0]:.2f} (2 shared cores); frames go to a live UDP listener on "
          f"127.0.0.1:{port}, API ports to unbound ports (HEARTBEAT only)")
    fleet_ns = [250, 1000] if args.quick else [250, 500, 1000, 1250, 1500, 2000]
    report("--streams fleet (HEARTBEAT 1 Hz; GLOBAL_POSITION_INT, ATTITUDE, LOCAL_POSITION_NED 10 Hz; truth 2 Hz)",
           measure(fleet_ns, "fleet", rounds, periods, port))
    default_ns = [50, 100] if args.quick else [50, 100, 150, 200]
    report("--streams default (17 messages, 190 per second per vehicle)",
           measure(default_ns, "default", rounds, periods, port))
    gcs.close()
    speed = lockstep_speed(100, 250 if args.quick else 1000)
    print(f"\nlock-step, the real process: sitl-quad --count 100 --lockstep --streams fleet: "
          f"{speed:.1f} simulated s per wall s ({speed * 100:.0f} vehicle-seconds per second)")


if __name__ == "__main__":
    main()
