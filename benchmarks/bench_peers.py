"""Vehicle-steps per second: our batch run against crazyflow's batched simulator, side by side.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_peers.py [--rounds 5] [--quick]
        [--peer-python /path/to/venv/bin/python] [--sizes 1 100 1000 10000]

crazyflow (the `peers` extra: `pip install -e '.[peers]'`, or a venv of its own, as its JAX and
MuJoCo may not sit with our pins) runs in its own interpreter, `--peer-python` (default: this
one, if crazyflow imports there; else the peer is skipped with one line saying so).

One step means the same on both sides: crazyflow's `Sim(n_worlds=N, n_drones=1, drone="cf21B_500",
dynamics="first_principles", control="state", integrator="rk4", freq=500, state_freq=100,
attitude_freq=500, force_torque_freq=500, device="cpu")` with a hover setpoint set once, timed as
`sim.step(200)` + `block_until_ready` (200 steps of 2 ms); ours `sitl.campaign.batch.run` of N seeds
for 200 periods of T = 0.002 s (one RK4 step of 2 ms a period, scenario 4.2's noise on from t = 0,
the default filter preset, the whole trace). JIT and compile time are excluded (untimed calls
first in the same process: one for ours, three for crazyflow, whose second call compiles again). Every measurement is a fresh child process; the rounds interleave the
two simulators, the sizes and the two thread settings:

- pinned: the child pins itself to core 0 (os.sched_setaffinity, before numpy or JAX start a
  thread) with OPENBLAS / OMP / NUMBA threads 1 and XLA's single-thread flags;
- default: no affinity, the libraries' own thread defaults.

Printed per setting: N, ours and crazyflow in vehicle-steps per wall second and per process-CPU
second (median [min..max] over the rounds; on a loaded host the CPU figure is the steadier one, and
pinned to one core the two agree when the core is free) and the ratio of the medians, ours /
crazyflow (above 1: ours is faster).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEPS = 200
"""Steps per timed call on both sides (crazyflow's sim.step(200); 200 periods of ours)."""
DT_S = 0.002
MIN_TIMED_S = 0.4
"""Each child repeats the timed call until this much time has passed (at least twice)."""
PEER_CONFIG = {"n_drones": 1, "drone": "cf21B_500", "dynamics": "first_principles", "control": "state",
               "integrator": "rk4", "freq": 500, "state_freq": 100, "attitude_freq": 500,
               "force_torque_freq": 500, "device": "cpu"}
SINGLE_THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                     "NUMBA_NUM_THREADS": "1",
                     "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}
THREAD_VARS = tuple(SINGLE_THREAD_ENV)


def _timed(call, sync=lambda: None, warm: int = 1) -> tuple[list[float], list[float]]:
    """Wall and process-CPU seconds per call of `call` (after `warm` untimed calls), repeated for
    MIN_TIMED_S, at least twice."""
    for _ in range(warm):
        call()
        sync()
    wall: list[float] = []
    cpu: list[float] = []
    start = time.perf_counter()
    while len(wall) < 2 or time.perf_counter() - start < MIN_TIMED_S:
        t0, c0 = time.perf_counter(), time.process_time()
        call()
        sync()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return wall, cpu


def _rates(n: int, times: tuple[list[float], list[float]]) -> dict:
    wall, cpu = times
    return {"steps_per_s": n * STEPS / statistics.median(wall), "steps_per_cpu_s": n * STEPS / statistics.median(cpu),
            "calls": len(wall)}


def child_ours(n: int) -> dict:
    from sitl import packing, params, scenarios
    from sitl.campaign import batch

    p = params.with_overrides(params.defaults(), {"dt": DT_S})
    sc = scenarios.SCENARIOS["4.2"]
    sc = sc._replace(noise=sc.noise._replace(start_s=0.0), duration_s=STEPS * DT_S)
    assert scenarios.steps(sc, p) == STEPS and packing.substeps(DT_S, p["h_max"]) == 1
    seeds = list(range(n))
    return {**_rates(n, _timed(lambda: batch.run(p, sc, seeds))),
            "config": f"sitl.campaign.batch.run(p, scenario 4.2 noise from 0 s, {STEPS} periods, seeds 0..{n - 1}), "
                      f"dt={DT_S}, h_max={p['h_max']} (1 RK4 step a period), filter preset {int(p['filter'])}, float64"}


def child_crazyflow(n: int) -> dict:
    import jax
    import numpy as np
    from importlib.metadata import version
    from crazyflow.sim import Sim

    sim = Sim(n_worlds=n, **PEER_CONFIG)
    cmd = np.zeros((n, 1, 16), dtype=np.float32)  # [pos, vel, acc, quat xyzw, rates]: hover at 0.5 m
    cmd[..., 2] = 0.5
    cmd[..., 12] = 1.0
    sim.state_control(cmd)
    # two untimed calls: the second compiles again (the state's pytree after the first call differs)
    times = _timed(lambda: sim.step(STEPS), lambda: jax.block_until_ready(sim.data.states.pos), warm=3)
    config = ", ".join(f"{k}={v!r}" for k, v in PEER_CONFIG.items())
    return {**_rates(n, times),
            "config": f"crazyflow {version('crazyflow')} (jax {version('jax')}): Sim(n_worlds={n}, {config}), "
                      f"state_control hover once, sim.step({STEPS}) + block_until_ready, "
                      f"{sim.data.states.pos.dtype}"}


def run_child(python: str, which: str, n: int, pinned: bool) -> dict:
    env = dict(os.environ)
    if pinned:
        env.update(SINGLE_THREAD_ENV)
    else:
        for name in THREAD_VARS:
            env.pop(name, None)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    cmd = [python, str(Path(__file__).resolve()), "--child", which, "--n", str(n)] + (["--pin"] if pinned else [])
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800,
                         cwd=tempfile.gettempdir())  # MuJoCo writes MUJOCO_LOG.TXT into its cwd
    if out.returncode != 0:
        raise RuntimeError(f"{which} N={n} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def peer_available(python: str) -> bool:
    probe = subprocess.run([python, "-c", "import crazyflow"], capture_output=True, timeout=300)
    return probe.returncode == 0


def _spread(values: list[float]) -> str:
    return f"{_si(statistics.median(values))} [{_si(min(values))}..{_si(max(values))}]"


def _si(v: float) -> str:
    return f"{v / 1e6:.2f}M" if v >= 1e6 else f"{v / 1e3:.1f}k"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="2 rounds, N = 1, 100, 1000, pinned only")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 100, 1000, 10000])
    ap.add_argument("--peer-python", default=sys.executable, help="an interpreter where crazyflow imports")
    ap.add_argument("--child", choices=("ours", "crazyflow"), help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--pin", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        if args.pin:
            os.sched_setaffinity(0, {0})
        result = (child_ours if args.child == "ours" else child_crazyflow)(args.n)
        result["cpus"] = sorted(os.sched_getaffinity(0))
        print(json.dumps(result))
        return
    rounds, sizes, settings = args.rounds, args.sizes, (True, False)
    if args.quick:
        rounds, sizes, settings = 2, [n for n in sizes if n <= 1000], (True,)
    peer = peer_available(args.peer_python)
    if not peer:
        print(f"crazyflow does not import in {args.peer_python}: peer skipped (install the `peers` extra, "
              f"pip install -e '.[peers]', or pass --peer-python of a venv that has it)")
    sides = ("ours", "crazyflow") if peer else ("ours",)
    metrics = ("steps_per_s", "steps_per_cpu_s")
    results = {(side, n, pin, m): [] for side in sides for n in sizes for pin in settings for m in metrics}
    configs: dict[str, str] = {}
    for r in range(rounds):
        for pin in settings:
            for n in sizes:
                order = sides if r % 2 == 0 else sides[::-1]
                for side in order:
                    python = args.peer_python if side == "crazyflow" else sys.executable
                    res = run_child(python, side, n, pin)
                    for m in metrics:
                        results[side, n, pin, m].append(res[m])
                    configs[side] = res["config"]
        print(f"round {r + 1}/{rounds} done", file=sys.stderr, flush=True)
    for side in sides:
        print(f"{side}: {configs[side]}")
    for pin, m in ((pin, m) for pin in settings for m in metrics):
        print(f"\n{'pinned to one core, threads 1' if pin else 'default threads, no affinity'}: "
              f"vehicle-steps per {'wall' if m == 'steps_per_s' else 'process CPU'} second, "
              f"median [min..max] of {rounds} rounds")
        print(f"{'N':>6s}  {'ours':>26s}  {'crazyflow':>26s}  {'ours / crazyflow':>16s}")
        for n in sizes:
            ours = results["ours", n, pin, m]
            if peer:
                cf = results["crazyflow", n, pin, m]
                ratio = f"{statistics.median(ours) / statistics.median(cf):16.2f}"
                print(f"{n:6d}  {_spread(ours):>26s}  {_spread(cf):>26s}  {ratio}")
            else:
                print(f"{n:6d}  {_spread(ours):>26s}  {'-':>26s}  {'-':>16s}")


if __name__ == "__main__":
    main()
