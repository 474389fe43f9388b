"""What gcs-plot draws: per vehicle, the local NED position estimate against the truth with the
filter's 2-sigma, the error and the NEES, from a tlog, a ULog or a live monitor's fleet.

No matplotlib here. The pairs are always made by gcs.estimation (the monitor's own pairing):

- tlog: every record goes through gcs.fleet.apply -> gcs.model.apply, as in the monitor, with a
  PairHistory per vehicle; so the estimate is ODOMETRY (else LOCAL_POSITION_NED with
  LOCAL_POSITION_NED_COV), the truth HIL_STATE_QUATERNION (else SIM_STATE), and 2-sigma the
  covariance's diagonal, exactly as the screen and the summary see them.
- ULog: vehicle_local_position (the estimate) and vehicle_local_position_groundtruth become
  estimation.Samples (timestamp in s since boot) handed to estimation.add_sample in time order.
  PX4's vehicle_local_position has no per-axis variance, only eph = sqrt(var_n + var_e) and
  epv = sqrt(var_d) (m, 1 sigma): north and east each get eph / sqrt(2), which is their own sigma
  when var_n = var_e (the vehicle's per-axis filter has the same model on both, see docs/gcs.md).

Times are seconds from the log's start: the first tlog record, the ULog header's timestamp, or the
monitor's start. NEES = sum over the three axes of (error / sigma)^2, 3 degrees of freedom (the
covariance's position block is taken as diagonal: the vehicle's filter runs one filter per axis).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import struct
import warnings

import numpy as np
from scipy.stats import chi2

from gcs import estimation, fleet, model
from gcs.tlog import read_tlog

AXES = ("north", "east", "down")
NEES_DOF = 3
CONFIDENCE = 0.95
FLEET_BIN_S = 0.5
"""Width (s) of the time bins over which a fleet's errors are pooled."""
ULOG_TOPICS = ("vehicle_local_position", "vehicle_local_position_groundtruth", "vehicle_status")


class PlotDataError(Exception):
    """A file that cannot be plotted (unreadable, no estimate, no truth); the message says why."""


@dataclass(frozen=True)
class Track:
    """One vehicle's position pairs. time_s (n,): s from the log's start; estimate, truth,
    two_sigma (n, 3): north, east, down in m (two_sigma NaN where the filter gave none)."""

    system_id: int
    time_s: np.ndarray
    estimate: np.ndarray
    truth: np.ndarray
    two_sigma: np.ndarray

    @property
    def error(self) -> np.ndarray:
        """estimate - truth (m), (n, 3)."""
        return self.estimate - self.truth

    @property
    def nees(self) -> np.ndarray:
        """(n,) normalised estimation error squared, 3 dof; NaN where a sigma is unknown or zero."""
        return nees(self.error, self.two_sigma)

    def window(self, start_s: float, end_s: float) -> Track:
        """The pairs with start_s <= time_s <= end_s."""
        keep = (self.time_s >= start_s) & (self.time_s <= end_s)
        return Track(self.system_id, self.time_s[keep], self.estimate[keep], self.truth[keep], self.two_sigma[keep])


@dataclass(frozen=True)
class Flight:
    """What one file (or one monitor run) holds. tracks: system id -> Track, vehicles with pairs
    only. sigma_note: where the 2-sigma came from, for the figure's caption."""

    source: str
    tracks: dict[int, Track]
    sigma_note: str

    def window(self, start_s: float, end_s: float) -> Flight:
        return Flight(self.source, {s: t.window(start_s, end_s) for s, t in self.tracks.items()}, self.sigma_note)


@dataclass(frozen=True)
class FleetDistribution:
    """A fleet's position error over time: per FLEET_BIN_S bin (time_s its centre, s from the
    log's start), the median and 95th percentile over every vehicle's pairs in the bin of |error|
    and of 2-sigma per axis (m, (n, 3)) and of NEES ((n,)); vehicles (n,): how many had a pair."""

    time_s: np.ndarray
    median_abs_error: np.ndarray
    p95_abs_error: np.ndarray
    median_two_sigma: np.ndarray
    median_nees: np.ndarray
    p95_nees: np.ndarray
    vehicles: np.ndarray


def nees(error: np.ndarray, two_sigma: np.ndarray) -> np.ndarray:
    """Sum over the last axis of (error / sigma)^2 with sigma = two_sigma / 2; NaN where a sigma is
    not finite and positive."""
    sigma = np.asarray(two_sigma, dtype=float) / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        value = np.sum((np.asarray(error, dtype=float) / sigma) ** 2, axis=-1)
    bad = ~np.all(np.isfinite(sigma) & (sigma > 0.0), axis=-1)
    return np.where(bad, np.nan, value)


def nees_band(dof: int = NEES_DOF, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The two-sided chi-square interval that holds a consistent filter's NEES with probability
    confidence (3 dof, 95 %: 0.216 .. 9.35)."""
    tail = (1.0 - confidence) / 2.0
    return float(chi2.ppf(tail, dof)), float(chi2.ppf(1.0 - tail, dof))


def track_from_history(system_id: int, history: estimation.PairHistory, origin_s: float) -> Track:
    n = len(history)
    shape = (n, 3)
    return Track(system_id, np.asarray(history.time_s, dtype=float).reshape(n) - origin_s,
                 np.asarray(history.estimate, dtype=float).reshape(shape),
                 np.asarray(history.truth, dtype=float).reshape(shape),
                 np.asarray(history.two_sigma, dtype=float).reshape(shape))


def flight_from_fleet(view: fleet.FleetView, origin_s: float, source: str) -> Flight:
    """The tracks of every vehicle of the first link of a FleetView made with history=True (empty
    ones left out), by system id (a tlog is one link; gcs-monitor --plot over several links draws
    its first link's vehicles)."""
    tracks = {}
    for link, system_id in fleet.keys(view):
        if link != 0:
            continue
        history = view.states[(link, system_id)].errors.history
        if history is not None and len(history):
            tracks[system_id] = track_from_history(system_id, history, origin_s)
    return Flight(source, tracks, "2σ: the covariance of ODOMETRY or LOCAL_POSITION_NED_COV")


def load_tlog(path: str) -> Flight:
    """Every vehicle's pairs in a tlog, through the monitor's model."""
    view = fleet.FleetView(started_s=0.0, history=True)
    origin_s = None
    try:
        for time_s, msg in read_tlog(path, decode_types=model.USED_TYPES):
            if origin_s is None:
                origin_s = time_s
            fleet.apply(view, msg, time_s)
    except OSError as error:
        raise PlotDataError(f"cannot read {path}: {error.strerror or error}") from None
    flight = flight_from_fleet(view, origin_s or 0.0, f"tlog {path}")
    if not flight.tracks:
        raise PlotDataError(f"{path}: no estimate paired with a truth (needs ODOMETRY or LOCAL_POSITION_NED, "
                            "HIL_STATE_QUATERNION or SIM_STATE, and HOME_POSITION)")
    return flight


def _dataset(ulog, name: str):
    for data in ulog.data_list:
        if data.name == name and data.multi_id == 0:
            return data.data
    return None


def load_ulog(path: str) -> Flight:
    """The pairs of a ULog's vehicle_local_position and vehicle_local_position_groundtruth."""
    from pyulog import ULog

    try:
        from pyulog.exceptions import ULogException
    except ImportError:  # pyulog before 1.1 raised plain exceptions
        ULogException = ValueError
    try:
        ulog = ULog(path, list(ULOG_TOPICS))
    except (OSError, ValueError, IndexError, struct.error, ULogException) as error:
        raise PlotDataError(f"cannot read {path} as a ULog: {getattr(error, 'strerror', None) or error}") from None
    estimate, truth = _dataset(ulog, ULOG_TOPICS[0]), _dataset(ulog, ULOG_TOPICS[1])
    missing = [name for name, data in zip(ULOG_TOPICS, (estimate, truth)) if data is None]
    if missing:
        raise PlotDataError(f"{path}: no {' and no '.join(missing)} in the log")
    status = _dataset(ulog, "vehicle_status")
    system_id = int(status["system_id"][0]) if status is not None and "system_id" in status else 1
    history = estimation.PairHistory()
    track = estimation.ErrorTrack(history=history)
    half = math.sqrt(0.5)
    events = []
    unknown = np.full(len(estimate["timestamp"]), np.nan)
    for t_us, x, y, z, eph, epv in zip(estimate["timestamp"], estimate["x"], estimate["y"], estimate["z"],
                                        estimate.get("eph", unknown), estimate.get("epv", unknown)):
        two_sigma = (2.0 * half * float(eph), 2.0 * half * float(eph), 2.0 * float(epv))
        events.append((int(t_us), 1, estimation.Sample(t_us / 1e6, (float(x), float(y), float(z)), two_sigma)))
    for t_us, x, y, z in zip(truth["timestamp"], truth["x"], truth["y"], truth["z"]):
        events.append((int(t_us), 0, estimation.Sample(t_us / 1e6, (float(x), float(y), float(z)))))
    events.sort(key=lambda event: (event[0], event[1]))
    for t_us, is_estimate, sample in events:
        estimation.add_sample(track, 0, sample, is_truth=not is_estimate, now_s=sample.time_s)
    if not len(history):
        raise PlotDataError(f"{path}: no vehicle_local_position sample within "
                            f"{estimation.PAIR_TOLERANCE_S * 1e3:g} ms of a groundtruth sample")
    return Flight(f"ULog {path}", {system_id: track_from_history(system_id, history, ulog.start_timestamp / 1e6)},
                  "2σ: vehicle_local_position eph/√2 (north, east), epv (down)")


def load(path: str) -> Flight:
    """A .ulg by pyulog, anything else as a tlog."""
    return load_ulog(path) if path.lower().endswith(".ulg") else load_tlog(path)


def fleet_distribution(tracks: list[Track], bin_s: float = FLEET_BIN_S) -> FleetDistribution:
    """Median and 95th percentile across the fleet per time bin (see FleetDistribution)."""
    tracks = [t for t in tracks if len(t.time_s)]
    if not tracks:
        empty3, empty = np.empty((0, 3)), np.empty(0)
        return FleetDistribution(empty, empty3, empty3, empty3, empty, empty, empty)
    time_s = np.concatenate([t.time_s for t in tracks])
    abs_error = np.abs(np.concatenate([t.error for t in tracks]))
    two_sigma = np.concatenate([t.two_sigma for t in tracks])
    nees_all = np.concatenate([t.nees for t in tracks])
    owner = np.concatenate([np.full(len(t.time_s), k) for k, t in enumerate(tracks)])
    bins = np.floor(time_s / bin_s).astype(np.int64)
    order = np.argsort(bins, kind="stable")
    bins, time_s = bins[order], time_s[order]
    abs_error, two_sigma, nees_all, owner = abs_error[order], two_sigma[order], nees_all[order], owner[order]
    starts = np.flatnonzero(np.r_[True, np.diff(bins) != 0])
    ends = np.r_[starts[1:], len(bins)]
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for a, b in zip(starts, ends):
            finite_nees = nees_all[a:b][np.isfinite(nees_all[a:b])]
            rows.append(((bins[a] + 0.5) * bin_s,
                         np.nanmedian(abs_error[a:b], axis=0), np.nanpercentile(abs_error[a:b], 95, axis=0),
                         np.nanmedian(two_sigma[a:b], axis=0),
                         np.median(finite_nees) if len(finite_nees) else np.nan,
                         np.percentile(finite_nees, 95) if len(finite_nees) else np.nan,
                         len(np.unique(owner[a:b]))))
    columns = list(zip(*rows))
    return FleetDistribution(np.array(columns[0]), np.array(columns[1]), np.array(columns[2]), np.array(columns[3]),
                             np.array(columns[4]), np.array(columns[5]), np.array(columns[6]))
