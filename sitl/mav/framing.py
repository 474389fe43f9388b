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

import struct

from sitl.mav.mavlink import mavlink

try:
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx  # pymavlink's own accelerator
except ImportError:  # pragma: no cover - fastcrc is a dependency; pymavlink's pure-Python CRC stands in
    _mcrf4xx = None

SEQ_OFFSET = 4
"""Byte of the sequence number in a MAVLink 2 frame (magic, len, incompat, compat, seq, ...)."""

_CRC_EXTRA = struct.Struct("B")
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
MAGIC_V2 = 253


def _payload_only(mav, crc_extra, payload, force_mavlink1=False) -> bytes:
    """Stands in for MAVLink_message._pack while `frame` takes the generated pack's payload."""
    return payload


def frame(msg, seq: int, sysid: int, compid: int) -> bytes:
    """The unsigned MAVLink 2 frame of msg: what pymavlink's msg.pack(mav) gives for an encoder
    with this seq, srcSystem and srcComponent (trailing zero bytes of the payload cut, as
    MAVLink 2 does, keeping at least one)."""
    msg._pack = _payload_only  # the instance attribute shadows the class's _pack for this call
    try:
        payload = msg.pack(None)
    finally:
        del msg._pack
    body = payload.rstrip(b"\0") or payload[:1]
    msg_id = msg.get_msgId()  # not msg.id: STATUSTEXT has a field named id
    buf = _HEADER.pack(MAGIC_V2, len(body), 0, 0, seq, sysid, compid, msg_id & 0xFFFF, msg_id >> 16) + body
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
    """Send msg on every open endpoint, each with its own sequence numbers (what pymavlink's
    MAVLink.send does: write, next seq, counters), framing it once."""
    first, first_seq = None, -1
    for ep in endpoints:
        if ep.closed:
            continue
        mav = ep.mav
        if mav.signing.sign_outgoing or mav.send_callback is not None:
            mav.send(msg)
            continue
        if first is None:
            first, first_seq = frame(msg, mav.seq, mav.srcSystem, mav.srcComponent), mav.seq
            out = first
        elif mav.seq == first_seq:
            out = first
        else:
            out = resequenced(first, mav.seq, msg.crc_extra)
        ep.write(out)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(out)
