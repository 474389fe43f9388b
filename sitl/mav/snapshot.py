"""One period's telemetry in MAVLink's frames and units, converted once, when a stream needs it.

The only place where the vehicle's paper-frame numbers become NED/FRD numbers for the wire (it
calls sitl.frames for every conversion). Estimate and truth come from the same sample, so they
share one time base (time_usec = simulated time of the sample). Every field is computed on first
use and kept (functools.cached_property): a period whose due streams read only the estimate
converts only the estimate, and each conversion runs once however many streams read it.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np
from numba import njit

from sitl import battery, frames
from sitl.mav import fields
from sitl.flight.vehicle import Vehicle

class cached_property:  # noqa: N801 - used as functools.cached_property is
    """functools.cached_property without its per-instance lock (Python 3.11 takes an RLock on
    every first read, a measurable share of a period's telemetry): a Snapshot belongs to one
    thread. The value is stored in the instance's __dict__, so later reads never come here."""

    def __init__(self, fn):
        self.fn = fn
        self.name = fn.__name__
        self.__doc__ = fn.__doc__

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        value = obj.__dict__[self.name] = self.fn(obj)
        return value


class Kinematics(NamedTuple):
    """A state in MAVLink terms: local NED (m, m/s, m/s^2), FRD body rates (rad/s), Z-Y-X Euler
    angles of FRD in NED (rad), quaternion [w, x, y, z], geodetic (deg, deg, m AMSL), and the
    integer fields the streams send, already scaled, rounded and clamped (sitl.mav.fields).
    Floats are wire-safe Python floats (NaN where not finite, clamped to +-FLT_MAX)."""

    pos_ned_m: list[float]
    vel_ned_m_s: list[float]
    acc_ned_m_s2: list[float]
    euler_rad: list[float]
    rates_frd_rad_s: list[float]
    quat: list[float]
    lat_deg: float
    lon_deg: float
    alt_m: float
    groundspeed_m_s: float
    """|(vn, ve)| (m/s), float32-safe."""
    climb_m_s: float
    """-vd (m/s), float32-safe."""
    lat_e7: int
    lon_e7: int
    alt_mm: int
    """AMSL (int32 mm)."""
    rel_alt_mm: int
    """Above home, -down (int32 mm)."""
    vel_cm_s: list[int]
    """vn, ve, vd (int16 cm/s)."""
    hdg_cdeg: int
    """Yaw as a heading, 0..35999 cdeg (UINT16_MAX unknown)."""
    groundspeed_cm_s: int
    """|(vn, ve)| (uint16 cm/s)."""
    acc_mg: list[int]
    """NED accelerations (int16 milli-g)."""


_N_FLOATS, _N_INTS = 24, 12
_G_M_S2 = 9.80665
"""Standard gravity: HIL_STATE_QUATERNION's accelerations are in mG."""


@njit(cache=True, nogil=True)
def _wire_from_vector(k, f, n):
    """The wire fields of a (22,) kinematics_ned vector k: floats f (_N_FLOATS,), integers n (_N_INTS,)."""
    for i in range(22):
        f[i] = fields.wire_f32(k[i])
    speed = math.hypot(f[3], f[4])
    f[22] = fields.wire_f32(speed)
    f[23] = fields.wire_f32(-f[5])
    i32_lo, i32_hi, i16_lo, i16_hi = -2147483648, 2147483647, -32768, 32767
    n[0] = fields.clamped(f[19] * 1e7, i32_lo, i32_hi)
    n[1] = fields.clamped(f[20] * 1e7, i32_lo, i32_hi)
    n[2] = fields.clamped(f[21] * 1000.0, i32_lo, i32_hi)
    n[3] = fields.clamped(-f[2] * 1000.0, i32_lo, i32_hi)
    for j in range(3):
        n[4 + j] = fields.clamped(f[3 + j] * 100.0, i16_lo, i16_hi)
        n[9 + j] = fields.clamped(f[6 + j] / _G_M_S2 * 1000.0, i16_lo, i16_hi)
    n[7] = fields.heading_cdeg(f[11])
    n[8] = fields.clamped(100.0 * speed, 0, 65535)


@njit(cache=True, nogil=True)
def _wire_kinematics(x, acc6, lat0, lon0, alt0, f, n):
    k = np.empty(22)
    frames.kinematics_ned_into(x, acc6, lat0, lon0, alt0, k)
    _wire_from_vector(k, f, n)


def _tri9(i: int, j: int) -> int:
    """Index of (i, j), i <= j, in the row-major upper triangle of a 9 x 9 matrix."""
    return i * 9 - i * (i - 1) // 2 + (j - i)


_COV9_ACC_ROWS = tuple(_tri9(i, j) for i in range(9) for j in range(i, 9) if j >= 6)
"""Where the acceleration rows and columns sit in LOCAL_POSITION_NED_COV's triangle."""
_COV9_AXES = tuple((_tri9(a, a), _tri9(a + 3, a + 3), _tri9(a, a + 3)) for a in range(3))
"""Per NED axis: where its position variance, velocity variance and their covariance go."""


_ZEROS6 = np.zeros(6)
_COV_LAYOUT = {"pose_var": 0, "vel_var": 6, "pos_vel": 12, "pose21": 15, "vel21": 36, "cov45": 57, "size": 102}
"""Where each part sits in the snapshot's covariance vector (Snapshot._covariances)."""


@njit(cache=True, nogil=True)
def _wire_covariances(P, out):
    """frames.dof_covariances_ned_into, then the triangles: ODOMETRY's two 21-element ones and
    LOCAL_POSITION_NED_COV's 45-element one, wire-safe (the variances themselves as they are)."""
    pose_var, vel_var, pos_vel = out[0:6], out[6:12], out[12:15]
    frames.dof_covariances_ned_into(P, pose_var, vel_var, pos_vel)
    pose21, vel21, cov45 = out[15:36], out[36:57], out[57:102]
    pose21[:] = 0.0
    vel21[:] = 0.0
    for i in range(6):
        pose21[frames.TRIU21_DIAGONAL[i]] = fields.wire_f32(pose_var[i])
        vel21[frames.TRIU21_DIAGONAL[i]] = fields.wire_f32(vel_var[i])
    cov45[:] = 0.0
    for i in _COV9_ACC_ROWS:
        cov45[i] = math.nan
    for a in range(3):
        pp, vv, pv = _COV9_AXES[a]
        cov45[pp] = fields.wire_f32(pose_var[a])
        cov45[vv] = fields.wire_f32(vel_var[a])
        cov45[pv] = fields.wire_f32(pos_vel[a])


def _split(f: list[float], n: list[int], fo: int = 0, no: int = 0) -> Kinematics:
    """The Kinematics of the wire floats f[fo:fo + _N_FLOATS] and integers n[no:no + _N_INTS]."""
    return Kinematics(f[fo:fo + 3], f[fo + 3:fo + 6], f[fo + 6:fo + 9], f[fo + 9:fo + 12], f[fo + 12:fo + 15],
                      f[fo + 15:fo + 19], f[fo + 19], f[fo + 20], f[fo + 21], f[fo + 22], f[fo + 23],
                      n[no], n[no + 1], n[no + 2], n[no + 3], n[no + 4:no + 7], n[no + 7], n[no + 8], n[no + 9:no + 12])


class Part(enum.IntFlag):
    """What a stream reads of a snapshot that the snapshot converts in one compiled call."""

    ESTIMATE = 1
    TRUTH = 2
    COVARIANCES = 4


_ESTIMATE, _TRUTH, _COVARIANCES = int(Part.ESTIMATE), int(Part.TRUTH), int(Part.COVARIANCES)
ALL_PARTS = _ESTIMATE | _TRUTH | _COVARIANCES
"""Part bits as plain ints (the snapshot combines them every period)."""
_F_TRUTH, _F_COV = _N_FLOATS, 2 * _N_FLOATS
"""Offsets in the merged float vector: [estimate | truth | covariances (_COV_LAYOUT)]; integers
[estimate | truth]."""


@njit(cache=True, nogil=True)
def _wire_parts(parts, est, acc_cmd, truth, truth_acc, P, lat0, lon0, alt0, f, n):
    """The parts asked for (Part bits) of one snapshot into f (2 _N_FLOATS + 102,) and n (2 _N_INTS,)."""
    k = np.empty(22)
    if parts & 1:
        frames.kinematics_ned_into(est, acc_cmd, lat0, lon0, alt0, k)
        _wire_from_vector(k, f[0:_N_FLOATS], n[0:_N_INTS])
    if parts & 2:
        frames.kinematics_ned_into(truth, truth_acc, lat0, lon0, alt0, k)
        _wire_from_vector(k, f[_F_TRUTH:_F_TRUTH + _N_FLOATS], n[_N_INTS:2 * _N_INTS])
    if parts & 4:
        _wire_covariances(P, f[_F_COV:])


def kinematics_from_vector(v: np.ndarray) -> Kinematics:
    """The Kinematics of a (22,) vector of frames.kinematics_ned(_one)."""
    f, n = np.empty(_N_FLOATS), np.empty(_N_INTS, dtype=np.int64)
    _wire_from_vector(np.ascontiguousarray(v, dtype=np.float64), f, n)
    return _split(f.tolist(), n.tolist())


def _kinematics(x: np.ndarray, acc6: np.ndarray, home: frames.Home) -> Kinematics:
    """The Kinematics of one state x (12,) with accelerations acc6 (6,) (paper frame): one
    compiled call (frames.kinematics_ned_into, then the wire rules)."""
    f, n = np.empty(_N_FLOATS), np.empty(_N_INTS, dtype=np.int64)
    _wire_kinematics(_f64(x), _f64(acc6), home[0], home[1], home[2], f, n)
    return _split(f.tolist(), n.tolist())


@njit(cache=True, nogil=True)
def _wire_kinematics_rows(rows, x, acc6, lat0, lon0, alt0, f, n):
    k = np.empty(22)
    for j in range(rows.shape[0]):
        i = rows[j]
        frames.kinematics_ned_into(x[i], acc6[i], lat0[i], lon0[i], alt0[i], k)
        _wire_from_vector(k, f[j], n[j])


def kinematics_rows(rows: np.ndarray, x: np.ndarray, acc6: np.ndarray,
                    homes: np.ndarray) -> list[tuple[Kinematics, np.ndarray, np.ndarray]]:
    """(Kinematics, wire floats, wire integers) of rows `rows` (int indices) of states x (n, 12)
    with accelerations acc6 (n, 6) about homes (3, n) (lat0, lon0 deg, alt0 m): what _kinematics
    gives each, in one compiled call (a fleet converts every vehicle due this period at once)."""
    m = len(rows)
    f, n = np.empty((m, _N_FLOATS)), np.empty((m, _N_INTS), dtype=np.int64)
    _wire_kinematics_rows(np.asarray(rows, dtype=np.int64), _f64(x), _f64(acc6), homes[0], homes[1], homes[2], f, n)
    return [(_split(fr, nr), f[j], n[j]) for j, (fr, nr) in enumerate(zip(f.tolist(), n.tolist()))]


def _f64(a) -> np.ndarray:
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=np.float64)


class Snapshot:
    """Everything the streams send for one period (attributes as below, computed when first read).

    Reads the vehicle's records of this period (sample, state, reference) when a field is first
    asked for: the server takes a new snapshot every period after the step, and the streams read
    it before anything else changes the vehicle.
    """

    def __init__(self, v: Vehicle, home: frames.Home, previous: "Snapshot | None" = None):
        self.home = home
        self._v = v
        self.time_usec: int = int(round(v.last_sample_t * 1e6))
        self._parts = ALL_PARTS
        self._preset: tuple[np.ndarray, np.ndarray] | None = None
        if previous is not None and "_target" in previous.__dict__ and previous._ref is v.ref \
                and previous.home == home:
            self._ref, self._target = previous._ref, previous._target  # the same reference object: unchanged

    def preset_estimate(self, estimate: Kinematics, floats: np.ndarray, ints: np.ndarray) -> None:
        """Take `estimate` as this snapshot's estimate, with its wire floats (_N_FLOATS,) and
        integers (_N_INTS,) (computed for several vehicles at once by kinematics_rows, from the
        same sample: the same numbers the snapshot's own conversion would give)."""
        self.__dict__["estimate"] = estimate
        self._preset = (floats, ints)
        self._parts &= ~_ESTIMATE

    @cached_property
    def _record(self) -> tuple:
        """What this period's sample gives the streams: (truth x, truth accelerations, estimate,
        measurement y, innovation nu, its variance S, collective thrust u1), read on first use
        (a fleet vehicle's sample is a set of views built when asked for)."""
        v = self._v
        s = v.last_sample
        if s is None:
            return v.state.x, np.zeros(6), v.estimate, v.state.x[0:6], None, None, 0.0
        truth_acc = s.truth_acc if s.truth_acc is not None else v.truth_accelerations()
        return s.truth, truth_acc, s.est, s.y, s.nu, s.S, float(s.u[0])

    @cached_property
    def _P(self) -> np.ndarray:
        return self._v.state.P

    @cached_property
    def _ref(self):
        return self._v.ref

    @cached_property
    def throttle_pct(self) -> float:
        """Collective thrust u1 as a percentage of twice the hover thrust m g."""
        p = self._v.p
        return 50.0 * self._record[6] / (p["m"] * p["g"])

    @cached_property
    def battery(self) -> battery.Reading:
        """The battery after this period (SI units; the streams scale them)."""
        v = self._v
        return battery.reading_after(v.battery, v.battery_load, v.p)

    def needs(self, parts: int) -> None:
        """Convert only these parts when the first of them is read (the streams due this period
        need no more: Server.emit); `parts`: Part bits as an int. By default every part is
        converted at that first read."""
        self._parts = parts

    @cached_property
    def _wire_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The parts of self._parts as wire floats (2 _N_FLOATS + 102,) and integers
        (2 _N_INTS,), in one compiled call; a preset estimate is copied in."""
        rec = self._record
        f, n = np.empty(2 * _N_FLOATS + _COV_LAYOUT["size"]), np.empty(2 * _N_INTS, dtype=np.int64)
        home = self.home
        _wire_parts(self._parts, _f64(rec[2]), _f64(self._v.state.acc_cmd), _f64(rec[0]), _f64(rec[1]),
                    _f64(self._P), home[0], home[1], home[2], f, n)
        if self._preset is not None:
            f[0:_N_FLOATS], n[0:_N_INTS] = self._preset
        return f, n

    @cached_property
    def _wire(self) -> tuple[list[float], list[int]]:
        """_wire_arrays as Python lists (what the stream functions take)."""
        f, n = self._wire_arrays
        return f.tolist(), n.tolist()

    def _ask(self, part: int) -> None:
        """Convert `part` too (a stream read more than its streams.NEEDS entry says)."""
        if not self._parts & part:
            self._parts |= part
            self.__dict__.pop("_wire_arrays", None)
            self.__dict__.pop("_wire", None)

    def wire_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(floats, integers) of the parts asked for (needs()), for sitl.mav.wirespec: the
        estimate at [0:_N_FLOATS] / [0:_N_INTS], the truth after it, then the covariances
        (_COV_LAYOUT) in the floats."""
        return self._wire_arrays

    def wire_lists(self) -> tuple[list[float], list[int]]:
        """wire_arrays() as Python lists, made once (the flight log reads them: sitl.mav.flightlog)."""
        return self._wire

    @cached_property
    def estimate(self) -> Kinematics:
        """The filter's estimate x(k|k), with the accelerations the command implies."""
        self._ask(_ESTIMATE)
        f, n = self._wire
        return _split(f, n)

    @cached_property
    def truth(self) -> Kinematics:
        """The plant's true state, with its accelerations (Eqs. 1-2, process noise not included)."""
        self._ask(_TRUTH)
        f, n = self._wire
        return _split(f, n, _F_TRUTH, _N_INTS)

    @cached_property
    def measured(self) -> Kinematics:
        """The measurement (positions, angles; rates zero): what a GPS and an AHRS would report.
        A measurement that was not finite is reported as the truth."""
        truth_x, y_m = self._record[0], self._record[3]
        y = np.zeros(12)
        y[0:6] = np.where(np.isfinite(y_m), y_m, truth_x[0:6])
        return _kinematics(y, np.zeros(6), self.home)

    @cached_property
    def _covariances(self) -> list[float]:
        """The filter's covariances in NED, laid out as _COV_LAYOUT."""
        self._ask(_COVARIANCES)
        return self._wire[0][_F_COV:]

    @property
    def pose_var_ned(self) -> list[float]:
        """(6,) variances of north, east, down (m^2), roll, pitch, yaw (rad^2)."""
        return self._covariances[0:6]

    @property
    def vel_var_ned(self) -> list[float]:
        """(6,) variances of vn, ve, vd (m^2/s^2) and of the Euler-angle rates (rad^2/s^2)."""
        return self._covariances[6:12]

    @property
    def pose_cov_21(self) -> list[float]:
        """diag(pose_var_ned) as MAVLink's 21-element row-major upper triangle (ODOMETRY), wire-safe."""
        return self._covariances[15:36]

    @property
    def vel_cov_21(self) -> list[float]:
        return self._covariances[36:57]

    @property
    def pos_vel_cov_45(self) -> list[float]:
        """LOCAL_POSITION_NED_COV.covariance: the row-major upper triangle of the 9 x 9 matrix of
        (north, east, down, vn, ve, vd, an, ae, ad): per axis its position and velocity variance
        and their covariance (m^2, m^2/s^2, m^2/s), 0 between axes, NaN in the acceleration rows
        (not estimated)."""
        return self._covariances[57:102]

    @cached_property
    def nis(self) -> np.ndarray:
        """(6,) normalised innovation squared per DOF (north, east, down, roll, pitch, yaw)."""
        nu, S = self._record[4], self._record[5]
        if nu is None:
            return np.zeros(6)
        return np.nan_to_num(nu * nu / S)

    @cached_property
    def _target(self) -> tuple[list[float], list[float], float]:
        """The reference in NED (converted again only when the vehicle has a new reference object:
        an unchanged reference is the same object, sitl.flight.position)."""
        k = _kinematics(np.concatenate([self._ref.pos, self._ref.vel]), _ZEROS6, self.home)
        return k.pos_ned_m, k.vel_ned_m_s, k.euler_rad[2]

    @property
    def target_pos_ned_m(self) -> list[float]:
        """The reference position, local NED (m), wire-safe."""
        return self._target[0]

    @property
    def target_vel_ned_m_s(self) -> list[float]:
        """The reference velocity, local NED (m/s), wire-safe."""
        return self._target[1]

    @property
    def target_yaw_rad(self) -> float:
        return self._target[2]


def take(v: Vehicle, home: frames.Home, previous: Snapshot | None = None) -> Snapshot:
    """The snapshot of the vehicle's last sample (or of its initial state before the first);
    what has not changed since `previous` (the last period's) is taken from it."""
    return Snapshot(v, home, previous)
