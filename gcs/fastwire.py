"""The ground station's own MAVLink decoder: the frequent telemetry of a live datagram and of a tlog.

pymavlink's parser spends 9-17 us on a message (parse_char's buffer bookkeeping, the checksum, the
generic decode of every field, its MAVLink object): more than a 1000-vehicle fleet's whole budget
(docs/gcs.md, "What 1000 vehicles cost") and most of a headless replay ("Telemetry logs"). This
module decodes the types of FAST_TYPES itself, for both:

- decode_datagram(data, link, source, slow): a live UDP datagram, frames back to back;
- decode_records(data, decoders) / read_tlog_fast(path, decode_types): a tlog, records of an 8-byte
  big-endian microsecond stamp and one frame (the records of gcs.tlog.read_tlog).

One frame walk (_walk) serves both. A frame's length follows from its marker (0xFD MAVLink 2:
payload + 12, + 13 signature bytes when incompat_flags has MAVLINK_IFLAG_SIGNED; 0xFE MAVLink 1:
payload + 8); its CRC is X.25 (CRC-16/MCRF4XX) over the frame after the marker up to the CRC, then
the message's CRC_EXTRA (pymavlink's MAVLINK_IGNORE_CRC honoured). The CRC is the standard library's
C code: binascii.crc_hqx is the same polynomial (0x1021) unreflected, so it runs over a bit-reversed
copy of the bytes (one bytes.translate of the datagram or of the whole log) and its result is compared
with the frame's CRC bytes bit-reversed. A payload MAVLink 2 trimmed is zero-filled, a longer one cut
to the message's length, as pymavlink does.

A decoded message is a FastMessage: a tuple of the frame's header (sequence, system, component),
its bytes, the link's index and the datagram's address (None in a replay), then the fields of the
message in wire order, under pymavlink's names, with pymavlink's get_* header methods. The fields are
the ones the ground station reads: for the model's high-rate types (MODEL_FIELDS) only those the
model reads, one struct per type that skips the others; for the other types gcs.model reads, every
field; for the streamed types it does not read (GLOBAL_POSITION_INT, GPS_RAW_INT, ...), none (the
header counts in the link statistics). Arrays are tuples (pymavlink gives lists). No signature is
verified: get_signed() is False, as for pymavlink's messages decoded without a key.

What each path leaves to pymavlink:

- a datagram: at the first frame it does not take whole (MAVLink 1, signed or other incompat flags, a
  bad CRC, a cut frame, garbage) the rest of the datagram goes to the link's pymavlink parser
  (slow(bytes)), which reports BAD_DATA as before; a valid-looking frame of another type (STATUSTEXT,
  COMMAND_ACK, PARAM_VALUE, the mission protocol, ...) goes to it alone, in order;
- a tlog: MAVLink 1 and signed frames are decoded here too; a frame of a type the caller does not
  want decoded comes out as a gcs.tlog.HeaderOnly once its CRC checked out (corrupted, it is
  pymavlink's BAD_DATA, as in pymavlink's own reader); a bad CRC, an unknown id, other incompat
  flags and the wanted types not decoded here go to pymavlink's MAVLink.decode as in read_tlog;
  garbage up to the next plausible record is one BAD_DATA; a truncated last record ends the log.

The log and its bit-reversed copy are held in memory: twice the file's size (about 10 MB for 50,000
messages). No numba: its first compiled call in a process costs about 0.3 s of CPU (its target
set-up imports scipy.linalg), more than the whole saving over a 50,000-message log; the ground
station imports no numba at all. No socket and no clock: the caller reads the datagram or the file.
tests/gcs/test_gcs_fastwire.py holds both paths to pymavlink.
"""

import binascii
from collections import namedtuple
import re
import struct
from operator import itemgetter
from typing import Callable, Iterable, Iterator

from gcs.mav import mavlink
from gcs.model import USED_TYPES
from gcs.tlog import HeaderOnly, MAGIC_V1, MAGIC_V2, STAMP_BYTES, TIMESTAMP, _resync

FAST_TYPES = ("HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
              "ODOMETRY", "LOCAL_POSITION_NED_COV", "SIM_STATE", "HIL_STATE_QUATERNION", "SYS_STATUS",
              "BATTERY_STATUS", "HOME_POSITION", "POSITION_TARGET_LOCAL_NED", "EXTENDED_SYS_STATE",
              "ESTIMATOR_STATUS", "GPS_RAW_INT", "VFR_HUD")
"""The streamed telemetry decoded here (numbers only: no text field)."""
MODEL_FIELDS = {
    "ATTITUDE": ("time_boot_ms", "roll", "pitch", "yaw"),
    "LOCAL_POSITION_NED": ("time_boot_ms", "x", "y", "z"),
    "ODOMETRY": ("time_usec", "x", "y", "z", "q", "pose_covariance", "frame_id"),
    "LOCAL_POSITION_NED_COV": ("covariance",),
    "HIL_STATE_QUATERNION": ("time_usec", "attitude_quaternion", "lat", "lon", "alt"),
    "SIM_STATE": ("roll", "pitch", "yaw", "lat", "lon", "alt", "lat_int", "lon_int"),
    "POSITION_TARGET_LOCAL_NED": ("x", "y", "z", "yaw", "type_mask"),
}
"""The model's high-rate types and the fields of each that gcs.model reads (wire order)."""
HEADER_FIELDS = ("gcs_seq", "gcs_system", "gcs_component", "gcs_frame", "gcs_link", "gcs_source")
"""The first fields of a FastMessage: the frame's header (in wire order), its bytes, and where it came from (the
index of the link, the UDP address: None in a replay); the message's fields follow."""
BIT_REVERSED = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
"""Byte -> the byte with its bits in reverse order (bytes.translate table)."""
CRC_INIT = 0xFFFF
"""X.25's initial value (its own bit reversal)."""


def decoded_fields(type_name: str) -> tuple[str, ...]:
    """The fields a FastMessage of type_name carries (wire order): see the module's docstring."""
    if type_name in MODEL_FIELDS:
        return MODEL_FIELDS[type_name]
    if type_name in USED_TYPES:
        return tuple(mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{type_name}")].ordered_fieldnames)
    return ()


def _message_class(cls, fields: tuple[str, ...]):
    """A tuple class with HEADER_FIELDS then `fields` of pymavlink's message class `cls`, and its get_* methods."""
    base = namedtuple(f"Fast{cls.msgname}", HEADER_FIELDS + fields)
    name, msg_id = cls.msgname, cls.id

    class FastMessage(base):
        __slots__ = ()

        def get_type(self) -> str:
            return name

        def get_msgId(self) -> int:
            return msg_id

        def get_seq(self) -> int:
            return self[0]

        def get_srcSystem(self) -> int:
            return self[1]

        def get_srcComponent(self) -> int:
            return self[2]

        def get_msgbuf(self) -> bytes:
            return self[3]

        @staticmethod
        def get_signed() -> bool:
            """False: no signature is verified here (as pymavlink's messages decoded without a key)."""
            return False

        def fields(self) -> dict:
            """The decoded fields by name (what the tests compare with pymavlink's)."""
            return dict(zip(self._fields[len(HEADER_FIELDS):], self[len(HEADER_FIELDS):]))

    FastMessage.__name__ = FastMessage.__qualname__ = f"Fast{name}"
    return FastMessage


def _field_layout(msg_class) -> dict[str, tuple[int, str, int]]:
    """field -> (payload offset in bytes, struct type character, length), from pymavlink's wire format."""
    tokens = re.findall(r"(\d*)([a-zA-Z])", msg_class.unpacker.format.lstrip("<"))
    layout, at = {}, 0
    for name, (count, char) in zip(msg_class.ordered_fieldnames, tokens):
        length = int(count or 1)
        layout[name] = (at, char, length)
        at += struct.calcsize("<" + char) * length
    return layout


def fields_struct(msg_class, fields: tuple[str, ...]) -> tuple[struct.Struct, Callable | None]:
    """The struct that unpacks `fields` (wire order) from a full-length payload of msg_class, skipping
    the rest, and what turns its values into the fields (None: one value a field; else a function of
    the values giving a tuple with an array's values as one tuple)."""
    layout = _field_layout(msg_class)
    parts, at, groups, value = ["<"], 0, [], 0
    for name in fields:
        offset, char, length = layout[name]
        array = msg_class.array_lengths[msg_class.ordered_fieldnames.index(name)] > 0
        if offset < at or char in "sc":
            raise ValueError(f"{msg_class.msgname}.{name}: not numbers after offset {at} on the wire")
        parts.append(f"{offset - at}x" if offset > at else "")
        parts.append(f"{length}{char}")
        at = offset + struct.calcsize("<" + char) * length
        groups.append(slice(value, value + length) if array else value)
        value += length
    size = msg_class.unpacker.size
    parts.append(f"{size - at}x" if size > at else "")
    unpacker = struct.Struct("".join(parts))
    assert unpacker.size == size
    if not any(type(g) is slice for g in groups):
        return unpacker, None
    if len(groups) == 1:
        only = groups[0]
        return unpacker, lambda values: (values[only],)
    return unpacker, itemgetter(*groups)


PYMAVLINK, HEADER_ONLY, FAST = 0, 1, 2
"""What the walk does with a frame: hand it to pymavlink (other), a HeaderOnly, or a FastMessage."""


def _fast_entry(msg_class) -> tuple:
    unpacker, groups = fields_struct(msg_class, decoded_fields(msg_class.msgname))
    return (BIT_REVERSED[msg_class.crc_extra:msg_class.crc_extra + 1], FAST,
            _message_class(msg_class, decoded_fields(msg_class.msgname)), unpacker, groups)


FAST_ENTRIES = {getattr(mavlink, f"MAVLINK_MSG_ID_{name}"): None for name in FAST_TYPES}
for _msg_id in FAST_ENTRIES:
    FAST_ENTRIES[_msg_id] = _fast_entry(mavlink.mavlink_map[_msg_id])
MESSAGE_CLASSES = {entry[2].__name__[4:]: entry[2] for entry in FAST_ENTRIES.values()}
"""Type name -> its FastMessage class."""


class Decoders:
    """A tlog's message id -> (CRC_EXTRA bit-reversed as one byte, FAST, FastMessage class, struct,
    grouping of its values) or (that byte, HEADER_ONLY, name, id, None), for the types the caller wants decoded
    (decode_types; None: all): the fast types the model reads are FAST, the types not wanted
    HEADER_ONLY, and the others absent (pymavlink decodes them)."""

    def __init__(self, decode_types: Iterable[str] | None = None):
        wanted = None if decode_types is None else set(decode_types)
        self.by_id: dict[int, tuple] = {}
        for msg_id, msg_class in mavlink.mavlink_map.items():
            name = msg_class.msgname
            if wanted is not None and name not in wanted:
                self.by_id[msg_id] = (BIT_REVERSED[msg_class.crc_extra:msg_class.crc_extra + 1], HEADER_ONLY,
                                      name, msg_id, None)
            elif msg_id in FAST_ENTRIES and name in USED_TYPES:
                self.by_id[msg_id] = FAST_ENTRIES[msg_id]


def walker(stamp_bytes: int, by_id: dict) -> Callable:
    """The frame walk over records of stamp_bytes and a frame, with the decoding table by_id:
    walk(data, reversed_data, at, link, source, other, out, stamps, limit) decodes the frames of data
    from `at` into out and returns where it stopped.

    stamp_bytes 0: a datagram (frames back to back; it stops at the first frame it does not take
    whole); 8: a tlog (every record's stamp appended to stamps; it stops at garbage, at a cut last
    record, or after `limit` records). other(frame) gives pymavlink's messages of a frame not decoded
    here (with stamps, exactly one). The constants are bound here, once, not at every call (a
    datagram is often one frame)."""
    crc_hqx, new, stamp_of = binascii.crc_hqx, tuple.__new__, TIMESTAMP.unpack_from
    datagram = stamp_bytes == 0

    def walk(data: bytes, reversed_data: bytes, at: int, link: int, source, other, out: list,
             stamps: list | None, limit: int) -> int:
        # the CRC runs over slices: a datagram's copied (cheaper than a memoryview of a few frames), a log's viewed
        view = reversed_data if datagram else memoryview(reversed_data)
        check_crc = not mavlink.MAVLINK_IGNORE_CRC
        end = len(data)
        while at + stamp_bytes + 3 <= end and limit:
            f = at + stamp_bytes
            marker = data[f]
            if marker == MAGIC_V2:
                flags = data[f + 2]
                if flags and datagram:
                    return at
                signature = 13 if flags & 1 else 0
                frame_end = f + data[f + 1] + 12 + signature
                if frame_end > end:
                    return at
                entry = by_id.get(data[f + 7] | data[f + 8] << 8 | data[f + 9] << 16) if flags < 2 else None
                seq_at, start = f + 4, f + 10
            elif marker == MAGIC_V1 and not datagram:
                signature, frame_end = 0, f + data[f + 1] + 8
                if frame_end > end:
                    return at
                entry = by_id.get(data[f + 5])
                seq_at, start = f + 2, f + 6
            else:
                return at
            if stamps is not None:
                stamps.append(stamp_of(data, at)[0])
                limit -= 1
            frame = data[f:frame_end]
            if entry is None:
                if datagram and frame_end < end and data[frame_end] != MAGIC_V2:
                    return at  # not followed by a frame: let pymavlink find its way through the rest
                out.extend(other(frame))
                at = frame_end
                continue
            at = frame_end
            crc_at = frame_end - 2 - signature
            if check_crc and crc_hqx(entry[0], crc_hqx(view[f + 1:crc_at], CRC_INIT)) != \
                    reversed_data[crc_at] << 8 | reversed_data[crc_at + 1]:
                if datagram:
                    return f
                out.extend(other(frame))
                continue
            _, action, message_class, unpacker, groups = entry
            if action == HEADER_ONLY:
                out.append(HeaderOnly(frame, message_class, unpacker))
                continue
            if crc_at - start >= unpacker.size:
                fields = unpacker.unpack_from(data, start)
            else:
                fields = unpacker.unpack(data[start:crc_at] + bytes(unpacker.size - crc_at + start))
            if groups is not None:
                fields = groups(fields)
            header = (data[seq_at], data[seq_at + 1], data[seq_at + 2], frame, link, source)
            out.append(new(message_class, header + fields))
        return at

    return walk


_WALK_DATAGRAM = walker(0, FAST_ENTRIES)
"""A datagram's walk: every one of FAST_TYPES decoded here (the others to the link's pymavlink parser)."""


def decode_datagram(data: bytes, link: int, source, slow) -> list:
    """The messages of one datagram, in order: FastMessages for the whole unsigned MAVLink 2 frames of
    FAST_TYPES, and whatever slow(bytes) (pymavlink's parser of this link) returns for the rest."""
    out: list = []
    at = _WALK_DATAGRAM(data, data.translate(BIT_REVERSED), 0, link, source, slow, out, None, -1)
    if at < len(data):
        out.extend(slow(data[at:] if at else data))
    return out


RECORDS_PER_WALK = 64
"""decode_records walks the log this many records at a time: a long log is not decoded all at once,
and few messages are held at once (thousands held make every garbage collection visit their fields:
about 1 us more a message)."""


def decode_records(data: bytes, decoders: Decoders) -> Iterator[tuple[float, object]]:
    """(receive time in s since the epoch, message) for every record of a tlog's bytes: gcs.tlog.read_tlog's records."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    decode, bad_data, error_type = parser.decode, mavlink.MAVLink_bad_data, mavlink.MAVError

    def other(frame: bytes) -> list:
        try:
            return [decode(bytearray(frame))]
        except error_type as error:
            return [bad_data(bytearray(frame), error.message)]

    reversed_data, walk = data.translate(BIT_REVERSED), walker(STAMP_BYTES, decoders.by_id)
    at, end, last_us = 0, len(data), None
    while at + STAMP_BYTES + 3 <= end:
        out: list = []
        stamps: list = []
        at = walk(data, reversed_data, at, 0, None, other, out, stamps, RECORDS_PER_WALK)
        for stamp_us, msg in zip(stamps, out):
            yield stamp_us / 1e6, msg
        if stamps:
            last_us = stamps[-1]
        if at + STAMP_BYTES + 3 > end or len(stamps) == RECORDS_PER_WALK:
            continue
        if data[at + STAMP_BYTES] in (MAGIC_V1, MAGIC_V2):
            return  # a truncated last record ends the log
        skip_to = _resync(data, at, last_us)
        stamp_us = last_us if last_us is not None or skip_to >= end else TIMESTAMP.unpack_from(data, skip_to)[0]
        yield (stamp_us or 0) / 1e6, bad_data(bytearray(data[at:skip_to]), "not a record")
        at = skip_to


def read_tlog_fast(path: str, decode_types: Iterable[str] | None = None) -> Iterator[tuple[float, object]]:
    """gcs.tlog.read_tlog through decode_records: the same records, times, headers and decoded fields."""
    with open(path, "rb") as log_file:
        data = log_file.read()
    yield from decode_records(data, Decoders(decode_types))
