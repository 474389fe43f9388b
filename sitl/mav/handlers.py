"""Incoming messages: commands, setpoints, parameters, missions and the small services.

Every COMMAND_LONG and COMMAND_INT addressed to this vehicle gets exactly one COMMAND_ACK.
Every value that reaches the vehicle is finite and in range (checked here, or refused with the
result MAVLink prescribes and a STATUSTEXT saying why). Frames are converted with sitl.frames.
"""

from __future__ import annotations

import logging
import math
from typing import Callable, NamedTuple

from sitl import frames
from sitl.mav import protocol
from sitl.mav.mavlink import mavlink
from sitl.mav.paramproto import ParamServer
from sitl.mav.scheduler import StreamScheduler
from sitl.vehicle import Refused, Vehicle

log = logging.getLogger(__name__)

M = mavlink
SETPOINT_LIMIT_M = 1000.0
"""|north|, |east|, |down| of a position setpoint (m)."""
VELOCITY_LIMIT_M_S = 20.0
FORCE_DISARM_MAGIC = 21196
MIN_TAKEOFF_M = 0.1
"""A takeoff altitude below home + this (m) is raised to MIS_TAKEOFF_ALT."""
FTP_NAK = 129
FTP_ERR_UNKNOWN_COMMAND = 7

CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255
"""Reported as PX4 1.14.0 (official), so that tools pick their PX4 behaviour."""


class Identity(NamedTuple):
    sysid: int
    compid: int
    autopilot: int
    home: frames.Home


class Command(NamedTuple):
    """A COMMAND_LONG or COMMAND_INT reduced to one form (params 5-7 as floats; for COMMAND_INT
    x, y are degE7 integers converted to degrees)."""

    command: int
    params: tuple[float, ...]
    frame: int | None


class Handlers:
    """Dispatches one received message. `reply(endpoint, msg)` answers on the endpoint it came
    from; `schedule` owns the stream rates; `params` the parameter protocol."""

    def __init__(self, vehicle: Vehicle, ident: Identity, reply: Callable[[object, object], None],
                 schedule: StreamScheduler, send_now: Callable[[object, str], None], mav: mavlink.MAVLink):
        self.v = vehicle
        self.ident = ident
        self.reply = reply
        self.schedule = schedule
        self.send_now = send_now
        self.mav = mav
        self.unknown_seen: set[str] = set()
        self.bad_frames = 0
        self.gcs_heartbeat_t: float | None = None

    # ----- dispatch --------------------------------------------------------------------------------
    def handle(self, endpoint, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.bad_frames += 1
            return
        if kind.startswith("UNKNOWN_"):
            if kind not in self.unknown_seen:
                self.unknown_seen.add(kind)
                self.v.say(4, f"Ignoring unknown message id {kind[8:]}")
            return
        target = getattr(msg, "target_system", None)
        component = getattr(msg, "target_component", None)
        if target not in (None, 0, self.ident.sysid) or component not in (None, 0, self.ident.compid):
            return  # addressed to another system or component: not ours to act on or to acknowledge
        method = getattr(self, "on_" + kind.lower(), None)
        if method is not None:
            method(endpoint, msg)

    def on_set_mode(self, endpoint, msg) -> None:
        """The legacy SET_MODE message (no acknowledgement exists for it)."""
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.v.say(4, "SET_MODE: only custom (PX4) modes")
            return
        main, sub = protocol.px4_mode_parts(msg.custom_mode)
        try:
            self._set_px4_mode(main, sub)
        except Refused as why:
            self.v.say(4, str(why))

    def on_heartbeat(self, endpoint, msg) -> None:
        if msg.type == M.MAV_TYPE_GCS:
            self.gcs_heartbeat_t = self.v.t

    # ----- commands --------------------------------------------------------------------------------
    def on_command_long(self, endpoint, msg) -> None:
        cmd = Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                                    msg.param6, msg.param7), None)
        self._ack(endpoint, msg, self.command(endpoint, cmd))

    def on_command_int(self, endpoint, msg) -> None:
        lat = msg.x / 1e7 if msg.x != 0x7FFFFFFF else math.nan
        lon = msg.y / 1e7 if msg.y != 0x7FFFFFFF else math.nan
        cmd = Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, lat, lon, msg.z), msg.frame)
        self._ack(endpoint, msg, self.command(endpoint, cmd))

    def _ack(self, endpoint, msg, result: int) -> None:
        self.reply(endpoint, self.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                         msg.get_srcComponent()))

    def command(self, endpoint, cmd: Command) -> int:
        """The MAV_RESULT of a command (it has been carried out when ACCEPTED)."""
        handler = COMMANDS.get(cmd.command)
        if handler is None:
            return M.MAV_RESULT_UNSUPPORTED
        try:
            return handler(self, endpoint, cmd)
        except Refused as why:
            self.v.say(4, str(why))
            return M.MAV_RESULT_DENIED
        except BadValue as why:
            self.v.say(4, str(why))
            return M.MAV_RESULT_DENIED

    def cmd_arm_disarm(self, endpoint, cmd: Command) -> int:
        arm, force = cmd.params[0], cmd.params[1] == FORCE_DISARM_MAGIC
        if arm == 1.0:
            self.v.arm()
        elif arm == 0.0:
            self.v.disarm(force)
        else:
            raise BadValue(f"ARM_DISARM: param1 must be 0 or 1, got {arm}")
        return M.MAV_RESULT_ACCEPTED

    def cmd_set_mode(self, endpoint, cmd: Command) -> int:
        base, main, sub = cmd.params[0], cmd.params[1], cmd.params[2]
        if not all(math.isfinite(x) for x in (base, main, sub)):
            raise BadValue("DO_SET_MODE: non-finite mode")
        if not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            raise BadValue("DO_SET_MODE: only custom (PX4) modes")
        return self._set_px4_mode(int(main), int(sub))

    def _set_px4_mode(self, main: int, sub: int) -> int:
        v = self.v
        if main == protocol.PX4_MAIN_MODE_OFFBOARD:
            v.offboard()
        elif main in (protocol.PX4_MAIN_MODE_POSCTL, protocol.PX4_MAIN_MODE_ALTCTL):
            v.hold()
        elif main == protocol.PX4_MAIN_MODE_AUTO and sub == protocol.PX4_AUTO_SUB_LOITER:
            v.hold()
        elif main == protocol.PX4_MAIN_MODE_AUTO and sub == protocol.PX4_AUTO_SUB_TAKEOFF:
            v.takeoff(None)
        elif main == protocol.PX4_MAIN_MODE_AUTO and sub == protocol.PX4_AUTO_SUB_LAND:
            v.land()
        elif main == protocol.PX4_MAIN_MODE_AUTO and sub == protocol.PX4_AUTO_SUB_RTL:
            v.return_home()
        elif main == protocol.PX4_MAIN_MODE_AUTO and sub == protocol.PX4_AUTO_SUB_MISSION:
            raise Refused("Mission denied: no mission loaded")
        else:
            raise Refused(f"Mode {main}/{sub} not available")
        return M.MAV_RESULT_ACCEPTED

    def cmd_takeoff(self, endpoint, cmd: Command) -> int:
        """p7 is AMSL (PX4). A value below home + 0.1 m (MAVProxy's `takeoff 5` sends metres
        above home) is raised to home + MIS_TAKEOFF_ALT, as PX4 raises a too-low request."""
        alt_amsl = cmd.params[6]
        if math.isnan(alt_amsl):
            self.v.takeoff(None)
        elif not math.isfinite(alt_amsl):
            raise BadValue("TAKEOFF: altitude is infinite")
        elif alt_amsl - self.ident.home.alt0_m < MIN_TAKEOFF_M:
            self.v.say(4, f"Using minimum takeoff altitude: {self.v.p['takeoff_alt']:.2f} m")
            self.v.takeoff(None)
        else:
            self.v.takeoff(alt_amsl - self.ident.home.alt0_m)
        return M.MAV_RESULT_ACCEPTED

    def cmd_land(self, endpoint, cmd: Command) -> int:
        self.v.land()
        return M.MAV_RESULT_ACCEPTED

    def cmd_return(self, endpoint, cmd: Command) -> int:
        self.v.return_home()
        return M.MAV_RESULT_ACCEPTED

    def cmd_reposition(self, endpoint, cmd: Command) -> int:
        yaw_deg, lat, lon, alt = cmd.params[3], cmd.params[4], cmd.params[5], cmd.params[6]
        if any(math.isinf(x) for x in (yaw_deg, lat, lon, alt)):
            raise BadValue("REPOSITION: infinite value")
        est_ned = frames.pos_ned_m(self.v.estimate)
        home = self.ident.home
        n, e, d = frames.ned_from_geodetic(lat if math.isfinite(lat) else home.lat0_deg,
                                           lon if math.isfinite(lon) else home.lon0_deg,
                                           alt if math.isfinite(alt) else home.alt0_m, home)
        n = float(n) if math.isfinite(lat) else float(est_ned[0])
        e = float(e) if math.isfinite(lon) else float(est_ned[1])
        d = float(d) if math.isfinite(alt) else float(est_ned[2])
        _check_position(n, e, d)
        pos = frames.dof_pos_from_ned(n, e, d, 0.0)[0:3]
        psi = None if math.isnan(yaw_deg) else self._psi_from_yaw(math.radians(yaw_deg))
        self.v.reposition(pos, psi)
        return M.MAV_RESULT_ACCEPTED

    def cmd_message_interval(self, endpoint, cmd: Command) -> int:
        msg_id, interval_us = cmd.params[0], cmd.params[1]
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            raise BadValue("SET_MESSAGE_INTERVAL: non-finite value")
        name = _message_name(int(msg_id))
        if name not in self.schedule.rates_hz:
            return M.MAV_RESULT_UNSUPPORTED
        if interval_us < -1:
            raise BadValue(f"SET_MESSAGE_INTERVAL: interval {interval_us:g} us < -1")
        if interval_us == 0:
            self.schedule.reset(name)
        else:
            self.schedule.set_rate(name, 0.0 if interval_us == -1 else 1e6 / interval_us)
        return M.MAV_RESULT_ACCEPTED

    def cmd_request_message(self, endpoint, cmd: Command) -> int:
        msg_id = cmd.params[0]
        if not math.isfinite(msg_id):
            raise BadValue("REQUEST_MESSAGE: non-finite id")
        msg_id = int(msg_id)
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.reply(endpoint, self.autopilot_version())
            return M.MAV_RESULT_ACCEPTED
        name = _message_name(msg_id)
        if name in self.schedule.rates_hz:
            self.send_now(endpoint, name)
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_UNSUPPORTED

    def cmd_autopilot_capabilities(self, endpoint, cmd: Command) -> int:
        self.reply(endpoint, self.autopilot_version())
        return M.MAV_RESULT_ACCEPTED

    def cmd_get_home(self, endpoint, cmd: Command) -> int:
        self.send_now(endpoint, "HOME_POSITION")
        return M.MAV_RESULT_ACCEPTED

    def autopilot_version(self):
        uid = 0x5155414400000000 + self.ident.sysid
        return self.mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                 [0] * 8, 0, 0, uid, [0] * 18)

    def _psi_from_yaw(self, yaw_ned_rad: float) -> float:
        return float(frames.unwrap_yaw_near(frames.yaw_paper_from_ned(yaw_ned_rad), self.v.estimate[5]))

    # ----- offboard setpoints ----------------------------------------------------------------------
    def on_set_position_target_local_ned(self, endpoint, msg) -> None:
        mask = msg.type_mask
        if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
            self.v.say(4, f"Setpoint rejected: frame {msg.coordinate_frame} not LOCAL_NED")
            return
        use_pos = not mask & 0b111
        use_vel = not mask & 0b111000
        use_yaw = not mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
        try:
            pos = vel = psi = None
            if use_pos:
                _check_position(msg.x, msg.y, msg.z)
                pos = frames.dof_pos_from_ned(msg.x, msg.y, msg.z, 0.0)[0:3]
            if use_vel:
                _check_velocity(msg.vx, msg.vy, msg.vz)
                vel = frames.vel_paper_from_ned(msg.vx, msg.vy, msg.vz)
            if use_yaw:
                if not math.isfinite(msg.yaw):
                    raise BadValue("Setpoint rejected: yaw not finite")
                psi = self._psi_from_yaw(msg.yaw)
        except BadValue as why:
            self.v.say(4, str(why))
            return
        if pos is None and vel is None:
            self.v.say(4, "Setpoint rejected: neither position nor velocity")
            return
        self.v.setpoint(pos, vel, psi)

    # ----- parameters, missions, services ------------------------------------------------------------
    def params_for(self, endpoint) -> ParamServer:
        return ParamServer(self.v.p, lambda m: self.reply(endpoint, m), self.v.say, self.mav)

    def on_param_request_list(self, endpoint, msg) -> None:
        self.params_for(endpoint).request_list()

    def on_param_request_read(self, endpoint, msg) -> None:
        self.params_for(endpoint).request_read(msg.param_id, msg.param_index)

    def on_param_set(self, endpoint, msg) -> None:
        self.params_for(endpoint).set(msg.param_id, msg.param_value)

    def on_mission_request_list(self, endpoint, msg) -> None:
        self.reply(endpoint, self.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                           getattr(msg, "mission_type", 0)))

    def on_mission_count(self, endpoint, msg) -> None:
        result = M.MAV_MISSION_ACCEPTED if msg.count == 0 else M.MAV_MISSION_UNSUPPORTED
        if msg.count:
            self.v.say(4, "Missions are not supported")
        self.reply(endpoint, self.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                                         getattr(msg, "mission_type", 0)))

    def on_mission_clear_all(self, endpoint, msg) -> None:
        self.reply(endpoint, self.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                         M.MAV_MISSION_ACCEPTED, getattr(msg, "mission_type", 0)))

    def on_file_transfer_protocol(self, endpoint, msg) -> None:
        payload = bytearray(msg.payload)
        seq = payload[0] | (payload[1] << 8)
        opcode = payload[3]
        nak = bytearray(251)
        nak[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        nak[2] = payload[2]
        nak[3] = FTP_NAK
        nak[4] = 1
        nak[5] = opcode
        nak[12] = FTP_ERR_UNKNOWN_COMMAND
        self.reply(endpoint, self.mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                                    list(nak)))

    def on_ping(self, endpoint, msg) -> None:
        if msg.target_system == 0:
            self.reply(endpoint, self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                      msg.get_srcComponent()))

    def on_timesync(self, endpoint, msg) -> None:
        if msg.tc1 == 0:
            now_ns = int(round(self.v.t * 1e9))
            routed = "target_system" in M.MAVLink_timesync_message.fieldnames  # newer common.xml
            extra = (msg.get_srcSystem(), msg.get_srcComponent()) if routed else ()
            self.reply(endpoint, self.mav.timesync_encode(now_ns, msg.ts1, *extra))

    def on_request_data_stream(self, endpoint, msg) -> None:
        self.schedule.request_data_stream(msg.req_stream_id, msg.req_message_rate, bool(msg.start_stop))


class BadValue(Exception):
    """A value in a command or setpoint that is not finite or not in range."""


def _check_position(n: float, e: float, d: float) -> None:
    if not all(math.isfinite(c) for c in (n, e, d)):
        raise BadValue("Setpoint rejected: position not finite")
    if max(abs(n), abs(e), abs(d)) > SETPOINT_LIMIT_M:
        raise BadValue(f"Setpoint rejected: |pos| > {SETPOINT_LIMIT_M:g} m")
    if d > 0.0:
        raise BadValue("Setpoint rejected: below ground (down > 0)")


def _check_velocity(vn: float, ve: float, vd: float) -> None:
    if not all(math.isfinite(c) for c in (vn, ve, vd)):
        raise BadValue("Setpoint rejected: velocity not finite")
    if max(abs(vn), abs(ve), abs(vd)) > VELOCITY_LIMIT_M_S:
        raise BadValue(f"Setpoint rejected: |vel| > {VELOCITY_LIMIT_M_S:g} m/s")


def _message_name(msg_id: int) -> str | None:
    cls = M.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else None


COMMANDS: dict[int, Callable[[Handlers, object, Command], int]] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: Handlers.cmd_arm_disarm,
    M.MAV_CMD_DO_SET_MODE: Handlers.cmd_set_mode,
    M.MAV_CMD_NAV_TAKEOFF: Handlers.cmd_takeoff,
    M.MAV_CMD_NAV_LAND: Handlers.cmd_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: Handlers.cmd_return,
    M.MAV_CMD_DO_REPOSITION: Handlers.cmd_reposition,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: Handlers.cmd_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: Handlers.cmd_request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Handlers.cmd_autopilot_capabilities,
    M.MAV_CMD_GET_HOME_POSITION: Handlers.cmd_get_home,
}
"""Supported commands; any other gets MAV_RESULT_UNSUPPORTED."""

