"""Campaign throughput: runs per second in this process, on 1 and on 2 local dask workers.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_campaign.py [--rounds 3] [--runs-coarse 2000] [--runs-fine 200]

Needs the cluster extra. Scenario 4.2 (fixed SMC, tuned OKF) at T = 0.2 s and T = 0.01 s, each
campaign cut as sitl-batch cuts it (campaign.default_chunk for that many workers). The three
paths alternate within a round (machine load hits them alike); every figure is the median over
the rounds with its spread [min..max]; the ratios are against the in-process path of the same
round set. Also printed:

- the overhead per chunk of going through dask: on one worker, the wall time of a set of small
  chunks minus the time they computed on the worker, divided by the number of chunks;
- the batch cost behind campaign.default_chunk: a batch's time per period against its size,
  as a fixed part per period and a part per vehicle-period (least squares over the sizes).

Both clusters are started before timing and warmed up (each worker loads the compiled kernels
once); starting a cluster is not counted.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sitl import params, scenarios  # noqa: E402

from sitl.campaign import batch, chunks as campaign  # noqa: E402

SCENARIO = "4.2"
SC = scenarios.SCENARIOS[SCENARIO]


def _params(dt: float) -> dict[str, float]:
    return scenarios.scenario_params(params.with_overrides(params.defaults(), {"dt": dt}), SC)


def _timed(p, runs: int, size: int, client) -> float:
    t0 = time.perf_counter()
    campaign.run_cells([p], SCENARIO, range(runs), size, client=client)
    return time.perf_counter() - t0


def _spread(values: list[float], fmt: str = "{:.1f}") -> str:
    return f"{fmt.format(statistics.median(values))} [{fmt.format(min(values))}..{fmt.format(max(values))}]"


def throughput(paths: dict[str, object], dts_runs: list[tuple[float, int]], rounds: int) -> None:
    print(f"\nruns per second, scenario {SCENARIO}, medians of {rounds} interleaved rounds [min..max]")
    print(f"{'T (s)':>6s} {'runs':>6s} " + " ".join(f"{name:>28s}" for name in paths) + "   ratio to in process")
    for dt, runs in dts_runs:
        p = _params(dt)
        periods = scenarios.steps(SC, p)
        sizes = {name: campaign.default_chunk(runs, periods, None if c is None else sum(c.nthreads().values()))
                 for name, c in paths.items()}
        rate: dict[str, list[float]] = {name: [] for name in paths}
        for _ in range(rounds):
            for name, client in paths.items():
                rate[name].append(runs / _timed(p, runs, sizes[name], client))
        med = {name: statistics.median(v) for name, v in rate.items()}
        first = next(iter(paths))
        cells = " ".join(f"{_spread(rate[n]) + f' (chunk {sizes[n]})':>28s}" for n in paths)
        ratios = "  ".join(f"{med[n] / med[first]:.2f}x" for n in paths)
        print(f"{dt:6g} {runs:6d} {cells}   {ratios}")


def _timed_chunk(*args) -> float:
    """The chunk task, returning how long it computed on the worker (s)."""
    t0 = time.perf_counter()
    campaign.run_chunk(*args)
    return time.perf_counter() - t0


def chunk_overhead(client, rounds: int, chunks: int = 20, size: int = 10) -> None:
    """Wall time on one worker minus the time the tasks computed there, per chunk: scheduling,
    serialisation and the round trip (at most `client` threads' worth of chunks at a time)."""
    from distributed import wait

    p = _params(0.2)
    extra = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        futures = [client.submit(_timed_chunk, p, SCENARIO, campaign.Chunk(0, i * size, range(i * size, (i + 1) * size)),
                                 pure=False) for i in range(chunks)]
        wait(futures)
        wall = time.perf_counter() - t0
        extra.append((wall - sum(client.gather(futures))) / chunks)
        client.cancel(futures)
    print(f"\noverhead per chunk through dask (1 worker, {chunks} chunks of {size} runs at T = 0.2 s: "
          f"wall time minus compute time on the worker): {_spread([e * 1e3 for e in extra], '{:.2f}')} ms")


def batch_cost(rounds: int, sizes=(8, 32, 128, 512)) -> None:
    p = _params(0.2)
    periods = scenarios.steps(SC, p)
    per_period = {n: [] for n in sizes}
    for _ in range(rounds):
        for n in sizes:
            t0 = time.perf_counter()
            batch.run(p, SC, list(range(n)))
            per_period[n].append((time.perf_counter() - t0) / periods)
    med = np.array([statistics.median(per_period[n]) for n in sizes])
    slope, intercept = np.polyfit(np.array(sizes, dtype=float), med, 1)
    print(f"\nbatch cost at T = 0.2 s (batch.run, sizes {', '.join(map(str, sizes))}): "
          f"{intercept * 1e6:.0f} us per period + {slope * 1e6:.2f} us per vehicle-period "
          f"(campaign.py assumes {campaign.PERIOD_OVERHEAD_S * 1e6:.0f} + {campaign.VEHICLE_PERIOD_S * 1e6:.2f}; "
          f"default chunk {campaign.default_chunk(10 ** 6, periods)} runs)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--runs-coarse", type=int, default=2000, help="runs at T = 0.2 s")
    ap.add_argument("--runs-fine", type=int, default=200, help="runs at T = 0.01 s")
    args = ap.parse_args()
    print(f"{os.cpu_count()} CPUs seen by this process; load average {os.getloadavg()[0]:.2f} at the start")
    one, two = campaign.connect(workers=1), campaign.connect(workers=2)
    try:
        paths = {"in process": None, "1 worker": one, "2 workers": two}
        for dt in (0.2, 0.01):  # warm-up: every worker loads the kernels, every path runs once
            for client in paths.values():
                _timed(_params(dt), 4, 2, client)
        batch_cost(args.rounds)
        chunk_overhead(one, args.rounds)
        throughput(paths, [(0.2, args.runs_coarse), (0.01, args.runs_fine)], args.rounds)
        print(f"load average {os.getloadavg()[0]:.2f} at the end (other processes share the cores)")
    finally:
        campaign.close(one)
        campaign.close(two)


if __name__ == "__main__":
    main()
