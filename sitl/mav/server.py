"""One vehicle on the wire: each control period, handle what arrived, advance the vehicle by one
period, send the streams that are due (in simulated time) and the queued STATUSTEXTs.

No pacing here (sitl.realtime drives `period()` against a clock), so a fake link and a fake clock
run exactly the same code as the real thing.
"""

from __future__ import annotations

import logging

from sitl import frames
from sitl.mav import protocol, snapshot, streams
from sitl.mav.handlers import Handlers, Identity
from sitl.mav.mavlink import mavlink
from sitl.mav.scheduler import StreamScheduler
from sitl.vehicle import Mode, Vehicle

log = logging.getLogger(__name__)
M = mavlink

PX4_MODES = {
    Mode.READY: protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_LOITER),
    Mode.TAKEOFF: protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_TAKEOFF),
    Mode.HOLD: protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_LOITER),
    Mode.OFFBOARD: protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_OFFBOARD),
    Mode.LAND: protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_LAND),
    Mode.RETURN: protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_RTL),
    Mode.PAPER: protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_OFFBOARD),
}
"""HEARTBEAT.custom_mode of each mode, in PX4's encoding. READY (disarmed on the ground) shows
as HOLD, as a disarmed PX4 does (PX4 never reports AUTO/READY); the paper's run as OFFBOARD."""

STATUSTEXT_BYTES = 50

GENERIC_MODES = {mode: i for i, mode in enumerate(Mode)}
"""With --autopilot generic: custom_mode is just the mode's number (documented in protocol.md)."""


class Server:
    """The vehicle, its link, its streams and its message handlers."""

    def __init__(self, vehicle: Vehicle, link, ident: Identity):
        self.v = vehicle
        self.link = link
        self.ident = ident
        self.schedule = StreamScheduler()
        self.mav = M.MAVLink(None, srcSystem=ident.sysid, srcComponent=ident.compid)
        self.handlers = Handlers(vehicle, ident, self.reply, self.schedule, self.send_stream, self.mav)
        self._snap: snapshot.Snapshot | None = None
        self._text_id = 0

    # ----- sending ---------------------------------------------------------------------------------
    def reply(self, endpoint, msg) -> None:
        """Answer on the endpoint a request came from (None: every endpoint)."""
        if endpoint is None:
            self.link.send(msg)
        else:
            endpoint.mav.send(msg)

    def status(self) -> streams.Status:
        v = self.v
        px4 = self.ident.autopilot == M.MAV_AUTOPILOT_PX4
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0)
        custom = (PX4_MODES if px4 else GENERIC_MODES)[v.mode]
        system_status = M.MAV_STATE_ACTIVE if v.armed else M.MAV_STATE_STANDBY
        if v.state.fault.any():
            system_status = M.MAV_STATE_CRITICAL
        return streams.Status(base, custom, system_status, M.MAV_TYPE_QUADROTOR, self.ident.autopilot,
                              self.landed_state(), self.snapshot().time_usec // 1000)

    def landed_state(self) -> int:
        v = self.v
        if v.landed:
            return M.MAV_LANDED_STATE_ON_GROUND
        if v.mode == Mode.TAKEOFF:
            return M.MAV_LANDED_STATE_TAKEOFF
        if v.mode == Mode.LAND:
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    def snapshot(self) -> snapshot.Snapshot:
        if self._snap is None:
            self._snap = snapshot.take(self.v, self.ident.home)
        return self._snap

    def send_stream(self, endpoint, name: str) -> None:
        """Send one stream message now (REQUEST_MESSAGE, GET_HOME_POSITION)."""
        self.reply(endpoint, streams.STREAMS[name](self.snapshot(), self.status(), self.mav))

    def flush_statustext(self) -> None:
        """Send the queued texts; a text longer than 50 bytes goes out in MAVLink 2 chunks
        (the same `id`, `chunk_seq` 0, 1, ...; a chunk shorter than 50 bytes ends it)."""
        while self.v.messages:
            severity, text = self.v.messages.popleft()
            raw = text.encode("ascii", "replace")
            if len(raw) <= STATUSTEXT_BYTES:
                self.link.send(self.mav.statustext_encode(severity, raw, 0, 0))
                continue
            self._text_id = self._text_id % 65535 + 1
            chunks = [raw[i:i + STATUSTEXT_BYTES] for i in range(0, len(raw), STATUSTEXT_BYTES)]
            for seq, chunk in enumerate(chunks):
                self.link.send(self.mav.statustext_encode(severity, chunk, self._text_id, seq))
            if len(chunks[-1]) == STATUSTEXT_BYTES:
                self.link.send(self.mav.statustext_encode(severity, b"", self._text_id, len(chunks)))

    # ----- one control period ----------------------------------------------------------------------
    def handle_incoming(self) -> int:
        """Handle everything that has arrived; returns how many messages there were."""
        received = self.link.poll()
        for r in received:
            self.handlers.handle(r.endpoint, r.msg)
        self.flush_statustext()
        return len(received)

    def period(self) -> None:
        """Handle input, advance the vehicle one control period, send what is due."""
        self.handle_incoming()
        self.v.advance()
        self._snap = None
        due = self.schedule.due(self.v.last_sample.t)
        if due:
            snap, st = self.snapshot(), self.status()
            for name in due:
                self.link.send(streams.STREAMS[name](snap, st, self.mav))
        self.flush_statustext()

    def describe(self) -> list[str]:
        return [f"link {ep.description}" for ep in self.link.endpoints]


def home_from_text(text: str) -> frames.Home:
    """--home LAT,LON,ALT (deg, deg, m AMSL), checked; ValueError names the flag."""
    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"--home takes LAT,LON,ALT in degrees, degrees, metres; got {text!r}") from None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and -500.0 <= alt <= 9000.0):
        raise ValueError(f"--home: latitude must be within [-90, 90], longitude [-180, 180], "
                         f"altitude [-500, 9000] m; got {text}")
    return frames.Home(lat, lon, alt)
