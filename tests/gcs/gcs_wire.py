"""Hand-built MAVLink messages for the ground-station tests, decoded as if they had been received.

Messages are encoded by a pymavlink MAVLink sender with the given source ids, packed with a running
sequence number, and parsed back, so get_msgbuf(), get_seq() and get_srcSystem() are real.
"""

import math

from gcs.mav import mavlink
from sitl.mav import protocol

HOME_LAT_E7, HOME_LON_E7, HOME_ALT_MM = 473977420, 85455940, 488000
"""The default sitl-quad home (deg E7, deg E7, mm AMSL)."""
NAN = math.nan


class Sender:
    """One system/component that 'sends' messages to the monitor under test."""

    def __init__(self, system: int = protocol.VEHICLE_SYSID, component: int = protocol.VEHICLE_COMPID):
        self.mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def frame(self, msg) -> bytes:
        """The packed frame; advances the sequence number as a real send does."""
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(data)

    def __call__(self, build: str, *fields):
        """Encode with mav.<build>_encode(*fields), then decode as received."""
        msg = getattr(self.mav, build + "_encode")(*fields)
        return self.parse(self.frame(msg))

    def parse(self, data: bytes):
        messages = self.parser.parse_buffer(data)
        assert messages and len(messages) == 1, messages
        return messages[0]

    # --- the vehicle's usual messages -------------------------------------------------------------
    def heartbeat(self, armed: bool = False, custom_mode: int = protocol.px4_custom_mode(4, 1),
                  mav_type: int = mavlink.MAV_TYPE_QUADROTOR, autopilot: int = mavlink.MAV_AUTOPILOT_PX4):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        return self("heartbeat", mav_type, autopilot, base, custom_mode, mavlink.MAV_STATE_STANDBY)

    def home(self, lat_e7=HOME_LAT_E7, lon_e7=HOME_LON_E7, alt_mm=HOME_ALT_MM):
        return self("home_position", lat_e7, lon_e7, alt_mm, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0)

    def odometry(self, time_usec, ned_m, q=(1, 0, 0, 0), variances=(NAN,) * 6):
        covariance = [0.0] * 21
        for value, index in zip(variances, (0, 6, 11, 15, 18, 20)):
            covariance[index] = value
        return self("odometry", time_usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, *ned_m,
                    list(q), 0, 0, 0, 0, 0, 0, covariance, [NAN] + [0.0] * 20)

    def hil_state(self, time_usec, lat_e7=HOME_LAT_E7, lon_e7=HOME_LON_E7, alt_mm=HOME_ALT_MM, q=(1, 0, 0, 0)):
        return self("hil_state_quaternion", time_usec, list(q), 0, 0, 0, lat_e7, lon_e7, alt_mm,
                    0, 0, 0, 0, 0, 0, 0, 0)

    def sim_state(self, roll=0.0, pitch=0.0, yaw=0.0, lat_e7=HOME_LAT_E7, lon_e7=HOME_LON_E7, alt_m=488.0):
        return self("sim_state", 1, 0, 0, 0, roll, pitch, yaw, 0, 0, 0, 0, 0, 0, lat_e7 / 1e7, lon_e7 / 1e7,
                    alt_m, 0, 0, 0, 0, 0, lat_e7, lon_e7)

    def command_ack(self, command, result, target_system=protocol.GCS_SYSID):
        return self("command_ack", command, result, 0, 0, target_system, protocol.GCS_COMPID)

    def param_value(self, name: str, value: float, index: int = 0, count: int = 1,
                    param_type: int = mavlink.MAV_PARAM_TYPE_REAL32):
        return self("param_value", name.encode(), value, param_type, count, index)


def garbage_messages(parser_data: bytes) -> list:
    """What a receiving parser makes of arbitrary bytes (BAD_DATA, unknown ids, or nothing)."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser.parse_buffer(parser_data) or []
