"""COMMAND_LONG, COMMAND_INT and the legacy SET_MODE: every command gets exactly one COMMAND_ACK.

Every value that reaches the vehicle is finite and in range, or the command is refused
(MAV_RESULT_DENIED) with a STATUSTEXT saying why. COMMAND_INT honours its frame for the commands
that carry a position (DO_REPOSITION, NAV_TAKEOFF): global (AMSL), global relative-altitude
(above home) and local (NED about home, or offset from the current position) frames; any other
frame is MAV_RESULT_UNSUPPORTED. COMMAND_LONG positions are global with AMSL altitude, as PX4.
"""

from __future__ import annotations

import logging
import math
from typing import Callable

from sitl import frames
from sitl.mav import compinfo, metadata
from sitl.mav import mission as mission_wire
from sitl.mav import modes
from sitl.mav.context import BadValue, Command, Context, Unsupported
from sitl.mav.mavlink import mavlink
from sitl.mav.wireframes import GLOBAL_AMSL_FRAMES, GLOBAL_RELATIVE_FRAMES, LOCAL_SCALE, SETPOINT_LIMIT_M
from sitl.flight.types import Refused

log = logging.getLogger(__name__)
M = mavlink
FORCE_DISARM_MAGIC = 21196
MIN_TAKEOFF_M = 0.1
"""A takeoff altitude below home + this (m) is raised to MIS_TAKEOFF_ALT."""
INT32_UNSET = 0x7FFFFFFF
"""COMMAND_INT x / y: INT32_MAX means "not given" (keep the current value)."""
LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED)
POSITION_FRAMES = GLOBAL_AMSL_FRAMES + GLOBAL_RELATIVE_FRAMES + LOCAL_FRAMES

CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255
"""Reported as PX4 1.14.0 (official), so that tools pick their PX4 behaviour."""


def check_position(n: float, e: float, d: float) -> None:
    """BadValue unless (north, east, down) in m is finite, within the limit and not below ground."""
    if not all(math.isfinite(c) for c in (n, e, d)):
        raise BadValue("Setpoint rejected: position not finite")
    if max(abs(n), abs(e), abs(d)) > SETPOINT_LIMIT_M:
        raise BadValue(f"Setpoint rejected: |pos| > {SETPOINT_LIMIT_M:g} m")
    if d > 0.0:
        raise BadValue("Setpoint rejected: below ground (down > 0)")


# ----- receiving ---------------------------------------------------------------------------------
def on_command_long(ctx: "Context", endpoint, msg) -> None:
    cmd = Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                                msg.param6, msg.param7), None)
    _ack(ctx, endpoint, msg, execute(ctx, endpoint, cmd))


def on_command_int(ctx: "Context", endpoint, msg) -> None:
    scale = 1.0 / LOCAL_SCALE if msg.frame in LOCAL_FRAMES else 1e-7
    x = msg.x * scale if msg.x != INT32_UNSET else math.nan
    y = msg.y * scale if msg.y != INT32_UNSET else math.nan
    cmd = Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z), msg.frame)
    _ack(ctx, endpoint, msg, execute(ctx, endpoint, cmd))


def on_set_mode(ctx: "Context", endpoint, msg) -> None:
    """The legacy SET_MODE message (no acknowledgement exists for it)."""
    if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        ctx.v.say(4, "SET_MODE: only custom (PX4) modes")
        return
    try:
        _set_px4_mode(ctx, *modes.parts(msg.custom_mode))
    except Refused as why:
        ctx.v.say(4, str(why))


def _ack(ctx: "Context", endpoint, msg, result: int) -> None:
    ctx.reply(endpoint, ctx.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                   msg.get_srcComponent()))


def execute(ctx: "Context", endpoint, cmd: Command) -> int:
    """The MAV_RESULT of a command (it has been carried out when ACCEPTED)."""
    handler = COMMANDS.get(cmd.command)
    if handler is None:
        return M.MAV_RESULT_UNSUPPORTED
    try:
        return handler(ctx, endpoint, cmd)
    except Unsupported as why:
        ctx.v.say(4, str(why))
        return M.MAV_RESULT_UNSUPPORTED
    except (Refused, BadValue) as why:
        ctx.v.say(4, str(why))
        return M.MAV_RESULT_DENIED
    except Exception:  # noqa: BLE001 - a failing command is FAILED, acknowledged, and the vehicle flies on
        log.exception("command %d failed", cmd.command)
        ctx.v.notice(f"command {cmd.command} failed", 3, f"Command {cmd.command} failed: internal error")
        return M.MAV_RESULT_FAILED


# ----- frames --------------------------------------------------------------------------------------
def target_ned(ctx: "Context", cmd: Command, what: str) -> tuple[float, float, float]:
    """(north, east, down) in m about home from params 5-7 in the command's frame; a NaN axis keeps
    the current estimate's. BadValue for an infinite value, Unsupported for another frame."""
    x, y, z = cmd.params[4], cmd.params[5], cmd.params[6]
    if any(math.isinf(c) for c in (x, y, z)):
        raise BadValue(f"{what}: infinite position")
    here = frames.pos_ned_m(ctx.v.estimate)
    home = ctx.ident.home
    frame = M.MAV_FRAME_GLOBAL if cmd.frame is None else cmd.frame
    if frame not in POSITION_FRAMES:
        raise Unsupported(f"{what}: frame {frame} not supported")
    if frame in LOCAL_FRAMES:
        offset = frame == M.MAV_FRAME_LOCAL_OFFSET_NED
        n, e, d = ((here[i] if math.isnan(c) else c + (here[i] if offset else 0.0)) for i, c in enumerate((x, y, z)))
        return float(n), float(e), float(d)
    if not (math.isnan(x) or -90.0 <= x <= 90.0) or not (math.isnan(y) or -180.0 <= y <= 180.0):
        raise BadValue(f"{what}: latitude/longitude out of range")
    alt_amsl = z + home.alt0_m if frame in GLOBAL_RELATIVE_FRAMES else z
    n, e, d = frames.ned_from_geodetic(home.lat0_deg if math.isnan(x) else x, home.lon0_deg if math.isnan(y) else y,
                                       home.alt0_m if math.isnan(alt_amsl) else alt_amsl, home)
    return (float(here[0] if math.isnan(x) else n), float(here[1] if math.isnan(y) else e),
            float(here[2] if math.isnan(z) else d))


def _psi_from_yaw(ctx: "Context", yaw_ned_rad: float) -> float:
    return float(frames.unwrap_yaw_near(frames.yaw_paper_from_ned(yaw_ned_rad), ctx.v.estimate[5]))


# ----- the commands --------------------------------------------------------------------------------
def cmd_arm_disarm(ctx: "Context", endpoint, cmd: Command) -> int:
    arm, force = cmd.params[0], cmd.params[1] == FORCE_DISARM_MAGIC
    if arm == 1.0:
        ctx.v.arm()
    elif arm == 0.0:
        ctx.v.disarm(force)
    else:
        raise BadValue(f"ARM_DISARM: param1 must be 0 or 1, got {arm}")
    return M.MAV_RESULT_ACCEPTED


def cmd_set_mode(ctx: "Context", endpoint, cmd: Command) -> int:
    base, main, sub = cmd.params[0], cmd.params[1], cmd.params[2]
    if not all(math.isfinite(x) for x in (base, main, sub)):
        raise BadValue("DO_SET_MODE: non-finite mode")
    if not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        raise BadValue("DO_SET_MODE: only custom (PX4) modes")
    return _set_px4_mode(ctx, int(main), int(sub))


def _set_px4_mode(ctx: "Context", main: int, sub: int) -> int:
    v = ctx.v
    if main == modes.OFFBOARD:
        v.offboard()
    elif main in (modes.POSCTL, modes.ALTCTL) or (main == modes.AUTO and sub == modes.LOITER):
        v.hold()
    elif main == modes.AUTO and sub == modes.TAKEOFF:
        v.takeoff(None)
    elif main == modes.AUTO and sub == modes.LAND:
        v.land()
    elif main == modes.AUTO and sub == modes.RTL:
        v.return_home()
    elif main == modes.AUTO and sub == modes.MISSION:
        v.start_mission()
    else:
        raise Refused(f"Mode {main}/{sub} not available")
    return M.MAV_RESULT_ACCEPTED


def cmd_takeoff(ctx: "Context", endpoint, cmd: Command) -> int:
    """p7 is the altitude in the command's frame (COMMAND_LONG: AMSL, as PX4). A value below
    home + 0.1 m (MAVProxy's `takeoff 5` sends metres above home) is raised to home +
    MIS_TAKEOFF_ALT, as PX4 raises a too-low request."""
    z = cmd.params[6]
    if math.isnan(z):
        ctx.v.takeoff(None)
        return M.MAV_RESULT_ACCEPTED
    if not math.isfinite(z):
        raise BadValue("TAKEOFF: altitude is infinite")
    frame = M.MAV_FRAME_GLOBAL if cmd.frame is None else cmd.frame
    if frame in GLOBAL_AMSL_FRAMES:
        above_home = z - ctx.ident.home.alt0_m
    elif frame in GLOBAL_RELATIVE_FRAMES:
        above_home = z
    elif frame == M.MAV_FRAME_LOCAL_NED:
        above_home = -z
    else:
        raise Unsupported(f"TAKEOFF: frame {frame} not supported")
    if above_home < MIN_TAKEOFF_M:
        ctx.v.say(4, f"Using minimum takeoff altitude: {ctx.v.p['takeoff_alt']:.2f} m")
        ctx.v.takeoff(None)
    else:
        ctx.v.takeoff(above_home)
    return M.MAV_RESULT_ACCEPTED


def cmd_land(ctx: "Context", endpoint, cmd: Command) -> int:
    ctx.v.land()
    return M.MAV_RESULT_ACCEPTED


def cmd_return(ctx: "Context", endpoint, cmd: Command) -> int:
    ctx.v.return_home()
    return M.MAV_RESULT_ACCEPTED


def cmd_reposition(ctx: "Context", endpoint, cmd: Command) -> int:
    yaw_deg = cmd.params[3]
    if math.isinf(yaw_deg):
        raise BadValue("REPOSITION: infinite yaw")
    n, e, d = target_ned(ctx, cmd, "REPOSITION")
    check_position(n, e, d)
    pos = frames.dof_pos_from_ned(n, e, d, 0.0)[0:3]
    psi = None if math.isnan(yaw_deg) else _psi_from_yaw(ctx, math.radians(yaw_deg))
    ctx.v.reposition(pos, psi)
    return M.MAV_RESULT_ACCEPTED


def cmd_reboot(ctx: "Context", endpoint, cmd: Command) -> int:
    """param1 1: reboot the autopilot (back at home, see Vehicle.reboot); 0: nothing; other
    values (shutdown, bootloader) are not supported."""
    action = cmd.params[0]
    if action == 0.0:
        return M.MAV_RESULT_ACCEPTED
    if action != 1.0:
        raise Unsupported(f"REBOOT_SHUTDOWN: param1 {action:g} not supported (1 reboots)")
    ctx.v.reboot()
    ctx.params_changed()
    return M.MAV_RESULT_ACCEPTED


def cmd_message_interval(ctx: "Context", endpoint, cmd: Command) -> int:
    msg_id, interval_us = cmd.params[0], cmd.params[1]
    if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
        raise BadValue("SET_MESSAGE_INTERVAL: non-finite value")
    name = _message_name(int(msg_id))
    if name not in ctx.schedule.rates_hz:
        return M.MAV_RESULT_UNSUPPORTED
    if interval_us < -1:
        raise BadValue(f"SET_MESSAGE_INTERVAL: interval {interval_us:g} us < -1")
    if interval_us == 0:
        ctx.schedule.reset(name)
    else:
        ctx.schedule.set_rate(name, 0.0 if interval_us == -1 else 1e6 / interval_us)
    return M.MAV_RESULT_ACCEPTED


def cmd_request_message(ctx: "Context", endpoint, cmd: Command) -> int:
    msg_id = cmd.params[0]
    if not math.isfinite(msg_id):
        raise BadValue("REQUEST_MESSAGE: non-finite id")
    msg_id = int(msg_id)
    if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        ctx.reply(endpoint, autopilot_version(ctx))
        return M.MAV_RESULT_ACCEPTED
    if msg_id in compinfo.BUILDERS:
        time_boot_ms = int(round(ctx.v.last_sample_t * 1e6)) // 1000
        ctx.reply(endpoint, compinfo.BUILDERS[msg_id](time_boot_ms, metadata.build().general_crc, metadata.GENERAL_URI))
        return M.MAV_RESULT_ACCEPTED
    name = _message_name(msg_id)
    if name in ctx.schedule.rates_hz:
        ctx.send_now(endpoint, name)
        return M.MAV_RESULT_ACCEPTED
    return M.MAV_RESULT_UNSUPPORTED


def cmd_autopilot_capabilities(ctx: "Context", endpoint, cmd: Command) -> int:
    ctx.reply(endpoint, autopilot_version(ctx))
    return M.MAV_RESULT_ACCEPTED


def cmd_get_home(ctx: "Context", endpoint, cmd: Command) -> int:
    ctx.send_now(endpoint, "HOME_POSITION")
    return M.MAV_RESULT_ACCEPTED


def autopilot_version(ctx: "Context"):
    uid = 0x5155414400000000 + ctx.ident.sysid
    return ctx.mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                            [0] * 8, 0, 0, uid, [0] * 18)


def _message_name(msg_id: int) -> str | None:
    cls = M.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else None


COMMANDS: dict[int, Callable[["Context", object, Command], int]] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: cmd_arm_disarm,
    M.MAV_CMD_DO_SET_MODE: cmd_set_mode,
    M.MAV_CMD_NAV_TAKEOFF: cmd_takeoff,
    M.MAV_CMD_NAV_LAND: cmd_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: cmd_return,
    M.MAV_CMD_DO_REPOSITION: cmd_reposition,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: cmd_reboot,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: cmd_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: cmd_request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: cmd_autopilot_capabilities,
    M.MAV_CMD_GET_HOME_POSITION: cmd_get_home,
    **mission_wire.COMMANDS,
}
"""Supported commands; any other gets MAV_RESULT_UNSUPPORTED."""

HANDLERS = {
    "COMMAND_LONG": on_command_long,
    "COMMAND_INT": on_command_int,
    "SET_MODE": on_set_mode,
}
"""Message type -> handler(ctx, endpoint, msg)."""
