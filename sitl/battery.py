"""The battery: charge drawn by the rotors' power, terminal voltage over state of charge.

Pure functions, SI units; no pymavlink, sockets, clock. The vehicle holds a BatteryState and calls
`discharge` once per control period with the rotor thrusts of that period (F_i = b Omega_i^2, the
paper's Eq. 3 per rotor; Omega_i from the step's state), so a run is deterministic in lock-step.

Model, per period T (s):

1. Rotor power from momentum theory (ideal induced power of a hovering rotor of disc area
   A = pi r^2 in air of density rho), over an overall efficiency eta (figure of merit x motor x
   ESC): P = sum_i F_i^(3/2) / sqrt(2 rho A) / eta (W).
2. Cell open-circuit voltage over state of charge s in [0, 1]: a LiPo discharge shape g(s)
   (piecewise linear, `OCV_SHAPE`) between the empty and the charged cell voltage:
   V_oc(s) = V_empty + (V_charged - V_empty) g(s) (V per cell).
3. Current from P = I n (V_oc - I R) (n cells in series, R internal resistance per cell, Ohm):
   I = (V_oc - sqrt(V_oc^2 - 4 R P / n)) / (2 R), the smaller root; past the pack's maximum
   power V_oc^2 n / (4 R) the current is that of the maximum (I = V_oc / (2 R)). R = 0 gives
   I = P / (n V_oc).
4. Terminal voltage V = n (V_oc - I R); charge drawn q += I T k (C), k the drain multiplier
   (SIM_BAT_MULT); s = 1 - q / Q with Q the capacity (mAh * 3.6 C).

The warning level follows PX4's battery library: LOW below BAT_LOW_THR, CRITICAL below
BAT_CRIT_THR, EMERGENCY below BAT_EMERGEN_THR (state of charge, 0..1), and it only ever gets worse
(until the battery is replaced: a reboot).
"""

from __future__ import annotations

import enum
import math
from typing import Mapping, NamedTuple

import numpy as np
from numba import njit

AIR_DENSITY_KG_M3 = 1.225
"""rho: ISA sea-level air density (kg/m^3)."""
COULOMB_PER_MAH = 3.6
OCV_SHAPE = ((0.0, 0.0), (0.05, 0.25), (0.15, 0.42), (0.5, 0.6), (0.85, 0.8), (1.0, 1.0))
"""(state of charge s, g(s)): the normalised open-circuit voltage of a LiPo cell, steep near
empty and full and flat in between (V_oc = V_empty + (V_charged - V_empty) g(s))."""
_JIT = dict(cache=True, nogil=True)
MIN_CURRENT_FOR_ESTIMATE_A = 0.1
"""Below this current the time remaining is unknown (reported as 0, MAVLink's "not known")."""


class BatteryWarning(enum.IntEnum):
    """PX4's battery warning levels (battery_status.warning), ordered by severity."""

    NONE = 0
    LOW = 1
    CRITICAL = 2
    EMERGENCY = 3


class BatteryState(NamedTuple):
    """What the battery carries from one period to the next: charge drawn q (C), energy drawn
    (J), and the worst warning level reached."""

    charge_c: float = 0.0
    energy_j: float = 0.0
    warning: BatteryWarning = BatteryWarning.NONE


class Reading(NamedTuple):
    """One period's battery reading: terminal voltage (V), per-cell voltage (V), current (A),
    state of charge s (0..1), charge and energy drawn (mAh, J), time left at this current (s,
    NaN unknown), cell count, warning level."""

    voltage_v: float
    cell_v: float
    current_a: float
    remaining: float
    consumed_mah: float
    energy_j: float
    time_left_s: float
    n_cells: int
    warning: BatteryWarning


def rotor_power_w(thrust_n, p: Mapping[str, float]) -> float:
    """Step 1: electrical power (W) of rotors giving thrusts F_i (N, (4,)); negative thrust counts
    as none."""
    f = np.asarray(thrust_n, dtype=float).tolist()
    return _rotor_power_w(f[0], f[1], f[2], f[3], p["bat_rotor_r"], p["bat_eta"])


@njit(**_JIT)
def _rotor_power_w(f0, f1, f2, f3, rotor_r, eta):
    total = 0.0  # summed in rotor order, as sum() of the F_i^(3/2) that are positive
    for f in (f0, f1, f2, f3):
        if f > 0.0:
            total += f ** 1.5
    return total / math.sqrt(2.0 * AIR_DENSITY_KG_M3 * (math.pi * rotor_r ** 2)) / eta


@njit(**_JIT)
def _ocv_shape(s):
    """g(s): OCV_SHAPE interpolated linearly, s in [0, 1]."""
    for i in range(len(OCV_SHAPE) - 1):
        x0, g0 = OCV_SHAPE[i]
        x1, g1 = OCV_SHAPE[i + 1]
        if s <= x1:
            return g0 + (g1 - g0) * (s - x0) / (x1 - x0)
    return OCV_SHAPE[-1][1]


def open_circuit_cell_v(soc: float, p: Mapping[str, float]) -> float:
    """Step 2: V_oc(s) per cell (V), s clamped to [0, 1]."""
    return _open_circuit_cell_v(float(soc), p["bat_v_empty"], p["bat_v_charged"])


@njit(**_JIT)
def _open_circuit_cell_v(soc, v_empty, v_charged):
    s = min(max(soc, 0.0), 1.0)
    return v_empty + (v_charged - v_empty) * _ocv_shape(s)


def pack_current_a(power_w: float, v_oc: float, n_cells: int, r_cell_ohm: float) -> float:
    """Step 3: the current (A) that delivers power_w from n cells of open-circuit voltage v_oc (V)
    and internal resistance r_cell_ohm (Ohm) each."""
    return _pack_current_a(float(power_w), float(v_oc), float(n_cells), float(r_cell_ohm))


@njit(**_JIT)
def _pack_current_a(power_w, v_oc, n_cells, r_cell_ohm):
    if power_w <= 0.0 or v_oc <= 0.0:
        return 0.0
    if r_cell_ohm <= 0.0:
        return power_w / (n_cells * v_oc)
    disc = v_oc * v_oc - 4.0 * r_cell_ohm * power_w / n_cells
    return (v_oc - math.sqrt(max(disc, 0.0))) / (2.0 * r_cell_ohm)


def capacity_c(p: Mapping[str, float]) -> float:
    """Q: the capacity in coulombs."""
    return p["bat_capacity"] * COULOMB_PER_MAH


def state_of_charge(state: BatteryState, p: Mapping[str, float]) -> float:
    """s = 1 - q / Q, clamped to [0, 1]."""
    return min(max(1.0 - state.charge_c / capacity_c(p), 0.0), 1.0)


def warning_level(soc: float, p: Mapping[str, float]) -> BatteryWarning:
    """The level for state of charge soc (PX4: emergency, critical, low thresholds)."""
    return BatteryWarning(_level(float(soc), p["bat_emergen_thr"], p["bat_crit_thr"], p["bat_low_thr"]))


@njit(**_JIT)
def _level(soc, emergency_thr, critical_thr, low_thr):
    """warning_level as the BatteryWarning's int."""
    if soc < emergency_thr:
        return 3
    if soc < critical_thr:
        return 2
    if soc < low_thr:
        return 1
    return 0


def discharge(state: BatteryState, thrust_n: np.ndarray, period_s: float,
              p: Mapping[str, float]) -> tuple[BatteryState, Reading]:
    """Steps 1-4 for one period of rotor thrusts thrust_n (N, (4,)) lasting period_s (s)."""
    after, voltage, current = discharged(state, thrust_n, period_s, p)
    return after, reading(after, voltage, current, p)


def discharged(state: BatteryState, thrust_n: np.ndarray, period_s: float,
               p: Mapping[str, float]) -> tuple[BatteryState, float, float]:
    """`discharge` without building the Reading: (state after, terminal voltage V, current A).
    The vehicle runs this every period (`discharged_by_rotors`) and builds the reading only when
    it is read."""
    f = np.asarray(thrust_n, dtype=float).tolist()
    out = _discharged(state.charge_c, state.energy_j, int(state.warning), f[0], f[1], f[2], f[3], period_s,
                      row_array(p), 0)
    return _after(state, out)


def discharged_by_rotors(state: BatteryState, omega: np.ndarray, period_s: float,
                         row: np.ndarray) -> tuple[BatteryState, float, float]:
    """`discharged` for rotor speeds omega (4,) (rad/s; F_i = b Omega_i^2, Eq. 3) and the
    parameters as `row_array` gives them: one compiled call, the per-period path."""
    return _after(state, _discharged_by_rotors(state.charge_c, state.energy_j, int(state.warning), omega,
                                               period_s, row))


def _after(state: BatteryState, out) -> tuple[BatteryState, float, float]:
    """(state after, voltage V, current A) from the compiled discharge's (charge, energy, level,
    voltage, current)."""
    warning = state.warning if out[2] == state.warning else BatteryWarning(out[2])
    return BatteryState(out[0], out[1], warning), out[3], out[4]


_ROW_B, _ROW_ROTOR_R, _ROW_ETA, _ROW_N_CELLS, _ROW_R, _ROW_DRAIN, _ROW_CAPACITY_C, _ROW_V_EMPTY, _ROW_V_CHARGED, \
    _ROW_EMERGEN, _ROW_CRIT, _ROW_LOW = range(12)


@njit(**_JIT)
def _discharged(charge_c, energy_j, warning, f0, f1, f2, f3, period_s, rp, col):
    """Steps 1-4 for thrusts f0..f3 (N) with the parameters of column col of rp (ROW_SYMBOLS
    rows, one column per vehicle): (charge C, energy J, warning level, voltage V, current A)."""
    n, r = rp[_ROW_N_CELLS, col], rp[_ROW_R, col]
    capacity = rp[_ROW_CAPACITY_C, col]
    v_oc = _open_circuit_cell_v(min(max(1.0 - charge_c / capacity, 0.0), 1.0), rp[_ROW_V_EMPTY, col],
                                rp[_ROW_V_CHARGED, col])
    current = _pack_current_a(_rotor_power_w(f0, f1, f2, f3, rp[_ROW_ROTOR_R, col], rp[_ROW_ETA, col]), v_oc, n, r)
    voltage = n * (v_oc - current * r)
    drawn = current * period_s * rp[_ROW_DRAIN, col]
    charge = charge_c + drawn
    soc = min(max(1.0 - charge / capacity, 0.0), 1.0)
    level = _level(soc, rp[_ROW_EMERGEN, col], rp[_ROW_CRIT, col], rp[_ROW_LOW, col])
    return charge, energy_j + voltage * drawn, max(warning, level), voltage, current


@njit(**_JIT)
def _discharged_by_rotors(charge_c, energy_j, warning, omega, period_s, row):
    b = row[_ROW_B, 0]
    return _discharged(charge_c, energy_j, warning, b * omega[0] ** 2, b * omega[1] ** 2, b * omega[2] ** 2,
                       b * omega[3] ** 2, period_s, row, 0)


@njit(**_JIT)
def _discharged_rows(charge_c, energy_j, warning, omega, period_s, rp, charge, energy, level, voltage, current):
    for i in range(charge_c.shape[0]):
        b = rp[_ROW_B, i]
        charge[i], energy[i], level[i], voltage[i], current[i] = _discharged(
            charge_c[i], energy_j[i], warning[i], b * omega[i, 0] ** 2, b * omega[i, 1] ** 2, b * omega[i, 2] ** 2,
            b * omega[i, 3] ** 2, period_s, rp, i)


def reading_after(state: BatteryState, load: tuple[float, float] | None, p: Mapping[str, float]) -> Reading:
    """The reading of `state` under load = (terminal voltage V, current A) of the last period
    (`discharged`), or unloaded when load is None."""
    return idle_reading(state, p) if load is None else reading(state, *load, p)


def idle_reading(state: BatteryState, p: Mapping[str, float]) -> Reading:
    """The reading with no load (before the first period, or with the motors off)."""
    voltage = _unloaded_v(state.charge_c, float(int(p["bat_n_cells"])), capacity_c(p), p["bat_v_empty"],
                          p["bat_v_charged"])
    return reading(state, voltage, 0.0, p)


def reading(state: BatteryState, voltage_v: float, current_a: float, p: Mapping[str, float]) -> Reading:
    n = int(p["bat_n_cells"])
    cell_v, soc, consumed_mah, time_left = _reading_values(state.charge_c, float(voltage_v), float(current_a),
                                                           float(n), capacity_c(p), p["bat_drain_mult"])
    return Reading(voltage_v, cell_v, current_a, soc, consumed_mah, state.energy_j, time_left, n, state.warning)


@njit(**_JIT)
def _unloaded_v(charge_c, n_cells, capacity_c, v_empty, v_charged):
    """The terminal voltage (V) with no load: n V_oc(s) of the state of charge s = 1 - q / Q."""
    return n_cells * _open_circuit_cell_v(min(max(1.0 - charge_c / capacity_c, 0.0), 1.0), v_empty, v_charged)


@njit(**_JIT)
def _reading_values(charge_c, voltage_v, current_a, n_cells, capacity_c, drain_mult):
    """The reading's derived fields of charge drawn charge_c (C) at terminal voltage voltage_v (V)
    and current current_a (A): (cell voltage V, state of charge s, charge drawn mAh, time left at
    this current s, NaN below MIN_CURRENT_FOR_ESTIMATE_A)."""
    soc = min(max(1.0 - charge_c / capacity_c, 0.0), 1.0)
    drain_a = current_a * drain_mult
    time_left = soc * capacity_c / drain_a if drain_a >= MIN_CURRENT_FOR_ESTIMATE_A else math.nan
    return voltage_v / n_cells, soc, charge_c / COULOMB_PER_MAH, time_left


@njit(**_JIT)
def status_row_into(out, i, charge_c, load, loaded, rp):
    """Vehicle i's reading of a fleet's battery rows (charge_c (n,) C, load (2, n) the last
    period's terminal voltage V and current A, loaded (n,): a last period, rp the columns of
    row_values; unloaded: reading_after of None) into out: voltage V, current A, charge drawn mAh,
    state of charge, time left s, cell count (battery_status's order)."""
    n, capacity = rp[_ROW_N_CELLS, i], rp[_ROW_CAPACITY_C, i]
    q = charge_c[i]
    if loaded[i]:
        voltage, current = load[0, i], load[1, i]
    else:
        voltage, current = _unloaded_v(q, n, capacity, rp[_ROW_V_EMPTY, i], rp[_ROW_V_CHARGED, i]), 0.0
    _, soc, consumed_mah, time_left = _reading_values(q, voltage, current, n, capacity, rp[_ROW_DRAIN, i])
    out[0], out[1], out[2], out[3], out[4], out[5] = voltage, current, consumed_mah, soc, time_left, n


ROW_SYMBOLS = ("b", "bat_rotor_r", "bat_eta", "bat_n_cells", "bat_r_internal", "bat_drain_mult", "bat_capacity",
               "bat_v_empty", "bat_v_charged", "bat_emergen_thr", "bat_crit_thr", "bat_low_thr")
"""The parameters the discharge reads, in the order of `row_values` (bat_capacity in mAh there
becomes coulombs)."""


def row_values(p: Mapping[str, float]) -> list[float]:
    """One vehicle's parameters for the discharge, in ROW_SYMBOLS order (a fleet keeps them as
    the columns of a (12, n) array and refreshes one when that vehicle's parameters change)."""
    values = [float(p[s]) for s in ROW_SYMBOLS]
    values[3] = float(int(values[3]))
    values[6] = capacity_c(p)
    return values


def row_array(p: Mapping[str, float]) -> np.ndarray:
    """row_values as a (12, 1) column: what `discharged_by_rotors` takes."""
    return np.array(row_values(p)).reshape(len(ROW_SYMBOLS), 1)


def discharged_rows(charge_c: np.ndarray, energy_j: np.ndarray, warning: np.ndarray, omega: np.ndarray,
                    period_s: float, rp: np.ndarray) -> tuple[np.ndarray, ...]:
    """`discharged` for every vehicle of a fleet at once: rows of charge_c (C), energy_j (J),
    warning (int levels), rotor speeds omega (n, 4) (rad/s; F_i = b Omega_i^2), rp (12, n) the
    columns of row_values. Returns (charge, energy, warning, terminal voltage V, current A), each
    (n,): the same compiled steps as one vehicle's, bit for bit."""
    n = charge_c.shape[0]
    out = (np.empty(n), np.empty(n), np.empty(n, dtype=np.int64), np.empty(n), np.empty(n))
    _discharged_rows(np.ascontiguousarray(charge_c, dtype=np.float64), np.ascontiguousarray(energy_j, dtype=np.float64),
                     np.ascontiguousarray(warning, dtype=np.int64), np.ascontiguousarray(omega, dtype=np.float64),
                     float(period_s), np.ascontiguousarray(rp, dtype=np.float64), *out)
    return out
