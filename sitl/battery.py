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

AIR_DENSITY_KG_M3 = 1.225
"""rho: ISA sea-level air density (kg/m^3)."""
COULOMB_PER_MAH = 3.6
OCV_SHAPE = ((0.0, 0.0), (0.05, 0.25), (0.15, 0.42), (0.5, 0.6), (0.85, 0.8), (1.0, 1.0))
"""(state of charge s, g(s)): the normalised open-circuit voltage of a LiPo cell, steep near
empty and full and flat in between (V_oc = V_empty + (V_charged - V_empty) g(s))."""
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
    as none. (Plain floats: it runs every period of every vehicle.)"""
    area = math.pi * p["bat_rotor_r"] ** 2
    total = sum(f ** 1.5 for f in np.asarray(thrust_n, dtype=float).tolist() if f > 0.0)
    return total / math.sqrt(2.0 * AIR_DENSITY_KG_M3 * area) / p["bat_eta"]


def _ocv_shape(s: float) -> float:
    """g(s): OCV_SHAPE interpolated linearly, s in [0, 1]."""
    for (x0, g0), (x1, g1) in zip(OCV_SHAPE, OCV_SHAPE[1:]):
        if s <= x1:
            return g0 + (g1 - g0) * (s - x0) / (x1 - x0)
    return OCV_SHAPE[-1][1]


def open_circuit_cell_v(soc: float, p: Mapping[str, float]) -> float:
    """Step 2: V_oc(s) per cell (V), s clamped to [0, 1]."""
    s = min(max(soc, 0.0), 1.0)
    return p["bat_v_empty"] + (p["bat_v_charged"] - p["bat_v_empty"]) * _ocv_shape(s)


def pack_current_a(power_w: float, v_oc: float, n_cells: int, r_cell_ohm: float) -> float:
    """Step 3: the current (A) that delivers power_w from n cells of open-circuit voltage v_oc (V)
    and internal resistance r_cell_ohm (Ohm) each."""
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
    if soc < p["bat_emergen_thr"]:
        return BatteryWarning.EMERGENCY
    if soc < p["bat_crit_thr"]:
        return BatteryWarning.CRITICAL
    if soc < p["bat_low_thr"]:
        return BatteryWarning.LOW
    return BatteryWarning.NONE


def discharge(state: BatteryState, thrust_n: np.ndarray, period_s: float,
              p: Mapping[str, float]) -> tuple[BatteryState, Reading]:
    """Steps 1-4 for one period of rotor thrusts thrust_n (N, (4,)) lasting period_s (s)."""
    after, voltage, current = discharged(state, thrust_n, period_s, p)
    return after, reading(after, voltage, current, p)


def discharged(state: BatteryState, thrust_n: np.ndarray, period_s: float,
               p: Mapping[str, float]) -> tuple[BatteryState, float, float]:
    """`discharge` without building the Reading: (state after, terminal voltage V, current A).
    The vehicle runs this every period and builds the reading only when it is read."""
    n = int(p["bat_n_cells"])
    r = p["bat_r_internal"]
    v_oc = open_circuit_cell_v(state_of_charge(state, p), p)
    current = pack_current_a(rotor_power_w(thrust_n, p), v_oc, n, r)
    voltage = n * (v_oc - current * r)
    drawn = current * period_s * p["bat_drain_mult"]
    charge = state.charge_c + drawn
    soc = min(max(1.0 - charge / capacity_c(p), 0.0), 1.0)
    warning = max(state.warning, warning_level(soc, p))
    return BatteryState(charge, state.energy_j + voltage * drawn, warning), voltage, current


def reading_after(state: BatteryState, load: tuple[float, float] | None, p: Mapping[str, float]) -> Reading:
    """The reading of `state` under load = (terminal voltage V, current A) of the last period
    (`discharged`), or unloaded when load is None."""
    return idle_reading(state, p) if load is None else reading(state, *load, p)


def idle_reading(state: BatteryState, p: Mapping[str, float]) -> Reading:
    """The reading with no load (before the first period, or with the motors off)."""
    v_oc = open_circuit_cell_v(state_of_charge(state, p), p)
    return reading(state, int(p["bat_n_cells"]) * v_oc, 0.0, p)


def reading(state: BatteryState, voltage_v: float, current_a: float, p: Mapping[str, float]) -> Reading:
    n = int(p["bat_n_cells"])
    soc = state_of_charge(state, p)
    left_c = soc * capacity_c(p)
    drain_a = current_a * p["bat_drain_mult"]
    time_left = left_c / drain_a if drain_a >= MIN_CURRENT_FOR_ESTIMATE_A else math.nan
    return Reading(voltage_v, voltage_v / n, current_a, soc, state.charge_c / COULOMB_PER_MAH,
                   state.energy_j, time_left, n, state.warning)


class RowParams(NamedTuple):
    """The parameters `discharged_rows` reads, one entry per vehicle of a fleet ((n,) arrays)."""

    b: np.ndarray
    rotor_r: np.ndarray
    eta: np.ndarray
    n_cells: np.ndarray
    r_internal: np.ndarray
    drain_mult: np.ndarray
    capacity_c: np.ndarray
    v_empty: np.ndarray
    v_charged: np.ndarray
    emergen_thr: np.ndarray
    crit_thr: np.ndarray
    low_thr: np.ndarray


ROW_SYMBOLS = ("b", "bat_rotor_r", "bat_eta", "bat_n_cells", "bat_r_internal", "bat_drain_mult", "bat_capacity",
               "bat_v_empty", "bat_v_charged", "bat_emergen_thr", "bat_crit_thr", "bat_low_thr")
"""The parameters of RowParams, in its order (bat_capacity in mAh; RowParams holds coulombs)."""


def row_values(p: Mapping[str, float]) -> list[float]:
    """One vehicle's entries of RowParams (a fleet refreshes a row when its parameters change)."""
    values = [float(p[s]) for s in ROW_SYMBOLS]
    values[3] = float(int(values[3]))
    values[6] = capacity_c(p)
    return values


def discharged_rows(charge_c: np.ndarray, energy_j: np.ndarray, warning: np.ndarray, omega: np.ndarray,
                    period_s: float, rp: RowParams) -> tuple[np.ndarray, ...]:
    """`discharged` for every vehicle of a fleet at once: rows of charge_c (C), energy_j (J),
    warning (int levels), rotor speeds omega (n, 4) (rad/s; F_i = b Omega_i^2). Returns (charge,
    energy, warning, terminal voltage V, current A), each (n,). The same steps 1-4 in the same
    order of operations (tests/test_fleet.py pins it to `discharged`)."""
    thrust = rp.b[:, None] * (omega * omega)  # Eq. 3 per rotor
    lifted = np.where(thrust > 0.0, thrust, 0.0) ** 1.5
    total = ((lifted[:, 0] + lifted[:, 1]) + lifted[:, 2]) + lifted[:, 3]  # step 1
    power = total / np.sqrt(2.0 * AIR_DENSITY_KG_M3 * (math.pi * rp.rotor_r ** 2)) / rp.eta
    soc = np.minimum(np.maximum(1.0 - charge_c / rp.capacity_c, 0.0), 1.0)  # step 2
    g = np.full(soc.shape, OCV_SHAPE[-1][1])
    done = np.zeros(soc.shape, dtype=bool)
    for (x0, g0), (x1, g1) in zip(OCV_SHAPE, OCV_SHAPE[1:]):
        here = ~done & (soc <= x1)
        g = np.where(here, g0 + (g1 - g0) * (soc - x0) / (x1 - x0), g)
        done |= here
    v_oc = rp.v_empty + (rp.v_charged - rp.v_empty) * g
    n, r = rp.n_cells, rp.r_internal  # step 3
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = v_oc * v_oc - 4.0 * r * power / n
        resistive = (v_oc - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * r)
        ideal = power / (n * v_oc)
    current = np.where((power <= 0.0) | (v_oc <= 0.0), 0.0, np.where(r <= 0.0, ideal, resistive))
    voltage = n * (v_oc - current * r)  # step 4
    drawn = current * period_s * rp.drain_mult
    charge = charge_c + drawn
    soc_after = np.minimum(np.maximum(1.0 - charge / rp.capacity_c, 0.0), 1.0)
    level = np.where(soc_after < rp.emergen_thr, int(BatteryWarning.EMERGENCY),
                     np.where(soc_after < rp.crit_thr, int(BatteryWarning.CRITICAL),
                              np.where(soc_after < rp.low_thr, int(BatteryWarning.LOW), int(BatteryWarning.NONE))))
    return charge, energy_j + voltage * drawn, np.maximum(warning, level), voltage, current
