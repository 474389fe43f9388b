"""The replay's decoder: one pass over a tlog that decodes only what the model reads, pymavlink for the rest.

pymavlink's MAVLink.decode builds every field of a message (struct, lists, a class constructor, the
header object): about 9 us a message here, most of a headless replay. decode_records walks the
tlog's records once and, for the high-rate types the model reads (FAST_TYPES), unpacks only the
fields the model uses (one precompiled struct per type, skipping the others) into a small message
object (a FastMessage: pymavlink's header methods over the raw frame, the fields as attributes).
What it checks, as pymavlink's MAVLink.decode does:

- the record walk of gcs.tlog.read_tlog: an 8-byte big-endian microsecond stamp, then a frame whose
  length follows from its marker (0xFD MAVLink 2: payload + 12, + 13 signature bytes when
  incompat_flags has MAVLINK_IFLAG_SIGNED; 0xFE MAVLink 1: payload + 8); garbage up to the next
  plausible record is one BAD_DATA; a truncated last record ends the log;
- the CRC: X.25 (CRC-16/MCRF4XX) over the frame after the marker up to the CRC, then the message's
  CRC_EXTRA (pymavlink's MAVLINK_IGNORE_CRC is honoured);
- a payload shorter than the message's (MAVLink 2 trims trailing zeros) is zero-filled, a longer
  one cut to the message's length.

The CRC is computed by the standard library's C code: binascii.crc_hqx is the same polynomial
(0x1021) unreflected, so it runs over the log with every byte bit-reversed (one bytes.translate of
the whole file) and its result is compared with the frame's CRC bytes bit-reversed (crc_hqx's high
byte is the reversed first CRC byte on the wire, its low byte the reversed second). The log and that
copy are held in memory: twice the file's size (about 10 MB for 50,000 messages). No numba: its
first compiled call in a process costs about 0.3 s of CPU (numba's target set-up imports
scipy.linalg), 6 us a message over a 50,000-message log, more than the whole saving; the ground
station imports no numba at all.

A frame not decoded here goes to pymavlink's MAVLink.decode exactly as in read_tlog, and comes out
as pymavlink's message (or BAD_DATA with pymavlink's reason): a bad CRC, an unknown message id,
incompat flags other than "signed", and every type the caller wants decoded that is not in
FAST_TYPES (HEARTBEAT, STATUSTEXT, PARAM_VALUE, COMMAND_ACK, mission messages, ...). A valid frame
of a type the caller does not want decoded comes out as a gcs.tlog.HeaderOnly, as in read_tlog, but
only once its CRC checked out (read_tlog does not check those; a corrupted one is BAD_DATA here, as
in pymavlink's own reader). A replay holds no signing key: no signature is verified and get_signed()
is False, as for pymavlink's messages decoded without a key.

tests/gcs/test_gcs_fastdecode.py holds this to pymavlink: the same records, times, headers and field
values of every message it decodes, on generated, recorded, corrupted, truncated, MAVLink 1 and
signed logs, and the same headless summary for a whole replay.
"""

import binascii
import re
import struct
from typing import Iterable, Iterator

from gcs.mav import mavlink
from gcs.tlog import HeaderOnly, MAGIC_V1, MAGIC_V2, STAMP_BYTES, TIMESTAMP, _resync

BIT_REVERSED = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
"""Byte -> the byte with its bits in reverse order (bytes.translate table)."""
CRC_INIT = 0xFFFF
"""X.25's initial value (its own bit reversal)."""


class FastMessage:
    """pymavlink's header methods over the raw frame, and the decoded fields as attributes.

    A subclass lists its FIELDS ((name, length) pairs in wire order; length > 1: a list, as
    pymavlink gives arrays) and its __init__ assigns them from the unpacked values, in that order
    (one call a message: the subclass does not call this __init__). header_at: the index of the
    sequence number in the frame (4 in MAVLink 2, 2 in MAVLink 1).
    """

    __slots__ = ("_frame", "_header_at")
    TYPE = ""
    MSG_ID = -1
    FIELDS: tuple = ()
    gcs_source = None
    """Where the datagram came from (gcs.link sets it on live messages): a replay does not know."""

    def __init__(self, frame: bytes, header_at: int, values: tuple):
        raise NotImplementedError

    def get_type(self) -> str:
        return self.TYPE

    def get_msgId(self) -> int:
        return self.MSG_ID

    def get_seq(self) -> int:
        return self._frame[self._header_at]

    def get_srcSystem(self) -> int:
        return self._frame[self._header_at + 1]

    def get_srcComponent(self) -> int:
        return self._frame[self._header_at + 2]

    def get_msgbuf(self) -> bytes:
        return self._frame

    @staticmethod
    def get_signed() -> bool:
        """False: a replay checks no signature (as pymavlink's messages decoded without a key)."""
        return False

    def fields(self) -> dict:
        """The decoded fields by name (what the tests compare with pymavlink's)."""
        return {name: getattr(self, name) for name, _ in self.FIELDS}


class Attitude(FastMessage):
    __slots__ = ("time_boot_ms", "roll", "pitch", "yaw")
    TYPE = "ATTITUDE"
    FIELDS = (("time_boot_ms", 1), ("roll", 1), ("pitch", 1), ("yaw", 1))

    def __init__(self, frame, header_at, values):
        self._frame, self._header_at = frame, header_at
        self.time_boot_ms, self.roll, self.pitch, self.yaw = values


class LocalPositionNed(FastMessage):
    __slots__ = ("time_boot_ms", "x", "y", "z")
    TYPE = "LOCAL_POSITION_NED"
    FIELDS = (("time_boot_ms", 1), ("x", 1), ("y", 1), ("z", 1))

    def __init__(self, frame, header_at, values):
        self._frame, self._header_at = frame, header_at
        self.time_boot_ms, self.x, self.y, self.z = values


class Odometry(FastMessage):
    __slots__ = ("time_usec", "x", "y", "z", "q", "pose_covariance", "frame_id")
    TYPE = "ODOMETRY"
    FIELDS = (("time_usec", 1), ("x", 1), ("y", 1), ("z", 1), ("q", 4), ("pose_covariance", 21), ("frame_id", 1))

    def __init__(self, frame, header_at, values):
        self._frame, self._header_at = frame, header_at
        self.time_usec, self.x, self.y, self.z = values[:4]
        self.q = list(values[4:8])
        self.pose_covariance = list(values[8:29])
        self.frame_id = values[29]


class LocalPositionNedCov(FastMessage):
    __slots__ = ("covariance",)
    TYPE = "LOCAL_POSITION_NED_COV"
    FIELDS = (("covariance", 45),)

    def __init__(self, frame, header_at, values):
        self._frame, self._header_at = frame, header_at
        self.covariance = list(values)


class HilStateQuaternion(FastMessage):
    __slots__ = ("time_usec", "attitude_quaternion", "lat", "lon", "alt")
    TYPE = "HIL_STATE_QUATERNION"
    FIELDS = (("time_usec", 1), ("attitude_quaternion", 4), ("lat", 1), ("lon", 1), ("alt", 1))

    def __init__(self, frame, header_at, values):
        self._frame, self._header_at = frame, header_at
        self.time_usec = values[0]
        self.attitude_quaternion = list(values[1:5])
        self.lat, self.lon, self.alt = values[5:]


class SimState(FastMessage):
    __slots__ = ("roll", "pitch", "yaw", "lat", "lon", "alt", "lat_int", "lon_int")
    TYPE = "SIM_STATE"
    FIELDS = (("roll", 1), ("pitch", 1), ("yaw", 1), ("lat", 1), ("lon", 1), ("alt", 1), ("lat_int", 1),
              ("lon_int", 1))

    def __init__(self, frame, header_at, values):
        self._frame, self._header_at = frame, header_at
        self.roll, self.pitch, self.yaw, self.lat, self.lon, self.alt, self.lat_int, self.lon_int = values


class PositionTargetLocalNed(FastMessage):
    __slots__ = ("x", "y", "z", "yaw", "type_mask")
    TYPE = "POSITION_TARGET_LOCAL_NED"
    FIELDS = (("x", 1), ("y", 1), ("z", 1), ("yaw", 1), ("type_mask", 1))

    def __init__(self, frame, header_at, values):
        self._frame, self._header_at = frame, header_at
        self.x, self.y, self.z, self.yaw, self.type_mask = values


FAST_TYPES = (Attitude, LocalPositionNed, Odometry, LocalPositionNedCov, HilStateQuaternion, SimState,
              PositionTargetLocalNed)
"""The types decoded here (the model's high-rate inputs); every other type the caller wants goes to pymavlink."""


def _field_layout(msg_class) -> dict[str, tuple[int, str, int]]:
    """field -> (payload offset in bytes, struct type character, length), from pymavlink's wire format."""
    tokens = re.findall(r"(\d*)([a-zA-Z])", msg_class.unpacker.format.lstrip("<"))
    layout, at = {}, 0
    for name, (count, char) in zip(msg_class.ordered_fieldnames, tokens):
        length = int(count or 1)
        layout[name] = (at, char, length)
        at += struct.calcsize("<" + char) * length
    return layout


def fields_struct(fast: type[FastMessage]) -> struct.Struct:
    """The struct that unpacks fast's FIELDS (in wire order) from a full-length payload, skipping the rest."""
    msg_class = mavlink.mavlink_map[fast.MSG_ID]
    layout = _field_layout(msg_class)
    parts, at = ["<"], 0
    for name, length in fast.FIELDS:
        offset, char, wire_length = layout[name]
        if wire_length != length or offset < at or char in "sc":
            raise ValueError(f"{fast.TYPE}.{name}: not {length} numbers after offset {at} on the wire")
        parts.append(f"{offset - at}x{length}{char}" if offset > at else f"{length}{char}")
        at = offset + struct.calcsize("<" + char) * length
    size = msg_class.unpacker.size
    parts.append(f"{size - at}x" if size > at else "")
    unpacker = struct.Struct("".join(parts))
    assert unpacker.size == size
    return unpacker


for _fast in FAST_TYPES:
    _fast.MSG_ID = getattr(mavlink, f"MAVLINK_MSG_ID_{_fast.TYPE}")


PYMAVLINK, HEADER_ONLY, FAST = 0, 1, 2
"""What decode_records does with a valid frame: pymavlink's decode, a HeaderOnly, or a FastMessage."""


class Decoders:
    """Message id -> (its CRC_EXTRA bit-reversed, as one byte; then PYMAVLINK, None, None, None;
    HEADER_ONLY, name, id, None; or FAST, FastMessage subclass, its struct, payload length), with the
    types the caller wants decoded (None: all) not HEADER_ONLY."""

    def __init__(self, decode_types: Iterable[str] | None = None):
        wanted = None if decode_types is None else set(decode_types)
        fast = {cls.MSG_ID: cls for cls in FAST_TYPES}
        self.by_id: dict[int, tuple] = {}
        for msg_id, msg_class in mavlink.mavlink_map.items():
            extra = BIT_REVERSED[msg_class.crc_extra:msg_class.crc_extra + 1]
            if wanted is not None and msg_class.msgname not in wanted:
                self.by_id[msg_id] = (extra, HEADER_ONLY, msg_class.msgname, msg_id, None)
            elif msg_id in fast:
                unpacker = fields_struct(fast[msg_id])
                self.by_id[msg_id] = (extra, FAST, fast[msg_id], unpacker, unpacker.size)
            else:
                self.by_id[msg_id] = (extra, PYMAVLINK, None, None, None)


def decode_records(data: bytes, decoders: Decoders) -> Iterator[tuple[float, object]]:
    """(receive time in s since the epoch, message) for every record of a tlog's bytes: gcs.tlog.read_tlog's records."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    decode, bad_data, error_type = parser.decode, mavlink.MAVLink_bad_data, mavlink.MAVError
    reversed_data = data.translate(BIT_REVERSED)
    view = memoryview(reversed_data)
    crc_hqx, by_id = binascii.crc_hqx, decoders.by_id
    check_crc = not mavlink.MAVLINK_IGNORE_CRC
    stamp_of = TIMESTAMP.unpack_from
    at, end, last_us = 0, len(data), None
    while at + STAMP_BYTES + 3 <= end:
        f = at + STAMP_BYTES
        marker = data[f]
        if marker == MAGIC_V2:
            flags = data[f + 2]
            signature = 13 if flags & 1 else 0
            size = data[f + 1] + 12 + signature
        elif marker == MAGIC_V1:
            flags, signature, size = 0, 0, data[f + 1] + 8
        else:
            skip_to = _resync(data, at, last_us)
            stamp_us = last_us if last_us is not None or skip_to >= end else stamp_of(data, skip_to)[0]
            yield (stamp_us or 0) / 1e6, bad_data(bytearray(data[at:skip_to]), "not a record")
            at = skip_to
            continue
        frame_end = f + size
        if frame_end > end:
            return
        last_us = stamp_of(data, at)[0]
        frame = data[f:frame_end]
        at = frame_end
        if marker == MAGIC_V2:
            entry = by_id.get(frame[7] | frame[8] << 8 | frame[9] << 16) if flags < 2 else None
            header, header_at = 10, 4
        else:
            entry = by_id.get(frame[5])
            header, header_at = 6, 2
        if entry is not None:
            extra, action, first, second, payload_size = entry
            crc_at = frame_end - 2 - signature
            if check_crc and crc_hqx(extra, crc_hqx(view[f + 1:crc_at], CRC_INIT)) != \
                    reversed_data[crc_at] << 8 | reversed_data[crc_at + 1]:
                action = PYMAVLINK
            if action == FAST:
                start = f + header
                if crc_at - start >= payload_size:
                    values = second.unpack_from(data, start)
                else:
                    values = second.unpack(data[start:crc_at] + bytes(payload_size - crc_at + start))
                yield last_us / 1e6, first(frame, header_at, values)
                continue
            if action == HEADER_ONLY:
                yield last_us / 1e6, HeaderOnly(frame, first, second)
                continue
        try:
            msg = decode(bytearray(frame))
        except error_type as error:
            msg = bad_data(bytearray(frame), error.message)
        yield last_us / 1e6, msg


def read_tlog_fast(path: str, decode_types: Iterable[str] | None = None) -> Iterator[tuple[float, object]]:
    """gcs.tlog.read_tlog through decode_records: the same records, times, headers and decoded fields."""
    with open(path, "rb") as log_file:
        data = log_file.read()
    yield from decode_records(data, Decoders(decode_types))
