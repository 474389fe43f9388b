"""One ULog file per armed period (PX4's logger with SDLOG_MODE 0: from arming to disarming).

Reads the period's snapshot (sitl.mav.snapshot: the wire's NED/FRD numbers, converted there and
nowhere else) and writes PX4's topics (sitl.ulog.topics) with sitl.ulog.writer. The file is
DIR/YYYY-MM-DD/HH_MM_SS.ulg from the wall clock (UTC) at arming, as PX4 names its logs; a second
file of the same second gets a _1, _2, ... suffix. Buffered: one write and flush per simulated
second (a kill loses at most that), no fsync.
"""

from __future__ import annotations

import datetime
import logging
import math
from pathlib import Path
from typing import Callable

from sitl import params
from sitl.mav import snapshot
from sitl.mav.snapshot import _F_COV, _F_TRUTH
from sitl.ulog import topics as T
from sitl.ulog.writer import Writer, parameter_entry

log = logging.getLogger(__name__)

_LP, _LP_GT = T.MSG_ID["vehicle_local_position"], T.MSG_ID["vehicle_local_position_groundtruth"]
_ATT, _ATT_GT = T.MSG_ID["vehicle_attitude"], T.MSG_ID["vehicle_attitude_groundtruth"]
_STATUS, _BATTERY = T.MSG_ID["vehicle_status"], T.MSG_ID["battery_status"]
_INTERVAL = [T.INTERVAL_US[t.name] for t in T.TOPICS]
_ZERO_SIGMAS = (0.0, 0.0, 0.0, 0.0)
"""The truth's eph, epv, evh, evv."""


def _utc_now() -> datetime.datetime:
    return datetime.datetime.now(datetime.timezone.utc)


def log_path(log_dir: Path, when: datetime.datetime) -> Path:
    """DIR/YYYY-MM-DD/HH_MM_SS.ulg, or with _1, _2, ... when that file exists already."""
    folder = Path(log_dir) / when.strftime("%Y-%m-%d")
    stem = when.strftime("%H_%M_%S")
    path, n = folder / f"{stem}.ulg", 0
    while path.exists():
        n += 1
        path = folder / f"{stem}_{n}.ulg"
    return path


def _sqrt(x: float) -> float:
    return math.sqrt(x) if x > 0.0 else 0.0


class FlightLog:
    """The vehicle's flight logs under log_dir. record() every period after the step, text() for
    every STATUSTEXT; close() at exit. now: the wall clock (UTC datetime) that names the files."""

    def __init__(self, log_dir: Path, sysid: int, compid: int, mav_type: int,
                 now: Callable[[], datetime.datetime] = _utc_now):
        self.log_dir = Path(log_dir)
        self.sysid, self.compid, self.mav_type = sysid, compid, mav_type
        self.now = now
        self.writer: Writer | None = None
        self.path: Path | None = None
        self.paths: list[Path] = []
        """Every file written, in order."""
        self._next_us: list[int] = []
        self._status: T.Status | None = None
        self._status_us = 0
        self._nav_since_us = 0
        self._armed_us = 0
        self._logged_params: dict[str, float] = {}
        self._given_up = False
        """This armed period's log could not be opened or written: no other file until disarming."""

    @property
    def active(self) -> bool:
        return self.writer is not None

    def sync(self, armed: bool, t_us: int, p: dict[str, float]) -> None:
        """Open a file at arming; the file is closed by record() of the first disarmed period."""
        if not armed:
            self._given_up = False
        elif self.writer is None and not self._given_up:
            self._open(t_us, p)

    def _open(self, t_us: int, p: dict[str, float]) -> None:
        path = log_path(self.log_dir, self.now())
        entries = [parameter_entry(d.mav_name, d.integer, p[d.symbol]) for d in params.PARAMS]
        info = [("char[]", "sys_name", "sitl-quad"), ("char[]", "ver_hw", "SITL"),
                ("char[]", "sys_os_name", "Python"), ("int32_t", "time_ref_utc", 0)]
        sink = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            sink = open(path, "wb")  # noqa: SIM115 - the Writer owns and closes it
            self.writer = Writer(sink, t_us, T.TOPICS, info, entries)
        except OSError as exc:
            log.error("cannot write the flight log %s: %s; this flight is not logged", path, exc)
            self._given_up = True
            if sink is not None:
                sink.close()
            return
        self._logged_params = {d.symbol: p[d.symbol] for d in params.PARAMS}
        self.path = path
        self.paths.append(path)
        self._next_us = [0] * len(T.TOPICS)
        self._status = None
        self._armed_us = t_us
        log.info("flight log %s", path)

    def text(self, severity: int, text: str, t_us: int) -> None:
        """A STATUSTEXT, as a logged string of the open file (none: not logged)."""
        if self.writer is not None:
            self.writer.log_string(severity, t_us, text)

    def params_changed(self, p: dict[str, float]) -> None:
        """Write the parameters whose value in force changed ('P' in the data section)."""
        w = self.writer
        if w is None:
            return
        for d in params.PARAMS:
            value = p[d.symbol]
            if self._logged_params.get(d.symbol) != value:
                self._logged_params[d.symbol] = value
                w.parameter(*parameter_entry(d.mav_name, d.integer, value))

    def record(self, snap: snapshot.Snapshot, armed: bool, mode) -> None:
        """This period's samples of the topics that are due; at disarming, the last ones and close."""
        w = self.writer
        if w is None:
            return
        t = snap.time_usec
        nxt = self._next_us
        status = T.Status(T.ARMING_STATE_ARMED if armed else T.ARMING_STATE_DISARMED, T.NAV_STATE[mode])
        if status != self._status or t - self._status_us >= T.STATUS_REPEAT_US:
            if self._status is None or status.nav_state != self._status.nav_state:
                self._nav_since_us = t
            self._status, self._status_us = status, t
            w.data(_STATUS, t, self._armed_us, status.arming_state, self._nav_since_us, status.nav_state,
                   self.mav_type, self.sysid, self.compid)
        f = snap.wire_lists()[0]
        home = snap.home
        if t >= nxt[_LP]:
            c = _F_COV
            sigmas = (_sqrt(f[c] + f[c + 1]), _sqrt(f[c + 2]), _sqrt(f[c + 6] + f[c + 7]), _sqrt(f[c + 8]))
            self._local_position(w, _LP, t, f, 0, sigmas, home)
        if t >= nxt[_ATT]:
            w.data(_ATT, t, t, f[15], f[16], f[17], f[18])
            nxt[_ATT] = t + _INTERVAL[_ATT]
        if t >= nxt[_LP_GT]:
            self._local_position(w, _LP_GT, t, f, _F_TRUTH, _ZERO_SIGMAS, home)
        if t >= nxt[_ATT_GT]:
            o = _F_TRUTH + 15
            w.data(_ATT_GT, t, t, f[o], f[o + 1], f[o + 2], f[o + 3])
            nxt[_ATT_GT] = t + _INTERVAL[_ATT_GT]
        if t >= nxt[_BATTERY]:
            b = snap.battery
            w.data(_BATTERY, t, True, b.voltage_v, b.current_a, b.consumed_mah, b.remaining, b.time_left_s,
                   b.n_cells, int(b.warning))
            nxt[_BATTERY] = t + _INTERVAL[_BATTERY]
        try:
            if not armed:
                self.close()
            else:
                w.tick(t)
        except OSError as exc:
            self._abandon(exc)

    def _local_position(self, w: Writer, msg_id: int, t: int, f: list[float], o: int, sigmas, home) -> None:
        """One VehicleLocalPosition from the wire floats f of one state at offset o (the snapshot's
        layout: position, velocity, acceleration NED at o + 0, 3, 6; Euler angles at o + 9)."""
        w.data(msg_id, t, t, True, True, True, True, f[o], f[o + 1], f[o + 2], f[o + 3], f[o + 4], f[o + 5],
               f[o + 6], f[o + 7], f[o + 8], f[o + 11], True, True, home[0], home[1], home[2], *sigmas)
        self._next_us[msg_id] = t + _INTERVAL[msg_id]

    def _abandon(self, exc: OSError) -> None:
        """A write failed (disk full, file gone): log it once and stop logging this flight; the
        vehicle flies on, and the file keeps what was flushed."""
        log.error("flight log %s: %s; the rest of this flight is not logged", self.path, exc)
        self._given_up = True
        w, self.writer = self.writer, None
        if w is not None:
            try:
                w.sink.close()
            except OSError:
                log.debug("flight log %s: closing after the failed write failed too", self.path)

    def close(self) -> None:
        """Flush and close the open file, if any (a failed write is logged, never raised)."""
        w = self.writer
        if w is None:
            return
        self.writer = None
        try:
            w.close()
        except OSError as exc:
            self.writer = w
            self._abandon(exc)
            return
        log.info("flight log %s closed", self.path)
