"""The simulator's truth from SIM_STATE and HIL_STATE_QUATERNION, as estimation.Sample pairs.

Truth positions arrive geodetic and become local NED through gcs.geo with the vehicle's home; until
HOME_POSITION has arrived only the attitude is known. HIL_STATE_QUATERNION carries the vehicle time
(time_usec); SIM_STATE carries none, so its samples are untimed.
"""

import math

from gcs.estimation import Sample
from gcs.geo import Home, geodetic_to_local_ned, quaternion_to_euler_rad


def _sim_state_lat_lon_deg(msg) -> tuple[float, float]:
    """SIM_STATE latitude and longitude (deg): lat_int/lon_int (degE7) when set, else the float fields.

    ArduPilot puts degE7 into the float fields, off the spec; such values (|lat| > 90) are scaled.
    """
    if getattr(msg, "lat_int", 0) or getattr(msg, "lon_int", 0):
        return msg.lat_int / 1e7, msg.lon_int / 1e7
    if abs(msg.lat) > 90.0 or abs(msg.lon) > 180.0:
        return msg.lat / 1e7, msg.lon / 1e7
    return msg.lat, msg.lon


def truth_samples(msg, home: Home | None) -> tuple[Sample | None, Sample | None]:
    """(position sample in local NED m or None, attitude sample in rad) of a truth message."""
    if msg.get_type() == "HIL_STATE_QUATERNION":
        time_s = msg.time_usec / 1e6
        lat_deg, lon_deg, alt_m = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3
        attitude = quaternion_to_euler_rad(*msg.attitude_quaternion)
    else:
        time_s = None
        lat_deg, lon_deg = _sim_state_lat_lon_deg(msg)
        alt_m = msg.alt
        attitude = (msg.roll, msg.pitch, msg.yaw)
    position = None
    if home is not None and math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(alt_m):
        position = Sample(time_s, geodetic_to_local_ned(lat_deg, lon_deg, alt_m, home))
    return position, Sample(time_s, attitude)
