"""failsafe.quiet: when it says no detector can act, none does (returns None, changes nothing)."""

import copy
from types import SimpleNamespace

import numpy as np

from sitl import battery
from sitl.flight import failsafe
from sitl.flight.types import Mode


def _vehicle(rng: np.random.Generator) -> SimpleNamespace:
    fs = failsafe.FailsafeState()
    fs.offboard_lost = bool(rng.integers(2))
    fs.gcs_heartbeat_t = None if rng.integers(2) else float(rng.uniform(0.0, 20.0))
    fs.gcs_lost = bool(rng.integers(2))
    fs.battery_announced = battery.BatteryWarning(int(rng.integers(4)))
    fs.fence_breached = bool(rng.integers(2))
    p = {"gf_max_hor": float(rng.choice([0.0, 3.0, 50.0])), "gf_max_ver": float(rng.choice([0.0, 2.0, 50.0])),
         "gf_action": float(rng.integers(6)), "dl_loss_t": float(rng.choice([1.0, 10.0])),
         "dll_act": float(rng.integers(4)), "obl_act": float(rng.integers(6)), "bat_act": float(rng.integers(4))}
    fresh = bool(rng.integers(2))
    return SimpleNamespace(
        failsafe=fs, p=p, t=float(rng.uniform(0.0, 30.0)), estimate=rng.uniform(-20.0, 20.0, 12),
        battery_warning=battery.BatteryWarning(int(rng.integers(4))),
        battery_reading=SimpleNamespace(remaining=float(rng.uniform(0.0, 1.0))),
        setpoint_fresh=lambda: fresh)


def test_quiet_means_every_detector_returns_none_and_keeps_its_state():
    rng = np.random.default_rng(19)
    quiet = loud = fired = 0
    modes = list(Mode)
    for _ in range(20000):
        v = _vehicle(rng)
        mode, armed = modes[int(rng.integers(len(modes)))], bool(rng.integers(2))
        if not failsafe.quiet(v, mode, armed):
            loud += 1
            before = copy.deepcopy(v.failsafe.__dict__)
            fired += any(d(v, mode, armed) is not None for d in failsafe.DETECTORS) or v.failsafe.__dict__ != before
            continue
        quiet += 1
        before = copy.deepcopy(v.failsafe.__dict__)
        for detect in failsafe.DETECTORS:
            assert detect(v, mode, armed) is None, (detect.__name__, mode, armed, before)
            assert v.failsafe.__dict__ == before, (detect.__name__, mode, armed)
    assert quiet > 1000 and loud > 1000 and fired > 100  # both sides were exercised, and detectors did fire
