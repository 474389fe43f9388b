"""Wire constants shared by the vehicle (sitl-quad) and the ground station (gcs-monitor).

Constants only (and the signing key convention both ends share): no pymavlink import, no sockets,
no maths. The ground station may import this module and nothing else from `sitl`.

Sources: PX4 SITL default ports (PX4 docs "Default PX4 MAVLink UDP Ports"), PX4's custom_mode
encoding (PX4 `src/modules/commander/px4_custom_mode.h`), MAVLink `common.xml` / `minimal.xml`.
"""

import hashlib

# --- Ports (UDP unless said otherwise) ------------------------------------------------------------
GCS_PORT = 14550
"""Where ground stations (QGroundControl, gcs-monitor, MAVProxy) listen; the vehicle sends here."""
API_PORT = 14540
"""Where offboard APIs (MAVSDK) listen."""
TCP_PORT = 5760
"""ArduPilot-style TCP server port for MAVProxy / Mission Planner."""
FLEET_API_PORT_STEP = 1
"""Vehicle i of a fleet sends its API traffic to --api-port-base + i (PX4: 14540 + instance)."""
INSTANCE_PORT_STEP = 1
"""Instance N shifts every remote port by N * INSTANCE_PORT_STEP, as PX4 SITL does."""

# --- Identity ------------------------------------------------------------------------------------
VEHICLE_SYSID = 1
"""System id of instance 0 (instance N has N + 1)."""
VEHICLE_COMPID = 1
"""MAV_COMP_ID_AUTOPILOT1: QGroundControl and MAVSDK only accept heartbeats from component 1."""
GCS_SYSID = 255
GCS_COMPID = 190
"""MAV_COMP_ID_MISSIONPLANNER, which QGroundControl also uses."""

# --- PX4 custom_mode encoding: custom_mode = (sub_mode << 24) | (main_mode << 16) -------------------
PX4_MAIN_MODE_MANUAL = 1
PX4_MAIN_MODE_ALTCTL = 2
PX4_MAIN_MODE_POSCTL = 3
PX4_MAIN_MODE_AUTO = 4
PX4_MAIN_MODE_ACRO = 5
PX4_MAIN_MODE_OFFBOARD = 6
PX4_MAIN_MODE_STABILIZED = 7

PX4_AUTO_SUB_READY = 1
PX4_AUTO_SUB_TAKEOFF = 2
PX4_AUTO_SUB_LOITER = 3
PX4_AUTO_SUB_MISSION = 4
PX4_AUTO_SUB_RTL = 5
PX4_AUTO_SUB_LAND = 6


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """HEARTBEAT.custom_mode for a PX4 (main_mode, sub_mode) pair."""
    return (sub_mode << 24) | (main_mode << 16)


def px4_mode_parts(custom_mode: int) -> tuple[int, int]:
    """(main_mode, sub_mode) of a PX4 HEARTBEAT.custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


PX4_MODE_NAMES = {
    px4_custom_mode(PX4_MAIN_MODE_MANUAL): "MANUAL",
    px4_custom_mode(PX4_MAIN_MODE_ALTCTL): "ALTCTL",
    px4_custom_mode(PX4_MAIN_MODE_POSCTL): "POSCTL",
    px4_custom_mode(PX4_MAIN_MODE_OFFBOARD): "OFFBOARD",
    px4_custom_mode(PX4_MAIN_MODE_STABILIZED): "STABILIZED",
    px4_custom_mode(PX4_MAIN_MODE_ACRO): "ACRO",
    px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_READY): "READY",
    px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_TAKEOFF): "TAKEOFF",
    px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_LOITER): "HOLD",
    px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_MISSION): "MISSION",
    px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_RTL): "RETURN",
    px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_LAND): "LAND",
}
"""PX4 mode names as QGroundControl shows them, keyed by HEARTBEAT.custom_mode."""

# --- Streams: default rates in Hz ---------------------------------------------------------------
DEFAULT_STREAM_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "ATTITUDE": 25.0,
    "ATTITUDE_QUATERNION": 25.0,
    "LOCAL_POSITION_NED": 25.0,
    "GLOBAL_POSITION_INT": 10.0,
    "ODOMETRY": 25.0,
    "LOCAL_POSITION_NED_COV": 10.0,
    "ESTIMATOR_STATUS": 1.0,
    "GPS_RAW_INT": 5.0,
    "VFR_HUD": 4.0,
    "EXTENDED_SYS_STATE": 1.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 1.0,
    "POSITION_TARGET_LOCAL_NED": 10.0,
    "SIM_STATE": 25.0,
    "HIL_STATE_QUATERNION": 25.0,
}
"""What sitl-quad streams unprompted, and how often (changeable with SET_MESSAGE_INTERVAL)."""

FLEET_STREAM_RATES_HZ = {name: 0.0 for name in DEFAULT_STREAM_RATES_HZ} | {
    "HEARTBEAT": 1.0,
    "GLOBAL_POSITION_INT": 10.0,
    "ATTITUDE": 10.0,
    "LOCAL_POSITION_NED": 10.0,
    "SIM_STATE": 2.0,
    "HIL_STATE_QUATERNION": 2.0,
    "LOCAL_POSITION_NED_COV": 1.0,
}
"""`--streams fleet`: what a ground station needs to show a fleet (the estimate's position
covariance at 1 Hz, so a fleet table can judge each vehicle's error against its 2-sigma), and
the truth at 2 Hz; every other message off until SET_MESSAGE_INTERVAL asks for it."""
STREAM_PROFILES = {"default": DEFAULT_STREAM_RATES_HZ, "fleet": FLEET_STREAM_RATES_HZ}
"""--streams NAME -> the rates at start."""

# --- The vehicle's start on a cold numba cache (sitl.mav.coldstart) ---------------------------------------
COMPILING_TEXT = "Compiling kernels: first run after install"
"""STATUSTEXT (INFO) the vehicle repeats every COMPILING_REPEAT_S while its kernels compile in the
background (it flies on their interpreted form meanwhile); a ground station shows it."""
COMPILED_TEXT = "Kernels compiled: full speed"
"""STATUSTEXT (INFO) once the compiled kernels are in use (after COMPILING_TEXT only)."""
COMPILING_REPEAT_S = 2.0
"""While the kernels compile, COMPILING_TEXT goes out again after this long (simulated s)."""

HEARTBEAT_TIMEOUT_S = 3.5
"""A link is lost after this long without a heartbeat (QGroundControl's value)."""

OFFBOARD_SETPOINT_MIN_RATE_HZ = 2.0
"""PX4 needs setpoints at >= 2 Hz before and during OFFBOARD."""

# --- MAVLink 2 signing -------------------------------------------------------------------------------
SIGNING_KEY_BYTES = 32


def signing_key_from_text(text: str) -> bytes:
    """The 32-byte signing key of a --signing-key flag: 64 hex digits as they are, anything else a
    passphrase hashed with SHA-256 (MAVProxy's `signing setup PASSPHRASE`). ValueError when empty."""
    if not text:
        raise ValueError("the key is empty: give 64 hex digits or a passphrase")
    if len(text) == 2 * SIGNING_KEY_BYTES:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode("utf-8")).digest()
