"""The logged topics: PX4's uORB names, field names and units (PX4's msg/*.msg), a subset of
each message's fields (the ones the vehicle has), and how often PX4's logger writes them.

Estimate and truth share one message type, as in PX4 (vehicle_local_position_groundtruth is a
VehicleLocalPosition): local NED about home (m, m/s, m/s^2), heading (rad), attitude as the
quaternion [w, x, y, z] of FRD in NED; every timestamp in us of simulated time since boot.
"""

from __future__ import annotations

from typing import NamedTuple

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

TOPICS = (VEHICLE_LOCAL_POSITION, VEHICLE_LOCAL_POSITION_GROUNDTRUTH, VEHICLE_ATTITUDE,
          VEHICLE_ATTITUDE_GROUNDTRUTH, VEHICLE_STATUS, BATTERY_STATUS)
"""In msg_id order (a topic's msg_id is its index)."""
MSG_ID = {t.name: i for i, t in enumerate(TOPICS)}

INTERVAL_US = {"vehicle_local_position": 0, "vehicle_local_position_groundtruth": 20_000,
               "vehicle_attitude": 0, "vehicle_attitude_groundtruth": 10_000,
               "vehicle_status": 0, "battery_status": 200_000}
"""PX4's logger in SITL (src/modules/logger/logged_topics.cpp): the least time between two
samples of a topic (0: every update). vehicle_status is written when it changes and at least
once per STATUS_REPEAT_US."""
STATUS_REPEAT_US = 1_000_000

ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
NAV_STATE = {Mode.READY: 4, Mode.TAKEOFF: 17, Mode.HOLD: 4, Mode.OFFBOARD: 14, Mode.LAND: 18,
             Mode.RETURN: 5, Mode.PAPER: 14, Mode.MISSION: 3}
"""vehicle_status.nav_state of each mode (PX4's NAVIGATION_STATE_*: AUTO_LOITER 4, AUTO_TAKEOFF
17, OFFBOARD 14, AUTO_LAND 18, AUTO_RTL 5, AUTO_MISSION 3); READY and PAPER as the HEARTBEAT
shows them (HOLD, OFFBOARD)."""
assert set(NAV_STATE) == set(Mode), "every mode needs its nav_state"


class Status(NamedTuple):
    """What vehicle_status holds, to tell a change."""

    arming_state: int
    nav_state: int
