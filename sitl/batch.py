"""Batch runs of the onboard loop: one vehicle or a vectorised Monte Carlo batch, no I/O.

`run` is a plain loop over `loop.step`; run i of a batch draws from its own generator seeded
with seeds[i], so run i of a batch is bit-identical to a single run with that seed.
"""

from __future__ import annotations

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
        self.generators = [np.random.default_rng(int(s)) for s in seeds]
        self._ahead = np.empty((len(self.generators), max(64, self.BUFFER_DOUBLES // max(1, len(self.generators)))))
        self._used = self._ahead.shape[1]

    def random(self, size: tuple[int, ...]) -> np.ndarray:
        """Draws in [0, 1) of shape `size`, whose first axis is the batch axis."""
        m = int(np.prod(size[1:], dtype=int))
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


def scenario_params(base: Mapping[str, float], scenario: scenarios.Scenario) -> dict[str, float]:
    """The parameters for a scenario: the tuned filter takes Q and R from the scenario's noise (the
    paper's and the adaptive preset know nothing of it)."""
    p = dict(base)
    if int(p["filter"]) == okf.Preset.TUNED:
        p.update(scenarios.tuned_filter(scenario.noise))
    return p


def run(p: Mapping[str, float], scenario: scenarios.Scenario, seeds: Sequence[int],
        progress: Callable[[int], None] | None = None) -> Trace:
    """Run `scenario` for every seed at once; `progress(k)` is called after each period."""
    n = len(seeds)
    ref_pos = scenarios.reference(scenario, (n,))
    if n == 1:  # one vehicle: the single-vehicle path, the same kernel and the same draws
        state, ref, rng = loop.initial_state(p), smc.hold(ref_pos[0]), np.random.default_rng(int(seeds[0]))
    else:
        state, ref, rng = loop.initial_state(p, (n,)), smc.hold(ref_pos), SeededBatch(seeds)
    K = scenarios.steps(scenario, p)
    t = np.empty(K)
    fields = ("truth", "y", "est", "P", "nu", "S", "u", "s", "q", "r")
    shapes = {"truth": (12,), "y": (6,), "est": (12,), "P": (6, 2, 2), "nu": (6,), "S": (6,), "u": (4,), "s": (4,),
              "q": (6,), "r": (6,)}
    out = {name: np.empty((K, n) + shape) for name, shape in shapes.items()}  # time-major: contiguous writes
    for k in range(K):
        state, sample = loop.step(state, ref, p, scenarios.noise_at(scenario, k * p["dt"]), rng)
        t[k] = sample.t
        for name in fields:
            out[name][k] = getattr(sample, name)
        if progress is not None:
            progress(k)
    traced = {name: out[name].swapaxes(0, 1) for name in fields}
    return Trace(t, *(traced[name] for name in fields[:8]), ref_pos, np.reshape(state.fault, (n,)),
                 traced["q"], traced["r"])
