"""Decoding a live link's UDP datagrams without pymavlink's per-byte parser, for the frequent telemetry.

A fleet of 1000 vehicles on the fleet stream profile is 35,000 messages a second; pymavlink's
parse_char spends about 12 us on each (buffer bookkeeping, the checksum, the generic decode, its
MAVLink object), more than the whole budget of the ground station (docs/gcs.md, "Fleets").
decode_datagram(data, ...) takes each whole, unsigned MAVLink 2 frame of a datagram whose message
is one of FAST_TYPES, checks its length and checksum (CRC-16/MCRF4XX with the message's CRC_EXTRA,
fastcrc's C function), and unpacks its payload with the message's own struct (trailing zeros
restored, as pymavlink does) into a FastMessage: a tuple whose fields are the pymavlink message's,
with the same get_* header methods gcs.model reads. Everything else goes to pymavlink unchanged, in
order: MAVLink 1 frames, signed frames, other message types (STATUSTEXT, COMMAND_ACK, PARAM_VALUE,
the mission protocol, ...), a bad checksum, a cut frame or garbage (pymavlink then reports BAD_DATA
as before). Array fields come as tuples (pymavlink gives lists). tests/test_gcs_fastwire.py pins
every fast type against pymavlink's decode of the same frame.

No socket and no clock: the caller reads the datagram.
"""

from collections import namedtuple
import struct

from gcs.mav import mavlink

try:
    from fastcrc.crc16 import mcrf4xx
except ImportError:  # pymavlink's optional accelerator; without it every frame goes to pymavlink
    mcrf4xx = None

AVAILABLE = mcrf4xx is not None
MAGIC_V2 = 0xFD
HEADER_BYTES, CHECKSUM_BYTES = 10, 2
FAST_TYPES = ("HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
              "ODOMETRY", "LOCAL_POSITION_NED_COV", "SIM_STATE", "HIL_STATE_QUATERNION", "SYS_STATUS",
              "BATTERY_STATUS", "HOME_POSITION", "POSITION_TARGET_LOCAL_NED", "EXTENDED_SYS_STATE",
              "ESTIMATOR_STATUS", "GPS_RAW_INT", "VFR_HUD")
"""The streamed telemetry decoded here (numbers only: no text field)."""
_HEADER = struct.Struct("<BBBBBBBHB")


HEADER_FIELDS = ("gcs_system", "gcs_component", "gcs_seq", "gcs_frame", "gcs_link", "gcs_source")
"""The first fields of a FastMessage: the frame's header, its bytes, and where it came from (the
index of the link, the UDP address); the message's own fields follow, in pymavlink's wire order."""


def _message_class(cls):
    """A tuple class with the fields of pymavlink's message class `cls` (wire order) and its get_* methods."""
    base = namedtuple(f"Fast{cls.msgname}", HEADER_FIELDS + tuple(cls.ordered_fieldnames))
    name, msg_id = cls.msgname, cls.id

    class FastMessage(base):
        __slots__ = ()

        def get_type(self) -> str:
            return name

        def get_msgId(self) -> int:
            return msg_id

        def get_srcSystem(self) -> int:
            return self[0]

        def get_srcComponent(self) -> int:
            return self[1]

        def get_seq(self) -> int:
            return self[2]

        def get_msgbuf(self) -> bytes:
            return self[3]

        @staticmethod
        def get_signed() -> bool:
            return False

    FastMessage.__name__ = FastMessage.__qualname__ = f"Fast{name}"
    return FastMessage


def _decoders() -> dict[int, tuple]:
    """msg id -> (CRC_EXTRA byte, payload struct, its size, message class, array groups or None)."""
    out = {}
    for type_name in FAST_TYPES:
        cls = getattr(mavlink, f"MAVLink_{type_name.lower()}_message")
        groups = None
        if any(cls.array_lengths):
            groups, at = [], 0
            for length in cls.array_lengths:
                groups.append((at, at + length) if length else at)
                at += max(length, 1)
        out[cls.id] = (bytes([cls.crc_extra]), cls.unpacker, cls.unpacker.size, _message_class(cls), groups)
    return out


DECODERS = _decoders()


def decode_datagram(data: bytes, link: int, source, slow) -> list:
    """The messages of one datagram, in order: FastMessages for the whole unsigned MAVLink 2 frames of
    FAST_TYPES, and whatever slow(bytes) (pymavlink's parser of this link) returns for the rest."""
    out = []
    at, end = 0, len(data)
    decoders, new = DECODERS, tuple.__new__
    while at < end:
        if end - at < HEADER_BYTES + CHECKSUM_BYTES or data[at] != MAGIC_V2 or data[at + 2]:
            break  # MAVLink 1, signed or other incompatibility flags, a cut header or garbage
        magic, length, _, _, seq, system, component, low, high = _HEADER.unpack_from(data, at)
        stop = at + HEADER_BYTES + length + CHECKSUM_BYTES
        if stop > end:
            break
        decoder = decoders.get(low | high << 16)
        if decoder is None:
            if stop < end and data[stop] != MAGIC_V2:
                break  # not followed by a frame: let pymavlink find its way through the rest
            out.extend(slow(data[at:stop]))  # another type: pymavlink decodes (and checks) it
            at = stop
            continue
        crc_extra, unpacker, size, message_class, groups = decoder
        if mcrf4xx(data[at + 1:stop - CHECKSUM_BYTES] + crc_extra) != data[stop - 2] | data[stop - 1] << 8:
            break
        if length >= size:
            fields = unpacker.unpack_from(data, at + HEADER_BYTES)
        else:
            fields = unpacker.unpack(data[at + HEADER_BYTES:stop - CHECKSUM_BYTES] + bytes(size - length))
        if groups is not None:
            fields = tuple(fields[g] if type(g) is int else fields[g[0]:g[1]] for g in groups)
        out.append(new(message_class, (system, component, seq, data[at:stop], link, source) + fields))
        at = stop
    if at < end:
        out.extend(slow(data[at:] if at else data))
    return out
