"""The logged topics: PX4's uORB names, field names and units (PX4's msg/*.msg), a subset of
each message's fields (the ones the vehicle has), and how often PX4's logger writes them.

Estimate and truth share one message type, as in PX4 (vehicle_local_position_groundtruth is a
VehicleLocalPosition): local NED about home (m, m/s, m/s^2), heading (rad), attitude as the
quaternion [w, x, y, z] of FRD in NED; every timestamp in us of simulated time since boot.
"""

from __future__ import annotations

from sitl.flight.types import Mode
from sitl.ulog.writer import Topic

_LOCAL_POSITION = (("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                   ("bool", "xy_valid"), ("bool", "z_valid"), ("bool", "v_xy_valid"), ("bool", "v_z_valid"),
                   ("float", "x"), ("float", "y"), ("float", "z"),
                   ("float", "vx"), ("float", "vy"), ("float", "vz"),
                   ("float", "ax"), ("float", "ay"), ("float", "az"), ("float", "heading"),
                   ("bool", "xy_global"), ("bool", "z_global"),
                   ("double", "ref_lat"), ("double", "ref_lon"), ("float", "ref_alt"),
                   ("float", "eph"), ("float", "epv"), ("float", "evh"), ("float", "evv"))
"""VehicleLocalPosition's fields the vehicle fills: ref_lat/ref_lon deg, ref_alt m AMSL; eph, epv,
evh, evv the 1-sigma horizontal/vertical position and velocity errors (m, m/s) of the filter's
covariance (0 for the truth)."""
_ATTITUDE = (("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[4]", "q"))
"""VehicleAttitude: q the quaternion [w, x, y, z] rotating FRD into NED."""

VEHICLE_LOCAL_POSITION = Topic("vehicle_local_position", _LOCAL_POSITION)
VEHICLE_LOCAL_POSITION_GROUNDTRUTH = Topic("vehicle_local_position_groundtruth", _LOCAL_POSITION)
VEHICLE_ATTITUDE = Topic("vehicle_attitude", _ATTITUDE)
VEHICLE_ATTITUDE_GROUNDTRUTH = Topic("vehicle_attitude_groundtruth", _ATTITUDE)
VEHICLE_STATUS = Topic("vehicle_status", (
    ("uint64_t", "timestamp"), ("uint64_t", "armed_time"), ("uint8_t", "arming_state"),
    ("uint64_t", "nav_state_timestamp"), ("uint8_t", "nav_state"),
    ("uint8_t", "system_type"), ("uint8_t", "system_id"), ("uint8_t", "component_id")))
"""VehicleStatus: arming_state 1 disarmed, 2 armed; nav_state NAVIGATION_STATE_* (NAV_STATE)."""
BATTERY_STATUS = Topic("battery_status", (
    ("uint64_t", "timestamp"), ("bool", "connected"), ("float", "voltage_v"), ("float", "current_a"),
    ("float", "discharged_mah"), ("float", "remaining"), ("float", "time_remaining_s"),
    ("uint8_t", "cell_count"), ("uint8_t", "warning")))
"""BatteryStatus: V, A, mAh, remaining 0..1, s (NaN unknown), warning BATTERY_WARNING_*."""

VEHICLE_LOCAL_POSITION_SETPOINT = Topic("vehicle_local_position_setpoint", (
    ("uint64_t", "timestamp"), ("float", "x"), ("float", "y"), ("float", "z"),
    ("float", "vx"), ("float", "vy"), ("float", "vz"), ("float[3]", "acceleration"), ("float[3]", "thrust"),
    ("float", "yaw"), ("float", "yawspeed")))
"""VehicleLocalPositionSetpoint, every field: the sliding-mode controller's reference of the
period in local NED: x y z (m), vx vy vz (m/s), acceleration (m/s^2), yaw (rad, (-pi, pi]),
yawspeed (rad/s about Down); thrust NaN (PX4: "NaN means the state was not controlled"; the
controller commands a collective thrust, not a normalised NED thrust vector)."""
ACTUATOR_OUTPUTS = Topic("actuator_outputs", (
    ("uint64_t", "timestamp"), ("uint32_t", "noutputs"), ("float[16]", "output")))
"""ActuatorOutputs, every field: noutputs 4, output[0..3] the rotor speeds of the period's command
in rad/s (PX4: "output data, in natural output units"; a simulated rotor's natural unit is its
speed), output[4..15] 0."""
ESTIMATOR_OKF = Topic("estimator_okf", (
    ("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
    ("float[6]", "innovation"), ("float[6]", "innovation_variance"), ("float[6]", "test_ratio"),
    ("float[6]", "gain_pos"), ("float[6]", "gain_vel"), ("float[6]", "q"), ("float[6]", "r")))
"""The filter's own topic (no PX4 message: PX4's EKF2 has estimator_innovations and
estimator_innovation_variances): per axis, in the order north, east, down, roll, pitch, yaw,
this period's update: innovation y - C x(k|k-1) (m, rad; NaN: the measurement was not fused),
innovation_variance S = C P(k|k-1) C' + R (m^2, rad^2), test_ratio nu^2 / S (NIS), the Kalman
gain K = P(k|k-1) C' / S as gain_pos (position row, 1) and gain_vel (velocity row, 1/s), and
the Q ((m/s^2)^2, (rad/s^2)^2) and R (m^2, rad^2) the update used (the adaptive preset's estimates
of the period, or the fixed preset's)."""

TOPICS = (VEHICLE_LOCAL_POSITION, VEHICLE_LOCAL_POSITION_GROUNDTRUTH, VEHICLE_ATTITUDE,
          VEHICLE_ATTITUDE_GROUNDTRUTH, VEHICLE_STATUS, BATTERY_STATUS, VEHICLE_LOCAL_POSITION_SETPOINT,
          ACTUATOR_OUTPUTS, ESTIMATOR_OKF)
"""In msg_id order (a topic's msg_id is its index)."""
MSG_ID = {t.name: i for i, t in enumerate(TOPICS)}

INTERVAL_US = {"vehicle_local_position": 100_000, "vehicle_local_position_groundtruth": 100_000,
               "vehicle_attitude": 100_000, "vehicle_attitude_groundtruth": 100_000,
               "vehicle_status": 0, "battery_status": 200_000,
               "vehicle_local_position_setpoint": 100_000, "actuator_outputs": 100_000, "estimator_okf": 100_000}
"""The least time between two samples of a topic (us; 0: every update), PX4's logger's default
set (src/modules/logger/logged_topics.cpp: vehicle_local_position and its setpoint 100 ms,
actuator_outputs 100 ms, battery_status 200 ms; SITL's vehicle_local_position_groundtruth 100 ms)
except the attitudes at 100 ms (PX4: vehicle_attitude 50 ms, vehicle_attitude_groundtruth 10 ms):
every per-period topic is sampled at the same instants, so that every truth sample has its
estimate and the vehicle's numbers are copied once per 100 ms (the logging cost, docs/protocol.md);
estimator_okf (not PX4's) with vehicle_local_position. A topic is written at the first period at
least its interval after its last sample. vehicle_status is written when it changes and at least
once per STATUS_REPEAT_US."""
COMPILED = ("vehicle_local_position", "vehicle_local_position_groundtruth", "vehicle_attitude",
            "vehicle_attitude_groundtruth", "vehicle_local_position_setpoint", "actuator_outputs", "estimator_okf",
            "battery_status")
"""The topics sitl.ulog.packer packs from a period's captured row, in this order (vehicle_status,
on change, is written from Python). battery_status is last: its values are the battery's reading
of the fleet's battery rows (sitl.battery.status_row_into), the others are copied from the fleet's
arrays; both in compiled code (sitl.mav.logvalues.capture)."""
STATUS_REPEAT_US = 1_000_000

ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
NAV_STATE = {Mode.READY: 4, Mode.TAKEOFF: 17, Mode.HOLD: 4, Mode.OFFBOARD: 14, Mode.LAND: 18,
             Mode.RETURN: 5, Mode.PAPER: 14, Mode.MISSION: 3}
"""vehicle_status.nav_state of each mode (PX4's NAVIGATION_STATE_*: AUTO_LOITER 4, AUTO_TAKEOFF
17, OFFBOARD 14, AUTO_LAND 18, AUTO_RTL 5, AUTO_MISSION 3); READY and PAPER as the HEARTBEAT
shows them (HOLD, OFFBOARD)."""
assert set(NAV_STATE) == set(Mode), "every mode needs its nav_state"

