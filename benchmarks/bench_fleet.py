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

The real process (benchmarks/fleet_process.py), watched by a listener on every network port
(vehicle i in network i // 254, network k's ground-station port the --udp port + k):

- `--process N [--seconds S]`: `sitl-quad --count N --streams fleet` in real time; over S wall
  seconds (60) after a warm-up, the wall ratio of every vehicle's ATTITUDE clock (time_boot_ms
  advance / wall time between its first and last ATTITUDE; first and last vehicle, the slowest,
  the median), and the process's CPU % of one core (/proc/PID/stat). Real time: every ratio >= 0.97.
- `--lockstep N [--seconds S]`: `sitl-quad --count N --streams fleet --lockstep` stepped 1 s at a
  time for S simulated seconds (20): simulated seconds per wall second, and the cost per
  vehicle-period that implies.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_fleet.py [--quick]
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_fleet.py --process 254 --seconds 60
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_fleet.py --lockstep 5000 --seconds 20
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fleet_process  # noqa: E402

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


def build_fleet(n: int, profile: str, gcs_port: int, api_base: int, batching: bool = True):
    p = params.with_overrides(params.defaults(), {"dt": T, "ground": 1})
    fleet = fleet_of([dict(p) for _ in range(n)], [np.random.default_rng(i) for i in range(n)])
    homes = grid_homes(HOME, n, 5.0)
    idents = [Identity(1 + i % 254, protocol.VEHICLE_COMPID, 12, homes[i]) for i in range(n)]  # 12: PX4
    server = open_fleet(fleet, idents, [(gcs_port, 0)], api_base, "127.0.0.1", protocol.STREAM_PROFILES[profile])
    server.batching = batching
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


def time_periods(server, periods: int) -> tuple[float, float]:
    """Wall and CPU (this process's) seconds per period, back to back."""
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(periods):
        server.period()
    return (time.perf_counter() - t0) / periods, (time.process_time() - c0) / periods


def measure(ns: list[int], profile: str, rounds: int, periods: int, gcs_port: int,
            unbatched: tuple[int, ...] = ()) -> dict[int, float]:
    """Median seconds per period for each fleet size (interleaved rounds), and the single baseline
    (key 0); the sizes in `unbatched` also with every vehicle framed by its own Server (key -n)."""
    servers = {0: build_single(profile, gcs_port, 1)}
    base = 30000
    for n in list(ns) + [-n for n in unbatched]:
        servers[n] = build_fleet(abs(n), profile, gcs_port, base, batching=n > 0)
        base += abs(n)
    for s in servers.values():
        for _ in range(150):  # takeoff done, streams in their steady state
            s.period()
    freeze_heap()  # as sitl-quad --count does before its first period
    samples: dict[int, list[float]] = {n: [] for n in servers}
    cpu: dict[int, list[float]] = {n: [] for n in servers}
    for _ in range(rounds):
        for n, s in servers.items():
            wall, used = time_periods(s, periods if n else periods * 20)
            samples[n].append(wall)
            cpu[n].append(used)
    for s in servers.values():
        if hasattr(s, "close"):
            s.close()
        else:
            s.link.close()
    CPU_MEDIANS[profile] = {n: statistics.median(v) for n, v in cpu.items()}
    return {n: statistics.median(v) for n, v in samples.items()}


CPU_MEDIANS: dict[str, dict[int, float]] = {}
"""Per profile, the CPU seconds per period of the last measure() (medians, same keys)."""


def report(title: str, result: dict[int, float], cpu: dict[int, float] | None = None) -> int:
    """The table of measure()'s wall medians; with `cpu` (CPU_MEDIANS[profile]) the CPU us per
    vehicle-period and its ratio to the single vehicle's CPU too (less moved by other work)."""
    single = result.pop(0)
    cpu = dict(cpu or {})
    single_cpu = cpu.pop(0, None)
    print(f"\n{title}")
    print(f"  single vehicle (Server.period): {single * 1e6:8.1f} us per period (baseline)"
          + (f", {single_cpu * 1e6:.1f} us CPU" if single_cpu else ""))
    print(f"  {'N':>6} {'ms/period':>10} {'x real time':>12} {'vehicle-periods/s':>18} {'us/vehicle':>11} "
          f"{'vs single':>10}" + (f" {'CPU us/vehicle':>15} {'vs single':>10}" if single_cpu else ""))
    best = 0
    for n, sec in sorted(result.items(), key=lambda kv: (abs(kv[0]), kv[0] < 0)):
        per = sec / abs(n)
        label = f"{abs(n)}" if n > 0 else f"{-n} (each vehicle's Server frames)"
        extra = ""
        if single_cpu and n in cpu:
            per_cpu = cpu[n] / abs(n)
            extra = f" {per_cpu * 1e6:>15.1f} {single_cpu / per_cpu:>9.1f}x"
        print(f"  {label:>6} {sec * 1e3:>10.2f} {T / sec:>12.2f} {abs(n) / sec:>18.0f} {per * 1e6:>11.1f} "
              f"{single / per:>9.1f}x" + extra)
        if sec < T and n > 0:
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


def process_real_time(n: int, seconds: float, warmup_s: float = 10.0, tree: Path = REPO) -> dict:
    """`sitl-quad --count n --streams fleet` in real time, a listener on every network port:
    per-vehicle ATTITUDE wall ratios over `seconds` after `warmup_s`, the process's CPU %."""
    fleet = fleet_process.Fleet(n, tree=tree)
    try:
        time.sleep(warmup_s)
        fleet.listener.mark()
        cpu0, wall0 = fleet_process.cpu_seconds(fleet.proc.pid), time.monotonic()
        time.sleep(seconds)
        cpu1, wall1 = fleet_process.cpu_seconds(fleet.proc.pid), time.monotonic()
        ratios = fleet.listener.ratios()
        rss = fleet_process.rss_mb(fleet.proc.pid)
        errors = fleet.error_lines()
    finally:
        fleet.close()
    expected = fleet_process.expected_vehicles(n)
    got = [ratios[key] for key in expected if key in ratios]
    return {"n": n, "networks": fleet.networks, "ready_s": fleet.ready_s, "heard": len(got),
            "first": ratios.get(expected[0], float("nan")), "last": ratios.get(expected[-1], float("nan")),
            "min": min(got) if got else float("nan"), "median": statistics.median(got) if got else float("nan"),
            "cpu_pct": 100.0 * (cpu1 - cpu0) / (wall1 - wall0), "rss_mb": rss, "errors": errors,
            "bad_datagrams": fleet.listener.bad, "cmd": " ".join(fleet.cmd[1:]), "tree": str(tree)}


def process_lockstep(n: int, sim_seconds: float, tree: Path = REPO) -> dict:
    """`sitl-quad --count n --streams fleet --lockstep` stepped one simulated second at a time."""
    fleet = fleet_process.Fleet(n, lockstep=True, tree=tree)
    per_s = round(1.0 / T)
    try:
        fleet.step(per_s)  # the first second: first due times, caches
        walls = []
        cpu0 = fleet_process.cpu_seconds(fleet.proc.pid)
        for _ in range(max(1, round(sim_seconds))):
            t0 = time.perf_counter()
            fleet.step(per_s)
            walls.append(time.perf_counter() - t0)
        cpu = fleet_process.cpu_seconds(fleet.proc.pid) - cpu0
        time.sleep(0.5)
        heard = len(fleet.listener.latest)
        errors = fleet.error_lines()
    finally:
        fleet.close()
    speeds = sorted(1.0 / w for w in walls)
    return {"n": n, "networks": fleet.networks, "speed": statistics.median(speeds), "lo": speeds[0],
            "hi": speeds[-1], "overall": len(walls) / sum(walls), "heard": heard, "errors": errors,
            "cpu_per_sim_s": cpu / len(walls),
            "cmd": " ".join(fleet.cmd[1:]), "tree": str(tree)}


def report_process(r: dict) -> None:
    print(f"\nthe real process, real time ({r['tree']}): {r['cmd']}\n"
          f"  {r['n']} vehicles on {r['networks']} network(s), "
          f"ready after {r['ready_s']:.1f} s; ATTITUDE heard from {r['heard']} vehicles")
    print(f"  wall ratio of the ATTITUDE clock: first vehicle {r['first']:.4f}, last {r['last']:.4f}, "
          f"slowest {r['min']:.4f}, median {r['median']:.4f} (real time: >= 0.97)")
    print(f"  CPU {r['cpu_pct']:.1f} % of one core (/proc/PID/stat): "
          f"{r['cpu_pct'] / 100 * T / r['n'] / r['median'] * 1e6:.2f} us per simulated vehicle-period; "
          f"RSS {r['rss_mb']:.0f} MB; error lines {len(r['errors'])}; "
          f"bad datagrams {r['bad_datagrams']}")
    for line in r["errors"][:5]:
        print(f"    {line}")


def report_lockstep(r: dict) -> None:
    print(f"\nthe real process, lock-step ({r['tree']}): {r['cmd']}\n"
          f"  {r['n']} vehicles on {r['networks']} network(s): "
          f"{r['speed']:.2f} simulated s per wall s (median of 1 s steps; {r['lo']:.2f}..{r['hi']:.2f}; overall "
          f"{r['overall']:.2f}), {T / r['n'] / r['speed'] * 1e6:.2f} us of wall time per vehicle-period;\n"
          f"  CPU {r['cpu_per_sim_s']:.3f} s per simulated s (/proc/PID/stat): "
          f"{r['cpu_per_sim_s'] * T / r['n'] * 1e6:.2f} "
          f"us per vehicle-period, {1.0 / r['cpu_per_sim_s']:.2f} simulated s per CPU s (what a core of its own "
          f"would give); ATTITUDE heard from {r['heard']} vehicles; error lines {len(r['errors'])}")
    for line in r["errors"][:5]:
        print(f"    {line}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer sizes and rounds")
    ap.add_argument("--process", type=int, metavar="N", help="the real sitl-quad --count N in real time")
    ap.add_argument("--lockstep", type=int, metavar="N", help="the real sitl-quad --count N --lockstep")
    ap.add_argument("--seconds", type=float, help="wall seconds measured (--process, 60) or simulated "
                                                  "seconds stepped (--lockstep, 20)")
    ap.add_argument("--baseline-tree", type=Path, metavar="DIR",
                    help="with --process / --lockstep: also run DIR's sitl-quad (another checkout, e.g. main), "
                         "interleaved with this tree's, --rounds times each")
    ap.add_argument("--rounds", type=int, default=1, help="interleaved rounds of --process / --lockstep")
    args = ap.parse_args()
    if args.process or args.lockstep:
        print(f"load average {os.getloadavg()[0]:.2f} (2 shared cores)")
        trees = [REPO] + ([args.baseline_tree.resolve()] if args.baseline_tree else [])
        for _ in range(args.rounds):
            for tree in trees:
                if args.process:
                    report_process(process_real_time(args.process, args.seconds or 60.0, tree=tree))
                if args.lockstep:
                    report_lockstep(process_lockstep(args.lockstep, args.seconds or 20.0, tree=tree))
                print(f"  (load average {os.getloadavg()[0]:.2f})", flush=True)
        return
    rounds, periods = (3, 50) if args.quick else (5, 100)
    gcs = _listener()
    port = gcs.getsockname()[1]
    print(f"load average {os.getloadavg()[0]:.2f} (2 shared cores); frames go to a live UDP listener on "
          f"127.0.0.1:{port}, API ports to unbound ports (HEARTBEAT only)")
    fleet_ns = [250, 1000] if args.quick else [250, 500, 1000, 1250, 1500, 2000, 5000]
    report("--streams fleet (HEARTBEAT 1 Hz; GLOBAL_POSITION_INT, ATTITUDE, LOCAL_POSITION_NED 10 Hz; truth 2 Hz)",
           measure(fleet_ns, "fleet", rounds, periods, port, unbatched=(1000,)), CPU_MEDIANS.get("fleet"))
    default_ns = [50, 100] if args.quick else [50, 100, 150, 200]
    report("--streams default (17 messages, 190 per second per vehicle)",
           measure(default_ns, "default", rounds, periods, port), CPU_MEDIANS.get("default"))
    gcs.close()
    speed = lockstep_speed(100, 250 if args.quick else 1000)
    print(f"\nlock-step, the real process: sitl-quad --count 100 --lockstep --streams fleet: "
          f"{speed:.1f} simulated s per wall s ({speed * 100:.0f} vehicle-seconds per second)")


if __name__ == "__main__":
    main()
