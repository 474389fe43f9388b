"""The vehicle's flight logs, as PX4's logger writes them: one ULog file per armed period
(SDLOG_MODE 0), from boot to the first disarming (1) or from boot to shutdown (2); -1 none.

Writes PX4's topics (sitl.ulog.topics): vehicle_status from Python (on change), and every
per-period topic, battery_status with them (every 200 ms), in one compiled call
(sitl.mav.logvalues, sitl.ulog.packer) from the arrays the vehicle's fleet already holds, with the snapshot's own conversions (sitl.mav.snapshot,
sitl.frames: the wire's NED/FRD numbers). The file is DIR/YYYY-MM-DD/HH_MM_SS.ulg from the wall
clock (UTC) at its start, as PX4 names its logs; a second file of the same second gets a _1,
_2, ... suffix. Buffered: one write and flush per simulated second (a kill loses at most that),
no fsync.
"""

from __future__ import annotations

import datetime
import logging
from pathlib import Path
from typing import Callable

import numpy as np

from sitl import jit, params
from sitl.mav import logvalues
from sitl.mav.logvalues import DUE_AT, RAW_WIDTH, capture
from sitl.ulog import packer
from sitl.ulog import topics as T
from sitl.ulog.writer import Writer, parameter_entry

log = logging.getLogger(__name__)

_STATUS, _BATTERY = T.MSG_ID["vehicle_status"], T.MSG_ID["battery_status"]
_BATTERY_INTERVAL_US = T.INTERVAL_US["battery_status"]
_BATTERY_SLOT = T.COMPILED.index("battery_status")
_ROWS, _CODES, _PERIOD_BYTES = packer.PLAN.rows, packer.PLAN.codes, packer.PLAN.max_bytes
_ROW_LIST = packer.PLAN.rows.tolist()
SDLOG_DISABLED, SDLOG_ARMED, SDLOG_BOOT_UNTIL_DISARM, SDLOG_BOOT_UNTIL_SHUTDOWN = -1, 0, 1, 2
"""SDLOG_MODE's values (PX4's logger; PX4's 3, by an RC switch, is not offered: no RC)."""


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


def _next_due():
    """Each compiled topic's next due time (us), all due now."""
    return np.zeros(len(_ROW_LIST), dtype=np.int64)


class FlightLog:
    """The vehicle's flight logs under log_dir. sync() before and record() after every period,
    text() for every STATUSTEXT; close() at exit (shutdown). now: the wall clock (UTC datetime)
    that names the files."""

    def __init__(self, log_dir: Path, sysid: int, compid: int, mav_type: int,
                 now: Callable[[], datetime.datetime] = _utc_now, compiled: bool = True):
        self.log_dir = Path(log_dir)
        self.compiled = compiled
        """Pack the per-period topics in compiled code (sitl.mav.logvalues.capture); False: the
        reference path (the same values, struct-packed by Writer.data; the tests compare both)."""
        self.sysid, self.compid, self.mav_type = sysid, compid, mav_type
        self.now = now
        self.writer: Writer | None = None
        self.path: Path | None = None
        self.paths: list[Path] = []
        """Every file written, in order."""
        self._next_us = _next_due()
        """Each compiled topic's next due time (us), kept by logvalues.capture (battery_status's
        also here, in a period without a sample)."""
        self._next_capture = 0
        """The soonest of them: no capture before."""
        self._next_any = 0
        """The soonest time anything periodic is due (a capture, vehicle_status, battery_status, the flush)."""
        self._row = np.empty(RAW_WIDTH)
        """The last capture's raw row (logvalues.RAW)."""
        self._arrays: tuple | None = None
        """(fleet, its arrays for parity 0, for parity 1): logvalues.fleet_arrays, made once."""
        self._boot: int | None = None
        """The vehicle's boot count at the last sync (a change: it rebooted)."""
        self._boot_logged = False
        """This boot's file from boot (SDLOG_MODE 1, 2) was opened."""
        self._armed_in_file = False
        self._last_armed: bool | None = None
        self._last_mode = None
        """The arming and mode of the last vehicle_status written (None: none yet in this file)."""
        self._status_us = 0
        self._nav_since_us = 0
        self._armed_us = 0
        self._logged_params: dict[str, float] = {}
        self._given_up = False
        """This armed period's log could not be opened or written: no other file until disarming."""

    @property
    def active(self) -> bool:
        return self.writer is not None

    def sync(self, armed: bool, t_us: int, p: dict[str, float], boot: int = 0) -> None:
        """Open a file when SDLOG_MODE (p["sdlog_mode"], in force) says so: at arming (0, and 1
        after its boot file ended), at boot (1, 2: the first sync, and the first after a reboot,
        `boot` being the vehicle's boot count; a reboot closes the previous boot's file). The file
        is closed by record() of the first disarmed period after arming (0, 1), by close() (2)."""
        if boot == self._boot and self.writer is not None:
            return
        if boot != self._boot:
            if self._boot is not None:
                self.close()
            self._boot, self._boot_logged, self._given_up = boot, False, False
        mode = int(p["sdlog_mode"])
        if mode == SDLOG_DISABLED:
            return
        if not self._boot_logged and mode in (SDLOG_BOOT_UNTIL_DISARM, SDLOG_BOOT_UNTIL_SHUTDOWN):
            self._boot_logged = True
            if self.writer is None:
                self._open(t_us, p)
            return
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
        self._next_us = _next_due()
        self._next_any = self._next_capture = 0
        self._armed_in_file = False
        self._mode = int(p["sdlog_mode"])
        self._last_armed = self._last_mode = None
        self._armed_us = 0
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

    def record(self, v, home, t_us: int | None = None, armed: bool | None = None) -> None:
        """This period's samples of the topics that are due, of vehicle v (sitl.flight.vehicle.Vehicle,
        after its step) about home (lat0, lon0 deg, alt0 m); t_us, armed: the sample's time (us)
        and v.armed, when the caller has them. At the end of the file's period (disarming,
        SDLOG_MODE 0 or 1), the last ones and close. Most periods cost two comparisons: all that
        is periodic waits for the soonest time something is due."""
        w = self.writer
        if w is None:
            return
        if t_us is None:
            t_us, armed = int(round(v.last_sample_t * 1e6)), v.armed
        mode = v.mode
        if armed is not self._last_armed or mode is not self._last_mode:
            self._status_changed(w, t_us, armed, mode)
        try:
            if t_us >= self._next_any:
                self._periodic(w, v, home, t_us, armed, mode)
            if not armed and self._armed_in_file and self._mode in (SDLOG_ARMED, SDLOG_BOOT_UNTIL_DISARM):
                self.close()
        except OSError as exc:
            self._abandon(exc)

    def _periodic(self, w: Writer, v, home, t: int, armed: bool, mode) -> None:
        """Whatever is due at t: vehicle_status again (STATUS_REPEAT_US), a capture of the compiled
        topics (logvalues.capture, battery_status with them), the flush; then the soonest next time."""
        if t - self._status_us >= T.STATUS_REPEAT_US:
            self._status_changed(w, t, armed, mode)
        if t >= self._next_capture:
            if v.has_sample:
                fleet = v.fleet
                cached = self._arrays
                if cached is None or cached[0] is not fleet:
                    cached = self._arrays = (fleet, logvalues.fleet_arrays(fleet, 0), logvalues.fleet_arrays(fleet, 1))
                packed = self.compiled and not jit.interpreting()
                if packed and w.n + _PERIOD_BYTES > len(w.buf):
                    w.reserve(_PERIOD_BYTES)
                lat0, lon0, alt0 = home
                w.n, self._next_capture = capture(w.buf, w.n, self._row, t, self._next_us, v.index,
                                                  *cached[1 + fleet._parity], fleet.bat_charge_c, fleet.bat_warning,
                                                  fleet.bat_load, fleet.bat_loaded, fleet.bat_params, float(lat0),
                                                  float(lon0), float(alt0), _ROWS, _CODES, packed)
                if not packed:
                    self._pack_reference(w, home, t)
            elif t >= self._next_us[_BATTERY_SLOT]:  # no sample to go with it (the period right after a reboot)
                b = v.battery_reading
                w.data(_BATTERY, t, True, b.voltage_v, b.current_a, b.consumed_mah, b.remaining, b.time_left_s,
                       b.n_cells, int(b.warning))
                self._next_us[_BATTERY_SLOT] = t + _BATTERY_INTERVAL_US
                self._next_capture = int(self._next_us.min())
        if t - w.last_flush_us >= w.flush_interval_us:
            w.tick(t)
        self._next_any = min(self._status_us + T.STATUS_REPEAT_US, self._next_capture,
                             w.last_flush_us + w.flush_interval_us)

    def _status_changed(self, w: Writer, t: int, armed: bool, mode) -> None:
        """vehicle_status, on a change of arming or mode and at least once per STATUS_REPEAT_US."""
        nav = T.NAV_STATE[mode]
        if self._last_mode is None or nav != T.NAV_STATE[self._last_mode]:
            self._nav_since_us = t
        if armed and not self._last_armed:
            self._armed_us = t
            self._armed_in_file = True
        self._last_armed, self._last_mode, self._status_us = armed, mode, t
        w.data(_STATUS, t, self._armed_us, T.ARMING_STATE_ARMED if armed else T.ARMING_STATE_DISARMED,
               self._nav_since_us, nav, self.mav_type, self.sysid, self.compid)

    def _pack_reference(self, w: Writer, home, t: int) -> None:
        """The reference path of the captured row's topics (logvalues.values, struct-packed by
        Writer.data): while the vehicle runs interpreted, or when not `compiled`."""
        row = self._row
        vals = logvalues.values(row, home, t)
        due = int(row[DUE_AT])
        for r, (msg_id, _, first, count, _) in enumerate(_ROW_LIST):
            if (due >> r) & 1:
                w.data(msg_id, *packer.typed(vals, first, count))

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
