"""Human names of MAVLink enum values and of the vehicle's flight mode."""

from gcs.mav import mavlink, mavutil

from sitl.mav.protocol import PX4_MODE_NAMES, px4_mode_parts



def enum_name(enum: str, value: int) -> str:
    """The name of value in a MAVLink enum without the enum prefix ("MAV_RESULT", 4 -> "FAILED")."""
    entry = mavlink.enums.get(enum, {}).get(value)
    if entry is None:
        return f"{enum}({value})"
    prefix = enum + "_"
    return entry.name[len(prefix):] if entry.name.startswith(prefix) else entry.name


def mode_name(heartbeat) -> str:
    """Flight-mode name of a vehicle HEARTBEAT: PX4 names for PX4, pymavlink's decoding otherwise."""
    if heartbeat.autopilot == mavlink.MAV_AUTOPILOT_PX4 and heartbeat.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        main_mode, sub_mode = px4_mode_parts(heartbeat.custom_mode)
        return PX4_MODE_NAMES.get(heartbeat.custom_mode, f"PX4 {main_mode}.{sub_mode}")
    return mavutil.mode_string_v10(heartbeat)
