"""The vehicle's modes in PX4's custom_mode encoding, both ways, from pymavlink's PX4 tables.

custom_mode = (sub_mode << 24) | (main_mode << 16), the constants of PX4's px4_custom_mode.h as
pymavlink's mavutil carries them (PX4_CUSTOM_MAIN_MODE_*, PX4_CUSTOM_SUB_MODE_AUTO_*).
"""

from __future__ import annotations

from pymavlink import mavutil

from sitl.flight.types import Mode

AUTO = mavutil.PX4_CUSTOM_MAIN_MODE_AUTO
OFFBOARD = mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD
POSCTL = mavutil.PX4_CUSTOM_MAIN_MODE_POSCTL
ALTCTL = mavutil.PX4_CUSTOM_MAIN_MODE_ALTCTL
LOITER = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER
TAKEOFF = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF
LAND = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LAND
RTL = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_RTL
MISSION = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_MISSION


def custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 (main_mode, sub_mode) pair."""
    return (sub_mode << 24) | (main_mode << 16)


def parts(custom: int) -> tuple[int, int]:
    """(main_mode, sub_mode) of a PX4 custom_mode."""
    return (custom >> 16) & 0xFF, (custom >> 24) & 0xFF


PX4_MODES = {
    Mode.READY: custom_mode(AUTO, LOITER),
    Mode.TAKEOFF: custom_mode(AUTO, TAKEOFF),
    Mode.HOLD: custom_mode(AUTO, LOITER),
    Mode.OFFBOARD: custom_mode(OFFBOARD),
    Mode.LAND: custom_mode(AUTO, LAND),
    Mode.RETURN: custom_mode(AUTO, RTL),
    Mode.PAPER: custom_mode(OFFBOARD),
    Mode.MISSION: custom_mode(AUTO, MISSION),
}
"""HEARTBEAT.custom_mode of each mode. READY (disarmed on the ground) shows as HOLD, as a
disarmed PX4 does (PX4 never reports AUTO/READY); the paper's run as OFFBOARD."""

GENERIC_MODES = {
    Mode.READY: 0,
    Mode.TAKEOFF: 1,
    Mode.HOLD: 2,
    Mode.OFFBOARD: 3,
    Mode.LAND: 4,
    Mode.RETURN: 5,
    Mode.PAPER: 6,
    Mode.MISSION: 7,
}
"""With --autopilot generic: custom_mode is the mode's fixed number (documented in protocol.md);
a new mode takes the next free number, never the enum's position, so no value on the wire moves."""

assert set(PX4_MODES) == set(Mode) == set(GENERIC_MODES), "every mode needs its PX4 and generic custom_mode"
assert len(set(GENERIC_MODES.values())) == len(GENERIC_MODES), "generic custom_mode numbers are unique"
