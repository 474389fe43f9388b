"""Batch runs of the onboard loop: one vehicle or a vectorised Monte Carlo batch, no I/O.

`run` is a plain loop over `loop.step`; run i of a batch draws from its own generator seeded
with seeds[i], so run i of a batch is bit-identical to a single run with that seed.
"""

from __future__ import annotations

from typing import Callable, Mapping, NamedTuple, Sequence

import numpy as np

from sitl import loop, scenarios, smc


class SeededBatch:
    """A stand-in for np.random.Generator over a batch: row i of every draw comes from its own
    generator (seeded with seeds[i]), so a run does not depend on the others in its batch."""

    def __init__(self, seeds: Sequence[int]):
        self.generators = [np.random.default_rng(int(s)) for s in seeds]

    def uniform(self, low: float, high: float, size: tuple[int, ...]) -> np.ndarray:
        """Draws of shape `size`, whose first axis is the batch axis."""
        return np.stack([g.uniform(low, high, size=size[1:]) for g in self.generators])


class Trace(NamedTuple):
    """Time histories, time on axis 1 of (runs, K, ...): see loop.Sample for the fields."""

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


def scenario_params(base: Mapping[str, float], scenario: scenarios.Scenario) -> dict[str, float]:
    """The parameters for a scenario: the tuned filter takes Q and R from the scenario's noise."""
    p = dict(base)
    if p["filter"]:
        p.update(scenarios.tuned_filter(scenario.noise))
    return p


def run(p: Mapping[str, float], scenario: scenarios.Scenario, seeds: Sequence[int],
        progress: Callable[[int], None] | None = None) -> Trace:
    """Run `scenario` for every seed at once; `progress(k)` is called after each period."""
    n = len(seeds)
    state = loop.initial_state(p, (n,))
    ref_pos = scenarios.reference(scenario, (n,))
    ref = smc.hold(ref_pos)
    rng = SeededBatch(seeds)
    samples = []
    for k in range(scenarios.steps(scenario, p)):
        state, sample = loop.step(state, ref, p, scenario.noise, rng)
        samples.append(sample)
        if progress is not None:
            progress(k)
    stack = lambda name: np.stack([getattr(s_, name) for s_ in samples], axis=1)
    t = np.array([s_.t for s_ in samples])
    return Trace(t, stack("truth"), stack("y"), stack("est"), stack("P"), stack("nu"), stack("S"),
                 stack("u"), stack("s"), ref_pos, state.fault)
