"""Telemetry logs (.tlog): write while flying, read back for replay.

The format of MAVProxy, QGroundControl and pymavlink's mavlogdump.py: each record is the receive time
as an 8-byte big-endian unsigned integer of microseconds since the Unix epoch, followed by one raw
MAVLink frame. The writer flushes at least every FLUSH_PERIOD_S, so a killed monitor loses at most
that much.
"""

import logging
import struct
import time
from typing import BinaryIO, Callable, Iterator

from gcs.mav import mavlink

log = logging.getLogger(__name__)

FLUSH_PERIOD_S = 0.5
TIMESTAMP = struct.Struct(">Q")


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


def read_tlog(path: str) -> Iterator[tuple[float, object]]:
    """(receive time in s since the epoch, pymavlink message) for every frame of a tlog, in order.

    Frames that fail to decode come out as BAD_DATA messages; a truncated last record ends the log.
    """
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    with open(path, "rb") as log_file:
        while True:
            stamp = log_file.read(TIMESTAMP.size)
            if len(stamp) < TIMESTAMP.size:
                return
            time_s = TIMESTAMP.unpack(stamp)[0] / 1e6
            msg = _read_frame(log_file, parser)
            if msg is None:
                return
            yield time_s, msg


def _read_frame(log_file: BinaryIO, parser):
    """One frame from the file through the parser, byte by byte as the parser asks for them."""
    while True:
        needed = parser.bytes_needed()
        chunk = log_file.read(needed)
        if len(chunk) < needed:
            return None
        msg = parser.parse_char(chunk)
        if msg is not None:
            return msg
