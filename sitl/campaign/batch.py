"""Batch runs of the onboard loop: one vehicle or a vectorised Monte Carlo batch, no I/O.

`run` is loop.step's period (kernels.vehicle_period) in a compiled loop over periods and vehicles;
run i of a batch draws from its own generator seeded with seeds[i], so run i of a batch is
bit-identical to a single run with that seed, and to loop.step period by period.
"""

from __future__ import annotations

from typing import Callable, Mapping, NamedTuple, Sequence

import numpy as np

from sitl import kernels, loop, packing, scenarios, smc


class Trace(NamedTuple):
    """Time histories, time on axis 1 of (runs, K, ...): see loop.Sample for the fields.

    `run` writes them in this layout (C-contiguous, run-major), as its compiled loop runs."""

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
DRAWS_AHEAD = 1 << 22
"""About how many uniform draws `run` holds ahead for the whole batch (32 MB, as sensors.SeededBatch): a
block of periods (fewer generator calls per period at large N)."""


def run(p: Mapping[str, float], scenario: scenarios.Scenario, seeds: Sequence[int],
        progress: Callable[[int], None] | None = None) -> Trace:
    """Run `scenario` for every seed at once; `progress(k)` is called for each period once its
    block of periods is done.

    The periods run in the compiled loop kernels.run_periods, a block of periods at a time, with
    each generator's draws of the block drawn ahead in one call (the same numbers, in the same
    order, as loop.step draws them period by period: six for the measurement, six for the process
    noise) and the record written straight into the run-major trace. The arithmetic of a period
    is loop.step's (kernels.vehicle_period), so a run is bit-identical to the loop.step periods of
    its seed, alone or in any batch."""
    n = len(seeds)
    ref_pos = scenarios.reference(scenario, (n,))
    ref = smc.hold(ref_pos)
    state = loop.initial_state(p, (n,))
    K = scenarios.steps(scenario, p)
    c = packing.packed(p)
    noise = [scenarios.noise_at(scenario, k * p["dt"]) for k in range(K)]
    on = np.array([packing.noise_on(k * p["dt"], m.start_s) for k, m in zip(range(K), noise)])
    amp_pos, amp_ang, amp_acc = (np.array([getattr(m, name) for m in noise], dtype=float)
                                 for name in ("meas_pos_m", "meas_ang_rad", "proc_acc"))
    x, xh, P, acc_cmd, omega, ad = (np.ascontiguousarray(a) for a in (state.x, state.xh, state.P, state.acc_cmd,
                                                                        state.omega, state.ad))
    fault = np.zeros(n, dtype=bool)
    rows = [np.ascontiguousarray(np.broadcast_to(a, (n, 6)), dtype=float) for a in (ref.pos, ref.vel, ref.acc)]
    t = np.arange(K) * p["dt"]
    out = {name: np.empty((n, K) + shape) for name, shape in SAMPLE_SHAPES.items()}  # the kernel's layout
    generators = [np.random.default_rng(int(seed)) for seed in seeds]
    block = max(1, min(K, DRAWS_AHEAD // (12 * max(1, n))))
    draws = np.empty((n, 12 * block))
    for k0 in range(0, K, block):
        k1 = min(K, k0 + block)
        for g, row in zip(generators, draws):
            g.random(out=row[:12 * (k1 - k0)])
        kernels.run_periods(x, xh, P, acc_cmd, omega, ad, fault, *rows, draws, on, amp_pos, amp_ang, amp_acc,
                            c, k0, k1, *(out[name] for name in ("truth", "y", "est", "P", "nu", "S", "u", "s", "q",
                                                                 "r")))
        if progress is not None:
            for k in range(k0, k1):
                progress(k)
    return Trace(t=t, ref=ref_pos, fault=fault, **out)
