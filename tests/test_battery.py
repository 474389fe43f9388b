"""The battery model (sitl/battery.py): power, voltage curve, current, drain, warning levels."""

import math

import numpy as np
import pytest

from sitl import battery, params
from sitl.battery import BatteryWarning


@pytest.fixture
def p():
    return params.defaults()


def hover_thrusts(p) -> np.ndarray:
    return np.full(4, p["m"] * p["g"] / 4.0)


def test_rotor_power_is_momentum_theory_over_efficiency(p):
    f = hover_thrusts(p)
    area = math.pi * p["bat_rotor_r"] ** 2
    expected = 4 * f[0] ** 1.5 / math.sqrt(2 * battery.AIR_DENSITY_KG_M3 * area) / p["bat_eta"]
    assert battery.rotor_power_w(f, p) == pytest.approx(expected, rel=1e-12)
    assert battery.rotor_power_w(-f, p) == 0.0  # a negative squared speed gives no thrust
    # twice the thrust per rotor: 2^1.5 the power
    assert battery.rotor_power_w(2 * f, p) == pytest.approx(2 ** 1.5 * expected, rel=1e-12)


def test_open_circuit_voltage_spans_empty_to_charged_monotonically(p):
    assert battery.open_circuit_cell_v(1.0, p) == pytest.approx(p["bat_v_charged"])
    assert battery.open_circuit_cell_v(0.0, p) == pytest.approx(p["bat_v_empty"])
    assert battery.open_circuit_cell_v(-0.5, p) == pytest.approx(p["bat_v_empty"])
    v = [battery.open_circuit_cell_v(s, p) for s in np.linspace(0.0, 1.0, 101)]
    assert all(b > a for a, b in zip(v, v[1:]))


def test_current_solves_the_power_balance_with_internal_resistance():
    power, v_oc, n, r = 300.0, 3.9, 4, 0.02
    i = battery.pack_current_a(power, v_oc, n, r)
    assert i * n * (v_oc - i * r) == pytest.approx(power, rel=1e-12)
    assert battery.pack_current_a(power, v_oc, n, 0.0) == pytest.approx(power / (n * v_oc))
    assert battery.pack_current_a(0.0, v_oc, n, r) == 0.0
    # beyond the pack's maximum power: the current of the maximum-power point, never NaN
    huge = battery.pack_current_a(1e9, v_oc, n, r)
    assert huge == pytest.approx(v_oc / (2 * r))


def test_hover_draws_a_plausible_current_and_the_voltage_sags(p):
    state = battery.BatteryState()
    idle = battery.idle_reading(state, p)
    state, r = battery.discharge(state, hover_thrusts(p), p["dt"], p)
    assert idle.voltage_v == pytest.approx(p["bat_n_cells"] * p["bat_v_charged"])
    assert 5.0 < r.current_a < 40.0  # a 2 kg quadrotor on a 4S pack
    assert r.voltage_v < idle.voltage_v
    assert r.voltage_v == pytest.approx(r.n_cells * r.cell_v)
    assert state.charge_c == pytest.approx(r.current_a * p["dt"])
    assert r.consumed_mah == pytest.approx(state.charge_c / 3.6)
    # time left: the remaining charge at this current
    assert r.time_left_s == pytest.approx(r.remaining * p["bat_capacity"] * 3.6 / r.current_a)


def test_no_thrust_no_drain(p):
    state, r = battery.discharge(battery.BatteryState(), np.zeros(4), p["dt"], p)
    assert state.charge_c == 0.0 and r.current_a == 0.0 and math.isnan(r.time_left_s)
    assert r.remaining == 1.0


def test_drain_multiplier_scales_the_charge_drawn(p):
    fast = dict(p, bat_drain_mult=50.0)
    slow_state, slow = battery.discharge(battery.BatteryState(), hover_thrusts(p), p["dt"], p)
    fast_state, quick = battery.discharge(battery.BatteryState(), hover_thrusts(p), p["dt"], fast)
    assert quick.current_a == pytest.approx(slow.current_a)  # the same load ...
    assert fast_state.charge_c == pytest.approx(50.0 * slow_state.charge_c)  # ... drains 50 times faster


def test_a_long_hover_passes_every_warning_level_in_order_and_never_recovers(p):
    q = dict(p, bat_drain_mult=200.0)
    state = battery.BatteryState()
    levels = [state.warning]
    voltages = []
    for _ in range(20000):
        state, r = battery.discharge(state, hover_thrusts(q), q["dt"], q)
        voltages.append(r.voltage_v)
        if state.warning != levels[-1]:
            levels.append(state.warning)
            soc = r.remaining
            thr = {BatteryWarning.LOW: q["bat_low_thr"], BatteryWarning.CRITICAL: q["bat_crit_thr"],
                   BatteryWarning.EMERGENCY: q["bat_emergen_thr"]}[state.warning]
            assert soc < thr
        if state.warning is BatteryWarning.EMERGENCY:
            break
    assert levels == [BatteryWarning.NONE, BatteryWarning.LOW, BatteryWarning.CRITICAL, BatteryWarning.EMERGENCY]
    assert all(b <= a + 1e-12 for a, b in zip(voltages, voltages[1:]))
    # no load after the emergency: the voltage recovers a little, the level does not
    state, r = battery.discharge(state, np.zeros(4), q["dt"], q)
    assert state.warning is BatteryWarning.EMERGENCY and r.voltage_v > voltages[-1]


def test_warning_levels_follow_the_thresholds(p):
    assert battery.warning_level(0.5, p) is BatteryWarning.NONE
    assert battery.warning_level(0.14, p) is BatteryWarning.LOW
    assert battery.warning_level(0.06, p) is BatteryWarning.CRITICAL
    assert battery.warning_level(0.01, p) is BatteryWarning.EMERGENCY


def test_the_voltage_curve_is_the_piecewise_linear_shape_numpy_interpolates():
    p = params.defaults()
    xs, gs = [x for x, _ in battery.OCV_SHAPE], [g for _, g in battery.OCV_SHAPE]
    for soc in np.linspace(-0.1, 1.1, 97):
        want = p["bat_v_empty"] + (p["bat_v_charged"] - p["bat_v_empty"]) * np.interp(min(max(soc, 0), 1), xs, gs)
        assert abs(battery.open_circuit_cell_v(float(soc), p) - want) < 1e-12
