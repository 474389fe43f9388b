"""Costs of the onboard loop, measured side by side (interleaved rounds, medians).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_core.py [--rounds 7]

Prints: one control period of one vehicle (the step function), per vehicle in a batch of 1000,
the filter alone against a textbook 12-state matrix filter, and the speed-up over real time of
the full SITL period (step + snapshot + every stream encoded) at the default 50 Hz.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sitl import frames, loop, okf, params, scenarios, smc  # noqa: E402
from sitl.mav.handlers import Identity  # noqa: E402
from sitl.mav.link import Link  # noqa: E402
from sitl.mav.mavlink import mavlink  # noqa: E402
from sitl.mav.server import Server  # noqa: E402
from sitl.vehicle import Vehicle  # noqa: E402


class NullEndpoint:
    description = "null"

    def __init__(self):
        self.mav = mavlink.MAVLink(self, srcSystem=1, srcComponent=1)

    def write(self, buf):
        pass

    def receive(self):
        return []

    def fileno_list(self):
        return []

    def close(self):
        pass


def _time(fn, n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - start) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    p = params.with_overrides(params.defaults(), {"dt": 0.02})
    noise = scenarios.SCENARIOS["4.2"].noise._replace(start_s=0.0)
    ref1 = smc.hold(np.array(scenarios.PAPER_REF))
    rng = np.random.default_rng(0)
    single = [loop.initial_state(p)]
    n_batch = 1000
    ref_b = smc.hold(scenarios.reference(scenarios.SCENARIOS["4.2"], (n_batch,)))
    many = [loop.initial_state(p, (n_batch,))]
    rng_b = np.random.default_rng(1)

    def step_one():
        single[0], _ = loop.step(single[0], ref1, p, noise, rng)

    def step_batch():
        many[0], _ = loop.step(many[0], ref_b, p, noise, rng_b)

    model = okf.model_from_params(p, 0.02)
    xh, P = okf.initial((), 1.0)
    acc, y = np.zeros(6), np.zeros(6)

    def filter_per_dof():
        xp, Pp = okf.predict(xh, P, acc, model)
        okf.update(xp, Pp, y, model)

    A = np.kron(np.array([[1.0, 0.02], [0.0, 1.0]]), np.eye(6))
    C = np.hstack([np.eye(6), np.zeros((6, 6))])
    Qm, Rm, P12, x12 = np.eye(12) * 1e-3, np.eye(6) * 3e-3, np.eye(12), np.zeros(12)

    def filter_matrix_12():
        xp = A @ x12
        Pp = A @ P12 @ A.T + Qm
        S = C @ Pp @ C.T + Rm
        K = np.linalg.solve(S, C @ Pp).T
        ikc = np.eye(12) - K @ C
        _ = xp + K @ (y - C @ xp), ikc @ Pp @ ikc.T + K @ Rm @ K.T

    vehicle = Vehicle(p | {"ground": 1.0}, np.random.default_rng(2), paper="4.2")
    server = Server(vehicle, Link([NullEndpoint()]), Identity(1, 1, mavlink.MAV_AUTOPILOT_PX4, frames.Home(47, 8, 500)))

    cases = {"step, 1 vehicle": (step_one, 200), "step, batch of 1000 (whole batch)": (step_batch, 20),
             "filter, per-DOF closed form": (filter_per_dof, 2000), "filter, 12-state matrices": (filter_matrix_12, 2000),
             "SITL period (step + all streams)": (server.period, 200)}
    results = {name: [] for name in cases}
    for _ in range(args.rounds):
        for name, (fn, n) in cases.items():
            results[name].append(_time(fn, n))
    med = {name: statistics.median(v) for name, v in results.items()}
    print(f"{'case':40s} {'median':>12s}")
    for name, value in med.items():
        print(f"{name:40s} {value * 1e6:10.1f} us")
    print()
    print(f"batch per vehicle / single step: {med['step, batch of 1000 (whole batch)'] / n_batch / med['step, 1 vehicle']:.4f}")
    print(f"per-DOF filter / 12-state matrix filter: {med['filter, per-DOF closed form'] / med['filter, 12-state matrices']:.3f}")
    print(f"SITL at T = 0.02 s, fastest possible: {0.02 / med['SITL period (step + all streams)']:.0f}x real time")
    print(f"SITL period: step share {med['step, 1 vehicle'] / med['SITL period (step + all streams)']:.2f}")


if __name__ == "__main__":
    main()
