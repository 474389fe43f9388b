"""The MAVLink parameter protocol over the one declaration in sitl.params.

A constant table (param_count never changes, index i is sitl.params.PARAMS[i]), reads by index
and by name, and every PARAM_SET answered by a PARAM_VALUE with the value now stored (the old
one when the write was refused, with a STATUSTEXT saying why), sent to every link as PX4 does.

As PX4, any value in range is stored: a parameter that applies at reboot (or at the next start,
SIM_DT) is kept in the vehicle's `pending` mapping, read back and echoed as stored, while the
value in force stays the old one until MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN; one STATUSTEXT (INFO)
per parameter says when it takes effect.

Types as PX4 types them: integer and option parameters are MAV_PARAM_TYPE_INT32, encoded
bytewise (the int32's four bytes in the float field, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE);
the rest are MAV_PARAM_TYPE_REAL32. Every comparison is made at the float32 the wire carries, so
writing back any value that was read is never refused.
"""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING, Callable

import numpy as np

from sitl import params
from sitl.mav.mavlink import mavlink

if TYPE_CHECKING:
    from sitl.mav.context import Context

M = mavlink
COUNT = len(params.PARAMS)
INDEX = {p.mav_name: i for i, p in enumerate(params.PARAMS)}
INT_TYPES = {M.MAV_PARAM_TYPE_UINT8: "<B", M.MAV_PARAM_TYPE_INT8: "<b", M.MAV_PARAM_TYPE_UINT16: "<H",
             M.MAV_PARAM_TYPE_INT16: "<h", M.MAV_PARAM_TYPE_UINT32: "<I", M.MAV_PARAM_TYPE_INT32: "<i"}
"""Integer param_types that fit the float field, with the struct format of their bytes."""


def param_id(raw) -> str:
    """A param_id as text: pymavlink gives str (bytes on some versions); cut at the first NUL,
    so that a 16-character id without terminator reads as exactly 16 characters."""
    if isinstance(raw, (bytes, bytearray)):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0][:16]


def wire_type(decl: params.Param) -> int:
    return M.MAV_PARAM_TYPE_INT32 if decl.integer else M.MAV_PARAM_TYPE_REAL32


def encode(decl: params.Param, value: float) -> float:
    """The float field of a PARAM_VALUE carrying `value` (bytewise for integers)."""
    if decl.integer:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return as_float32(value)


def decode(wire_value: float, param_type: int) -> float:
    """The number a PARAM_SET's float field carries for its param_type: integer types bytewise,
    REAL32 (and anything else) as the float itself (a client that casts integers to float)."""
    fmt = INT_TYPES.get(param_type)
    if fmt is None:
        return float(wire_value)
    raw = struct.pack("<f", wire_value)
    return float(struct.unpack(fmt, raw[:struct.calcsize(fmt)])[0])


def as_float32(value: float) -> float:
    """value rounded to float32 as the wire carries it (beyond float32's range: +-inf)."""
    with np.errstate(over="ignore"):
        return float(np.float32(value))


class ParamServer:
    """Answers PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET on the live mapping `p`.

    p is the mapping in force; pending (symbol -> value) the stored values that take effect at
    reboot or start (params.Applies). reply(msg) answers the requester; broadcast(msg) goes to
    every link; say(severity, text) queues a STATUSTEXT; changed() is called after a value in
    force changed (cached derived values).
    """

    def __init__(self, p: dict[str, float], pending: dict[str, float], reply: Callable[[object], None],
                 broadcast: Callable[[object], None], say: Callable[[int, str], None], mav: mavlink.MAVLink,
                 changed: Callable[[], None] = lambda: None):
        self.p = p
        self.pending = pending
        self.reply = reply
        self.broadcast = broadcast
        self.say = say
        self.mav = mav
        self.changed = changed

    def stored(self, decl: params.Param) -> float:
        """The value stored for decl: pending (until reboot or start) or else in force."""
        return self.pending.get(decl.symbol, self.p[decl.symbol])

    def value_msg(self, index: int):
        decl = params.PARAMS[index]
        return self.mav.param_value_encode(decl.mav_name.encode("ascii"), encode(decl, self.stored(decl)),
                                           wire_type(decl), COUNT, index)

    def request_list(self) -> None:
        for i in range(COUNT):
            self.reply(self.value_msg(i))

    def request_read(self, name_raw, index: int) -> None:
        if index >= 0:
            if index < COUNT:
                self.reply(self.value_msg(index))
            else:
                self.say(4, f"PARAM_REQUEST_READ: index {index} outside 0..{COUNT - 1}")
            return
        name = param_id(name_raw)
        if name in INDEX:
            self.reply(self.value_msg(INDEX[name]))
        else:
            self.say(4, f"Unknown parameter {name!r}")

    def set(self, name_raw, wire_value: float, param_type: int = M.MAV_PARAM_TYPE_REAL32) -> None:
        name = param_id(name_raw)
        if name not in INDEX:
            self.say(4, f"Unknown parameter {name!r}")
            return
        index = INDEX[name]
        decl = params.PARAMS[index]
        try:
            self._store(decl, decode(wire_value, param_type))
        except ValueError as exc:
            self.say(4, f"Param rejected: {exc}")
        self.broadcast(self.value_msg(index))

    def _store(self, decl: params.Param, value: float) -> None:
        """Check `value` at float32 against the declaration and store it (ValueError why not).
        A value equal at float32 to the one stored changes nothing; a value of a parameter that
        applies later is kept pending (back to the value in force: nothing pending)."""
        if as_float32(value) == as_float32(self.stored(decl)):
            return
        low, high = as_float32(decl.low), as_float32(decl.high)
        checked = value
        if low <= as_float32(value) <= high:
            checked = min(max(value, decl.low), decl.high)
        checked = decl.check(checked)
        if decl.applies is params.Applies.LIVE:
            self.p[decl.symbol] = checked
            self.changed()
        elif as_float32(checked) == as_float32(self.p[decl.symbol]):
            del self.pending[decl.symbol]
        else:
            if decl.symbol not in self.pending:
                self.say(6, f"{decl.mav_name} {WHEN[decl.applies]}")
            self.pending[decl.symbol] = checked


WHEN = {params.Applies.REBOOT: "takes effect after reboot",
        params.Applies.START: "takes effect at the next start of sitl-quad"}
"""STATUSTEXT wording, by when a stored value takes effect."""


def on_param_request_list(ctx: "Context", endpoint, msg) -> None:
    ctx.params(endpoint).request_list()


def on_param_request_read(ctx: "Context", endpoint, msg) -> None:
    ctx.params(endpoint).request_read(msg.param_id, msg.param_index)


def on_param_set(ctx: "Context", endpoint, msg) -> None:
    ctx.params(endpoint).set(msg.param_id, msg.param_value, msg.param_type)


HANDLERS = {
    "PARAM_REQUEST_LIST": on_param_request_list,
    "PARAM_REQUEST_READ": on_param_request_read,
    "PARAM_SET": on_param_set,
}
"""Message type -> handler(ctx, endpoint, msg)."""
