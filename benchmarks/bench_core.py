"""Costs of the onboard loop, compiled kernels against the numpy reference, side by side.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_core.py [--rounds 7] [--mc-rounds 3] [--no-start]

Every figure is the median over interleaved rounds (compiled and reference alternate within a
round, so machine load hits both alike), printed with its spread (min..max over the rounds):

- one control period of one vehicle (loop.step against loop.reference_step);
- the lock-step SITL period at T = 0.02 s: step + snapshot + every default stream encoded and sent
  to two null endpoints, and x real time; again with no endpoint (the messages are built but
  never packed), which shows what the wire code costs per link. The reference
  column runs the numpy step and an eager numpy snapshot (every field converted every period,
  the pre-kernel behaviour);
- Monte Carlo: 1000 runs x 40 s of scenario 4.2 at T = 0.2 s and at T = 0.01 s (batch.run), and
  a batch of one against a plain single-vehicle loop;
- the first HEARTBEAT of a real sitl-quad with a cold and a warm numba cache (bench_start.py).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sitl import frames, loop, params, scenarios, smc  # noqa: E402

from sitl.campaign import batch  # noqa: E402
from sitl.mav import framing, snapshot  # noqa: E402
from sitl.mav.context import Identity  # noqa: E402
from sitl.mav.link import Endpoint, Link  # noqa: E402
from sitl.mav.mavlink import mavlink  # noqa: E402
from sitl.mav.server import Server  # noqa: E402
from sitl.flight.vehicle import Vehicle  # noqa: E402

import bench_start  # noqa: E402

SC = scenarios.SCENARIOS["4.2"]


class NullEndpoint(Endpoint):
    """Packs and discards: the wire cost without a socket."""

    description = "null"

    def __init__(self):
        super().__init__(1, 1)

    def write(self, buf):
        pass

    def receive(self):
        return []

    def fileno_list(self):
        return []

    def close(self):
        pass


def _eager_numpy_kinematics(x, acc6, home):
    return snapshot.kinematics_from_vector(frames.kinematics_ned(x, acc6, home))


class _EagerSnapshot(snapshot.Snapshot):
    """The pre-kernel snapshot: every field converted (numpy) whether a stream reads it or not,
    nothing kept from the previous period."""

    def __init__(self, v, home, previous=None):
        super().__init__(v, home)
        self.__dict__["estimate"] = _eager_numpy_kinematics(self._record[2], v.state.acc_cmd, home)
        self.__dict__["truth"] = _eager_numpy_kinematics(self._record[0], self._record[1], home)
        for name in ("estimate", "truth", "measured", "pose_cov_21", "vel_cov_21", "pos_vel_cov_45", "nis",
                     "target_pos_ned_m"):
            getattr(self, name)


@contextlib.contextmanager
def reference_path():
    """Run the numpy reference step, the eager numpy snapshot and the stream functions instead of
    the compiled step, snapshot and framing."""
    saved = loop.step, snapshot._kinematics, snapshot.take, framing.can_take_frames
    loop.step, snapshot._kinematics, snapshot.take = loop.reference_step, _eager_numpy_kinematics, _EagerSnapshot
    framing.can_take_frames = lambda endpoints: False  # every stream through its function (no wirespec)
    try:
        yield
    finally:
        loop.step, snapshot._kinematics, snapshot.take, framing.can_take_frames = saved


def _per_call(fn, n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - start) / n


def _sitl_server(links: int) -> Server:
    p = params.with_overrides(params.defaults(), {"dt": 0.02, "ground": 1})
    vehicle = Vehicle(p, np.random.default_rng(2), paper="4.2")
    link = Link([NullEndpoint() for _ in range(links)])
    return Server(vehicle, link, Identity(1, 1, mavlink.MAV_AUTOPILOT_PX4, frames.Home(47, 8, 500)))


def _mc_params(dt: float) -> dict[str, float]:
    return scenarios.scenario_params(params.with_overrides(params.defaults(), {"dt": dt}), SC)


def _plain_single_run(p, seed: int) -> list:
    """One vehicle looping loop.step, keeping its samples (the least a run must do)."""
    state, ref, rng = loop.initial_state(p), smc.hold(np.array(SC.ref_pos)), np.random.default_rng(seed)
    samples = []
    for _ in range(scenarios.steps(SC, p)):
        state, sample = loop.step(state, ref, p, SC.noise, rng)
        samples.append(sample)
    return samples


def _cases() -> dict[str, tuple]:
    """name -> (setup() -> fn, calls per timing, applies to the reference column too)."""
    p = params.with_overrides(params.defaults(), {"dt": 0.02})
    noise = SC.noise._replace(start_s=0.0)
    ref1 = smc.hold(np.array(scenarios.PAPER_REF))

    def step_one():
        holder = [loop.initial_state(p), np.random.default_rng(0)]

        def fn():
            holder[0], _ = loop.step(holder[0], ref1, p, noise, holder[1])
        return fn

    def sitl_period(links):
        return lambda: _sitl_server(links).period

    def mc(dt, runs):
        pp = _mc_params(dt)
        return lambda: batch.run(pp, SC, range(runs))

    def one_batch():
        pp = _mc_params(0.2)
        return lambda: batch.run(pp, SC, [7])

    def one_plain():
        pp = _mc_params(0.2)
        return lambda: _plain_single_run(pp, 7)

    return {
        "step, 1 vehicle (us)": (step_one, 2000, 1e6),
        "SITL period T=0.02, 2 links (us)": (sitl_period(2), 2000, 1e6),
        "  same, 0 links: no pack/send (us)": (sitl_period(0), 2000, 1e6),
        "MC 1000 x 40 s, T=0.2 (s)": (lambda: mc(0.2, 1000), 1, 1.0),
        "MC 1000 x 40 s, T=0.01 (s)": (lambda: mc(0.01, 1000), 1, 1.0),
        "batch of one, 40 s, T=0.2 (ms)": (one_batch, 3, 1e3),
        "plain single run, 40 s, T=0.2 (ms)": (one_plain, 3, 1e3),
    }


def _spread(values: list[float], scale: float) -> str:
    return f"{statistics.median(values) * scale:10.2f} [{min(values) * scale:.2f}..{max(values) * scale:.2f}]"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=7, help="rounds of the per-period cases")
    ap.add_argument("--mc-rounds", type=int, default=3, help="rounds of the Monte Carlo cases")
    ap.add_argument("--no-start", action="store_true", help="skip the sitl-quad start-up measurement")
    args = ap.parse_args()
    cases = _cases()
    results = {name: {"compiled": [], "reference": []} for name in cases}
    fns = {}
    for name, (setup, _, _) in cases.items():
        fns[name, "compiled"] = setup()
        fns[name, "compiled"]()  # compile / load the kernels, warm the caches
        with reference_path():
            fns[name, "reference"] = setup()
    for r in range(max(args.rounds, args.mc_rounds)):
        for name, (_, n, _) in cases.items():
            is_mc = n == 1
            if r >= (args.mc_rounds if is_mc else args.rounds):
                continue
            for column in ("compiled", "reference"):
                ctx = reference_path() if column == "reference" else contextlib.nullcontext()
                with ctx:
                    results[name][column].append(_per_call(fns[name, column], n))
    print(f"{'case':38s} {'compiled: median [min..max]':>32s} {'numpy reference: median [min..max]':>38s} {'speed-up':>9s}")
    med = {}
    for name, (_, _, scale) in cases.items():
        c, ref = results[name]["compiled"], results[name]["reference"]
        med[name] = statistics.median(c), statistics.median(ref)
        print(f"{name:38s} {_spread(c, scale):>32s} {_spread(ref, scale):>38s} {med[name][1] / med[name][0]:8.1f}x")
    period = med["SITL period T=0.02, 2 links (us)"]
    print()
    print(f"SITL lock-step at T = 0.02 s: {0.02 / period[0]:.0f}x real time (reference {0.02 / period[1]:.0f}x)")
    one, plain = med["batch of one, 40 s, T=0.2 (ms)"][0], med["plain single run, 40 s, T=0.2 (ms)"][0]
    print(f"batch of one / plain single run (compiled): {one / plain:.2f}")
    if not args.no_start:
        start = bench_start.measure(1, 2.0)
        print(f"first HEARTBEAT of sitl-quad: cold numba cache {start['cold'][0]['heartbeat_s']:.2f} s (compiled "
              f"kernels in use after {start['cold'][0]['compiled_s']:.1f} s), warm {start['warm'][0]['heartbeat_s']:.2f} s "
              f"(benchmarks/bench_start.py: rounds and the clock)")


if __name__ == "__main__":
    main()
