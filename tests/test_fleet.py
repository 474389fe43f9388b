"""sitl.flight.rows: n vehicles as one batch, each bit-identical to a single vehicle with its seed."""

import numpy as np
import pytest

from sitl import battery, params
from sitl.flight import envelope
from sitl.flight.envelope import outside_envelope
from sitl.flight.vehicle import Vehicle, fleet_of
from sitl.mav.fleetserver import grid_offsets_m

from sitl.flight.types import Mode, Setpoint

PERIODS = 260


def _params(**over):
    return params.with_overrides(params.defaults(), {"ground": 1, **over})


def _script(v: Vehicle, k: int, which: int) -> None:
    """Different commands for different vehicles at the same periods."""
    if which == 0 and k == 5:
        v.arm()
        v.takeoff(1.5 + 0.1 * which)
    if which == 1 and k == 3:
        v.setpoint(Setpoint(np.array([1.0, -0.5, 1.0]), np.full(3, np.nan)))
        v.arm()
        v.offboard()
    if which == 1 and 3 < k < 150:
        v.setpoint(Setpoint(np.array([1.0, -0.5, 1.0]), np.full(3, np.nan)))
    if which == 3 and k == 10:  # a battery that empties within the run: its failsafes act
        v.p["bat_capacity"], v.p["bat_drain_mult"] = 50.0, 500.0
        v.params_changed()
        v.arm()
        v.takeoff(2.0)
    if which == 2 and k == 40:
        v.p["noise_pos"] = 0.3  # a live parameter change on one vehicle only
        v.params_changed()
        v.arm()
        v.takeoff(None)


def test_fleet_vehicles_are_bit_identical_to_single_vehicles_with_their_seeds():
    seeds = [11, 12, 13, 14]
    fl = fleet_of([_params() for _ in seeds], [np.random.default_rng(s) for s in seeds])
    singles = [Vehicle(_params(), np.random.default_rng(s)) for s in seeds]
    for k in range(PERIODS):
        for which, (fv, sv) in enumerate(zip(fl.vehicles, singles)):
            _script(fv, k, which)
            _script(sv, k, which)
        fl.step()
        for sv in singles:
            sv.advance()
        for fv, sv in zip(fl.vehicles, singles):
            assert fv.t == sv.t
            np.testing.assert_array_equal(fv.state.x, sv.state.x)
            np.testing.assert_array_equal(fv.last_sample.est, sv.last_sample.est)
            np.testing.assert_array_equal(fv.last_sample.truth, sv.last_sample.truth)
            np.testing.assert_array_equal(fv.last_sample.P, sv.last_sample.P)
            np.testing.assert_array_equal(fv.last_sample.q, sv.last_sample.q)
            np.testing.assert_array_equal(fv.last_sample.r, sv.last_sample.r)
            assert fv.mode == sv.mode and fv.armed == sv.armed
            assert fv.battery.warning == sv.battery.warning
            np.testing.assert_allclose(fv.battery[:2], sv.battery[:2], rtol=1e-13, atol=1e-12)
            np.testing.assert_allclose(fv.battery_load, sv.battery_load, rtol=1e-13)
    modes = [v.mode for v in fl.vehicles]
    assert modes[0] == Mode.HOLD and fl.vehicles[0].state.x[2] > 1.0
    assert fl.vehicles[3].battery.warning == battery.BatteryWarning.EMERGENCY
    assert fl.vehicles[1].battery.warning == battery.BatteryWarning.NONE  # none drained by another's battery
    assert [m for _, m in fl.vehicles[3].messages if "battery" in m.lower()] == \
        [m for _, m in singles[3].messages if "battery" in m.lower()] != []
    assert not np.array_equal(fl.vehicles[2].last_sample.y, fl.vehicles[3].last_sample.y)


def test_a_crash_and_a_reboot_touch_only_their_own_row():
    fl = fleet_of([_params() for _ in range(3)], [np.random.default_rng(s) for s in range(3)])
    for _ in range(3):
        fl.step()
    bad = fl.vehicles[1].state._replace(x=np.full(12, np.nan))
    fl.vehicles[1].state = bad
    others = [fl.vehicles[i].state.x.copy() for i in (0, 2)]
    fl.step()
    assert fl.vehicles[1].crashed == "state not finite"
    assert np.all(np.isfinite(fl.current.x))
    assert not fl.vehicles[0].crashed and not fl.vehicles[2].crashed
    assert fl.vehicles[0].state.x[2] == others[0][2] == 0.0
    fl.vehicles[1].reboot()
    assert fl.vehicles[1].last_sample is None and fl.vehicles[0].last_sample is not None
    assert not fl.vehicles[1].crashed


def test_outside_envelope_agrees_with_envelope_breach():
    rng = np.random.default_rng(5)
    x = rng.normal(scale=0.2, size=(400, 12))
    big = rng.integers(0, 12, 400)
    x[np.arange(400), big] *= rng.choice([1.0, 1e3, 1e6], 400)
    x[::37, 4] = np.nan
    x[::41, 0] = np.inf
    x[::43, 3] = envelope.ENVELOPE_TILT_RAD
    mask = outside_envelope(x)
    expected = np.array([envelope.envelope_breach(row) is not None for row in x])
    np.testing.assert_array_equal(mask, expected)
    assert 0 < mask.sum() < len(x)


def test_a_fleet_needs_one_control_period():
    with pytest.raises(ValueError, match="same control period"):
        fleet_of([_params(dt=0.02), _params(dt=0.01)], [np.random.default_rng(0)] * 2)


def test_grid_offsets():
    assert grid_offsets_m(5, 5.0) == [(0.0, 0.0), (0.0, 5.0), (0.0, 10.0), (5.0, 0.0), (5.0, 5.0)]


def test_discharged_rows_is_discharged_per_vehicle():
    rng = np.random.default_rng(3)
    n = 300
    ps = [_params(bat_r_internal=r, bat_capacity=cap, bat_drain_mult=k)
          for r, cap, k in zip(rng.choice([0.0, 0.005, 0.2], n), rng.uniform(500, 8000, n), rng.uniform(1, 50, n))]
    charge = np.array([rng.uniform(0, 0.99) * battery.capacity_c(p) for p in ps])
    energy = rng.uniform(0, 1e5, n)
    warning = rng.integers(0, 4, n)
    omega = rng.uniform(0, 1500, (n, 4)) * (rng.random((n, 4)) > 0.1)
    rp = np.array([battery.row_values(p) for p in ps]).T
    got = battery.discharged_rows(charge, energy, warning, omega, 0.02, rp)
    for i, p in enumerate(ps):
        state = battery.BatteryState(charge[i], energy[i], battery.BatteryWarning(int(warning[i])))
        after, voltage, current = battery.discharged(state, p["b"] * omega[i] ** 2, 0.02, p)
        np.testing.assert_allclose([got[0][i], got[1][i], got[3][i], got[4][i]],
                                   [after.charge_c, after.energy_j, voltage, current], rtol=1e-13, atol=1e-12)
        assert got[2][i] == int(after.warning)
    assert len(set(got[2].tolist())) > 1
