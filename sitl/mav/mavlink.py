"""The MAVLink 2 dialect the vehicle speaks (pymavlink's generated common.xml, v2.0).

Importing the v2.0 dialect directly makes every frame MAVLink 2 from the first one, whatever the
MAVLINK20 environment variable says.
"""

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["mavlink"]
