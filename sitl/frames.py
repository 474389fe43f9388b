"""The only conversion between the paper's frame and MAVLink's frames (and local NED <-> geodetic).

Owns: paper (world North-West-Up, body Forward-Left-Up, Z-Y-X Euler angles, Euler-angle rates) to
MAVLink (world local North-East-Down, body Forward-Right-Down, body rates) and back, and the
flat-earth map between local NED and geodetic coordinates about home. Must not import pymavlink,
socket, time or rich: pure numpy functions that broadcast over leading axes (the quaternion from
scipy.spatial.transform.Rotation), plus `kinematics_ned_one`, the same conversions of one state
compiled with numba for the one-vehicle telemetry path (tests/test_frames_fast.py pins it to the
vectorised functions and to scipy).

The paper's state x (..., 12) = [x, y, z, phi, theta, psi, x', y', z', phi', theta', psi'] (see
sitl.plant) has R = Rz(psi) Ry(theta) Rx(phi), rotating body FLU vectors into world NWU. Both frame
changes are the same 180 degree turn about North/Forward, D = diag(1, -1, -1) (D = D' = D^-1):

    pos_ned = D pos,   vel_ned = D vel,   R_ned_frd = D R D = Rz(-psi) Ry(-theta) Rx(phi),

so (roll, pitch, yaw) = (phi, -theta, -psi) exactly. The rates are Euler-angle rates; MAVLink's
rollspeed, pitchspeed, yawspeed are body rates: omega_frd = D W(phi, theta) [phi', theta', psi'].
See docs/frames.md for the matrices and worked examples.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.spatial.transform import Rotation

D_DIAG = np.array([1.0, -1.0, -1.0])
"""The diagonal of D = diag(1, -1, -1): NWU <-> NED and FLU <-> FRD (both ways)."""
DOF_SIGNS = np.concatenate([D_DIAG, D_DIAG])
"""Signs taking the six DOFs (x, y, z, phi, theta, psi) to (north, east, down, roll, pitch, yaw)."""
EARTH_RADIUS_M = 6378137.0
"""WGS-84 equatorial radius, the radius of the flat-earth approximation (m); as in gcs/geo.py."""


def _as_float(a) -> np.ndarray:
    return np.asarray(a, dtype=float)


def wrap_pi_rad(angle_rad):
    """An angle (rad) wrapped into (-pi, pi]; pi stays pi, -pi becomes pi."""
    return np.pi - np.mod(np.pi - _as_float(angle_rad), 2.0 * np.pi)


def pos_ned_m(x) -> np.ndarray:
    """Position (..., 3) [north, east, down] in local NED (m) of the paper state x (..., 12)."""
    return D_DIAG * _as_float(x)[..., 0:3]


def vel_ned_m_s(x) -> np.ndarray:
    """Velocity (..., 3) [vn, ve, vd] in local NED (m/s) of the paper state x (..., 12)."""
    return D_DIAG * _as_float(x)[..., 6:9]


def accel_ned_m_s2(acc6) -> np.ndarray:
    """Acceleration (..., 3) in local NED (m/s^2) from the paper's (..., 6) [x'', y'', z'', ...]."""
    return D_DIAG * _as_float(acc6)[..., 0:3]


def euler_ned_frd_rad(x) -> np.ndarray:
    """Z-Y-X Euler angles (..., 3) [roll, pitch, yaw] (rad) of the FRD body in local NED.

    (roll, pitch, yaw) = (phi, -theta, -psi), yaw wrapped into (-pi, pi]; roll and pitch are the
    paper's angles with the sign flip only. Pitch > 0 is nose up, yaw > 0 turns the nose east.
    """
    x = _as_float(x)
    return np.stack([x[..., 3], -x[..., 4], wrap_pi_rad(-x[..., 5])], axis=-1)


def body_rates_flu_rad_s(x) -> np.ndarray:
    """Body angular velocity (..., 3) [p, q, r] (rad/s) in the FLU body from the Euler-angle rates.

    The Z-Y-X map W(phi, theta): p = phi' - sin(theta) psi',
    q = cos(phi) theta' + sin(phi) cos(theta) psi', r = -sin(phi) theta' + cos(phi) cos(theta) psi'.
    """
    x = _as_float(x)
    phi, theta = x[..., 3], x[..., 4]
    phid, thetad, psid = x[..., 9], x[..., 10], x[..., 11]
    p = phid - np.sin(theta) * psid
    q = np.cos(phi) * thetad + np.sin(phi) * np.cos(theta) * psid
    r = -np.sin(phi) * thetad + np.cos(phi) * np.cos(theta) * psid
    return np.stack([p, q, r], axis=-1)


def body_rates_frd_rad_s(x) -> np.ndarray:
    """Body angular velocity (..., 3) [rollspeed, pitchspeed, yawspeed] (rad/s) in the FRD body.

    omega_frd = D W(phi, theta) [phi', theta', psi'] (see body_rates_flu_rad_s). These are the
    body rates MAVLink expects; the paper's Euler-angle rates are never sent as they are.
    """
    return D_DIAG * body_rates_flu_rad_s(x)


def quaternion_from_euler_ned_frd(roll_rad, pitch_rad, yaw_rad) -> np.ndarray:
    """Unit quaternion (..., 4) [w, x, y, z] (Hamilton) rotating FRD body vectors into NED.

    From Z-Y-X Euler angles (rad): R = Rz(yaw) Ry(pitch) Rx(roll), MAVLink's order and convention
    (scipy's intrinsic "ZYX"), sign chosen with w >= 0.
    """
    angles = np.stack(np.broadcast_arrays(_as_float(yaw_rad), _as_float(pitch_rad), _as_float(roll_rad)), axis=-1)
    q = Rotation.from_euler("ZYX", angles.reshape(-1, 3)).as_quat(canonical=True, scalar_first=True)
    return q.reshape(angles.shape[:-1] + (4,))


def quaternion_ned_frd(x) -> np.ndarray:
    """Attitude quaternion (..., 4) [w, x, y, z] (FRD body -> local NED) of the paper state x."""
    euler = euler_ned_frd_rad(x)
    return quaternion_from_euler_ned_frd(euler[..., 0], euler[..., 1], euler[..., 2])


def dof_pos_from_ned(north_m, east_m, down_m, yaw_rad) -> np.ndarray:
    """Paper setpoint (..., 4) [x, y, z, psi] (m, rad; NWU, psi about Up) from local NED and yaw.

    psi = -yaw is not wrapped; pass it through unwrap_yaw_near before it becomes a setpoint.
    """
    return np.stack(np.broadcast_arrays(
        _as_float(north_m), -_as_float(east_m), -_as_float(down_m), yaw_paper_from_ned(yaw_rad)), axis=-1)


def vel_paper_from_ned(vn_m_s, ve_m_s, vd_m_s) -> np.ndarray:
    """Paper velocity (..., 3) [x', y', z'] (m/s, NWU) from a local NED velocity (m/s)."""
    return np.stack(np.broadcast_arrays(_as_float(vn_m_s), -_as_float(ve_m_s), -_as_float(vd_m_s)), axis=-1)


def yaw_paper_from_ned(yaw_rad):
    """The paper's psi (rad, about Up, positive turns the nose west) from a NED yaw (rad): -yaw."""
    return -_as_float(yaw_rad)


def unwrap_yaw_near(psi_target_rad, psi_now_rad):
    """psi_target + 2 pi k (rad) nearest to psi_now, so a yaw setpoint never asks for a full turn.

    Both in the same frame (the paper's psi); the result is within pi of psi_now.
    """
    psi_now_rad = _as_float(psi_now_rad)
    return psi_now_rad + wrap_pi_rad(_as_float(psi_target_rad) - psi_now_rad)


def cov_ned_from_paper(P6) -> np.ndarray:
    """A (..., 6, 6) covariance over (x, y, z, phi, theta, psi) (or their rates) in NED order.

    Returns S P S with S = diag(1, -1, -1, 1, -1, -1), over (north, east, down, roll, pitch, yaw):
    variances are unchanged, off-diagonals between a flipped and an unflipped axis change sign.
    """
    return DOF_SIGNS[..., :, None] * _as_float(P6) * DOF_SIGNS[..., None, :]


def variances_ned_from_dof_cov(P) -> tuple[np.ndarray, np.ndarray]:
    """(pose variances (..., 6), velocity variances (..., 6)) in NED order from per-DOF filter covariances.

    P (..., 6, 2, 2): one [position, velocity] covariance per DOF (x, y, z, phi, theta, psi), as in
    sitl.okf. Outputs are ordered (north, east, down, roll, pitch, yaw) in m^2, rad^2 and
    (m/s)^2, (rad/s)^2; sign flips leave variances unchanged. The angular velocity variances are
    those of the Euler-angle rates, equal to the body-rate variances at level attitude (W = I).
    """
    P = _as_float(P)
    return P[..., 0, 0].copy(), P[..., 1, 1].copy()


@njit(cache=True, nogil=True)
def dof_covariances_ned_into(P, pose_var, vel_var, pos_vel):
    """variances_ned_from_dof_cov for one vehicle's P (6, 2, 2), compiled, into pose_var (6,)
    and vel_var (6,), and pos_vel (3,): the covariance of each NED position with its own velocity
    (m^2/s; the signs of a flipped axis cancel). tests/test_frames_fast.py pins it."""
    for i in range(6):
        pose_var[i] = P[i, 0, 0]
        vel_var[i] = P[i, 1, 1]
    for i in range(3):
        pos_vel[i] = P[i, 0, 1]



@njit(cache=True, nogil=True)
def dof_ned_into(v, out):
    """A per-DOF vector (6,) of the paper's (x, y, z, phi, theta, psi) (an innovation, a rate) as
    (north, east, down, roll, pitch, yaw): v times DOF_SIGNS, compiled, into out (6,). Variances and
    gains of a DOF are the same in both frames (the sign squares away or cancels)."""
    out[0], out[1], out[2] = v[0], -v[1], -v[2]
    out[3], out[4], out[5] = v[3], -v[4], -v[5]


@njit(cache=True, nogil=True)
def setpoint_ned_into(pos6, vel6, acc6, out):
    """A controller reference (the paper's 6-DOF position, velocity, acceleration) in local NED,
    compiled, into out (11,): position (m), velocity (m/s), acceleration (m/s^2), yaw (rad,
    wrapped into (-pi, pi]) and yaw rate (rad/s, about Down: -psi'), PX4's
    vehicle_local_position_setpoint order (x, y, z, vx, vy, vz, acceleration[3], yaw, yawspeed)."""
    out[0], out[1], out[2] = pos6[0], -pos6[1], -pos6[2]
    out[3], out[4], out[5] = vel6[0], -vel6[1], -vel6[2]
    out[6], out[7], out[8] = acc6[0], -acc6[1], -acc6[2]
    out[9] = math.pi - (math.pi - -pos6[5]) % (2.0 * math.pi)
    out[10] = -vel6[5]

def upper_triangle_21(diag6) -> np.ndarray:
    """MAVLink's 21-element row-major upper triangle (..., 21) of the 6x6 matrix diag(diag6).

    As in ODOMETRY.pose_covariance / velocity_covariance: the units are those of diag6 and every
    off-diagonal entry is 0. The diagonal sits at indices 0, 6, 11, 15, 18, 20.
    """
    diag6 = _as_float(diag6)
    out = np.zeros(diag6.shape[:-1] + (21,))
    out[..., _TRIU_DIAGONAL] = diag6
    return out


TRIU21_DIAGONAL = (0, 6, 11, 15, 18, 20)
"""Where the diagonal of a 6x6 matrix sits in its 21-element row-major upper triangle."""
_TRIU_DIAGONAL = np.array(TRIU21_DIAGONAL)


class Home(NamedTuple):
    """The geodetic point of the local NED origin: WGS-84 degrees and metres AMSL."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float


def ned_from_geodetic(lat_deg, lon_deg, alt_m, home) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local NED (north_m, east_m, down_m) of a geodetic point (deg, deg, m AMSL) about home.

    Equirectangular flat earth with R = EARTH_RADIUS_M: north = radians(lat - lat0) R,
    east = radians(lon - lon0) R cos(radians(lat0)), down = -(alt - alt0); the ground station
    (gcs/geo.py) uses the same formula. home is a Home or any (lat0_deg, lon0_deg, alt0_m).
    """
    lat0_deg, lon0_deg, alt0_m = home
    north_m = np.radians(_as_float(lat_deg) - lat0_deg) * EARTH_RADIUS_M
    east_m = np.radians(_as_float(lon_deg) - lon0_deg) * EARTH_RADIUS_M * np.cos(np.radians(lat0_deg))
    down_m = -(_as_float(alt_m) - alt0_m)
    return north_m, east_m, down_m


def geodetic_from_ned(north_m, east_m, down_m, home) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic (lat_deg, lon_deg, alt_m AMSL) of a local NED point (m) about home.

    The exact inverse of ned_from_geodetic (same flat-earth formula as the ground station).
    """
    lat0_deg, lon0_deg, alt0_m = home
    lat_deg = lat0_deg + np.degrees(_as_float(north_m) / EARTH_RADIUS_M)
    lon_deg = lon0_deg + np.degrees(_as_float(east_m) / (EARTH_RADIUS_M * np.cos(np.radians(lat0_deg))))
    alt_m = alt0_m - _as_float(down_m)
    return lat_deg, lon_deg, alt_m


def ned_from_heading_frame(forward, right, down, yaw_rad) -> tuple[float, float, float]:
    """A vector given in the heading frame (forward, right, down: the body frame turned by yaw
    only, as MAVLink's BODY_NED / BODY_OFFSET_NED frames use it) in local NED, for yaw (rad, NED)."""
    c, s = float(np.cos(yaw_rad)), float(np.sin(yaw_rad))
    return forward * c - right * s, forward * s + right * c, down


def yaw_rate_paper_from_ned(yaw_rate_rad_s: float) -> float:
    """psi' (rad/s, about z up) from a NED yaw rate (rad/s, about z down)."""
    return -yaw_rate_rad_s


KINEMATICS_LAYOUT = {"pos_ned_m": slice(0, 3), "vel_ned_m_s": slice(3, 6), "acc_ned_m_s2": slice(6, 9),
                     "euler_rad": slice(9, 12), "rates_frd_rad_s": slice(12, 15), "quat": slice(15, 19),
                     "lat_deg": 19, "lon_deg": 20, "alt_m": 21}
"""Where each quantity sits in the (22,) vector of kinematics_ned / kinematics_ned_one."""


def kinematics_ned(x, acc6, home) -> np.ndarray:
    """One state in MAVLink terms (..., 22), laid out as KINEMATICS_LAYOUT, from the functions
    above: NED position, velocity, acceleration (m, m/s, m/s^2; acc6 (..., 6) the paper's
    accelerations), FRD-in-NED Euler angles (rad), FRD body rates (rad/s), the quaternion, and
    geodetic latitude, longitude (deg) and altitude (m AMSL) about home."""
    x = _as_float(x)
    pos = pos_ned_m(x)
    lat, lon, alt = geodetic_from_ned(pos[..., 0], pos[..., 1], pos[..., 2], home)
    return np.concatenate([pos, vel_ned_m_s(x), accel_ned_m_s2(acc6), euler_ned_frd_rad(x), body_rates_frd_rad_s(x),
                           quaternion_ned_frd(x), np.stack([lat, lon, alt], axis=-1)], axis=-1)


def kinematics_ned_one(x: np.ndarray, acc6: np.ndarray, home) -> np.ndarray:
    """kinematics_ned for one state x (12,) and acc6 (6,), compiled: the per-period telemetry path.

    The same formulas written per scalar (the quaternion by the half-angle product that scipy's
    from_euler("ZYX") computes); tests/test_frames_fast.py pins it to kinematics_ned and scipy.
    """
    out = np.empty(22)
    lat0, lon0, alt0 = home
    kinematics_ned_into(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(acc6, dtype=np.float64),
                        float(lat0), float(lon0), float(alt0), out)
    return out


@njit(cache=True, error_model="numpy", nogil=True)
def kinematics_ned_into(x, acc6, lat0, lon0, alt0, out):
    """kinematics_ned_one's compiled body: writes the (22,) vector into out (for other kernels,
    e.g. the snapshot's telemetry, to call)."""
    out[0], out[1], out[2] = x[0], -x[1], -x[2]  # pos_ned = D pos
    out[3], out[4], out[5] = x[6], -x[7], -x[8]  # vel_ned = D vel
    out[6], out[7], out[8] = acc6[0], -acc6[1], -acc6[2]
    roll, pitch = x[3], -x[4]  # (roll, pitch, yaw) = (phi, -theta, -psi), yaw wrapped into (-pi, pi]
    yaw = math.pi - (math.pi - -x[5]) % (2.0 * math.pi)
    out[9], out[10], out[11] = roll, pitch, yaw
    phi, theta, phid, thetad, psid = x[3], x[4], x[9], x[10], x[11]  # omega_frd = D W(phi, theta) eta'
    out[12] = phid - math.sin(theta) * psid
    out[13] = -(math.cos(phi) * thetad + math.sin(phi) * math.cos(theta) * psid)
    out[14] = -(-math.sin(phi) * thetad + math.cos(phi) * math.cos(theta) * psid)
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)  # q = q_z(yaw) q_y(pitch) q_x(roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    w, qx = cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy
    qy, qz = cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy
    sign = -1.0 if w < 0.0 else 1.0  # w >= 0, as quaternion_from_euler_ned_frd
    out[15], out[16], out[17], out[18] = sign * w, sign * qx, sign * qy, sign * qz
    out[19] = lat0 + (out[0] / EARTH_RADIUS_M) * (180.0 / math.pi)  # geodetic_from_ned
    out[20] = lon0 + (out[1] / (EARTH_RADIUS_M * math.cos(lat0 * (math.pi / 180.0)))) * (180.0 / math.pi)
    out[21] = alt0 - out[2]
