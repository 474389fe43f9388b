"""Telemetry logs (.tlog): write while flying, read back for replay.

The format of MAVProxy, QGroundControl and pymavlink's mavlogdump.py: each record is the receive time
as an 8-byte big-endian unsigned integer of microseconds since the Unix epoch, followed by one raw
MAVLink frame.

Writing: TlogWriter appends every frame the link hands it (received from the vehicle, sent to it,
forwarded). pymavlink's own logger (mavfile.setup_logfile) cannot do it: its UDP and TCP connections
never write to it, and it knows nothing of the frames the monitor sends. The writer flushes at least
every FLUSH_PERIOD_S, so a killed monitor loses at most that much.

Reading: pymavlink reads tlogs (`mavutil.mavlink_connection("x.tlog")`, with `msg._timestamp`), and the
tests hold read_tlog to it: the same messages with the same times. Replay does not use it because it
feeds its parser a few bytes at a time and keeps its own per-message bookkeeping: about 16 us a
message here, most of the headless replay's budget (docs/gcs.md, "Speed"). read_tlog walks the records
of the file in memory and hands whole frames to pymavlink's decoder (MAVLink.decode: CRC and fields);
frames of a type the caller does not use are not decoded at all (HeaderOnly).
"""

import logging
import mmap
import struct
import time
from typing import BinaryIO, Callable, Iterable, Iterator

from gcs.mav import mavlink

log = logging.getLogger(__name__)

FLUSH_PERIOD_S = 0.5
TIMESTAMP = struct.Struct(">Q")
STAMP_BYTES = TIMESTAMP.size
MAGIC_V1, MAGIC_V2 = 0xFE, 0xFD
RESYNC_WINDOW_US = 86_400_000_000
"""After garbage, the next record is where a frame marker follows a time within a day of the last one."""


class TlogWriter:
    """Appends frames with their wall-clock time; clock() gives seconds since the epoch."""

    def __init__(self, path: str, clock: Callable[[], float] = time.time):
        self.path = path
        self._file: BinaryIO = open(path, "wb")
        self._clock = clock
        self._last_flush_s = clock()
        self.records = 0

    def write(self, frame: bytes) -> None:
        now_s = self._clock()
        self._file.write(TIMESTAMP.pack(int(now_s * 1e6)) + bytes(frame))
        self.records += 1
        self.flush_if_due(now_s)

    def flush_if_due(self, now_s: float | None = None) -> None:
        now_s = self._clock() if now_s is None else now_s
        if now_s - self._last_flush_s >= FLUSH_PERIOD_S:
            self._file.flush()
            self._last_flush_s = now_s

    def close(self) -> None:
        self._file.close()


class HeaderOnly:
    """A frame left undecoded: the header fields of a pymavlink message, none of the payload.

    Its CRC is not checked either; a replayed log holds only frames that were valid when recorded.
    """

    __slots__ = ("_frame", "_type", "_msg_id", "_header_at")
    gcs_source = None
    """Where the datagram came from (gcs.link sets it on live messages): a replay does not know."""

    def __init__(self, frame: bytes, msg_type: str, msg_id: int):
        self._frame, self._type, self._msg_id = frame, msg_type, msg_id
        self._header_at = 4 if frame[0] == MAGIC_V2 else 2
        """Index of seq; system and component follow (MAVLink 2 has two flag bytes before it)."""

    def get_type(self) -> str:
        return self._type

    def get_msgId(self) -> int:
        return self._msg_id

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
        """False: a replay checks no signature (as pymavlink's own messages when parsed without a key)."""
        return False


def _frame_size(data, at: int) -> int | None:
    """Length of the frame starting at data[at] (header, payload, CRC, signature), None if no marker."""
    magic = data[at]
    if magic == MAGIC_V2:
        return data[at + 1] + 12 + (13 if data[at + 2] & mavlink.MAVLINK_IFLAG_SIGNED else 0)
    if magic == MAGIC_V1:
        return data[at + 1] + 8
    return None


def _msg_id(frame: bytes) -> int:
    return frame[7] | frame[8] << 8 | frame[9] << 16 if frame[0] == MAGIC_V2 else frame[5]


def _resync(data, at: int, last_us: int | None) -> int:
    """The offset of the next plausible record after at (or len(data))."""
    end = len(data)
    for candidate in range(at + 1, end - STAMP_BYTES):
        if data[candidate + STAMP_BYTES] in (MAGIC_V1, MAGIC_V2):
            stamp_us = int.from_bytes(data[candidate:candidate + STAMP_BYTES], "big")
            if last_us is None or abs(stamp_us - last_us) <= RESYNC_WINDOW_US:
                return candidate
    return end


def read_tlog(path: str, decode_types: Iterable[str] | None = None) -> Iterator[tuple[float, object]]:
    """(receive time in s since the epoch, message) for every record of a tlog, in order.

    decode_types: the message types to decode (None: all); a frame of another known type comes out as
    a HeaderOnly. A frame that fails to decode comes out as BAD_DATA, an unknown id as pymavlink's
    UNKNOWN message, and garbage between records as one BAD_DATA; a truncated last record ends the log.
    """
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    known = mavlink.mavlink_map
    wanted = set(known) if decode_types is None else {i for i, c in known.items() if c.msgname in set(decode_types)}
    with open(path, "rb") as log_file:
        if log_file.seek(0, 2) == 0:
            return
        with mmap.mmap(log_file.fileno(), 0, access=mmap.ACCESS_READ) as data:
            at, end, last_us = 0, len(data), None
            while at + STAMP_BYTES + 3 <= end:
                size = _frame_size(data, at + STAMP_BYTES)
                if size is None:
                    skip_to = _resync(data, at, last_us)
                    stamp_us = last_us if last_us is not None or skip_to >= end else \
                        int.from_bytes(data[skip_to:skip_to + STAMP_BYTES], "big")
                    yield (stamp_us or 0) / 1e6, mavlink.MAVLink_bad_data(bytearray(data[at:skip_to]), "not a record")
                    at = skip_to
                    continue
                if at + STAMP_BYTES + size > end:
                    return
                last_us = int.from_bytes(data[at:at + STAMP_BYTES], "big")
                frame = data[at + STAMP_BYTES:at + STAMP_BYTES + size]
                at += STAMP_BYTES + size
                msg_id = _msg_id(frame)
                if msg_id in wanted or msg_id not in known:
                    try:
                        msg = parser.decode(bytearray(frame))
                    except mavlink.MAVError as error:
                        msg = mavlink.MAVLink_bad_data(bytearray(frame), error.message)
                else:
                    msg = HeaderOnly(frame, known[msg_id].msgname, msg_id)
                yield last_us / 1e6, msg
