"""The MAVLink mission protocol as PX4 speaks it (mavlink.io/en/services/mission.html).

Float or INT, per link (PX4's `_int_mode` of mavlink_mission.cpp, one per MAVLink instance): every
link starts in float mode and follows the last mission message its client sent: MISSION_ITEM_INT
or MISSION_REQUEST_INT switch it to INT, MISSION_ITEM or MISSION_REQUEST back to float, and a
MISSION_ACK UNSUPPORTED during an upload flips it (MAVSDK's answer to a float request). Uploads
are requested and downloads answered in the link's mode, so a client that only speaks the float
messages (DroneKit) and one that only speaks INT (MAVSDK) both get their own. A fleet vehicle keeps
a mode per link too: on a shared socket each vehicle has its own channel.

Upload (the vehicle pulls): MISSION_COUNT -> MISSION_REQUEST (MISSION_REQUEST_INT in INT mode) per
item -> MISSION_ITEM / MISSION_ITEM_INT -> MISSION_ACK. A request not answered within RETRY_S is
sent again, at most MAX_RETRIES times, then the upload is abandoned with a STATUSTEXT. Every item is
checked and converted to the paper frame (through sitl/frames.py) as it arrives; the new mission
replaces the old one only when the last item has arrived and the whole plan checks out, so a failed,
cancelled or timed-out upload leaves the previous mission flying. Download (the client pulls):
MISSION_REQUEST_LIST -> MISSION_COUNT -> per MISSION_REQUEST_INT / MISSION_REQUEST the item as
uploaded, MISSION_ITEM_INT / MISSION_ITEM -> the client's MISSION_ACK. Clear: MISSION_CLEAR_ALL (or
MISSION_COUNT 0) -> MISSION_ACK.

Geofence and rally points are not implemented: their download is an empty list (MISSION_COUNT 0),
an upload of one or more items is MAV_MISSION_UNSUPPORTED with a STATUSTEXT, a clear is accepted.

Progress, as PX4 streams it: MISSION_CURRENT at 1 Hz and at once on a change (seq, total or
UINT16_MAX without a mission, mission_state, mission_mode); MISSION_ITEM_REACHED at once for every
item reached, and the last one again with each MISSION_CURRENT, 10 times.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from sitl import frames, mission
from sitl.mav.mavlink import mavlink
from sitl.mav.wireframes import GLOBAL_AMSL_FRAMES, GLOBAL_RELATIVE_FRAMES, LOCAL_SCALE, SETPOINT_LIMIT_M
from sitl.flight.types import Mode, Refused

if TYPE_CHECKING:
    from sitl.mav.context import Command, Context

log = logging.getLogger(__name__)
M = mavlink

RETRY_S = 0.5
"""A MISSION_REQUEST(_INT) not answered within this (simulated s) is sent again (PX4's
MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT)."""
MAX_RETRIES = 5
"""Re-requests of one item before the upload is abandoned (the spec's default)."""
DOWNLOAD_TIMEOUT_S = 5.0
"""A download whose client has been silent this long (simulated s) is forgotten."""
MAX_ITEMS = 1000
"""Largest mission accepted (MAV_MISSION_NO_SPACE beyond)."""
CURRENT_INTERVAL_S = 1.0
"""MISSION_CURRENT period (PX4: 1 Hz), simulated s."""
REACHED_REPEATS = 10
"""The last MISSION_ITEM_REACHED is repeated this many times with MISSION_CURRENT (PX4)."""
LIMIT_M = SETPOINT_LIMIT_M
"""Largest |north|, |east| of a mission position about home, and largest altitude (m)."""
GLOBAL_AMSL, GLOBAL_RELATIVE = GLOBAL_AMSL_FRAMES, GLOBAL_RELATIVE_FRAMES
FLOAT_FRAME = {M.MAV_FRAME_GLOBAL_INT: M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
               M.MAV_FRAME_GLOBAL_RELATIVE_ALT}
"""Stored (int) global frame -> the frame a float MISSION_ITEM carries on download (as PX4)."""
INT_FRAME = {v: k for k, v in FLOAT_FRAME.items()}

COMMAND_KIND = {
    M.MAV_CMD_NAV_WAYPOINT: mission.Kind.WAYPOINT,
    M.MAV_CMD_NAV_TAKEOFF: mission.Kind.TAKEOFF,
    M.MAV_CMD_NAV_LAND: mission.Kind.LAND,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: mission.Kind.RETURN,
    M.MAV_CMD_NAV_LOITER_TIME: mission.Kind.LOITER_TIME,
    M.MAV_CMD_DO_CHANGE_SPEED: mission.Kind.CHANGE_SPEED,
    M.MAV_CMD_DO_JUMP: mission.Kind.JUMP,
}
"""The mission commands flown; any other is MAV_MISSION_UNSUPPORTED at upload."""

MISSION_STATE = {mission.State.NO_MISSION: M.MISSION_STATE_NO_MISSION,
                 mission.State.NOT_STARTED: M.MISSION_STATE_NOT_STARTED,
                 mission.State.ACTIVE: M.MISSION_STATE_ACTIVE,
                 mission.State.COMPLETE: M.MISSION_STATE_COMPLETE}


class WireItem(NamedTuple):
    """One mission item as uploaded, in MISSION_ITEM_INT's encoding: x, y are degE7 in a global
    frame, metres * 1e4 in a local one; frame is the _INT variant of a global frame."""

    frame: int
    command: int
    current: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float


class ItemError(Exception):
    """An item refused at upload: code is the MAV_MISSION_RESULT, the message says why (STATUSTEXT)."""

    def __init__(self, code: int, text: str):
        super().__init__(text)
        self.code = code


def command_name(command: int) -> str:
    entry = M.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command}"


def _int_or_zero(value: float, scale: float) -> int:
    value = float(value) * scale
    return int(round(value)) if math.isfinite(value) and abs(value) < 2 ** 31 else 0


def wire_item(msg, int_message: bool) -> WireItem:
    """A MISSION_ITEM_INT (int_message) or MISSION_ITEM as stored (float x/y scaled to the int form)."""
    params = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
    frame = msg.frame
    if int_message:
        return WireItem(frame, msg.command, msg.current, msg.autocontinue, params, int(msg.x), int(msg.y),
                        float(msg.z))
    frame = INT_FRAME.get(frame, frame)
    scale = 1e7 if frame in GLOBAL_AMSL + GLOBAL_RELATIVE else LOCAL_SCALE if frame == M.MAV_FRAME_LOCAL_NED else 1.0
    return WireItem(frame, msg.command, msg.current, msg.autocontinue, params, _int_or_zero(msg.x, scale),
                    _int_or_zero(msg.y, scale), float(msg.z))


def _ned(w: WireItem, seq: int, home: frames.Home) -> tuple[float, float, float]:
    """(north, east, down) in m about home of a positional item, or ItemError."""
    if w.frame in GLOBAL_AMSL + GLOBAL_RELATIVE:
        lat, lon = w.x * 1e-7, w.y * 1e-7
        if not (-90.0 <= lat <= 90.0):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X, f"Mission item {seq}: latitude {lat:g} invalid")
        if not (-180.0 <= lon <= 180.0):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM6_Y, f"Mission item {seq}: longitude {lon:g} invalid")
        up = w.z if w.frame in GLOBAL_RELATIVE else w.z - home.alt0_m
        n, e, _ = frames.ned_from_geodetic(lat, lon, home.alt0_m, home)
        return float(n), float(e), -float(up)
    if w.frame == M.MAV_FRAME_LOCAL_NED:
        return w.x / LOCAL_SCALE, w.y / LOCAL_SCALE, float(w.z)
    raise ItemError(M.MAV_MISSION_UNSUPPORTED_FRAME, f"Mission item {seq}: frame {w.frame} not supported")


def to_item(w: WireItem, seq: int, home: frames.Home) -> mission.Item:
    """The paper-frame mission item of a stored wire item, or ItemError saying what is wrong."""
    kind = COMMAND_KIND.get(w.command)
    if kind is None:
        raise ItemError(M.MAV_MISSION_UNSUPPORTED, f"Mission item {seq}: {command_name(w.command)} not supported")
    p1, p2, _, p4 = w.params
    if kind is mission.Kind.RETURN:
        return mission.Item(kind)
    if kind is mission.Kind.CHANGE_SPEED:
        return mission.Item(kind, speed_m_s=p2 if math.isfinite(p2) and p2 > 0.0 else None)
    if kind is mission.Kind.JUMP:
        if not (math.isfinite(p1) and p1 == int(p1)):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"Mission item {seq}: DO_JUMP target {p1:g} invalid")
        if not (math.isfinite(p2) and p2 == int(p2) and p2 >= 0):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM2, f"Mission item {seq}: DO_JUMP repeat {p2:g} invalid")
        return mission.Item(kind, jump_to=int(p1), repeat=int(p2))
    n, e, d = _ned(w, seq, home)
    if not all(math.isfinite(c) for c in (n, e, d)):
        raise ItemError(M.MAV_MISSION_INVALID, f"Mission item {seq}: position not finite")
    if kind is not mission.Kind.TAKEOFF and max(abs(n), abs(e)) > LIMIT_M:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X, f"Mission item {seq}: more than {LIMIT_M:g} m from home")
    if kind is not mission.Kind.LAND and not -LIMIT_M <= d <= 0.0:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM7, f"Mission item {seq}: altitude {-d:g} m outside "
                        f"[0, {LIMIT_M:g}] m above home")
    psi = float(frames.yaw_paper_from_ned(math.radians(p4))) if math.isfinite(p4) else None
    here = kind in (mission.Kind.TAKEOFF, mission.Kind.LAND) and w.frame != M.MAV_FRAME_LOCAL_NED and w.x == w.y == 0
    pos = None if here and kind is mission.Kind.LAND else frames.dof_pos_from_ned(n, e, d, 0.0)[0:3]
    if kind is mission.Kind.LOITER_TIME:
        return mission.Item(kind, pos, None, None, _seconds(p1, seq))
    if kind is mission.Kind.WAYPOINT:
        radius = p2 if math.isfinite(p2) and p2 > 0.0 else None
        return mission.Item(kind, pos, psi, radius, _seconds(p1, seq))
    return mission.Item(kind, pos, psi)


def _seconds(value: float, seq: int) -> float:
    if math.isnan(value):
        return 0.0
    if not 0.0 <= value <= 3600.0:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"Mission item {seq}: hold time {value:g} s outside [0, 3600]")
    return float(value)


@dataclass
class Upload:
    """An upload in progress (the vehicle requesting items from one client)."""

    endpoint: object
    partner: tuple[int, int]
    count: int
    last_sent_s: float = 0.0
    retries: int = 0

    def __post_init__(self):
        self.wire: list[WireItem] = []
        self.items: list[mission.Item] = []


@dataclass
class Download:
    endpoint: object
    partner: tuple[int, int]
    last_heard_s: float


class MissionProtocol:
    """The mission as stored (wire items), the transfers in progress and what was last streamed."""

    def __init__(self):
        self.wire: tuple[WireItem, ...] = ()
        self.upload: Upload | None = None
        self.download: Download | None = None
        self.int_links: set[object] = set()
        """The links (endpoints) in INT mode; every other link is in float mode (see the module's doc)."""
        self.last_done: tuple[tuple[int, int], int] | None = None
        """(partner, count) of the last completed upload: a repeated last item is re-acknowledged."""
        self._next_current_s = 0.0
        self._last_current: tuple | None = None
        self._executor: mission.Executor | None = None
        self._reached_sent = 0
        self._reached_repeats = 0

    # ----- sending -----------------------------------------------------------------------------------
    def ack(self, ctx: "Context", endpoint, partner, result: int, mission_type: int = M.MAV_MISSION_TYPE_MISSION):
        ctx.reply(endpoint, ctx.mav.mission_ack_encode(partner[0], partner[1], result, mission_type))

    def int_mode(self, endpoint) -> bool:
        """The link speaks the INT mission messages (else the float ones)."""
        return endpoint in self.int_links

    def set_int_mode(self, endpoint, int_mode: bool) -> None:
        if int_mode:
            self.int_links.add(endpoint)
        else:
            self.int_links.discard(endpoint)

    def request(self, ctx: "Context", up: Upload) -> None:
        seq = len(up.wire)
        int_mode = self.int_mode(up.endpoint)
        encode = ctx.mav.mission_request_int_encode if int_mode else ctx.mav.mission_request_encode
        ctx.reply(up.endpoint, encode(up.partner[0], up.partner[1], seq, M.MAV_MISSION_TYPE_MISSION))
        up.last_sent_s = ctx.v.t

    def item_message(self, ctx: "Context", seq: int, partner, int_mode: bool):
        w = self.wire[seq]
        current = int(seq == ctx.v.mission.current)
        if int_mode:
            return ctx.mav.mission_item_int_encode(partner[0], partner[1], seq, w.frame, w.command, current,
                                                   w.autocontinue, *w.params, w.x, w.y, w.z,
                                                   M.MAV_MISSION_TYPE_MISSION)
        frame = FLOAT_FRAME.get(w.frame, w.frame)
        scale = 1e-7 if w.frame in GLOBAL_AMSL + GLOBAL_RELATIVE else 1.0 / LOCAL_SCALE \
            if w.frame == M.MAV_FRAME_LOCAL_NED else 1.0
        return ctx.mav.mission_item_encode(partner[0], partner[1], seq, frame, w.command, current, w.autocontinue,
                                           *w.params, w.x * scale, w.y * scale, w.z, M.MAV_MISSION_TYPE_MISSION)

    # ----- each period -------------------------------------------------------------------------------
    @property
    def next_current_s(self) -> float:
        """Simulated time (s) at which MISSION_CURRENT is next due unless something changes first."""
        return self._next_current_s

    @property
    def transferring(self) -> bool:
        """An upload or a download is in progress (tick() times it out or retries)."""
        return self.upload is not None or self.download is not None

    def tick(self, ctx: "Context") -> None:
        """Retries and timeouts of the transfers; MISSION_CURRENT and MISSION_ITEM_REACHED."""
        now = ctx.v.t
        up = self.upload
        if up is not None and now - up.last_sent_s >= RETRY_S - 1e-9:
            if up.retries >= MAX_RETRIES:
                self.upload = None
                ctx.v.say(4, f"Mission upload timed out at item {len(up.wire)}; previous mission kept")
            else:
                up.retries += 1
                self.request(ctx, up)
        if self.download is not None and now - self.download.last_heard_s > DOWNLOAD_TIMEOUT_S:
            self.download = None
        self._stream(ctx, now)

    def _stream(self, ctx: "Context", now: float) -> None:
        ex = ctx.v.mission
        if ex is not self._executor:
            self._executor, self._reached_sent, self._reached_repeats = ex, 0, 0
        if len(ex.reached) > self._reached_sent:
            for r in ex.reached[self._reached_sent:]:
                ctx.broadcast(ctx.mav.mission_item_reached_encode(r.seq))
                self._reached_repeats = REACHED_REPEATS
            self._reached_sent = len(ex.reached)
        in_mission = ctx.v.mode == Mode.MISSION
        state = MISSION_STATE[ex.state]
        if ex.state is mission.State.ACTIVE and not in_mission:
            state = M.MISSION_STATE_PAUSED
        now_current = (ex.current, ex.count or 0xFFFF, state, 1 if in_mission else 2)
        if now_current == self._last_current and now + 1e-9 < self._next_current_s:
            return
        self._last_current = now_current
        self._next_current_s = now + CURRENT_INTERVAL_S
        ctx.broadcast(ctx.mav.mission_current_encode(*now_current))
        if self._reached_repeats > 0 and ex.reached:
            self._reached_repeats -= 1
            ctx.broadcast(ctx.mav.mission_item_reached_encode(ex.reached[-1].seq))

    # ----- upload --------------------------------------------------------------------------------------
    def on_count(self, ctx: "Context", endpoint, msg) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        if mtype != M.MAV_MISSION_TYPE_MISSION:
            unsupported = msg.count > 0 or mtype not in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)
            if unsupported:
                ctx.v.notice(f"mission type {mtype}", 4, f"Mission type {mtype} (fence/rally) not supported")
            self.ack(ctx, endpoint, partner, M.MAV_MISSION_UNSUPPORTED if unsupported else M.MAV_MISSION_ACCEPTED,
                     mtype)
            return
        if self.upload is not None and self.upload.partner != partner:
            ctx.v.notice("mission busy", 4, "Mission upload busy: another upload in progress")
            self.ack(ctx, endpoint, partner, M.MAV_MISSION_ERROR)
            return
        self.upload = None
        if msg.count > MAX_ITEMS:
            ctx.v.notice("mission size", 4, f"Mission of {msg.count} items: at most {MAX_ITEMS}")
            self.ack(ctx, endpoint, partner, M.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:
            self._install(ctx, (), mission.check_plan(()))
            self.ack(ctx, endpoint, partner, M.MAV_MISSION_ACCEPTED)
            return
        self.last_done = None
        self.upload = Upload(endpoint, partner, msg.count)
        self.request(ctx, self.upload)

    def on_item(self, ctx: "Context", endpoint, msg, int_message: bool) -> None:
        self.set_int_mode(endpoint, int_message)
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        up = self.upload
        if up is None or up.partner != partner:
            if self.last_done == (partner, msg.seq + 1):
                self.ack(ctx, endpoint, partner, M.MAV_MISSION_ACCEPTED)  # our ACK was lost: the client resends
            else:
                ctx.v.notice("mission no transfer", 4, "Mission item ignored: no upload in progress")
                self.ack(ctx, endpoint, partner, M.MAV_MISSION_ERROR, mtype)
            return
        if mtype != M.MAV_MISSION_TYPE_MISSION:
            self._fail(ctx, M.MAV_MISSION_ERROR, f"Mission item {msg.seq}: mission type {mtype} unexpected")
            return
        if msg.seq != len(up.wire):
            return  # a repeat or out of order: the retry asks again for the one we need
        up.retries = 0
        w = wire_item(msg, int_message)
        try:
            up.items.append(to_item(w, msg.seq, ctx.ident.home))
        except ItemError as why:
            self._fail(ctx, why.code, str(why))
            return
        up.wire.append(w)
        if len(up.wire) < up.count:
            self.request(ctx, up)
            return
        current = next((i for i, wi in enumerate(up.wire) if wi.current), 0)
        try:
            plan = mission.check_plan(up.items, current)
        except mission.PlanError as why:
            self._fail(ctx, M.MAV_MISSION_INVALID_PARAM1, str(why))
            return
        self.upload = None
        self._install(ctx, tuple(up.wire), plan)
        self.last_done = (partner, up.count)
        self.ack(ctx, up.endpoint, partner, M.MAV_MISSION_ACCEPTED)
        ctx.v.say(6, f"Mission of {up.count} items accepted")

    def _fail(self, ctx: "Context", code: int, text: str) -> None:
        up = self.upload
        self.upload = None
        ctx.v.say(4, text)
        ctx.v.say(4, "Mission upload refused; previous mission kept")
        self.ack(ctx, up.endpoint, up.partner, code)

    def _install(self, ctx: "Context", wire: tuple[WireItem, ...], plan: mission.Plan) -> None:
        self.wire = wire
        ctx.v.load_mission(plan)

    def on_ack(self, ctx: "Context", endpoint, msg) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.download is not None and self.download.partner == partner:
            self.download = None
            return
        up = self.upload
        if up is None or up.partner != partner:
            return
        if msg.type == M.MAV_MISSION_UNSUPPORTED:
            # the client does not speak this request: try the other (PX4; MAVSDK refuses MISSION_REQUEST)
            self.set_int_mode(up.endpoint, not self.int_mode(up.endpoint))
            self.request(ctx, up)
        elif msg.type == M.MAV_MISSION_OPERATION_CANCELLED or msg.type != M.MAV_MISSION_ACCEPTED:
            self.upload = None
            ctx.v.say(4, "Mission upload cancelled; previous mission kept")

    # ----- download and clear -------------------------------------------------------------------------
    def on_request_list(self, ctx: "Context", endpoint, msg) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        count = len(self.wire) if mtype == M.MAV_MISSION_TYPE_MISSION else 0
        if mtype == M.MAV_MISSION_TYPE_MISSION and count:
            self.download = Download(endpoint, partner, ctx.v.t)
        ctx.reply(endpoint, ctx.mav.mission_count_encode(partner[0], partner[1], count, mtype))

    def on_request(self, ctx: "Context", endpoint, msg, int_mode: bool) -> None:
        self.set_int_mode(endpoint, int_mode)
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        if self.upload is not None and self.upload.partner == partner:
            return  # we are the ones requesting from this client
        if mtype != M.MAV_MISSION_TYPE_MISSION or msg.seq >= len(self.wire):
            ctx.v.notice("mission request", 4, f"Mission request for item {msg.seq}: not in the mission")
            self.ack(ctx, endpoint, partner, M.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        if self.download is not None and self.download.partner == partner:
            self.download.last_heard_s = ctx.v.t
        ctx.reply(endpoint, self.item_message(ctx, msg.seq, partner, int_mode))

    def on_clear_all(self, ctx: "Context", endpoint, msg) -> None:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        if self.upload is not None:
            ctx.v.notice("mission busy", 4, "Mission clear ignored: upload in progress")
            self.ack(ctx, endpoint, partner, M.MAV_MISSION_ERROR, mtype)
            return
        if mtype in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_ALL):
            self._install(ctx, (), mission.check_plan(()))
        self.ack(ctx, endpoint, partner, M.MAV_MISSION_ACCEPTED, mtype)

    def on_set_current(self, ctx: "Context", endpoint, msg) -> None:
        """MISSION_SET_CURRENT (no acknowledgement exists; MISSION_CURRENT shows the result)."""
        try:
            ctx.v.set_mission_current(msg.seq)
        except Refused as why:
            ctx.v.say(4, str(why))
        self._next_current_s = 0.0


# ----- handlers ------------------------------------------------------------------------------------------
def _on(method: str, *extra):
    def handler(ctx: "Context", endpoint, msg) -> None:
        getattr(ctx.missions, method)(ctx, endpoint, msg, *extra)
    handler.__name__ = f"on_{method}"
    return handler


HANDLERS = {
    "MISSION_COUNT": _on("on_count"),
    "MISSION_ITEM_INT": _on("on_item", True),
    "MISSION_ITEM": _on("on_item", False),
    "MISSION_ACK": _on("on_ack"),
    "MISSION_REQUEST_LIST": _on("on_request_list"),
    "MISSION_REQUEST_INT": _on("on_request", True),
    "MISSION_REQUEST": _on("on_request", False),
    "MISSION_CLEAR_ALL": _on("on_clear_all"),
    "MISSION_SET_CURRENT": _on("on_set_current"),
}
"""Message type -> handler(ctx, endpoint, msg)."""


# ----- commands --------------------------------------------------------------------------------------------
def cmd_set_mission_current(ctx: "Context", endpoint, cmd: "Command") -> int:
    """MAV_CMD_DO_SET_MISSION_CURRENT: p1 the item to continue from (flown at once in MISSION)."""
    seq = cmd.params[0]
    if not (math.isfinite(seq) and seq == int(seq)):
        raise Refused(f"SET_MISSION_CURRENT: item {seq} invalid")
    ctx.v.set_mission_current(int(seq))
    ctx.missions._next_current_s = 0.0
    return M.MAV_RESULT_ACCEPTED


def cmd_mission_start(ctx: "Context", endpoint, cmd: "Command") -> int:
    """MAV_CMD_MISSION_START: p1 first item (-1 or NaN: the current one); AUTO.MISSION and arm, as
    PX4's commander does. p2 (last item) is not honoured: the mission runs to its end."""
    first = cmd.params[0]
    count = ctx.v.mission.count
    if count == 0:
        raise Refused("Mission denied: no mission loaded")
    if math.isfinite(first) and first >= 0:
        if first != int(first) or first >= count:
            raise Refused(f"MISSION_START: first item {first:g} not in 0..{count - 1}")
        ctx.v.set_mission_current(int(first))
    ctx.v.start_mission()
    ctx.v.arm()
    return M.MAV_RESULT_ACCEPTED


COMMANDS = {
    M.MAV_CMD_DO_SET_MISSION_CURRENT: cmd_set_mission_current,
    M.MAV_CMD_MISSION_START: cmd_mission_start,
}
