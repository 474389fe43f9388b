"""Where messages come from: a live link, or a tlog being replayed. Both give (time_s, msg) pairs.

A source has clock() (its current time in seconds), receive() (messages ready now, each with the time
it arrived; a live link's messages carry `gcs_link`, their link's index, which the monitor reads
when it has several links), fds() (descriptors to wait on), send() (live only) and finished (replay only).
"""

from itertools import islice
import time

from gcs.fastwire import read_tlog_fast
from gcs.link import Link
from gcs.model import USED_TYPES
from gcs.outgoing import Outgoing

REPLAY_BATCH = 500
"""Messages handed over per receive() when replaying as fast as possible."""


class LiveSource:
    """The vehicle links (one per --connect URL, in order); times are time.monotonic() seconds.

    Each message received carries `gcs_link`, the index of the link it came in on (gcs.fleet keys
    vehicles by it; gcs.link.Link tags them); send() goes out on one link, with that link's own
    sequence numbers and signing.
    """

    can_send = True
    finished = False

    def __init__(self, link: Link | list[Link]):
        self.links = list(link) if isinstance(link, (list, tuple)) else [link]
        self.link = self.links[0]
        self.signing = self.link.signing

    @staticmethod
    def clock() -> float:
        return time.monotonic()

    def receive(self) -> list[tuple[float, object]]:
        out = []
        for link in self.links:
            messages = link.receive()
            now_s = self.clock()
            out += [(now_s, msg) for msg in messages]
        return out

    def fds(self) -> list[int]:
        return [fd for link in self.links for fd in link.fds()]

    def send(self, message: Outgoing, target_system: int, target_component: int, link: int = 0) -> None:
        self.links[link].send(message, target_system, target_component)

    def close(self) -> None:
        for link in self.links:
            link.close()


class ReplaySource:
    """A tlog played back; times are the log's (s since the epoch). Only the message types the model
    reads are decoded (gcs.fastwire.read_tlog_fast, which gives what gcs.tlog.read_tlog gives: the
    streamed types the model reads in one pass, the others by pymavlink); the others count in the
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

    def send(self, message: Outgoing, target_system: int, target_component: int, link: int = 0) -> None:
        raise RuntimeError("a replay sends nothing")

    def close(self) -> None:
        self._records.close()
