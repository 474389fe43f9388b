"""Monte Carlo campaigns in chunks: in this process, or on a dask.distributed cluster.

A campaign is one or more *cells* (a parameter mapping each) run on the same seeds. The seeds of
a cell are cut into chunks of consecutive seeds; a chunk is one task: one vectorised batch
(`batch.run`) whose per-run metrics (`metrics.compute`) come back, never its trace. Run i draws
from its own generator seeded with seed i and its metrics are computed run by run, so a run's
numbers are the same whatever chunk it is in and whichever worker ran it.

What travels: in, the parameter mapping (about a hundred floats), the scenario's name and the
chunk's seeds (a `range`); out, about a dozen float64 numbers per run. The client keeps only the
per-run metrics of the campaign (about 100 bytes a run) and the traces of the chunks in flight,
which live on the workers: chunks are submitted lazily, at most `in_flight` at a time.

dask is optional (the `cluster` extra); this module imports it only when a client is used.
"""

from __future__ import annotations

import logging
import math
import uuid
from typing import Callable, Iterator, Mapping, NamedTuple, Sequence

import numpy as np

from sitl import scenarios


from sitl.campaign import batch, bound_sums, metrics

log = logging.getLogger("sitl.campaign.chunks")

PERIOD_OVERHEAD_S = 1.0e-4
"""Measured (benchmarks/bench_campaign.py, 'batch cost'): one period of a batch beyond its
vehicles (the Python of loop.step and batch.run), whatever the batch size."""
VEHICLE_PERIOD_S = 6.0e-6
"""Measured likewise: one vehicle-period inside a batch (4.2, fixed SMC, tuned OKF)."""
OVERHEAD_SHARE = 0.05
"""The default chunk keeps the per-period overhead below this share of the chunk's work."""
TRACE_BUDGET_BYTES = 256 << 20
"""The default chunk keeps one chunk's trace below this (a worker holds one chunk at a time)."""
CHUNKS_PER_WORKER = 4
"""On a cluster the default chunk gives every worker at least this many chunks (load balance)."""
TASK_RETRIES = 2
"""A chunk whose task raised is run again this many times (dask `retries=`); a chunk whose worker
died is rescheduled by the scheduler (`distributed.scheduler.allowed-failures`, 3 by default)."""
SPREAD_RUNS = 50
"""montecarlo.png draws the first this many runs of the first chunk."""

CLUSTER_EXTRA_HINT = "install the cluster extra: pip install -e '.[cluster]' (dask[distributed])"


CONNECT_TIMEOUT_S = 30.0
"""How long --scheduler waits for the scheduler to answer."""


class MissingExtra(RuntimeError):
    """dask.distributed is not installed; the message names the extra to install."""


class ClusterUnreachable(RuntimeError):
    """The scheduler at the given address did not answer (or the address is malformed)."""


class Chunk(NamedTuple):
    """One task: the runs `seeds` of cell `cell`, the first of them run `start` of the cell."""

    cell: int
    start: int
    seeds: range


class ChunkResult(NamedTuple):
    """What a task sends back: per-run metrics as arrays (float64, NaN where undefined; `stable`
    bool) and, for the first chunk of a cell when asked, the spread of its first runs."""

    chunk: Chunk
    per_run: dict[str, np.ndarray]
    spread: object | None = None
    bound: bound_sums.BoundSums | None = None
    """The chunk's additive pieces of the bound block (bound_sums.of_trace)."""


class CellResult(NamedTuple):
    """One cell's campaign: per-run metrics over its seeds, in seed order, and the spread
    (`figures.Spread` of the first runs, or None)."""

    params: dict[str, float]
    per_run: dict[str, np.ndarray]
    spread: object | None
    bound: bound_sums.BoundSums | None = None
    """The chunks' bound sums added in seed order: bound_sums.summary gives the bound block."""


def default_chunk(runs: int, periods: int, workers: int | None = None) -> int:
    """Runs per chunk from the measured batch cost.

    Large enough that the per-period overhead is under OVERHEAD_SHARE of the work, small enough
    that one chunk's trace fits in TRACE_BUDGET_BYTES. With `workers`, small enough that every
    worker gets CHUNKS_PER_WORKER chunks, as long as a chunk keeps a quarter of the amortised
    size; a small campaign is at least cut in one chunk per worker, and the chunks come in
    whole rounds of `workers` (about) so that none idles at the end."""
    amortised = math.ceil(PERIOD_OVERHEAD_S / (OVERHEAD_SHARE * VEHICLE_PERIOD_S))
    fits = max(1, TRACE_BUDGET_BYTES // (periods * batch.TRACE_BYTES_PER_PERIOD_RUN))
    size = min(amortised, fits, runs)
    if workers:
        balanced = math.ceil(runs / (CHUNKS_PER_WORKER * workers))
        one_each = math.ceil(runs / workers)
        size = max(1, min(size, max(balanced, min(one_each, amortised // CHUNKS_PER_WORKER))))
        rounds = math.ceil(math.ceil(runs / size) / workers)  # whole rounds of chunks: no worker idles at the end
        size = math.ceil(runs / (rounds * workers))
    return max(1, size)


def plan(cells: int, seeds: range, size: int) -> Iterator[Chunk]:
    """The chunks of every cell, cell by cell, in seed order."""
    for cell in range(cells):
        for start in range(0, len(seeds), size):
            yield Chunk(cell, start, seeds[start:start + size])


def run_chunk(p: Mapping[str, float], scenario_name: str, chunk: Chunk, spread: bool = False) -> ChunkResult:
    """The task: one vectorised batch of the chunk's seeds, reduced to per-run metrics and the
    additive sums of the bound block (bound_sums.of_trace).

    A run that diverges is a result (stable False, NaN metrics), not an error."""
    scenario = scenarios.SCENARIOS[scenario_name]
    trace = batch.run(p, scenario, list(chunk.seeds))
    per_run = {k: np.asarray(v, dtype=bool if k == "stable" else float) for k, v in metrics.compute(trace).items()}
    sums = bound_sums.of_trace(trace, p["dt"], scenario.noise, scenario.proc_from_s)
    shown = None
    if spread:
        from sitl.campaign import figures

        shown = figures.spread(trace, SPREAD_RUNS)
    return ChunkResult(chunk, per_run, shown, sums)


class _Collector:
    """Per-run metrics of every cell, preallocated, filled as chunks complete (in any order)."""

    def __init__(self, cells: int, runs: int):
        self.runs = runs
        self.per_run: list[dict[str, np.ndarray] | None] = [None] * cells
        self.spread: list[object | None] = [None] * cells
        self.bound: list[dict[int, bound_sums.BoundSums]] = [{} for _ in range(cells)]

    def add(self, result: ChunkResult) -> int:
        c = result.chunk
        store = self.per_run[c.cell]
        if store is None:
            store = self.per_run[c.cell] = {k: np.empty(self.runs, dtype=v.dtype) for k, v in result.per_run.items()}
        for k, v in result.per_run.items():
            store[k][c.start:c.start + len(c.seeds)] = v
        if result.spread is not None:
            self.spread[c.cell] = result.spread
        if result.bound is not None:
            self.bound[c.cell][c.start] = result.bound
        return len(c.seeds)

    def bound_of(self, cell: int) -> bound_sums.BoundSums | None:
        """The cell's bound sums, chunks added in seed order (None if a chunk sent none)."""
        parts = self.bound[cell]
        if not parts or sum(p.nees_run.size for p in parts.values()) != self.runs:
            return None
        return bound_sums.combine([parts[k] for k in sorted(parts)])


def run_cells(cells: Sequence[Mapping[str, float]], scenario_name: str, seeds: range, size: int,
              client=None, on_runs: Callable[[int], None] | None = None, spread: bool = False,
              in_flight: int | None = None, task: Callable[..., ChunkResult] = run_chunk) -> list[CellResult]:
    """Every cell's Monte Carlo on `seeds` in chunks of `size` runs.

    client: a dask.distributed Client (None: run the chunks here, one after the other).
    on_runs(n): called as each chunk completes with its number of runs (a progress bar).
    spread: the first chunk of each cell also sends back `figures.Spread` of its first runs.
    in_flight: at most this many chunks submitted and not yet collected (default: twice the
    cluster's threads); `task` is the chunk function (run_chunk; tests wrap it).
    """
    collect = _Collector(len(cells), len(seeds))
    chunks = plan(len(cells), seeds, size)
    args = [dict(p) for p in cells]

    def submit_args(chunk: Chunk):
        return args[chunk.cell], scenario_name, chunk, spread and chunk.start == 0

    if client is None:
        for chunk in chunks:
            n = collect.add(task(*submit_args(chunk)))
            if on_runs is not None:
                on_runs(n)
    else:
        _run_on_cluster(client, chunks, submit_args, collect, on_runs, in_flight, task)
    return [CellResult(args[i], collect.per_run[i], collect.spread[i], collect.bound_of(i)) for i in range(len(cells))]


def _run_on_cluster(client, chunks, submit_args, collect, on_runs, in_flight, task) -> None:
    """Submit lazily, at most `in_flight` chunks outstanding; collect as they complete."""
    from distributed import as_completed

    if in_flight is None:
        in_flight = max(2, 2 * sum(client.nthreads().values()))
    tag = uuid.uuid4().hex[:12]

    def submit(chunk: Chunk):
        return client.submit(task, *submit_args(chunk), pure=False, retries=TASK_RETRIES,
                             key=f"sitl-chunk-{tag}-{chunk.cell}-{chunk.start}")

    first = [submit(c) for _, c in zip(range(in_flight), chunks)]
    pending = as_completed(first)
    for future in pending:
        result = future.result()
        future.release()
        n = collect.add(result)
        if on_runs is not None:
            on_runs(n)
        nxt = next(chunks, None)
        if nxt is not None:
            pending.add(submit(nxt))


def connect(workers: int | None = None, scheduler: str | None = None):
    """A dask Client: on a new LocalCluster of `workers` processes (one thread each), or on the
    running scheduler at `scheduler` (tcp://host:8786). MissingExtra names the extra to install;
    ClusterUnreachable says which address did not answer."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise MissingExtra(f"dask.distributed, which is not installed: {CLUSTER_EXTRA_HINT}") from None
    logging.getLogger("distributed").setLevel(logging.WARNING)
    if scheduler is not None:
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, ValueError) as exc:
            raise ClusterUnreachable(f"cannot reach a dask scheduler at {scheduler!r}: {exc}") from None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0")
    return Client(cluster)


def close(client) -> None:
    """Close the client, and the LocalCluster it started (a remote cluster keeps running)."""
    from distributed import LocalCluster

    cluster = client.cluster
    client.close()
    if isinstance(cluster, LocalCluster):
        cluster.close()
