"""One MAVLink 2 frame per message, re-sequenced for each further endpoint.

pymavlink packs a message with one encoder's sequence number, and the checksum covers it, so a
vehicle with several endpoints used to pack every message once per endpoint. Here a message is
framed once and every other endpoint whose next sequence number differs gets a copy with its own
number and the checksum recomputed: byte for byte what that endpoint's own `mav.send` would have
written (tests/test_framing.py pins it, message by message).

`frame` builds the unsigned MAVLink 2 frame itself around the payload that pymavlink's generated
`pack` serialises (the field order, types and CRC_EXTRA stay pymavlink's): pymavlink's generic
`_pack` builds a header object and parses its version string for every message, which was a
third of the vehicle's telemetry cost. The checksum is pymavlink's x25crc (fastcrc when
installed). Signing covers the sequence number too, so an encoder that signs packs for itself.
"""

from __future__ import annotations

import inspect
import struct
from typing import NamedTuple

from sitl.mav.mavlink import mavlink

try:
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx  # pymavlink's own accelerator
except ImportError:  # pragma: no cover - fastcrc is a dependency; pymavlink's pure-Python CRC stands in
    _mcrf4xx = None

SEQ_OFFSET = 4
"""Byte of the sequence number in a MAVLink 2 frame (magic, len, incompat, compat, seq, ...)."""

_CRC_EXTRA = struct.Struct("B")
_CRC_EXTRA_BYTE = [bytes((i,)) for i in range(256)]
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
MAGIC_V2 = 253
HEARTBEAT_ID = 0
"""What a quiet endpoint (link.Endpoint.quiet) sends before anyone has spoken to it."""


class Packed(NamedTuple):
    """A message already serialised: what `PackingEncoder` returns instead of a pymavlink object."""

    msg_id: int
    crc_extra: int
    payload: bytes
    name: str

    def get_type(self) -> str:
        return self.name

    def get_msgId(self) -> int:
        return self.msg_id


def _packer(cls, encode_name: str):
    """A function of cls's encode arguments (declaration order and defaults, as pymavlink's
    `x_encode` takes them) that returns the payload in wire order, arrays expanded, as cls.pack
    serialises it."""
    names, wire = list(cls.fieldnames), list(cls.ordered_fieldnames)
    args = []
    for name, length, native in zip(wire, cls.array_lengths, cls.native_format[1:].decode()):
        i = names.index(name)
        args.append(f"*a{i}" if length and native != "c" else f"a{i}")
    defaults = {name: p.default for name, p in inspect.signature(getattr(mavlink.MAVLink, encode_name)).parameters.items()
                if p.default is not inspect.Parameter.empty}
    env = {"pack": cls.unpacker.pack}
    params = []
    for i, name in enumerate(names):
        if name in defaults:
            env[f"d{i}"] = defaults[name]
            params.append(f"a{i}=d{i}")
        else:
            params.append(f"a{i}")
    code = f"lambda {', '.join(params)}: pack({', '.join(args)})"
    return eval(code, env)  # noqa: S307 - built from pymavlink's own field tables


class PackingEncoder:
    """Stands in for pymavlink's MAVLink object where only its `x_encode` methods are used (the
    stream functions): each returns a Packed payload, serialised by one struct call, with no
    message object. tests/test_framing.py pins every stream's bytes to pymavlink's."""

    def __getattr__(self, name: str):
        if not name.endswith("_encode"):
            raise AttributeError(name)
        cls = getattr(mavlink, f"MAVLink_{name[:-len('_encode')]}_message")
        pack, msg_id, crc_extra, msg_name = _packer(cls, name), cls.id, cls.crc_extra, cls.msgname

        def encode(*args):
            return Packed(msg_id, crc_extra, pack(*args), msg_name)
        setattr(self, name, encode)
        return encode


def _payload_only(mav, crc_extra, payload, force_mavlink1=False) -> bytes:
    """Stands in for MAVLink_message._pack while `frame` takes the generated pack's payload."""
    return payload


def frame(msg, seq: int, sysid: int, compid: int) -> bytes:
    """The unsigned MAVLink 2 frame of msg: what pymavlink's msg.pack(mav) gives for an encoder
    with this seq, srcSystem and srcComponent (trailing zero bytes of the payload cut, as
    MAVLink 2 does, keeping at least one)."""
    if type(msg) is Packed:
        payload, msg_id = msg.payload, msg.msg_id
    else:
        msg._pack = _payload_only  # the instance attribute shadows the class's _pack for this call
        try:
            payload = msg.pack(None)
        finally:
            del msg._pack
        msg_id = msg.get_msgId()  # not msg.id: STATUSTEXT has a field named id
    body = payload.rstrip(b"\0") or payload[:1]
    buf = _HEADER.pack(MAGIC_V2, len(body), 0, 0, seq, sysid, compid, msg_id & 0xFFFF, msg_id >> 16) + body
    if _mcrf4xx is not None:  # checksum() inline: this runs for every frame of every period
        return buf + _CRC.pack(_mcrf4xx(buf[1:] + _CRC_EXTRA_BYTE[msg.crc_extra]))
    return buf + _CRC.pack(checksum(buf, msg.crc_extra))


def checksum(buf, crc_extra: int) -> int:
    """MAVLink's CRC-16/MCRF4XX of a frame's bytes after the magic (buf[1:], up to the checksum),
    then CRC_EXTRA: fastcrc's mcrf4xx in one call where installed, else pymavlink's x25crc."""
    if _mcrf4xx is not None:
        return _mcrf4xx(bytes(buf[1:]) + _CRC_EXTRA.pack(crc_extra))
    crc = mavlink.x25crc(buf[1:])
    crc.accumulate(_CRC_EXTRA.pack(crc_extra))
    return crc.crc


def resequenced(frame: bytes, seq: int, crc_extra: int) -> bytes:
    """An unsigned MAVLink 2 frame with sequence number seq (0-255) and its checksum redone."""
    buf = bytearray(frame[:-2])
    buf[SEQ_OFFSET] = seq
    return bytes(buf) + _CRC.pack(checksum(buf, crc_extra))


def send_to_all(msg, endpoints) -> None:
    """Send msg on every open endpoint (send_all_to_all of one message)."""
    send_all_to_all((msg,), endpoints)


def send_all_to_all(msgs, endpoints) -> None:
    """Send msgs, in order, on every open endpoint, each with its own sequence numbers (what
    pymavlink's MAVLink.send does: write, next seq, counters), framing each message once. A
    quiet endpoint nobody has spoken to takes only HEARTBEAT."""
    firsts: list = [None] * len(msgs)
    """Per message: (its frame, the sequence number in it), once one endpoint has framed it."""
    for ep in endpoints:
        if ep.closed:
            continue
        quiet = ep.quiet and not ep.spoken
        mav = ep.mav
        own = _packs_for_itself(mav)
        for j, msg in enumerate(msgs):
            if quiet and msg.get_msgId() != HEARTBEAT_ID:
                continue
            if own:  # an encoder that signs (or has a callback) packs for itself
                mav.send(as_message(msg))
                continue
            seq = mav.seq
            first = firsts[j]
            if first is None:
                out = frame(msg, seq, mav.srcSystem, mav.srcComponent)
                firsts[j] = (out, seq)
            elif first[1] == seq:
                out = first[0]
            else:
                out = resequenced(first[0], seq, msg.crc_extra)
            ep.write(out)
            mav.seq = (seq + 1) % 256
            mav.total_packets_sent += 1
            mav.total_bytes_sent += len(out)


def _packs_for_itself(mav) -> bool:
    """An encoder that signs (the signature covers the sequence number) or has a send callback
    must pack each message itself."""
    return mav.signing.sign_outgoing or mav.send_callback is not None


def can_take_frames(endpoints) -> bool:
    """No open endpoint packs for itself: every one can take frames built elsewhere
    (send_frames_to_all)."""
    for ep in endpoints:
        if not ep.closed and _packs_for_itself(ep.mav):
            return False
    return True


def send_frames_to_all(build, count: int, endpoints) -> None:
    """Write `count` unsigned frames on every open endpoint (quiet ones excepted: the frames are
    not HEARTBEATs), numbered from that endpoint's next sequence number: build(seq, sysid, compid)
    returns their bytes, called once per distinct numbering. Only where can_take_frames."""
    built: dict = {}
    for ep in endpoints:
        if ep.closed or (ep.quiet and not ep.spoken):
            continue
        mav = ep.mav
        key = (mav.seq, mav.srcSystem, mav.srcComponent)
        out = built.get(key)
        if out is None:
            out = built[key] = build(*key)
        ep.write(out)
        mav.seq = (mav.seq + count) % 256
        mav.total_packets_sent += count
        mav.total_bytes_sent += len(out)


def as_message(msg):
    """A pymavlink message object for msg (a Packed payload is decoded: the rare path of an
    encoder that signs, or that has a send callback). A message the dialect lacks
    (COMPONENT_METADATA: sitl.mav.compinfo) becomes a RawMessage that packs its payload as it is."""
    if type(msg) is not Packed:
        return msg
    if msg.msg_id not in mavlink.mavlink_map:
        return RawMessage(msg)
    return _DECODER.decode(bytearray(frame(msg, 0, 0, 0)))


class RawMessage(mavlink.MAVLink_message):
    """A Packed payload of a message pymavlink's dialect does not have, as a pymavlink message:
    its pack(mav) frames (and signs) the payload with the Packed CRC_EXTRA, as a generated class would."""

    def __init__(self, packed: Packed):
        mavlink.MAVLink_message.__init__(self, packed.msg_id, packed.name)
        self.packed = packed
        self.crc_extra = packed.crc_extra

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.packed.payload, force_mavlink1=force_mavlink1)


_DECODER = mavlink.MAVLink(None)
