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

from sitl import battery
from sitl.mav.fields import INT16, INT32, UINT16, clamped_int, cm_s, e7, f32, hdg_cdeg, mm
from sitl.mav.mavlink import mavlink
from sitl.mav.snapshot import Part, Snapshot

SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS
           | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
"""SYS_STATUS sensor bits: present, enabled and healthy (QGC ready-to-fly, MAVSDK health)."""

BATTERY_CHARGE_STATES = {
    battery.BatteryWarning.NONE: mavlink.MAV_BATTERY_CHARGE_STATE_OK,
    battery.BatteryWarning.LOW: mavlink.MAV_BATTERY_CHARGE_STATE_LOW,
    battery.BatteryWarning.CRITICAL: mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL,
    battery.BatteryWarning.EMERGENCY: mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY,
}
"""BATTERY_STATUS.charge_state for each warning level (as PX4's mavlink battery stream)."""
CELL_FIELDS = 10
"""BATTERY_STATUS.voltages holds cells 1-10; voltages_ext cells 11-14."""
UINT16_UNKNOWN_CELL = 2 ** 16 - 1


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
    errors_comm: int = 0
    """Frames the vehicle dropped: bad CRC, truncated, unsigned or badly signed (SYS_STATUS.errors_comm)."""


def heartbeat(s: Snapshot, st: Status, mav) -> object:
    return mav.heartbeat_encode(st.mav_type, st.autopilot, st.base_mode, st.custom_mode, st.system_status)


def sys_status(s: Snapshot, st: Status, mav) -> object:
    load = 100
    health = SENSORS | mavlink.MAV_SYS_STATUS_GEOFENCE  # no fence mission, healthy: as ArduPilot, so MAVProxy sees no breach
    if st.controller_fault or st.crashed:
        health &= ~CONTROL_HEALTH
    if st.crashed:
        health &= ~mavlink.MAV_SYS_STATUS_AHRS
    b = s.battery
    present = SENSORS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    if b.warning < battery.BatteryWarning.CRITICAL:
        health |= mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    return mav.sys_status_encode(present, present, health, load, clamped_int(b.voltage_v * 1000.0, (0, UINT16[1] - 1)),
                                 clamped_int(b.current_a * 100.0, INT16), clamped_int(100.0 * b.remaining, (0, 100)), 0,
                                 clamped_int(st.errors_comm, UINT16), 0, 0, 0, 0)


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
    return mav.global_position_int_encode(st.time_boot_ms, e.lat_e7, e.lon_e7, e.alt_mm, e.rel_alt_mm, *e.vel_cm_s,
                                          e.hdg_cdeg)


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
    (off-axis terms 0); the acceleration rows are not estimated (NaN): Snapshot.pos_vel_cov_45."""
    e = s.estimate
    return mav.local_position_ned_cov_encode(
        s.time_usec, mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, *e.pos_ned_m, *e.vel_ned_m_s,
        *e.acc_ned_m_s2, s.pos_vel_cov_45)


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
    return mav.gps_raw_int_encode(s.time_usec, mavlink.GPS_FIX_TYPE_3D_FIX, m.lat_e7, m.lon_e7, m.alt_mm, 80, 120,
                                  s.estimate.groundspeed_cm_s, 65535, 12)


def vfr_hud(s: Snapshot, st: Status, mav) -> object:
    e = s.estimate
    throttle = clamped_int(min(max(s.throttle_pct, 0.0), 100.0), UINT16) if math.isfinite(s.throttle_pct) else 0
    return mav.vfr_hud_encode(e.groundspeed_m_s, e.groundspeed_m_s, e.hdg_cdeg // 100, throttle, e.alt_m, e.climb_m_s)


def extended_sys_state(s: Snapshot, st: Status, mav) -> object:
    return mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, st.landed_state)


def home_position(s: Snapshot, st: Status, mav) -> object:
    h = s.home
    return mav.home_position_encode(e7(h.lat0_deg), e7(h.lon0_deg), mm(h.alt0_m), 0.0, 0.0, 0.0,
                                    [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, s.time_usec)


def battery_status(s: Snapshot, st: Status, mav) -> object:
    """Cell voltages (mV, UINT16_MAX past the cell count), current (cA), charge (mAh) and energy
    (hJ) drawn, remaining (%), time left (s, 0 unknown), charge state from the warning level."""
    b = s.battery
    cell_mv = clamped_int(b.cell_v * 1000.0, (0, UINT16[1] - 1))
    cells = [cell_mv if i < b.n_cells else UINT16_UNKNOWN_CELL for i in range(CELL_FIELDS + 4)]
    ext = [c if c != UINT16_UNKNOWN_CELL else 0 for c in cells[CELL_FIELDS:]]  # voltages_ext: 0 is "unknown"
    time_left = 0 if not math.isfinite(b.time_left_s) else max(1, clamped_int(b.time_left_s, INT32))
    return mav.battery_status_encode(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, INT16[1], cells[:CELL_FIELDS],
        clamped_int(b.current_a * 100.0, INT16), clamped_int(b.consumed_mah, INT32),
        clamped_int(b.energy_j / 100.0, INT32), clamped_int(100.0 * b.remaining, (0, 100)), time_left,
        BATTERY_CHARGE_STATES[b.warning], ext)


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
        t.lat_deg, t.lon_deg, t.alt_m, std_h, std_h, *t.vel_ned_m_s, t.lat_e7, t.lon_e7)


def hil_state_quaternion(s: Snapshot, st: Status, mav) -> object:
    """The truth, as MAVSDK's Telemetry.ground_truth() reads it (accelerations in mG, NED)."""
    t = s.truth
    return mav.hil_state_quaternion_encode(
        s.time_usec, t.quat, *t.rates_frd_rad_s, t.lat_e7, t.lon_e7, t.alt_mm, *t.vel_cm_s, t.groundspeed_cm_s,
        t.groundspeed_cm_s, *t.acc_mg)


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

_E, _T, _C = Part.ESTIMATE, Part.TRUTH, Part.COVARIANCES
_NONE = Part(0)
NEEDS: dict[str, int] = {name: int(parts) for name, parts in {
    "HEARTBEAT": _NONE, "SYS_STATUS": _NONE, "ATTITUDE": _E, "ATTITUDE_QUATERNION": _E,
    "LOCAL_POSITION_NED": _E, "GLOBAL_POSITION_INT": _E, "ODOMETRY": _E | _C, "LOCAL_POSITION_NED_COV": _E | _C,
    "ESTIMATOR_STATUS": _C, "GPS_RAW_INT": _E, "VFR_HUD": _E, "EXTENDED_SYS_STATE": _NONE,
    "HOME_POSITION": _NONE, "BATTERY_STATUS": _NONE, "POSITION_TARGET_LOCAL_NED": _NONE, "SIM_STATE": _T,
    "HIL_STATE_QUATERNION": _T,
}.items()}
"""What each stream reads of the snapshot's merged conversion (snapshot.Part bits, as plain ints:
an IntFlag's | is Python code, too slow for every vehicle every period): Server.emit asks for the
union over the streams due (tests/test_snapshot_wire.py checks the table)."""
