"""One small function per outgoing MAVLink message: copies fields of a Snapshot, no maths
beyond unit scaling (m -> mm, rad -> cdeg, ...). Frames were converted in snapshot.py.

Each function takes (snapshot, status, mav) and returns a message; `mav` is a pymavlink MAVLink
object used only for its *_encode methods. Units are those of the MAVLink spec (common.xml).

Every field fits its MAVLink type whatever the vehicle does (sitl.mav.fields): the snapshot's
float vectors arrive already made wire-safe (NaN where not finite, clamped to +-FLT_MAX), so they
are passed as they are; integer fields and floats computed here go through fields' clamps.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

from sitl.mav.fields import INT16, UINT16, clamped_int, cm_s, e7, f32, hdg_cdeg, mm
from sitl.mav.mavlink import mavlink
from sitl.mav.snapshot import Snapshot

SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS
           | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
"""SYS_STATUS sensor bits: present, enabled and healthy (QGC ready-to-fly, MAVSDK health)."""

BATTERY_MV = 16200
"""The simulated battery: a constant 4S pack at 16.2 V, 100 % (there is no battery model)."""


CONTROL_HEALTH = (mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                  | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                  | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                  | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
"""Health bits a controller fault or a crash clears (and with them the pre-arm check)."""

class Status(NamedTuple):
    """Vehicle status the streams need besides the snapshot."""

    base_mode: int
    custom_mode: int
    system_status: int
    mav_type: int
    autopilot: int
    landed_state: int
    time_boot_ms: int
    crashed: bool = False
    controller_fault: bool = False


def heartbeat(s: Snapshot, st: Status, mav) -> object:
    return mav.heartbeat_encode(st.mav_type, st.autopilot, st.base_mode, st.custom_mode, st.system_status)


def sys_status(s: Snapshot, st: Status, mav) -> object:
    load = 100
    health = SENSORS | mavlink.MAV_SYS_STATUS_GEOFENCE  # no fence, healthy: as ArduPilot, so MAVProxy sees no breach
    if st.controller_fault or st.crashed:
        health &= ~CONTROL_HEALTH
    if st.crashed:
        health &= ~mavlink.MAV_SYS_STATUS_AHRS
    return mav.sys_status_encode(SENSORS, SENSORS, health, load, BATTERY_MV, -1, 100, 0, 0, 0, 0, 0, 0)


def attitude(s: Snapshot, st: Status, mav) -> object:
    e = s.estimate
    return mav.attitude_encode(st.time_boot_ms, *e.euler_rad, *e.rates_frd_rad_s)


def attitude_quaternion(s: Snapshot, st: Status, mav) -> object:
    e = s.estimate
    return mav.attitude_quaternion_encode(st.time_boot_ms, *e.quat, *e.rates_frd_rad_s)


def local_position_ned(s: Snapshot, st: Status, mav) -> object:
    e = s.estimate
    return mav.local_position_ned_encode(st.time_boot_ms, *e.pos_ned_m, *e.vel_ned_m_s)


def global_position_int(s: Snapshot, st: Status, mav) -> object:
    e = s.estimate
    rel_alt_m = -float(e.pos_ned_m[2])
    return mav.global_position_int_encode(
        st.time_boot_ms, e7(e.lat_deg), e7(e.lon_deg), mm(e.alt_m), mm(rel_alt_m),
        *(cm_s(float(c)) for c in e.vel_ned_m_s), hdg_cdeg(float(e.euler_rad[2])))


def odometry(s: Snapshot, st: Status, mav) -> object:
    e = s.estimate
    pose_cov = s.pose_cov_21
    vel_cov = s.vel_cov_21
    return mav.odometry_encode(
        s.time_usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED,
        *e.pos_ned_m, e.quat, *e.vel_ned_m_s,
        *e.rates_frd_rad_s, pose_cov, vel_cov, 0, mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)


def local_position_ned_cov(s: Snapshot, st: Status, mav) -> object:
    """Per axis the filter's [position, velocity] covariance; axes are filtered independently
    (off-axis terms 0); the acceleration rows are not estimated (NaN)."""
    e = s.estimate
    cov = [0.0 if j < 6 else float("nan") for i in range(9) for j in range(i, 9)]
    for axis in range(3):
        cov[_tri9(axis, axis)] = f32(s.pose_var_ned[axis])
        cov[_tri9(axis + 3, axis + 3)] = f32(s.vel_var_ned[axis])
        cov[_tri9(axis, axis + 3)] = f32(s.pos_vel_cov_ned[axis])
    return mav.local_position_ned_cov_encode(
        s.time_usec, mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, *e.pos_ned_m, *e.vel_ned_m_s,
        *e.acc_ned_m_s2, cov)


def _tri9(i: int, j: int) -> int:
    """Index of (i, j), i <= j, in the row-major upper triangle of a 9 x 9 matrix."""
    return i * 9 - i * (i - 1) // 2 + (j - i)


def estimator_status(s: Snapshot, st: Status, mav) -> object:
    flags = (mavlink.ESTIMATOR_ATTITUDE | mavlink.ESTIMATOR_VELOCITY_HORIZ | mavlink.ESTIMATOR_VELOCITY_VERT
             | mavlink.ESTIMATOR_POS_HORIZ_REL | mavlink.ESTIMATOR_POS_HORIZ_ABS | mavlink.ESTIMATOR_POS_VERT_ABS
             | mavlink.ESTIMATOR_PRED_POS_HORIZ_REL | mavlink.ESTIMATOR_PRED_POS_HORIZ_ABS)
    if st.crashed:
        flags = mavlink.ESTIMATOR_ACCEL_ERROR  # no valid solution until a reboot
    gate_sq = 9.0  # PX4-style test ratio: NIS over a 3-sigma gate
    horiz_ratio = f32(max(s.nis[0], s.nis[1]) / gate_sq)
    return mav.estimator_status_encode(
        s.time_usec, flags, horiz_ratio, horiz_ratio, f32(s.nis[2] / gate_sq), 0.0, 0.0, 0.0,
        _sigma(max(s.pose_var_ned[0], s.pose_var_ned[1])), _sigma(s.pose_var_ned[2]))


def _sigma(variance: float) -> float:
    """The standard deviation of a variance as a float32 field (a negative variance counts as 0)."""
    return f32(math.sqrt(max(float(variance), 0.0)))


def gps_raw_int(s: Snapshot, st: Status, mav) -> object:
    m = s.measured
    speed_m_s = math.hypot(float(s.estimate.vel_ned_m_s[0]), float(s.estimate.vel_ned_m_s[1]))
    return mav.gps_raw_int_encode(s.time_usec, mavlink.GPS_FIX_TYPE_3D_FIX, e7(m.lat_deg), e7(m.lon_deg),
                                  mm(m.alt_m), 80, 120, clamped_int(speed_m_s * 100.0, UINT16), 65535, 12)


def vfr_hud(s: Snapshot, st: Status, mav) -> object:
    e = s.estimate
    speed = math.hypot(float(e.vel_ned_m_s[0]), float(e.vel_ned_m_s[1]))
    heading = hdg_cdeg(float(e.euler_rad[2])) // 100
    throttle = clamped_int(min(max(s.throttle_pct, 0.0), 100.0), UINT16) if math.isfinite(s.throttle_pct) else 0
    return mav.vfr_hud_encode(f32(speed), f32(speed), heading, throttle, f32(e.alt_m), f32(-e.vel_ned_m_s[2]))


def extended_sys_state(s: Snapshot, st: Status, mav) -> object:
    return mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, st.landed_state)


def home_position(s: Snapshot, st: Status, mav) -> object:
    h = s.home
    return mav.home_position_encode(e7(h.lat0_deg), e7(h.lon0_deg), mm(h.alt0_m), 0.0, 0.0, 0.0,
                                    [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, s.time_usec)


def battery_status(s: Snapshot, st: Status, mav) -> object:
    cells = [BATTERY_MV] + [65535] * 9
    return mav.battery_status_encode(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
                                     32767, cells, -1, -1, -1, 100)


def position_target_local_ned(s: Snapshot, st: Status, mav) -> object:
    ignore = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
              | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
    return mav.position_target_local_ned_encode(
        st.time_boot_ms, mavlink.MAV_FRAME_LOCAL_NED, ignore, *s.target_pos_ned_m,
        *s.target_vel_ned_m_s, 0.0, 0.0, 0.0, f32(s.target_yaw_rad), 0.0)


def sim_state(s: Snapshot, st: Status, mav) -> object:
    """The truth. Spec units: attitude rad, accelerations m/s^2 (here local NED, kinematic),
    rates rad/s (FRD body), lat/lon deg (float) and degE7 (lat_int/lon_int), alt m AMSL."""
    t = s.truth
    std_h = 0.0
    return mav.sim_state_encode(
        *t.quat, *t.euler_rad, *t.acc_ned_m_s2, *t.rates_frd_rad_s,
        f32(t.lat_deg), f32(t.lon_deg), f32(t.alt_m), std_h, std_h, *t.vel_ned_m_s, e7(t.lat_deg), e7(t.lon_deg))


def hil_state_quaternion(s: Snapshot, st: Status, mav) -> object:
    """The truth, as MAVSDK's Telemetry.ground_truth() reads it (accelerations in mG, NED)."""
    t = s.truth
    speed_cm_s = clamped_int(100.0 * math.hypot(float(t.vel_ned_m_s[0]), float(t.vel_ned_m_s[1])), UINT16)
    mg = [clamped_int(float(a) / 9.80665 * 1000.0, INT16) for a in t.acc_ned_m_s2]
    return mav.hil_state_quaternion_encode(
        s.time_usec, t.quat, *t.rates_frd_rad_s, e7(t.lat_deg), e7(t.lon_deg),
        mm(t.alt_m), *(cm_s(float(c)) for c in t.vel_ned_m_s), speed_cm_s, speed_cm_s, *mg)


StreamFn = Callable[[Snapshot, Status, object], object]

STREAMS: dict[str, StreamFn] = {
    "HEARTBEAT": heartbeat,
    "SYS_STATUS": sys_status,
    "ATTITUDE": attitude,
    "ATTITUDE_QUATERNION": attitude_quaternion,
    "LOCAL_POSITION_NED": local_position_ned,
    "GLOBAL_POSITION_INT": global_position_int,
    "ODOMETRY": odometry,
    "LOCAL_POSITION_NED_COV": local_position_ned_cov,
    "ESTIMATOR_STATUS": estimator_status,
    "GPS_RAW_INT": gps_raw_int,
    "VFR_HUD": vfr_hud,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "HOME_POSITION": home_position,
    "BATTERY_STATUS": battery_status,
    "POSITION_TARGET_LOCAL_NED": position_target_local_ned,
    "SIM_STATE": sim_state,
    "HIL_STATE_QUATERNION": hil_state_quaternion,
}
"""Every stream by message name (the keys of protocol.DEFAULT_STREAM_RATES_HZ)."""
