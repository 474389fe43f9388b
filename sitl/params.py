"""Every parameter of the vehicle, declared once: value, unit, allowed range, paper reference.

The numerics read parameters from a plain mapping `{symbol: float}` (``defaults()``), in the
paper's symbols. The MAVLink parameter table (``sitl.mav.params``), the TOML config file
(``load_overrides``) and ``docs/params.md`` (``markdown_table``) are all derived from ``PARAMS``.

Choice-valued options (controller form, filter preset, ...) are integers with named choices, so
that they can be MAVLink parameters too.
"""

from __future__ import annotations

import enum
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping


class Applies(enum.Enum):
    """When a stored parameter value takes effect (PX4 stores any value it is sent and applies a
    reboot-required one at the next boot)."""

    LIVE = "live"
    """At the next control period."""
    REBOOT = "reboot"
    """At the next MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (until then the value in force is the old one)."""
    START = "start"
    """At the next start of sitl-quad: the process's pacing period, shared by a fleet."""


@dataclass(frozen=True)
class Param:
    """One declared parameter.

    symbol: the name the numerics use (the paper's symbol where it has one).
    mav_name: the MAVLink param_id (<= 16 characters).
    choices: for option parameters, the names of the integer values 0, 1, ...
    applies: when a change takes effect (Applies): at the next period, at the next reboot
    (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN) or at the next start of sitl-quad.
    """

    symbol: str
    mav_name: str
    value: float
    unit: str
    low: float
    high: float
    ref: str
    doc: str
    choices: tuple[str, ...] = field(default=())
    is_int: bool = False
    applies: Applies = Applies.LIVE

    def check(self, value: float) -> float:
        """The value as stored, or ValueError naming the parameter and the allowed range."""
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{self.mav_name}: {value} is not a finite number")
        if not self.low <= value <= self.high:
            raise ValueError(f"{self.mav_name}: {value:g} is outside [{self.low:g}, {self.high:g}]")
        if self.integer and value != int(value):
            raise ValueError(f"{self.mav_name}: {value:g} is not a whole number")
        return value

    @property
    def integer(self) -> bool:
        """True for integer and option parameters: MAV_PARAM_TYPE_INT32 on the wire, as PX4 types them."""
        return self.is_int or bool(self.choices)

    def choice_name(self, value: float) -> str:
        """The name of an option value (for docs and messages)."""
        return self.choices[int(value)] if self.choices else f"{value:g}"


def _p(symbol, mav, value, unit, low, high, ref, doc, **kw) -> Param:
    return Param(symbol, mav, float(value), unit, float(low), float(high), ref, doc, **kw)


def _opt(symbol, mav, value, choices, ref, doc, applies=Applies.LIVE) -> Param:
    return Param(symbol, mav, float(value), "", 0.0, float(len(choices) - 1), ref, doc,
                 choices=tuple(choices), applies=applies)


PLANT = (
    _p("m", "QUAD_M", 2.0, "kg", 0.1, 50.0, "Table 1", "total mass"),
    _p("l", "QUAD_L", 0.2, "m", 0.01, 5.0, "Table 1", "rotor arm length"),
    _p("Ix", "QUAD_IX", 1.2, "N s^2/rad", 1e-3, 100.0, "Table 1", "moment of inertia about x"),
    _p("Iy", "QUAD_IY", 1.2, "N s^2/rad", 1e-3, 100.0, "Table 1", "moment of inertia about y"),
    _p("Iz", "QUAD_IZ", 2.2, "N s^2/rad", 1e-3, 100.0, "Table 1", "moment of inertia about z"),
    _p("Jr", "QUAD_JR", 0.2, "N s^2/rad", 0.0, 10.0, "Table 1", "rotor moment of inertia"),
    _p("K1", "QUAD_K1", 0.01, "N s/m", 0.0, 10.0, "Table 1", "translational drag x"),
    _p("K2", "QUAD_K2", 0.01, "N s/m", 0.0, 10.0, "Table 1", "translational drag y"),
    _p("K3", "QUAD_K3", 0.01, "N s/m", 0.0, 10.0, "Table 1", "translational drag z"),
    _p("K4", "QUAD_K4", 0.012, "N s/rad", 0.0, 10.0, "Table 1", "rotational drag roll"),
    _p("K5", "QUAD_K5", 0.012, "N s/rad", 0.0, 10.0, "Table 1", "rotational drag pitch"),
    _p("K6", "QUAD_K6", 0.012, "N s/rad", 0.0, 10.0, "Table 1", "rotational drag yaw"),
    _p("g", "QUAD_G", 9.8, "m/s^2", 0.0, 20.0, "Table 1", "gravity"),
    _p("b", "QUAD_B", 5.0, "N s^2", 1e-3, 100.0, "Table 1", "rotor thrust coefficient, F = b Omega^2"),
    _p("d", "QUAD_D", 2.0, "N m s^2", 1e-3, 100.0, "Table 1", "rotor drag coefficient"),
)

SMC = (
    _p("cz", "SMC_CZ", 1.0, "1/s", 0.0, 50.0, "Table 2", "altitude surface slope s1"),
    _p("cpsi", "SMC_CPSI", 1.0, "1/s", 0.0, 50.0, "Table 2", "yaw surface slope s2"),
    _p("eps1", "SMC_EPS1", 0.8, "m/s^2", 0.0, 50.0, "Table 2", "reaching gain sgn(s1)"),
    _p("eps2", "SMC_EPS2", 0.8, "rad/s^2", 0.0, 50.0, "Table 2", "reaching gain sgn(s2)"),
    _p("eta1", "SMC_ETA1", 2.0, "1/s", 0.0, 50.0, "Table 2", "reaching gain s1"),
    _p("eta2", "SMC_ETA2", 2.0, "1/s", 0.0, 50.0, "Table 2", "reaching gain s2"),
    _p("k1", "SMC_K1", 11.0, "1/s", 0.0, 100.0, "Table 2",
       "c1 = k1 m / (u1 cos(phi) cos(psi)) (x velocity)"),
    _p("k2", "SMC_K2", 6.0, "1/s^2", 0.0, 100.0, "Table 2",
       "c2 = k2 m / (u1 cos(phi) cos(psi)) (x position)"),
    _p("k5", "SMC_K5", 11.0, "1/s", 0.0, 100.0, "Table 2",
       "c5 = -k5 m / (u1 cos(psi)) (y velocity)"),
    _p("k6", "SMC_K6", 6.0, "1/s^2", 0.0, 100.0, "Table 2",
       "c6 = -k6 m / (u1 cos(psi)) (y position)"),
    _p("c3", "SMC_C3", 1.0, "-", 1e-3, 100.0, "Table 2", "pitch rate weight in s3"),
    _p("c4", "SMC_C4", 6.0, "1/s", 0.0, 100.0, "Table 2", "pitch weight in s3"),
    _p("c7", "SMC_C7", 1.0, "-", 1e-3, 100.0, "Table 2", "roll rate weight in s4"),
    _p("c8", "SMC_C8", 6.0, "1/s", 0.0, 100.0, "Table 2", "roll weight in s4"),
    _p("eps3", "SMC_EPS3", 0.5, "rad/s^2", 0.0, 50.0, "Table 2", "reaching gain sgn(s3)"),
    _p("eps4", "SMC_EPS4", 0.5, "rad/s^2", 0.0, 50.0, "Table 2", "reaching gain sgn(s4)"),
    _p("eta3", "SMC_ETA3", 5.0, "1/s", 0.0, 50.0, "Table 2", "reaching gain s3"),
    _p("eta4", "SMC_ETA4", 5.0, "1/s", 0.0, 50.0, "Table 2", "reaching gain s4"),
)

FIXED = (
    _p("fix_margin", "SMC_FIX_MARGIN", 0.25, "-", 0.05, 0.95, "docs/paper.md",
       "fixed form: keeps (c4/c3 + eta3 + eps3/phi3) T <= 2 margin (sampled-data limit is 2)"),
    _p("phi1", "SMC_PHI1", 0.5, "m/s", 1e-4, 10.0, "docs/paper.md",
       "fixed form: boundary layer of s1 (sat(s/phi) replaces sgn)"),
    _p("phi2", "SMC_PHI2", 0.5, "rad/s", 1e-4, 10.0, "docs/paper.md", "fixed form: boundary layer of s2"),
    _p("phi3", "SMC_PHI3", 0.5, "rad/s", 1e-4, 10.0, "docs/paper.md", "fixed form: boundary layer of s3"),
    _p("phi4", "SMC_PHI4", 0.5, "rad/s", 1e-4, 10.0, "docs/paper.md", "fixed form: boundary layer of s4"),
    _p("tilt_max", "SMC_TILT_MAX", 0.35, "rad", 0.01, 1.2, "docs/paper.md",
       "fixed form: limit of the attitude the x/y channels may ask for"),
)

OKF = (
    _opt("filter", "OKF_PRESET", 1, ("paper", "tuned", "adaptive"), "Sec. 4.1",
         "paper: Q = R = P(0) = 1; tuned: Q, R from the noise model (OKF_* below); adaptive: Q, R "
         "estimated online per DOF, starting from 1 (OKF_AD_* below)"),
    _opt("okf_b", "OKF_B_FORM", 1, ("euler", "zoh"), "Eq. 5",
         "input matrix: Euler B = [0, T]' as Eq. 5, or exact zero-order hold [T^2/2, T]'"),
    _p("q_pos", "OKF_Q_POS", 0.003, "(m/s^2)^2", 1e-9, 1e3, "Eq. 9",
       "tuned: acceleration noise variance, position DOFs (G = [T^2/2, T]')"),
    _p("q_ang", "OKF_Q_ANG", 0.003, "(rad/s^2)^2", 1e-9, 1e3, "Eq. 9",
       "tuned: acceleration noise variance, angle DOFs"),
    _p("r_pos", "OKF_R_POS", 0.1 ** 2 / 3, "m^2", 1e-12, 1e3, "Eq. 10",
       "tuned: position measurement variance (uniform +-a has a^2/3)"),
    _p("r_ang", "OKF_R_ANG", 0.01 ** 2 / 3, "rad^2", 1e-12, 1e3, "Eq. 10",
       "tuned: angle measurement variance"),
    _p("p0", "OKF_P0", 1.0, "m^2 | rad^2", 1e-9, 1e6, "Sec. 4.1", "initial covariance P_i(0) = p0 I"),
    _p("q_floor", "OKF_Q_FLOOR", 3e-3, "(m/s^2)^2 | (rad/s^2)^2", 1e-9, 1e3, "docs/paper.md",
       "tuned preset in sitl-batch and --paper: Q = process noise variance + this floor (sitl-quad derives "
       "Q from it when --paper starts)", applies=Applies.START),
)

ADAPTIVE = (
    _p("ad_win_q", "OKF_AD_WIN_Q", 10.0, "s", 0.05, 600.0, "docs/paper.md",
       "adaptive: memory of the recursive maximum-likelihood estimate of Q (forgetting 1 - T / window)"),
    _p("ad_win_r", "OKF_AD_WIN_R", 5.0, "s", 0.05, 600.0, "docs/paper.md",
       "adaptive: memory of the second-difference covariance matching of R"),
    _p("ad_jump", "OKF_AD_JUMP", 4.0, "-", 1.5, 1e3, "docs/paper.md",
       "adaptive: R's average restarts at the newest sample when its short (window / 5, at least OKF_AD_SHORT_N periods) average differs from it by this factor"),
    _p("ad_gate", "OKF_AD_GATE", 25.0, "-", 4.0, 1e6, "docs/paper.md",
       "adaptive: an innovation with nu^2 / S above this raises ln Q at the largest rate (the model is short)"),
    _p("ad_nis_high", "OKF_AD_NIS_HI", 2.0, "-", 1.0, 1e6, "docs/paper.md",
       "adaptive: when the short (OKF_AD_SHORT_N) average of nu^2 / E (E: the innovation variance at the gains used, okf.adapt) exceeds this, Q's information forgets over that short window"),
    _p("ad_rate", "OKF_AD_RATE", 2.236, "1/sqrt(s)", 0.01, 100.0, "docs/paper.md",
       "adaptive: a step of ln Q is at most rate sqrt(T) (the steps' noise grows as sqrt(T): the clip bites "
       "the same share of it at any T; 1 per period at T = 0.2 s)"),
    _p("ad_q_min", "OKF_AD_Q_MIN", 3e-3, "(m/s^2)^2 | (rad/s^2)^2", 1e-12, 1e3, "docs/paper.md",
       "adaptive: floor of the estimated Q (the per-DOF model is never exact: the tuned floor)"),
    _p("ad_q_max", "OKF_AD_Q_MAX", 1e3, "(m/s^2)^2 | (rad/s^2)^2", 1e-12, 1e6, "docs/paper.md",
       "adaptive: ceiling of the estimated Q"),
    _p("ad_r_min_pos", "OKF_AD_RMIN_POS", 1e-4, "m^2", 1e-15, 1e3, "docs/paper.md",
       "adaptive: floor of the estimated position R (a real position sensor is never exact: 1 cm)"),
    _p("ad_r_min_ang", "OKF_AD_RMIN_ANG", 1e-6, "rad^2", 1e-15, 1e3, "docs/paper.md",
       "adaptive: floor of the estimated angle R (0.06 deg)"),
    _p("ad_r_max", "OKF_AD_R_MAX", 1e3, "m^2 | rad^2", 1e-15, 1e6, "docs/paper.md",
       "adaptive: ceiling of the estimated R"),
    _p("ad_drift", "OKF_AD_DRIFT", 3.0, "-", 0.5, 1e6, "docs/paper.md",
       "adaptive: when the short (OKF_AD_SHORT_N) average of ln Q's score exceeds this many of its sigmas, Q's information forgets over that short window"),
    _p("ad_q_wide", "OKF_AD_Q_WIDE", 0.05, "(m/s^2)^2 | (rad/s^2)^2", 1e-12, 1e3, "docs/paper.md",
       "adaptive: when R's average restarts (the noise changed), ln Q restarts from at least this (Q is not known "
       "either; at or below OKF_AD_Q_MIN: off)"),
    _opt("ad_p_floor", "OKF_AD_P_FLOOR", 1, ("off", "on"), "docs/paper.md",
         "adaptive: P(k|k) is not let below Q H + R J, the covariance the present Q and R give at the gains used"),
    _p("ad_short_n", "OKF_AD_SHORT_N", 5.0, "periods", 2.0, 1e4, "docs/paper.md",
       "adaptive: the short averages (R's restart test, the NIS and score guards) remember the longer of R window / 5 "
       "and this many periods (nu^2 / S is one number a period: an average of n scatters by about sqrt(2 / n))"),
)

OPTIONS = (
    _opt("controller", "SMC_FORM", 1, ("paper", "fixed"), "Eq. 4",
         "paper: Eq. 4 as printed (misprints corrected); fixed: sampled-data safe gains, "
         "boundary layer, heading-frame x/y, tilt and thrust limits"),
    _opt("rotor_clip", "QUAD_ROTOR_CLIP", 0, ("ideal", "clip"), "Eq. 3",
         "ideal: the plant applies u as Eqs. 1-2 do; clip: squared rotor speeds are clipped at 0 "
         "and u is what the clipped rotors give"),
    _opt("ground", "QUAD_GROUND", 0, ("off", "on"), "-", "ground plane at z = 0"),
    _p("dt", "SIM_DT", 0.02, "s", 0.001, 0.5, "Sec. 4", "control period T", applies=Applies.START),
    _p("h_max", "SIM_H_MAX", 0.005, "s", 1e-4, 0.05, "-",
       "largest RK4 step inside one control period", applies=Applies.REBOOT),
)

NOISE = (
    _p("noise_pos", "SIM_NOISE_POS", 0.1, "m", 0.0, 10.0, "Sec. 4.1",
       "sitl-quad: uniform measurement noise amplitude on positions"),
    _p("noise_ang", "SIM_NOISE_ANG", 0.01, "rad", 0.0, 1.0, "Sec. 4.1",
       "sitl-quad: uniform measurement noise amplitude on Euler angles"),
    _p("noise_acc", "SIM_NOISE_ACC", 0.0, "m/s^2 | rad/s^2", 0.0, 10.0, "Sec. 4.2",
       "sitl-quad: uniform process noise amplitude on the six accelerations"),
)

VEHICLE = (
    _p("takeoff_alt", "MIS_TAKEOFF_ALT", 2.5, "m", 0.1, 100.0, "PX4", "default takeoff altitude"),
    _p("of_loss_t", "COM_OF_LOSS_T", 1.0, "s", 0.0, 60.0, "PX4", "offboard setpoint loss timeout"),
    _opt("obl_act", "COM_OBL_RC_ACT", 5,
         ("position", "altitude", "manual", "return", "land", "hold"), "PX4",
         "action on offboard loss (0-2 hold here, as there is no RC)"),
    _p("rc_in_mode", "COM_RC_IN_MODE", 4, "", 0, 4, "PX4", "4: no RC required", is_int=True),
    _p("land_speed", "MPC_LAND_SPEED", 0.5, "m/s", 0.1, 5.0, "PX4", "descent speed when landing"),
    _p("rtl_alt", "RTL_RETURN_ALT", 2.5, "m", 0.5, 100.0, "PX4", "altitude of the return leg"),
    _opt("dll_act", "NAV_DLL_ACT", 0, ("disabled", "hold", "return", "land"), "PX4",
         "action when no ground-station HEARTBEAT arrived for COM_DL_LOSS_T (off by default, as PX4 SITL)"),
    _p("dl_loss_t", "COM_DL_LOSS_T", 10.0, "s", 1.0, 300.0, "PX4", "ground-station link loss timeout",
       is_int=True),
    _p("xy_vel_max", "MPC_XY_VEL_MAX", 12.0, "m/s", 0.5, 20.0, "PX4",
       "offboard: largest horizontal speed of the reference"),
    _p("z_vel_max_up", "MPC_Z_VEL_MAX_UP", 3.0, "m/s", 0.5, 8.0, "PX4", "offboard: largest climb speed"),
    _p("z_vel_max_dn", "MPC_Z_VEL_MAX_DN", 1.5, "m/s", 0.5, 4.0, "PX4", "offboard: largest descent speed"),
)

MISSION = (
    _p("acc_rad", "NAV_ACC_RAD", 2.0, "m", 0.05, 200.0, "PX4",
       "mission: horizontal acceptance radius of a waypoint whose param2 is 0 (PX4 multicopters use 2 m)"),
    _p("alt_rad", "NAV_MC_ALT_RAD", 0.8, "m", 0.05, 10.0, "PX4", "mission: vertical acceptance radius"),
    _p("xy_cruise", "MPC_XY_CRUISE", 2.0, "m/s", 0.5, 20.0, "PX4",
       "mission: horizontal speed until a DO_CHANGE_SPEED (PX4's default is 5 m/s)"),
)

BATTERY = (
    _p("bat_capacity", "BAT1_CAPACITY", 5000.0, "mAh", 50.0, 100000.0, "PX4", "battery capacity Q",
       applies=Applies.REBOOT),
    _p("bat_n_cells", "BAT1_N_CELLS", 4, "", 1, 14, "PX4", "cells in series n (14: MAVLink's cell fields)",
       is_int=True, applies=Applies.REBOOT),
    _p("bat_v_charged", "BAT1_V_CHARGED", 4.05, "V", 3.0, 4.4, "PX4", "full cell voltage V_charged",
       applies=Applies.REBOOT),
    _p("bat_v_empty", "BAT1_V_EMPTY", 3.5, "V", 2.5, 4.0, "PX4", "empty cell voltage V_empty",
       applies=Applies.REBOOT),
    _p("bat_r_internal", "BAT1_R_INTERNAL", 0.005, "Ohm", 0.0, 0.2, "PX4",
       "internal resistance per cell R (PX4's -1, estimate online, is not offered)", applies=Applies.REBOOT),
    _p("bat_low_thr", "BAT_LOW_THR", 0.15, "norm", 0.12, 0.5, "PX4", "state of charge below which the battery is low"),
    _p("bat_crit_thr", "BAT_CRIT_THR", 0.07, "norm", 0.05, 0.25, "PX4",
       "state of charge below which the battery is critical"),
    _p("bat_emergen_thr", "BAT_EMERGEN_THR", 0.05, "norm", 0.03, 0.1, "PX4",
       "state of charge below which the battery is an emergency"),
    _opt("bat_act", "COM_LOW_BAT_ACT", 0, ("warning", "return", "land", "return_or_land"), "PX4",
         "battery failsafe: warn only; return (critical and emergency); land (critical); "
         "return at critical, land at emergency"),
    _p("bat_rotor_r", "SIM_ROTOR_R", 0.12, "m", 0.01, 2.0, "-", "battery model: rotor radius r (disc area pi r^2)"),
    _p("bat_eta", "SIM_BAT_ETA", 0.5, "-", 0.05, 1.0, "-",
       "battery model: efficiency eta from electrical to ideal induced power"),
    _p("bat_drain_mult", "SIM_BAT_MULT", 1.0, "-", 0.0, 10000.0, "-",
       "battery model: drain multiplier k (charge drawn = k I T; 0 never drains)"),
)

GEOFENCE = (
    _opt("gf_action", "GF_ACTION", 2, ("none", "warning", "hold", "return", "terminate", "land"), "PX4",
         "geofence breach: nothing; a warning; hold; return; flight termination (motors off, reboot to fly "
         "again); land"),
    _p("gf_max_hor", "GF_MAX_HOR_DIST", 0.0, "m", 0.0, 10000.0, "PX4",
       "geofence: largest horizontal distance of the estimate from home (0: no limit)"),
    _p("gf_max_ver", "GF_MAX_VER_DIST", 0.0, "m", 0.0, 10000.0, "PX4",
       "geofence: largest height of the estimate above home (0: no limit)"),
)

LOGGER = (
    _p("sdlog_mode", "SDLOG_MODE", 0, "", -1, 2, "PX4",
       "flight log (with --log-dir): -1 none; 0 from arming to disarming; 1 from boot to the first disarming "
       "(then per armed period); 2 from boot to shutdown (PX4's 3, by an RC switch, is not offered); "
       "a reboot is a new boot", is_int=True, applies=Applies.REBOOT),
)

PARAMS: tuple[Param, ...] = (PLANT + SMC + FIXED + OKF + ADAPTIVE + OPTIONS + NOISE + VEHICLE + MISSION + BATTERY
                             + GEOFENCE + LOGGER)
BY_SYMBOL: dict[str, Param] = {p.symbol: p for p in PARAMS}
BY_MAV_NAME: dict[str, Param] = {p.mav_name: p for p in PARAMS}

assert len(BY_SYMBOL) == len(PARAMS) and len(BY_MAV_NAME) == len(PARAMS)
assert all(len(p.mav_name) <= 16 for p in PARAMS)


def defaults() -> dict[str, float]:
    """A fresh mapping {symbol: value} of every declared default."""
    return {p.symbol: p.value for p in PARAMS}


VEHICLE_START: dict[str, float] = {"ground": 1.0}
"""sitl-quad's start values where they differ from the declared defaults (sitl-batch keeps those):
the vehicle stands on a ground plane. These are the defaults its parameter metadata announces."""


def vehicle_defaults() -> dict[str, float]:
    """A fresh mapping {symbol: value} of sitl-quad's values at start, before any --config / --param."""
    return with_overrides(defaults(), VEHICLE_START)


def with_overrides(base: Mapping[str, float], overrides: Mapping[str, object]) -> dict[str, float]:
    """A copy of `base` with overrides applied, keyed by symbol or MAVLink name.

    Option values may be given by choice name ("fixed"). Raises ValueError naming the key and
    the allowed range for an unknown key or an out-of-range value.
    """
    out = dict(base)
    for key, raw in overrides.items():
        param = BY_SYMBOL.get(key) or BY_MAV_NAME.get(key)
        if param is None:
            raise ValueError(f"unknown parameter {key!r}")
        if param.choices and isinstance(raw, str):
            if raw not in param.choices:
                raise ValueError(f"{param.mav_name}: {raw!r} is not one of {', '.join(param.choices)}")
            raw = param.choices.index(raw)
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise ValueError(f"{param.mav_name}: {raw!r} is not a number")
        out[param.symbol] = param.check(raw)
    return out


def load_overrides(path: Path) -> dict[str, object]:
    """The overrides of a TOML file: a flat table of `symbol_or_mav_name = value`."""
    with open(path, "rb") as f:
        data = tomllib.load(f)
    flat: dict[str, object] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            flat.update(value)
        else:
            flat[key] = value
    return flat


def apply_at_reboot(p: dict[str, float], pending: dict[str, float]) -> None:
    """Move the pending values that apply at reboot into the mapping in force p (in place); the
    ones that apply at start stay pending."""
    for symbol in [s for s in pending if BY_SYMBOL[s].applies is Applies.REBOOT]:
        p[symbol] = pending.pop(symbol)


_APPLIES_NOTE = {Applies.LIVE: "", Applies.REBOOT: " (*after reboot*)", Applies.START: " (*at start*)"}


def markdown_table() -> str:
    """docs/params.md, generated from PARAMS (a test fails when the committed file is stale)."""
    lines = [
        "# Parameters",
        "",
        "Generated from `sitl/params.py` by `python -m sitl.params > docs/params.md`; do not edit.",
        "Every row is a MAVLink parameter (PARAM_SET stores any value in range and echoes it, as PX4",
        "does; it takes effect at the next period, or *after reboot* (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN),",
        "or *at start* of sitl-quad; INT32 values travel bytewise in the float field, as PX4 sends them), a key of",
        "the `--config` TOML file (by symbol or MAVLink name) and a key the numerics read.",
        "",
        "| MAVLink name | type | symbol | default | unit | range | source | meaning |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in PARAMS:
        default = p.choice_name(p.value) if p.choices else f"{p.value:g}"
        rng = " / ".join(f"{i} {c}" for i, c in enumerate(p.choices)) if p.choices else f"{p.low:g} .. {p.high:g}"
        doc = p.doc + _APPLIES_NOTE[p.applies]
        kind = "INT32" if p.integer else "REAL32"
        lines.append(f"| `{p.mav_name}` | {kind} | `{p.symbol}` | {default} | {p.unit} | {rng} | {p.ref} | {doc} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(markdown_table(), end="")
