"""Batch runs of the onboard loop: one vehicle or a vectorised Monte Carlo batch, no I/O.

`run` is a plain loop over `loop.step`; run i of a batch draws from its own generator seeded
with seeds[i], so run i of a batch is bit-identical to a single run with that seed.
"""

from __future__ import annotations

from typing import Callable, Mapping, NamedTuple, Sequence

import numpy as np

from sitl import loop, scenarios, smc
from sitl.sensors import DrawnAhead, SeededBatch


class Trace(NamedTuple):
    """Time histories, time on axis 1 of (runs, K, ...): see loop.Sample for the fields.

    `run` stores them time-major and returns (runs, K, ...) views (not C-contiguous)."""

    t: np.ndarray
    truth: np.ndarray
    y: np.ndarray
    est: np.ndarray
    P: np.ndarray
    nu: np.ndarray
    S: np.ndarray
    u: np.ndarray
    s: np.ndarray
    ref: np.ndarray
    fault: np.ndarray
    q: np.ndarray
    """(runs, K, 6) the Q_i the filter held after each period (loop.Sample.q)."""
    r: np.ndarray
    """(runs, K, 6) the R_i the filter held after each period."""


SAMPLE_SHAPES = {"truth": (12,), "y": (6,), "est": (12,), "P": (6, 2, 2), "nu": (6,), "S": (6,), "u": (4,), "s": (4,),
                 "q": (6,), "r": (6,)}
"""The per-period, per-run fields `run` records, and their shapes."""
TRACE_BYTES_PER_PERIOD_RUN = 8 * sum(int(np.prod(shape)) for shape in SAMPLE_SHAPES.values())
"""Bytes of trace one run holds per period (float64)."""


def run(p: Mapping[str, float], scenario: scenarios.Scenario, seeds: Sequence[int],
        progress: Callable[[int], None] | None = None) -> Trace:
    """Run `scenario` for every seed at once; `progress(k)` is called after each period."""
    n = len(seeds)
    ref_pos = scenarios.reference(scenario, (n,))
    if n == 1:  # one vehicle: the single-vehicle path, the same kernel and the same draws
        state, ref, rng = loop.initial_state(p), smc.hold(ref_pos[0]), DrawnAhead(seeds[0])
    else:
        state, ref, rng = loop.initial_state(p, (n,)), smc.hold(ref_pos), SeededBatch(seeds)
    K = scenarios.steps(scenario, p)
    fields = tuple(SAMPLE_SHAPES)
    if n == 1:  # the single path writes each period's record straight into the trace: no copies
        t = np.empty(K)
        rows = {name: np.empty((K,) + shape) for name, shape in SAMPLE_SHAPES.items()}
        rows["truth_acc"] = np.empty((K, 6))
        order = loop.Sample._fields[1:]  # the record's arrays in Sample's order, one row per period
        for k, arrays in enumerate(zip(*(rows[name] for name in order))):
            record = loop.Sample(0.0, *arrays)
            state, sample = loop.step(state, ref, p, scenarios.noise_at(scenario, k * p["dt"]), rng, record=record)
            t[k] = sample.t
            if progress is not None:
                progress(k)
        return _trace(t, {name: rows[name][None] for name in fields}, ref_pos, state)
    t = np.empty(K)
    out = {name: np.empty((K, n) + shape) for name, shape in SAMPLE_SHAPES.items()}  # time-major: contiguous rows
    truth_acc = np.empty((n, 6))  # written every period, not traced
    order = loop.Sample._fields[1:]
    for k in range(K):  # the kernel writes each period's record straight into row k of the trace
        record = loop.Sample(0.0, *(truth_acc if name == "truth_acc" else out[name][k] for name in order))
        state, sample = loop.step(state, ref, p, scenarios.noise_at(scenario, k * p["dt"]), rng, record=record)
        t[k] = sample.t
        if progress is not None:
            progress(k)
    return _trace(t, {name: out[name].swapaxes(0, 1) for name in fields}, ref_pos, state)


def _trace(t: np.ndarray, traced: dict[str, np.ndarray], ref_pos: np.ndarray, state: loop.VehicleState) -> Trace:
    """The Trace of (runs, K, ...) histories by field name, the reference and the final state."""
    return Trace(t=t, ref=ref_pos, fault=np.reshape(state.fault, (ref_pos.shape[0],)), **traced)
