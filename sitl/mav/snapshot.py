"""One period's telemetry in MAVLink's frames and units, converted once for every stream.

The only place where the vehicle's paper-frame numbers become NED/FRD numbers for the wire (it
calls sitl.frames for every conversion). Estimate and truth come from the same sample, so they
share one time base (time_usec = simulated time of the sample).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sitl import frames
from sitl.vehicle import Vehicle


class Kinematics(NamedTuple):
    """A state in MAVLink terms: local NED (m, m/s, m/s^2), FRD body rates (rad/s), Z-Y-X Euler
    angles of FRD in NED (rad), quaternion [w, x, y, z], geodetic (deg, deg, m AMSL)."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    euler_rad: np.ndarray
    rates_frd_rad_s: np.ndarray
    quat: np.ndarray
    lat_deg: float
    lon_deg: float
    alt_m: float


class Snapshot(NamedTuple):
    """Everything the streams send for one period."""

    time_usec: int
    estimate: Kinematics
    truth: Kinematics
    pose_var_ned: np.ndarray
    """(6,) variances of north, east, down (m^2), roll, pitch, yaw (rad^2)."""
    vel_var_ned: np.ndarray
    """(6,) variances of vn, ve, vd (m^2/s^2) and of the Euler-angle rates (rad^2/s^2)."""
    pose_cov_21: np.ndarray
    """diag(pose_var_ned) as MAVLink's 21-element row-major upper triangle (ODOMETRY)."""
    vel_cov_21: np.ndarray
    pos_vel_cov_ned: np.ndarray
    """(3,) covariance of each NED position with its own velocity (m^2/s)."""
    nis: np.ndarray
    """(6,) normalised innovation squared per DOF (north, east, down, roll, pitch, yaw)."""
    measured: Kinematics
    """The measurement (positions, angles; rates zero): what a GPS and an AHRS would report."""
    target_pos_ned_m: np.ndarray
    target_vel_ned_m_s: np.ndarray
    target_yaw_rad: float
    throttle_pct: float
    """Collective thrust u1 as a percentage of twice the hover thrust m g."""
    home: frames.Home


def _kinematics(x: np.ndarray, acc6: np.ndarray, home: frames.Home) -> Kinematics:
    pos = frames.pos_ned_m(x)
    lat, lon, alt = frames.geodetic_from_ned(pos[0], pos[1], pos[2], home)
    return Kinematics(pos, frames.vel_ned_m_s(x), frames.accel_ned_m_s2(acc6), frames.euler_ned_frd_rad(x),
                      frames.body_rates_frd_rad_s(x), frames.quaternion_ned_frd(x),
                      float(lat), float(lon), float(alt))


def take(v: Vehicle, home: frames.Home) -> Snapshot:
    """The snapshot of the vehicle's last sample (or of its initial state before the first)."""
    s = v.last_sample
    if s is None:
        truth_x, est_x, t = v.state.x, v.estimate, 0.0
        P = v.state.P
        y = np.concatenate([v.state.x[0:6], np.zeros(6)])
        nis = np.zeros(6)
        thrust = 0.0
    else:
        truth_x, est_x, t, P = s.truth, s.est, s.t, s.P
        y = np.concatenate([np.where(np.isfinite(s.y), s.y, s.truth[0:6]), np.zeros(6)])
        nis = np.nan_to_num(s.nu * s.nu / s.S)
        thrust = float(s.u[0])
    pose_var, vel_var = frames.variances_ned_from_dof_cov(P)
    ref = v.ref
    ref_x = np.concatenate([ref.pos, ref.vel])
    return Snapshot(
        time_usec=int(round(t * 1e6)),
        estimate=_kinematics(est_x, v.state.acc_cmd, home),
        truth=_kinematics(truth_x, v.truth_accelerations(), home),
        pose_var_ned=pose_var,
        vel_var_ned=vel_var,
        pose_cov_21=frames.upper_triangle_21(pose_var),
        vel_cov_21=frames.upper_triangle_21(vel_var),
        pos_vel_cov_ned=P[0:3, 0, 1].copy(),
        nis=nis,
        measured=_kinematics(y, np.zeros(6), home),
        target_pos_ned_m=frames.pos_ned_m(ref_x),
        target_vel_ned_m_s=frames.vel_ned_m_s(ref_x),
        target_yaw_rad=float(frames.euler_ned_frd_rad(ref_x)[2]),
        throttle_pct=50.0 * thrust / (v.p["m"] * v.p["g"]),
        home=home,
    )
