"""MAVLink position frames and limits shared by the commands (COMMAND_INT) and the mission items."""

from sitl.mav.mavlink import mavlink as M

SETPOINT_LIMIT_M = 1000.0
"""|north|, |east|, |down| of any position the vehicle accepts (m)."""
LOCAL_SCALE = 1e4
"""COMMAND_INT / MISSION_ITEM_INT x / y in a local frame: metres * 1e4 (common.xml)."""
GLOBAL_AMSL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)
"""Global frames whose altitude is AMSL (m)."""
GLOBAL_RELATIVE_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
"""Global frames whose altitude is above home (m)."""
