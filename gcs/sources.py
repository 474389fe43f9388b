"""Where messages come from: a live link, or a tlog being replayed. Both give (time_s, msg) pairs.

A source has clock() (its current time in seconds), receive() (messages ready now, each with the time
it arrived), fds() (descriptors to wait on), send() (live only) and finished (replay only).
"""

from itertools import islice
import time

from gcs.fastdecode import read_tlog_fast
from gcs.link import Link
from gcs.model import USED_TYPES
from gcs.outgoing import Outgoing

REPLAY_BATCH = 500
"""Messages handed over per receive() when replaying as fast as possible."""


class LiveSource:
    """The vehicle link; times are time.monotonic() seconds."""

    can_send = True
    finished = False

    def __init__(self, link: Link):
        self.link = link
        self.signing = link.signing

    @staticmethod
    def clock() -> float:
        return time.monotonic()

    def receive(self) -> list[tuple[float, object]]:
        messages = self.link.receive()
        now_s = self.clock()
        return [(now_s, msg) for msg in messages]

    def fds(self) -> list[int]:
        return self.link.fds()

    def send(self, message: Outgoing, target_system: int, target_component: int) -> None:
        self.link.send(message, target_system, target_component)

    def close(self) -> None:
        self.link.close()


class ReplaySource:
    """A tlog played back; times are the log's (s since the epoch). Only the message types the model
    reads are decoded (gcs.fastdecode.read_tlog_fast, which gives what gcs.tlog.read_tlog gives: the
    model's high-rate types in one compiled pass, the others by pymavlink); the others count in the
    link statistics by their header.

    speed > 0 paces the replay against the wall clock (1.0 = as recorded); speed None plays as fast as
    receive() is called.
    """

    can_send = False
    signing = False

    def __init__(self, path: str, speed: float | None = 1.0, reader=read_tlog_fast):
        """reader(path, decode_types): the records of the log (the tests replay through
        gcs.tlog.read_tlog, pymavlink's decoding, to compare)."""
        self._records = reader(path, decode_types=USED_TYPES)
        self._speed = speed
        self._next = next(self._records, None)
        self.finished = self._next is None
        self._log_start_s = self._next[0] if self._next else 0.0
        self._wall_start_s = time.monotonic()
        self._log_now_s = self._log_start_s

    def clock(self) -> float:
        if self._speed is not None:
            self._log_now_s = self._log_start_s + (time.monotonic() - self._wall_start_s) * self._speed
        return self._log_now_s

    def receive(self) -> list[tuple[float, object]]:
        if self._speed is None:
            return self._receive_all()
        until_s = self.clock()
        out = []
        while self._next is not None and self._next[0] <= until_s and len(out) < REPLAY_BATCH:
            out.append(self._next)
            self._next = next(self._records, None)
        self.finished = self._next is None
        return out

    def _receive_all(self) -> list[tuple[float, object]]:
        """The next REPLAY_BATCH records, taken by islice (no Python loop per record)."""
        if self._next is None:
            return []
        out = [self._next]
        out += islice(self._records, REPLAY_BATCH - 1)
        self._next = next(self._records, None)
        self._log_now_s = out[-1][0]
        self.finished = self._next is None
        return out

    @staticmethod
    def fds() -> list[int]:
        return []

    def send(self, message: Outgoing, target_system: int, target_component: int) -> None:
        raise RuntimeError("a replay sends nothing")

    def close(self) -> None:
        self._records.close()
