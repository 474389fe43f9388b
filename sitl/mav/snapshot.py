"""One period's telemetry in MAVLink's frames and units, converted once, when a stream needs it.

The only place where the vehicle's paper-frame numbers become NED/FRD numbers for the wire (it
calls sitl.frames for every conversion). Estimate and truth come from the same sample, so they
share one time base (time_usec = simulated time of the sample). Every field is computed on first
use and kept (functools.cached_property): a period whose due streams read only the estimate
converts only the estimate, and each conversion runs once however many streams read it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sitl import battery, frames
from sitl.mav import fields
from sitl.vehicle import Vehicle

_K = frames.KINEMATICS_LAYOUT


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
    angles of FRD in NED (rad), quaternion [w, x, y, z], geodetic (deg, deg, m AMSL).
    Lists of wire-safe Python floats (sitl.mav.fields.wire_floats: NaN where not finite)."""

    pos_ned_m: list[float]
    vel_ned_m_s: list[float]
    acc_ned_m_s2: list[float]
    euler_rad: list[float]
    rates_frd_rad_s: list[float]
    quat: list[float]
    lat_deg: float
    lon_deg: float
    alt_m: float


def kinematics_from_vector(v: np.ndarray) -> Kinematics:
    """The (22,) vector of frames.kinematics_ned(_one), made wire-safe and split."""
    w = fields.wire_floats(v)
    return Kinematics(w[_K["pos_ned_m"]], w[_K["vel_ned_m_s"]], w[_K["acc_ned_m_s2"]], w[_K["euler_rad"]],
                      w[_K["rates_frd_rad_s"]], w[_K["quat"]], w[_K["lat_deg"]], w[_K["lon_deg"]], w[_K["alt_m"]])


def _kinematics(x: np.ndarray, acc6: np.ndarray, home: frames.Home) -> Kinematics:
    return kinematics_from_vector(frames.kinematics_ned_one(x, acc6, home))


class Snapshot:
    """Everything the streams send for one period (attributes as below, computed when first read).

    Reads the vehicle's records of this period (sample, state, reference) when a field is first
    asked for: the server takes a new snapshot every period after the step, and the streams read
    it before anything else changes the vehicle.
    """

    def __init__(self, v: Vehicle, home: frames.Home):
        self.home = home
        self._v = v
        self.time_usec: int = int(round(v.last_sample_t * 1e6))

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

    @cached_property
    def estimate(self) -> Kinematics:
        """The filter's estimate x(k|k), with the accelerations the command implies."""
        return _kinematics(self._record[2], self._v.state.acc_cmd, self.home)

    @cached_property
    def truth(self) -> Kinematics:
        """The plant's true state, with its accelerations (Eqs. 1-2, process noise not included)."""
        return _kinematics(self._record[0], self._record[1], self.home)

    @cached_property
    def measured(self) -> Kinematics:
        """The measurement (positions, angles; rates zero): what a GPS and an AHRS would report.
        A measurement that was not finite is reported as the truth."""
        truth_x, y_m = self._record[0], self._record[3]
        y = np.zeros(12)
        y[0:6] = np.where(np.isfinite(y_m), y_m, truth_x[0:6])
        return _kinematics(y, np.zeros(6), self.home)

    @cached_property
    def _variances(self) -> tuple[np.ndarray, np.ndarray]:
        return frames.variances_ned_from_dof_cov(self._P)

    @property
    def pose_var_ned(self) -> np.ndarray:
        """(6,) variances of north, east, down (m^2), roll, pitch, yaw (rad^2)."""
        return self._variances[0]

    @property
    def vel_var_ned(self) -> np.ndarray:
        """(6,) variances of vn, ve, vd (m^2/s^2) and of the Euler-angle rates (rad^2/s^2)."""
        return self._variances[1]

    @cached_property
    def pose_cov_21(self) -> list[float]:
        """diag(pose_var_ned) as MAVLink's 21-element row-major upper triangle (ODOMETRY), wire-safe."""
        return fields.wire_floats(frames.upper_triangle_21(self.pose_var_ned))

    @cached_property
    def vel_cov_21(self) -> list[float]:
        return fields.wire_floats(frames.upper_triangle_21(self.vel_var_ned))

    @cached_property
    def pos_vel_cov_ned(self) -> np.ndarray:
        """(3,) covariance of each NED position with its own velocity (m^2/s)."""
        return self._P[0:3, 0, 1].copy()

    @cached_property
    def nis(self) -> np.ndarray:
        """(6,) normalised innovation squared per DOF (north, east, down, roll, pitch, yaw)."""
        nu, S = self._record[4], self._record[5]
        if nu is None:
            return np.zeros(6)
        return np.nan_to_num(nu * nu / S)

    @cached_property
    def _target(self) -> tuple[list[float], list[float], float]:
        k = kinematics_from_vector(frames.kinematics_ned_one(np.concatenate([self._ref.pos, self._ref.vel]),
                                                             np.zeros(6), self.home))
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


def take(v: Vehicle, home: frames.Home) -> Snapshot:
    """The snapshot of the vehicle's last sample (or of its initial state before the first)."""
    return Snapshot(v, home)
