"""Geodetic -> local NED and quaternion -> Euler: the ground station's only conversions.

The vehicle reports its truth position geodetically (SIM_STATE, HIL_STATE_QUATERNION: latitude and
longitude in degE7, altitude in metres or millimetres AMSL) and its estimate in local NED (metres from
the local origin). HOME_POSITION ties the two: its latitude/longitude/altitude is a geodetic point whose
local NED coordinates are its x, y, z. This module turns a geodetic point into local NED with the
equirectangular (flat-earth) approximation about home, the same formula the vehicle uses:

    north = radians(lat - lat0) * R
    east  = radians(lon - lon0) * R * cos(radians(lat0))
    down  = -(alt - alt0)

with R = 6378137.0 m (WGS-84 equatorial radius). Over the few hundred metres of a SITL flight the
approximation error is far below the estimator's.
"""

from dataclasses import dataclass
import math

EARTH_RADIUS_M = 6378137.0
"""WGS-84 equatorial radius, the radius of the flat-earth approximation (m)."""


@dataclass(frozen=True, slots=True)
class Home:
    """The vehicle's home: geodetic point and its coordinates in the local NED frame.

    lat_deg, lon_deg: WGS-84 degrees; alt_m: metres AMSL; north_m, east_m, down_m: the same point in
    the vehicle's local NED frame (HOME_POSITION.x, .y, .z).
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0


def geodetic_to_local_ned(lat_deg: float, lon_deg: float, alt_m: float, home: Home) -> tuple[float, float, float]:
    """Local NED position (north_m, east_m, down_m) of a geodetic point (degrees, metres AMSL)."""
    north_from_home_m = math.radians(lat_deg - home.lat_deg) * EARTH_RADIUS_M
    east_from_home_m = math.radians(lon_deg - home.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))
    down_from_home_m = -(alt_m - home.alt_m)
    return (home.north_m + north_from_home_m, home.east_m + east_from_home_m, home.down_m + down_from_home_m)


def quaternion_to_euler_rad(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll_rad, pitch_rad, yaw_rad) of a unit quaternion (w, x, y, z).

    MAVLink convention: the quaternion rotates FRD body vectors into NED, as in ATTITUDE_QUATERNION,
    ODOMETRY.q and HIL_STATE_QUATERNION.attitude_quaternion. A non-unit quaternion is normalised.
    """
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not norm > 0.0:
        return (math.nan, math.nan, math.nan)
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    roll_rad = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch_rad = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw_rad = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll_rad, pitch_rad, yaw_rad)


def wrap_pi(angle_rad: float) -> float:
    """The angle wrapped into [-pi, pi) (rad)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
