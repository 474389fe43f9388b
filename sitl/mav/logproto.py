"""Log download over MAVLink: the ULog files under `--log-dir` (sitl.mav.flightlog), served as PX4's
mavlink_log_handler.cpp serves its SD card's log/ folder (https://mavlink.io/en/services/log.html).

- LOG_REQUEST_LIST: the folder is scanned (every DIR/*/*.ulg) when there is no list yet or `start`
  is 0; then one LOG_ENTRY per log from `start` to `end` (both clamped to the last id), each with
  its id (0-based, as PX4), num_logs, last_log_num (the last id sent), time_utc (the file's mtime,
  s) and size (bytes, at the scan). No logs: one LOG_ENTRY with id 0, num_logs 0, last_log_num 0.
- LOG_REQUEST_DATA: the range [ofs, ofs + count) of log `id`, cut at the size of the scan, streamed
  in LOG_DATA of 90 bytes (ofs, count; the last may be shorter); a range starting at or past the end
  is answered with one LOG_DATA of count 0. A file being written is served up to what had been
  flushed at the scan (list again to see more). Before any list, or with an id not listed: ignored
  (as PX4), with one STATUSTEXT per cause.
- LOG_ERASE: every file and day folder under DIR is deleted (PX4 does not refuse it when armed, nor
  here: the open file of the flight in progress is unlinked and its writer goes on into it unseen).
- LOG_REQUEST_END: the transfer stops and the list is dropped.

Streamed over periods: at most MESSAGES_PER_PERIOD LOG_ENTRY or LOG_DATA per control period
(PX4 sends as many as its link's buffer takes, at most 256 KiB per loop). One transfer per link,
answered on the link it was asked on. LogServer is pure (files in, message fields out, no
pymavlink); the handlers at the bottom put it on the wire.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from sitl.mav.context import Context

log = logging.getLogger(__name__)

DATA_BYTES = 90
"""The data of one LOG_DATA."""
MESSAGES_PER_PERIOD = 40
"""LOG_ENTRY or LOG_DATA sent per control period at most (40 x 90 B per 20 ms: 180 kB/s)."""
U16_MAX = 0xFFFF


class Entry(NamedTuple):
    path: Path
    time_utc: int
    """The file's mtime (s since 1970), as PX4's LOG_ENTRY.time_utc."""
    size: int
    """Bytes at the scan."""


class LogEntry(NamedTuple):
    id: int
    num_logs: int
    last_log_num: int
    time_utc: int
    size: int


class LogData(NamedTuple):
    id: int
    ofs: int
    count: int
    data: bytes
    """count bytes (the wire pads to DATA_BYTES)."""


def scan(log_dir: Path | None) -> list[Entry]:
    """The logs of DIR/*/*.ulg, ordered by path (the names are the UTC start times: oldest first).
    None or a missing folder: none."""
    if log_dir is None:
        return []
    entries = []
    try:
        paths = sorted(p for p in Path(log_dir).glob("*/*.ulg") if p.is_file())
    except OSError as exc:
        log.warning("cannot list the logs in %s: %s", log_dir, exc)
        return []
    for path in paths:
        try:
            st = path.stat()
        except OSError:
            continue
        entries.append(Entry(path, int(st.st_mtime), int(st.st_size)))
    return entries


def erase(log_dir: Path | None) -> int:
    """Delete every log file and day folder under DIR (DIR stays); returns the files deleted."""
    if log_dir is None:
        return 0
    deleted = 0
    root = Path(log_dir)
    try:
        days = [d for d in root.iterdir() if d.is_dir() and not d.name.startswith(".")]
    except OSError:
        return 0
    for day in days:
        try:
            for f in [f for f in day.iterdir() if f.is_file()]:
                f.unlink()
                deleted += 1
            day.rmdir()
        except OSError as exc:
            log.warning("cannot erase the logs of %s: %s", day, exc)
    return deleted


@dataclass
class LogServer:
    """One link's log transfer: the list of the last scan, what is being listed or sent."""

    log_dir: Path | None
    entries: list[Entry] | None = None
    """The last scan (None: not listed yet)."""
    _next_entry: int = 0
    _last_entry: int = 0
    _listing: bool = False
    _data_id: int = -1
    _data_ofs: int = 0
    _data_left: int = 0
    _sending: bool = False
    _file: object = field(default=None, repr=False)

    def request_list(self, start: int, end: int) -> None:
        if self.entries is None or start == 0:
            self._close()
            self.entries = scan(self.log_dir)
            self._data_id = -1
        n = len(self.entries)
        self._next_entry = min(start, n - 1) if n else 0
        self._last_entry = min(end, n - 1) if n else 0
        self._sending = False
        self._listing = True

    def request_data(self, log_id: int, ofs: int, count: int) -> str | None:
        """Start sending; returns why the request is ignored (None: accepted)."""
        if self.entries is None:
            return "no list"
        if log_id >= len(self.entries):
            return "bad id"
        self._listing = False
        size = self.entries[log_id].size
        if log_id != self._data_id:
            self._close()
            self._data_id = log_id
        self._data_ofs = ofs
        self._data_left = min(max(size - ofs, 0), count)
        self._sending = True
        return None

    def end(self) -> None:
        self._close()
        self.entries = None
        self._data_id = -1
        self._listing = self._sending = False

    def erase(self) -> int:
        self.end()
        return erase(self.log_dir)

    @property
    def busy(self) -> bool:
        return self._listing or self._sending

    def pump(self, budget: int = MESSAGES_PER_PERIOD) -> list[LogEntry | LogData]:
        """The messages of this period: LOG_ENTRYs or LOG_DATAs, at most budget."""
        out: list[LogEntry | LogData] = []
        while self._listing and len(out) < budget:
            out.append(self._entry())
        while self._sending and len(out) < budget:
            out.append(self._data())
        return out

    def _entry(self) -> LogEntry:
        entries = self.entries or []
        i = self._next_entry
        e = entries[i] if i < len(entries) else None
        msg = LogEntry(i, len(entries), self._last_entry, e.time_utc if e else 0, e.size if e else 0)
        if i >= self._last_entry:
            self._listing = False
        else:
            self._next_entry += 1
        return msg

    def _data(self) -> LogData:
        n = min(self._data_left, DATA_BYTES)
        chunk = self._read(n) if n else b""
        msg = LogData(self._data_id, self._data_ofs, len(chunk), chunk)
        self._data_ofs += len(chunk)
        self._data_left -= len(chunk)
        if len(chunk) < DATA_BYTES or self._data_left == 0:
            self._sending = False
        return msg

    def _read(self, n: int) -> bytes:
        try:
            if self._file is None:
                self._file = open(self.entries[self._data_id].path, "rb")  # noqa: SIM115 - kept open across periods
            self._file.seek(self._data_ofs)
            return self._file.read(n)
        except OSError as exc:
            log.warning("log %d: %s", self._data_id, exc)
            self._close()
            return b""

    def _close(self) -> None:
        f, self._file = self._file, None
        if f is not None:
            f.close()


class LinkLogs:
    """One LogServer per link (endpoint), all serving log_dir (None: no logs)."""

    def __init__(self, log_dir: Path | None = None):
        self.log_dir = log_dir
        self.servers: dict[int, tuple[object, LogServer]] = {}

    def for_link(self, endpoint) -> LogServer:
        entry = self.servers.get(id(endpoint))
        if entry is None or entry[0] is not endpoint:
            entry = self.servers[id(endpoint)] = (endpoint, LogServer(self.log_dir))
        return entry[1]

    def tick(self, ctx: "Context") -> None:
        """Send this period's LOG_ENTRY / LOG_DATA of every link's transfer."""
        for endpoint, server in self.servers.values():
            if not server.busy:
                continue
            for m in server.pump():
                if isinstance(m, LogEntry):
                    ctx.reply(endpoint, ctx.mav.log_entry_encode(m.id, m.num_logs, m.last_log_num, m.time_utc,
                                                                  m.size))
                else:
                    data = list(m.data) + [0] * (DATA_BYTES - len(m.data))
                    ctx.reply(endpoint, ctx.mav.log_data_encode(m.id, m.ofs, m.count, data))


def on_log_request_list(ctx: "Context", endpoint, msg) -> None:
    ctx.logs.for_link(endpoint).request_list(int(msg.start), int(msg.end))


def on_log_request_data(ctx: "Context", endpoint, msg) -> None:
    why = ctx.logs.for_link(endpoint).request_data(int(msg.id), int(msg.ofs), int(msg.count))
    if why == "no list":
        ctx.v.notice("log no list", 4, "Log data requested before LOG_REQUEST_LIST: ignored")
    elif why == "bad id":
        ctx.v.notice("log bad id", 4, f"Log {int(msg.id)} requested: no such log, ignored")


def on_log_erase(ctx: "Context", endpoint, msg) -> None:
    for _, server in ctx.logs.servers.values():
        server.end()
    deleted = ctx.logs.for_link(endpoint).erase()
    log.info("LOG_ERASE: %d log files deleted", deleted)


def on_log_request_end(ctx: "Context", endpoint, msg) -> None:
    ctx.logs.for_link(endpoint).end()


HANDLERS = {"LOG_REQUEST_LIST": on_log_request_list, "LOG_REQUEST_DATA": on_log_request_data,
            "LOG_ERASE": on_log_erase, "LOG_REQUEST_END": on_log_request_end}
"""Message type -> handler(ctx, endpoint, msg)."""
