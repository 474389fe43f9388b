"""Batch runs of the onboard loop: one vehicle or a vectorised Monte Carlo batch, no I/O.

`run` is a plain loop over `loop.step`; run i of a batch draws from its own generator seeded
with seeds[i], so run i of a batch is bit-identical to a single run with that seed.
"""

from __future__ import annotations

import math
from typing import Callable, Mapping, NamedTuple, Sequence

import numpy as np

from sitl import loop, okf, scenarios, smc


class SeededBatch:
    """A stand-in for np.random.Generator over a batch: row i of every draw comes from its own
    generator (seeded with seeds[i]), so a run does not depend on the others in its batch.

    Each generator's stream is drawn ahead in blocks (one call per generator per block, not one
    per period) and served in order: row i gets exactly the numbers generators[i].random would
    give call by call, and uniform(low, high) = low + (high - low) random(), as numpy computes it.
    """

    BUFFER_DOUBLES = 1 << 22
    """About how many draws are held ahead for the whole batch (32 MB)."""

    def __init__(self, seeds: Sequence[int]):
        self._start([np.random.default_rng(int(s)) for s in seeds])

    @classmethod
    def of_generators(cls, generators: Sequence[np.random.Generator]) -> "SeededBatch":
        """Over generators that already exist (a fleet's vehicles' own): row i is generators[i]."""
        out = cls.__new__(cls)
        out._start(list(generators))
        return out

    def _start(self, generators: list[np.random.Generator]) -> None:
        self.generators = generators
        self._ahead = np.empty((len(self.generators), max(64, self.BUFFER_DOUBLES // max(1, len(self.generators)))))
        self._used = self._ahead.shape[1]

    def random(self, size: tuple[int, ...]) -> np.ndarray:
        """Draws in [0, 1) of shape `size`, whose first axis is the batch axis."""
        m = math.prod(size[1:])
        width = self._ahead.shape[1]
        if m > width:
            return np.stack([g.random(size[1:]) for g in self.generators])
        if self._used + m > width:
            left = width - self._used
            self._ahead[:, :left] = self._ahead[:, self._used:]
            for g, row in zip(self.generators, self._ahead):
                g.random(out=row[left:])
            self._used = 0
        out = self._ahead[:, self._used:self._used + m].reshape(size).copy()
        self._used += m
        return out

    def uniform(self, low: float, high: float, size: tuple[int, ...]) -> np.ndarray:
        """Uniform draws on [low, high) of shape `size` (the first axis is the batch axis)."""
        return low + (high - low) * self.random(size)


class DrawnAhead:
    """One generator's stream drawn ahead in blocks, served call by call: random(size) gives
    exactly what generator.random(size) would (a block of doubles is the same stream as the
    calls it replaces), for a fraction of the per-call cost. SeededBatch of one generator would
    do the same with a batch axis to add and strip and a copy per call; this serves views of
    blocks it never overwrites (a new block is a new array): 0.7 us a period against 1.15 us."""

    BLOCK_DOUBLES = 1 << 14

    def __init__(self, seed: int):
        self.generator = np.random.default_rng(int(seed))
        self._ahead = np.empty(0)
        self._used = 0

    def random(self, size: tuple[int, ...]) -> np.ndarray:
        m = math.prod(size)
        if self._used + m > self._ahead.size:
            left = self._ahead[self._used:]
            self._ahead = np.concatenate([left, self.generator.random(max(self.BLOCK_DOUBLES, m))])
            self._used = 0
        out = self._ahead[self._used:self._used + m].reshape(size)
        self._used += m
        return out

    def uniform(self, low: float, high: float, size: tuple[int, ...]) -> np.ndarray:
        return low + (high - low) * self.random(size)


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


def scenario_params(base: Mapping[str, float], scenario: scenarios.Scenario) -> dict[str, float]:
    """The parameters for a scenario: the tuned filter takes Q and R from the scenario's noise
    (and Q's floor from OKF_Q_FLOOR); the paper's and the adaptive preset know nothing of it."""
    p = dict(base)
    if int(p["filter"]) == okf.Preset.TUNED:
        p.update(scenarios.tuned_filter(scenario.noise, p["q_floor"]))
    return p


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
