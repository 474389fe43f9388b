"""The MAVLink parameter protocol over the one declaration in sitl.params.

A constant table (param_count never changes, index i is sitl.params.PARAMS[i]), reads by index
and by name, and every PARAM_SET answered by a PARAM_VALUE with the value now in force (the old
one when the write was refused, with a STATUSTEXT saying why). Values travel as float32
(MAV_PARAM_TYPE_REAL32), options and integers included.
"""

from __future__ import annotations

from typing import Callable

from sitl import params
from sitl.mav.mavlink import mavlink

COUNT = len(params.PARAMS)
INDEX = {p.mav_name: i for i, p in enumerate(params.PARAMS)}


def param_id(raw) -> str:
    """A param_id as text: pymavlink gives str (bytes on some versions); cut at the first NUL,
    so that a 16-character id without terminator reads as exactly 16 characters."""
    if isinstance(raw, (bytes, bytearray)):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0][:16]


class ParamServer:
    """Answers PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET on the live mapping `p`.

    send(msg) sends a message to the ground stations; say(severity, text) queues a STATUSTEXT.
    """

    def __init__(self, p: dict[str, float], send: Callable[[object], None], say: Callable[[int, str], None],
                 mav: mavlink.MAVLink):
        self.p = p
        self.send = send
        self.say = say
        self.mav = mav

    def value_msg(self, index: int):
        decl = params.PARAMS[index]
        return self.mav.param_value_encode(decl.mav_name.encode("ascii"), float(self.p[decl.symbol]),
                                           mavlink.MAV_PARAM_TYPE_REAL32, COUNT, index)

    def request_list(self) -> None:
        for i in range(COUNT):
            self.send(self.value_msg(i))

    def request_read(self, name_raw, index: int) -> None:
        if index >= 0:
            if index < COUNT:
                self.send(self.value_msg(index))
            else:
                self.say(4, f"PARAM_REQUEST_READ: index {index} outside 0..{COUNT - 1}")
            return
        name = param_id(name_raw)
        if name in INDEX:
            self.send(self.value_msg(INDEX[name]))
        else:
            self.say(4, f"Unknown parameter {name!r}")

    def set(self, name_raw, value: float) -> None:
        name = param_id(name_raw)
        if name not in INDEX:
            self.say(4, f"Unknown parameter {name!r}")
            return
        index = INDEX[name]
        decl = params.PARAMS[index]
        try:
            checked = decl.check(value)
            if not decl.live and checked != self.p[decl.symbol]:
                raise ValueError(f"{decl.mav_name} is set at start only")
        except ValueError as exc:
            self.say(4, f"Param rejected: {exc}")
        else:
            self.p[decl.symbol] = checked
        self.send(self.value_msg(index))
