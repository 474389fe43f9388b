"""The golden per-period trace of one Vehicle flown through every command, mode and failsafe.

tests/vehicle_script.py flies a `sitl.flight.vehicle.Vehicle` (a fleet of one) directly (no sockets, no clock, seed 7):
arm, takeoff, offboard (position, then velocity with a yaw rate), offboard loss (land), hold,
reposition, land, a mission with DO_JUMP, CHANGE_SPEED, LOITER_TIME and RETURN, a commanded
return interrupted by hold, link loss (return) and its recovery, the battery's low, critical
(return) and emergency (land) levels, a refused arm, a crash, reboots; and a paper run (PAPER
mode, scenario qstep, across its process-noise switch at 20 s). Every period's numbers (truth,
estimate, filter, measurement, control, reference, target, battery) and discrete state (mode,
arming, failsafe flags, mission progress) are compared bit for bit with tests/golden/vehicle_flight.npz,
which holds a 32-bit digest of each number group per period (the first differing period and
group are named on failure; a row is a period, T = 0.02 s), the discrete columns themselves and
every STATUSTEXT with its period.

After a reviewed change of behaviour, regenerate it with
    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 python -m tests.test_vehicle_golden
and commit the new file with the change that explains it.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

import numpy as np

from sitl.flight.types import Mode
from tests import vehicle_script as vs

GOLDEN = Path(__file__).parent / "golden" / "vehicle_flight.npz"
SEED = 7
PAPER_SCENARIO, PAPER_SECONDS = "qstep", 24.0


def _digest(row: np.ndarray) -> int:
    return int.from_bytes(hashlib.blake2b(np.ascontiguousarray(row, dtype=np.float64).tobytes(),
                                          digest_size=4).digest(), "little")


def arrays(name: str, rec: vs.Recorder) -> dict[str, np.ndarray]:
    """What the golden file holds of one trace, keyed "name/what"."""
    out = {}
    for group in vs.FLOAT_GROUPS:
        out[f"{name}/{group}"] = np.array([_digest(row[group]) for row in rec.rows], dtype=np.uint32)
    for field in vs.INT_FIELDS:
        out[f"{name}/{field}"] = rec.column(field).astype(np.int16)
    out[f"{name}/texts"] = np.array([f"{k}|{severity}|{text}" for k, severity, text in rec.texts])
    return out


@lru_cache(maxsize=1)
def traces() -> dict[str, vs.Recorder]:
    flight, _ = vs.fly_single(SEED)
    return {"flight": flight, "paper": vs.fly_paper(PAPER_SCENARIO, SEED, PAPER_SECONDS)}


def golden_arrays() -> dict[str, np.ndarray]:
    out = {}
    for name, rec in traces().items():
        out.update(arrays(name, rec))
    return out


def _first_difference(got: np.ndarray, want: np.ndarray) -> str:
    if got.shape != want.shape:
        n = min(len(got), len(want))
        if np.array_equal(got[:n], want[:n]):
            return f"{len(got)} rows, golden {len(want)}"
        got, want = got[:n], want[:n]
    k = int(np.flatnonzero(got != want)[0])
    return f"first at row {k}: {got[k]!r}, golden {want[k]!r}"


def test_the_flight_matches_the_golden_trace_bit_for_bit():
    with np.load(GOLDEN) as golden:
        want = {key: golden[key] for key in golden.files}
    got = golden_arrays()
    assert sorted(got) == sorted(want), "the trace's fields changed: regenerate (see the module docstring)"
    bad = [f"{key}: {_first_difference(got[key], want[key])}" for key in sorted(got)
           if not np.array_equal(got[key], want[key])]
    assert not bad, "\n".join(bad)


def test_the_flight_reaches_every_mode_and_failsafe():
    """The golden trace is not vacuous: every mode, failsafe and refusal of the script happened."""
    recs = traces()
    seen = set()
    for rec in recs.values():
        seen |= set(rec.column("mode").tolist())
    assert seen == {vs.MODE_CODES[m.name] for m in Mode}, seen
    said = [text for rec in recs.values() for _, _, text in rec.texts]
    for want in vs.FAILSAFE_TEXTS:
        assert any(text.startswith(want) for text in said), want
    flight = recs["flight"]
    for field in ("offboard_lost", "gcs_lost", "crashed", "armed", "landed", "on_ground"):
        assert set(flight.column(field).tolist()) == {0, 1}, field
    assert set(flight.column("warning").tolist()) == {0, 1, 2, 3}
    assert set(flight.column("return_leg").tolist()) == {0, 1}
    paper = recs["paper"]
    assert set(paper.column("mode").tolist()) == {vs.MODE_CODES["PAPER"]}
    # qstep: the process noise switches on at 20 s (truth_acc excludes it; the plant feels it)
    assert paper.group("time")[-1, 1] > 20.0


def test_the_same_seed_flies_the_same_flight_and_another_seed_does_not():
    again, _ = vs.fly_single(SEED)
    first = traces()["flight"]
    for group in vs.FLOAT_GROUPS:
        np.testing.assert_array_equal(again.group(group), first.group(group), err_msg=group)
    other, _ = vs.fly_single(SEED + 1, periods=100)
    assert not np.array_equal(other.group("measurement")[:100], first.group("measurement")[:100])


def main() -> None:
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **golden_arrays())
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
