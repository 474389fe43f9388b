"""pymavlink for the ground station, always MAVLink 2: import mavutil and mavlink from here.

pymavlink picks MAVLink 1 or 2 when mavutil is first imported, from the MAVLINK20 environment
variable. gcs/__init__ sets it; if mavutil was imported earlier without it (another module in the
same process), the dialect is selected again here, as MAVLink 2.
"""

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402  (must follow the environment variable)

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect(mavutil.current_dialect)

mavlink = mavutil.mavlink
"""The MAVLink 2 dialect module (constants, enums, message classes, MAVLink codec)."""
