"""Soak: `sitl-quad --count N --streams fleet --lockstep` for S simulated seconds with a live
listener on every network port (issue 19, item 6: N = 1000, S = 3600).

Steps one simulated second at a time; reports the error lines of the process's log (ERROR,
CRITICAL, tracebacks) and its warnings, the vehicles lost (expected (network, system id) whose
latest ATTITUDE is more than 2 simulated seconds behind the process's clock, or never heard), the
resident memory after the first simulated minute (or at the end of a shorter run) and at the end,
and the simulated seconds per wall second. Passing: no error line, no vehicle lost, the final RSS
within 5 % of the one after the first minute.

    OPENBLAS_NUM_THREADS=1 python benchmarks/soak_fleet.py --count 1000 --seconds 3600
    OPENBLAS_NUM_THREADS=1 python benchmarks/soak_fleet.py --count 300 --seconds 120   # short
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import fleet_process  # noqa: E402

T = 0.02
LOST_S = 2.0
"""A vehicle whose latest ATTITUDE is this far (simulated s) behind the process's clock is lost."""
FIRST_MINUTE_S = 60


def soak(n: int, seconds: int, extra: list[str], progress_s: int = 300) -> dict:
    fleet = fleet_process.Fleet(n, lockstep=True, extra=extra)
    per_s = round(1.0 / T)
    rss_first = None
    try:
        wall0 = time.perf_counter()
        sim = 0.0
        for k in range(1, seconds + 1):
            sim = fleet.step(per_s)
            if k == min(FIRST_MINUTE_S, seconds):
                rss_first = fleet_process.rss_mb(fleet.proc.pid)
            if progress_s and k % progress_s == 0:
                print(f"  {k} s simulated, {time.perf_counter() - wall0:.0f} s wall, "
                      f"RSS {fleet_process.rss_mb(fleet.proc.pid):.1f} MB", flush=True)
        wall = time.perf_counter() - wall0
        time.sleep(1.0)  # the last datagrams reach the listener
        rss_end = fleet_process.rss_mb(fleet.proc.pid)
        with fleet.listener.lock:
            latest = dict(fleet.listener.latest)
        expected = fleet_process.expected_vehicles(n)
        lost = [key for key in expected
                if key not in latest or sim - latest[key][1] / 1000.0 > LOST_S]
        errors, warnings = fleet.error_lines(), fleet.warning_lines()
    finally:
        code = fleet.close()
    return {"n": n, "networks": fleet.networks, "seconds": seconds, "sim_end_s": sim, "wall_s": wall,
            "rss_first_mb": rss_first, "rss_end_mb": rss_end, "lost": lost, "errors": errors,
            "warnings": warnings, "frames": fleet.listener.frames, "bad": fleet.listener.bad, "exit": code,
            "cmd": " ".join(fleet.cmd[1:])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=1000)
    ap.add_argument("--seconds", type=int, default=3600, help="simulated seconds")
    ap.add_argument("--progress", type=int, default=300, help="a progress line every this many simulated s (0: none)")
    ap.add_argument("extra", nargs="*", help="more sitl-quad flags (after --)")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} (2 shared cores)", flush=True)
    r = soak(args.count, args.seconds, args.extra, args.progress)
    growth = (r["rss_end_mb"] / r["rss_first_mb"] - 1.0) * 100.0
    print(f"soak: {r['cmd']}")
    print(f"  {r['n']} vehicles on {r['networks']} network(s), {r['sim_end_s']:.0f} simulated s in {r['wall_s']:.0f} "
          f"wall s ({r['sim_end_s'] / r['wall_s']:.2f} simulated s per wall s)")
    print(f"  error lines: {len(r['errors'])}; warning lines: {len(r['warnings'])}; vehicles lost: {len(r['lost'])} "
          f"{r['lost'][:10]}; frames heard {r['frames']}, bad datagrams {r['bad']}; exit status {r['exit']}")
    print(f"  RSS after the first {min(FIRST_MINUTE_S, r['seconds'])} simulated s: {r['rss_first_mb']:.1f} MB, "
          f"at the end: {r['rss_end_mb']:.1f} MB ({growth:+.2f} %; the issue allows 5 %)")
    for line in (r["errors"] + r["warnings"])[:10]:
        print(f"    {line}")
    ok = not r["errors"] and not r["lost"] and abs(growth) <= 5.0
    print("  PASS" if ok else "  FAIL")


if __name__ == "__main__":
    main()
