"""One vehicle on the wire: each control period, handle what arrived, advance the vehicle by one
period, send the streams that are due (in simulated time) and the queued STATUSTEXTs.

No pacing here (sitl.realtime drives `period()` against a clock), so a fake link and a fake clock
run exactly the same code as the real thing.
"""

from __future__ import annotations

import logging

import numpy as np

from sitl import frames, jit
from sitl.mav import framing, modes, snapshot, streams, wirespec
from sitl.mav.context import Identity
from sitl.mav.handlers import Handlers, new_context
from sitl.mav.mavlink import mavlink
from sitl.mav.scheduler import StreamScheduler
from sitl.flight.vehicle import Vehicle

from sitl.flight.types import Mode

log = logging.getLogger(__name__)
M = mavlink

STATUSTEXT_BYTES = 50


class Server:
    """The vehicle, its link, its streams and its message handlers."""

    def __init__(self, vehicle: Vehicle, link, ident: Identity, schedule: StreamScheduler | None = None):
        self.v = vehicle
        self.link = link
        self.ident = ident
        self.schedule = StreamScheduler() if schedule is None else schedule
        self.mav = M.MAVLink(None, srcSystem=ident.sysid, srcComponent=ident.compid)
        self.packing = framing.PackingEncoder()
        """The streams' encoder: payloads serialised once, no pymavlink message objects."""
        self.signing = link.signing
        self.handlers = Handlers(new_context(vehicle, ident, self.reply, link.send, self.schedule, self.send_stream,
                                             self.mav, self.params_changed, self.signing))
        self._snap: snapshot.Snapshot | None = None
        self._last_snap: snapshot.Snapshot | None = None
        """The latest snapshot taken (emit() drops _snap each period; this one stays for reuse)."""
        self._snap_t = 0.0
        self._text_id = 0
        self._stream_errors: set[tuple[str, str]] = set()
        self._framed: dict[str, int] = dict(wirespec.INDEX)
        """The streams framed in compiled code (sitl.mav.wirespec), by name."""
        self.flight_log = None
        """A sitl.mav.flightlog.FlightLog (sitl-quad --log-dir), or None: no flight logs."""

    def params_changed(self) -> None:
        """A parameter changed (PARAM_SET) or the vehicle rebooted: what was derived from them is stale."""
        self._snap = None
        self.v.params_changed()
        if self.flight_log is not None:
            self.flight_log.params_changed(self.v.p)

    # ----- sending ---------------------------------------------------------------------------------
    def reply(self, endpoint, msg) -> None:
        """Answer on the endpoint a request came from (None: every endpoint)."""
        if endpoint is None:
            self.link.send(msg)
        else:
            framing.send_to_all(msg, [endpoint])

    def status(self) -> streams.Status:
        base, custom, system_status, fault, crashed = self.heartbeat_fields()
        return streams.Status(base, custom, system_status, M.MAV_TYPE_QUADROTOR, self.ident.autopilot,
                              self.landed_state(), self.snapshot().time_usec // 1000, crashed, fault,
                              self.handlers.dropped_frames)

    def heartbeat_fields(self) -> tuple[int, int, int, bool, bool]:
        """(base_mode, custom_mode, system_status, controller fault, crashed): what HEARTBEAT
        reports besides the constants (a fleet frames its vehicles' HEARTBEATs from these)."""
        v = self.v
        armed = v.armed
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        custom = (modes.PX4_MODES if self.ident.autopilot == M.MAV_AUTOPILOT_PX4 else modes.GENERIC_MODES)[v.mode]
        fault, crashed = v.controller_fault, bool(v.crashed)
        system_status = M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
        if fault:
            system_status = M.MAV_STATE_CRITICAL
        if crashed:
            system_status = M.MAV_STATE_EMERGENCY
        elif v.terminated:
            system_status = M.MAV_STATE_FLIGHT_TERMINATION  # as PX4 after a geofence termination
        return base, custom, system_status, fault, crashed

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
        """This period's snapshot (taken again once the vehicle has advanced)."""
        t = self.v.t
        if self._snap is None or self._snap_t != t:
            self._snap = snapshot.take(self.v, self.ident.home, self._last_snap)
            self._snap_t = t
            self._last_snap = self._snap
        return self._snap

    def send_stream(self, endpoint, name: str) -> None:
        """Send one stream message now (REQUEST_MESSAGE, GET_HOME_POSITION)."""
        msg = self._encode(name, self.snapshot(), self.status())
        if msg is not None:
            self.reply(endpoint, msg)

    def _encode(self, name: str, snap: snapshot.Snapshot, st: streams.Status):
        """The stream message, or None when encoding it failed: logged once per stream and cause,
        and the period goes on (one broken stream must not stop the vehicle)."""
        try:
            return streams.STREAMS[name](snap, st, self.packing)
        except Exception as exc:  # noqa: BLE001 - any failure of one stream is contained here
            key = (name, type(exc).__name__)
            if key not in self._stream_errors:
                self._stream_errors.add(key)
                log.exception("stream %s failed (%s); it is skipped while the failure lasts", name, key[1])
            return None

    def flush_statustext(self) -> None:
        """Send the queued texts; a text longer than 50 bytes goes out in MAVLink 2 chunks
        (the same `id`, `chunk_seq` 0, 1, ...; a chunk shorter than 50 bytes ends it)."""
        flight_log = self.flight_log
        if flight_log is not None and self.v.messages:  # a file that opens now (arming) gets the texts
            flight_log.sync(self.v.armed, int(round(self.v.t * 1e6)), self.v.p, self.v.boots)
        while self.v.messages:
            severity, text = self.v.messages.popleft()
            if flight_log is not None:
                flight_log.text(severity, text, int(round(self.v.t * 1e6)))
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
    def handle_incoming(self, send: bool = True) -> int:
        """Handle everything that has arrived; returns how many messages there were. The replies
        go out now unless not `send` (then with the next send_pending())."""
        received = self.link.poll()
        for r in received:
            self.handlers.handle(r.endpoint, r.msg)
        self.flush_statustext()
        if send:
            self.link.send_pending()
        return len(received)

    def period(self, send: bool = True) -> None:
        """Handle input, advance the vehicle one control period, send what is due. Not `send`:
        the frames stay queued (a datagram still leaves whenever the next frame would not fit)
        until send_pending(): lock-step's `step N` sends once at its end."""
        self.handle_incoming(send)
        self.signing.tick()
        self.v.advance()
        self.emit()
        if send:
            self.link.send_pending()

    def send_pending(self) -> None:
        """Put every queued frame on the wire."""
        self.link.send_pending()

    def emit(self, estimate: tuple | None = None, due: list[str] | None = None) -> None:
        """After the vehicle advanced: queue the streams due and the texts waiting (a fleet calls
        this for each of its vehicles after its one step, then sends the datagrams; `estimate`:
        this period's estimate already converted: an entry of snapshot.kinematics_rows; `due`:
        this period's due streams when the fleet already asked the schedule for them)."""
        self._snap = None
        if due is None:
            due = self.schedule.due(self.v.last_sample_t)
        flight_log = self.flight_log
        if flight_log is not None:
            v = self.v
            t_us, armed = int(round(v.last_sample_t * 1e6)), v.armed
            flight_log.sync(armed, t_us, v.p, v.boots)
            if flight_log.writer is None:
                flight_log = None
        if due:
            snap, st = self.snapshot(), self.status()
            parts = 0
            for name in due:
                parts |= streams.NEEDS[name]
            snap.needs(parts)
            if estimate is not None:
                snap.preset_estimate(*estimate)
            framed = self._framed if framing.can_take_frames(self.link.endpoints) and not jit.interpreting() else {}
            compiled, msgs = [], []
            for name in due:  # in the schedule's order: runs of compiled frames between the others
                if name in framed:
                    if msgs:
                        self.link.send_all(msgs)
                        msgs = []
                    compiled.append(framed[name])
                    continue
                if compiled:
                    framed = self._send_compiled(compiled, snap, st)
                    compiled = []
                msg = self._encode(name, snap, st)
                if msg is not None:
                    msgs.append(msg)
            if compiled:
                self._send_compiled(compiled, snap, st)
            if msgs:
                self.link.send_all(msgs)
        if flight_log is not None:
            flight_log.record(v, self.ident.home, t_us, armed)
        self.tick_missions()
        logs = self.handlers.ctx.logs
        if logs.servers:
            logs.tick(self.handlers.ctx)
        if self.v.messages:
            self.flush_statustext()

    def log_period(self) -> None:
        """The flight log's part of emit() alone (a fleet's vehicle with nothing else due this period;
        a second call in the same period writes nothing new)."""
        flight_log = self.flight_log
        if flight_log is not None:
            v = self.v
            t_us, armed = int(round(v.last_sample_t * 1e6)), v.armed
            flight_log.sync(armed, t_us, v.p, v.boots)
            flight_log.record(v, self.ident.home, t_us, armed)

    def _send_compiled(self, compiled: list[int], snap: snapshot.Snapshot, st: streams.Status) -> dict[str, int]:
        """The streams that sitl.mav.wirespec frames, in one compiled call per numbering; should
        it fail, they are encoded one by one instead, and wirespec is not used again. Returns the
        streams still framed in compiled code."""
        try:
            floats, ints = snap.wire_arrays()
            rows = np.array(compiled, dtype=np.int64)

            def build(seq, sysid, compid):
                return wirespec.frames(rows, floats, ints, st.time_boot_ms, snap.time_usec, seq, sysid, compid)

            framing.send_frames_to_all(build, len(compiled), self.link.endpoints)
        except Exception:  # noqa: BLE001 - the vehicle flies on with the stream functions
            log.exception("compiled framing failed; the streams are encoded one by one from now on")
            self._framed = {}
            names = {i: name for name, i in wirespec.INDEX.items()}
            self.link.send_all([m for m in (self._encode(names[i], snap, st) for i in compiled) if m is not None])
        return self._framed

    def tick_missions(self) -> None:
        """The mission protocol's retries, timeouts and MISSION_CURRENT (every period)."""
        self.handlers.ctx.missions.tick(self.handlers.ctx)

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
