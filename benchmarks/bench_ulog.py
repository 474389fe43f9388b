"""The flight log's cost: the lock-step SITL period (Server.period, every default stream encoded
for two null endpoints, as benchmarks/bench_vehicle.py measures it) with and without a ULog being
written (sitl-quad --log-dir), in one process, rounds interleaved.

Each round times BLOCK periods of each of two armed vehicles (the paper's 4.2 run, the same seed),
one logging to a temporary folder and one not, in alternating order, in CPU time of this process
(time.process_time: what the period costs, not the time other programs of a shared machine take
from it). Printed: the median period of each with its spread [min..max], and the median of the
rounds' ratios (logging / not).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_ulog.py [--rounds 15] [--block 500]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from sitl import frames, params
from sitl.flight.vehicle import Vehicle
from sitl.mav.flightlog import FlightLog
from sitl.mav.link import Link
from sitl.mav.mavlink import mavlink
from sitl.mav.server import Identity, Server

from bench_core import NullEndpoint

WARMUP = 200


def _server(log_dir: Path | None) -> Server:
    p = params.with_overrides(params.defaults(), {"dt": 0.02, "ground": 1})
    server = Server(Vehicle(p, np.random.default_rng(2), paper="4.2"), Link([NullEndpoint(), NullEndpoint()]),
                    Identity(1, 1, mavlink.MAV_AUTOPILOT_PX4, frames.Home(47, 8, 500)))
    if log_dir is not None:
        server.flight_log = FlightLog(log_dir, 1, 1, mavlink.MAV_TYPE_QUADROTOR)
    return server


def _time(server: Server, n: int) -> float:
    t0 = time.process_time()
    for _ in range(n):
        server.period()
    return (time.process_time() - t0) / n


def _spread(values: list[float]) -> str:
    return f"{statistics.median(values) * 1e6:6.1f} us [{min(values) * 1e6:.1f}..{max(values) * 1e6:.1f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--block", type=int, default=500, help="periods per vehicle per round")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-ulog-") as tmp:
        plain, logging_ = _server(None), _server(Path(tmp))
        _time(plain, WARMUP)
        _time(logging_, WARMUP)
        results: dict[str, list[float]] = {"no log": [], "log": []}
        for r in range(args.rounds):
            order = (("no log", plain), ("log", logging_)) if r % 2 else (("log", logging_), ("no log", plain))
            for name, server in order:
                results[name].append(_time(server, args.block))
        assert logging_.flight_log.active and logging_.v.armed, "the logging vehicle stopped logging"
        size = logging_.flight_log.path.stat().st_size
        logging_.flight_log.close()
    ratios = [a / b for a, b in zip(results["log"], results["no log"])]
    print(f"{'no log':8s} {_spread(results['no log'])}")
    print(f"{'log':8s} {_spread(results['log'])}")
    print(f"ratio    {statistics.median(ratios):.3f}x [{min(ratios):.3f}..{max(ratios):.3f}] "
          f"(median of {args.rounds} interleaved rounds of {args.block} periods)")
    periods = WARMUP + args.rounds * args.block
    print(f"log size {size} bytes after {periods} periods ({size / periods:.0f} bytes per period)")


if __name__ == "__main__":
    main()
