"""Parameter values on the wire: PARAM_VALUE / PARAM_SET carry every value in a float32 field.

Integer parameters are encoded either "bytewise" (the integer's four bytes reinterpreted as a float,
as PX4 does) or by C cast (the float holds the number, as ArduPilot does) (MAVLink parameter protocol,
"Parameter Encoding"). This ground station uses bytewise for PX4 autopilots and C cast otherwise.
"""

import math
import struct

from gcs.mav import mavlink


INTEGER_TYPES = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<B", mavlink.MAV_PARAM_TYPE_INT8: "<b",
    mavlink.MAV_PARAM_TYPE_UINT16: "<H", mavlink.MAV_PARAM_TYPE_INT16: "<h",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I", mavlink.MAV_PARAM_TYPE_INT32: "<i",
}
"""Integer parameter types that fit the 4-byte field, with their struct formats."""
FLOAT32_MAX = 3.4028234663852886e38


def decode(wire_value: float, param_type: int, bytewise: bool) -> float:
    """The parameter's value from the float field of a PARAM_VALUE."""
    fmt = INTEGER_TYPES.get(param_type)
    if fmt is None or not bytewise:
        return float(wire_value)
    raw = struct.pack("<f", wire_value)
    size = struct.calcsize(fmt)
    return float(struct.unpack(fmt, raw[:size])[0])


def check(value: float, param_type: int) -> str | None:
    """Why value cannot be written to a parameter of param_type, or None when it can."""
    if not math.isfinite(value) or abs(value) > FLOAT32_MAX:
        return f"value must be a finite float32 (|value| <= {FLOAT32_MAX:.3g}), got {value}"
    fmt = INTEGER_TYPES.get(param_type)
    if fmt is None:
        return None
    if value != int(value):
        return f"this parameter is an integer, got {value:g}"
    bits = struct.calcsize(fmt) * 8
    low, high = (0, 2 ** bits - 1) if fmt[1].isupper() else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
    if not low <= value <= high:
        return f"this parameter's range is {low} to {high}, got {value:g}"
    return None


def encode(value: float, param_type: int, bytewise: bool) -> float:
    """The float field of a PARAM_SET carrying value (check() it first)."""
    fmt = INTEGER_TYPES.get(param_type)
    if fmt is None or not bytewise:
        return float(value)
    raw = struct.pack(fmt, int(value)).ljust(4, b"\0")
    return struct.unpack("<f", raw)[0]
