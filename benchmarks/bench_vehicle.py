"""One vehicle's control period, this tree against a baseline revision, in the same run.

Each round runs a fresh process per tree (the baseline checked out with `git worktree` into a
temporary folder, its numba cache warmed once first), which times PERIODS periods of
  - `advance`: Vehicle.advance() alone (the flight logic and the step, no wire), and
  - `sitl period`: the lock-step SITL period with every default stream encoded for two null
    endpoints (Server.period), as benchmarks/bench_core.py measures it,
after WARMUP periods; the rounds alternate between the trees. Printed: each tree's median per
period with its spread [min..max], and this tree / baseline (below 1: faster now).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_vehicle.py --baseline 325cd76 [--rounds 7]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PERIODS = 3000
WARMUP = 200

WORKER = r"""
import json, sys, time
import numpy as np
from pathlib import Path
import sitl
from sitl import frames, params
if (Path(sitl.__file__).parent / "flight").is_dir():
    from sitl.flight.vehicle import Vehicle
else:  # a tree from before sitl/flight/ (asked by path: an editable install would find this tree's)
    from sitl.vehicle import Vehicle
from sitl.mav.link import Endpoint, Link
from sitl.mav.mavlink import mavlink
from sitl.mav.server import Identity, Server

class Null(Endpoint):  # packs and discards, as benchmarks/bench_core.py's NullEndpoint
    description = "null"
    def __init__(self):
        super().__init__(1, 1)
    def write(self, buf): pass
    def receive(self): return []
    def fileno_list(self): return []

periods, warmup = int(sys.argv[1]), int(sys.argv[2])
def make():
    p = params.with_overrides(params.defaults(), {"dt": 0.02, "ground": 1})
    return Vehicle(p, np.random.default_rng(2), paper="4.2")
out = {}
v = make()
for _ in range(warmup):
    v.advance()
t0 = time.perf_counter()
for _ in range(periods):
    v.advance()
out["advance"] = (time.perf_counter() - t0) / periods
server = Server(make(), Link([Null(), Null()]), Identity(1, 1, mavlink.MAV_AUTOPILOT_PX4, frames.Home(47, 8, 500)))
for _ in range(warmup):
    server.period()
t0 = time.perf_counter()
for _ in range(periods):
    server.period()
out["sitl period"] = (time.perf_counter() - t0) / periods
print(json.dumps(out))
"""


def _run(tree: Path, periods: int, warmup: int) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", WORKER, str(periods), str(warmup)], cwd=tree, env=env,
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"the measurement in {tree} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _spread(values: list[float]) -> str:
    return f"{statistics.median(values) * 1e6:6.1f} us [{min(values) * 1e6:.1f}..{max(values) * 1e6:.1f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="the git revision to compare against (e.g. main~5)")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--periods", type=int, default=PERIODS)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-vehicle-") as tmp:
        base = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(base), args.baseline],
                       check=True)
        try:
            print(f"warming the baseline's numba cache ({args.baseline}) ...", file=sys.stderr, flush=True)
            _run(base, 10, 10)
            _run(ROOT, 10, 10)
            results = {"this tree": [], "baseline": []}
            for r in range(args.rounds):
                for name, tree in (("baseline", base), ("this tree", ROOT)) if r % 2 else \
                        (("this tree", ROOT), ("baseline", base)):
                    results[name].append(_run(tree, args.periods, WARMUP))
                print(f"round {r + 1}/{args.rounds}", file=sys.stderr, flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=False)
    print(f"{'case':14s} {'this tree':>28s} {'baseline ' + args.baseline:>32s} {'ratio':>7s}")
    for case in ("advance", "sitl period"):
        now = [r[case] for r in results["this tree"]]
        then = [r[case] for r in results["baseline"]]
        ratios = [a / b for a, b in zip(now, then)]
        print(f"{case:14s} {_spread(now):>28s} {_spread(then):>32s} {statistics.median(ratios):6.2f}x "
              f"[{min(ratios):.2f}..{max(ratios):.2f}]")


if __name__ == "__main__":
    main()
