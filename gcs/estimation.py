"""Estimate-against-truth bookkeeping: pairing samples by vehicle time, per-axis error statistics.

Pure functions on frozen dataclasses; no pymavlink, no clock. The six axes are the local NED position
(north_m, east_m, down_m) and the ZYX Euler attitude of the FRD body in NED (roll_rad, pitch_rad,
yaw_rad). They travel in two groups, position and attitude, because vehicles send them in different
messages (LOCAL_POSITION_NED and ATTITUDE) or together (ODOMETRY); each group is paired on its own.

Pairing: an estimate sample and a truth sample form one error sample when their vehicle times
(seconds since vehicle boot) differ by at most PAIR_TOLERANCE_S; each sample is used at most once.
A sample without a time (SIM_STATE carries none) pairs with the newest waiting counterpart.
Error = estimate - truth; angle errors are wrapped into [-pi, pi).
"""

from dataclasses import dataclass, field, replace
import math

from gcs.geo import wrap_pi

AXES = ("north", "east", "down", "roll", "pitch", "yaw")
"""Axis names in display order: local NED position (m), then Euler angles (rad)."""
AXIS_UNITS = ("m", "m", "m", "rad", "rad", "rad")
POSITION_AXES = (0, 1, 2)
ATTITUDE_AXES = (3, 4, 5)
GROUPS = (POSITION_AXES, ATTITUDE_AXES)

PAIR_TOLERANCE_S = 0.010
"""Largest vehicle-time difference (s) between an estimate and the truth it is compared with."""
MAX_WAITING = 8
"""Unpaired samples kept per side and group; older ones are dropped."""
TREND_WINDOW_S = 10.0
"""How much error history (s of receive time) the trend keeps."""

NAN3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class Sample:
    """Three axes of one group at one vehicle time.

    time_s: seconds since vehicle boot, or None when the message carries no time.
    values: the group's three values (m or rad). two_sigma: twice the standard deviation per axis from
    the estimator's covariance (same units; NaN when unknown; always NaN for truth).
    """

    time_s: float | None
    values: tuple[float, float, float]
    two_sigma: tuple[float, float, float] = NAN3


@dataclass(frozen=True, slots=True)
class AxisStats:
    """Running error statistics of one axis since the vehicle was first seen (units of the axis)."""

    samples: int = 0
    sum_error: float = 0.0
    sum_squared_error: float = 0.0
    max_abs_error: float = 0.0
    judged: int = 0
    """Samples that came with a finite 2-sigma."""
    inside_two_sigma: int = 0
    """Judged samples whose |error| <= 2 sigma."""

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_squared_error / self.samples) if self.samples else math.nan

    @property
    def mean(self) -> float:
        return self.sum_error / self.samples if self.samples else math.nan

    @property
    def inside_fraction(self) -> float:
        return self.inside_two_sigma / self.judged if self.judged else math.nan


def _add_error(stats: AxisStats, error: float, two_sigma: float) -> AxisStats:
    judged = math.isfinite(two_sigma)
    return AxisStats(
        samples=stats.samples + 1,
        sum_error=stats.sum_error + error,
        sum_squared_error=stats.sum_squared_error + error * error,
        max_abs_error=max(stats.max_abs_error, abs(error)),
        judged=stats.judged + judged,
        inside_two_sigma=stats.inside_two_sigma + (judged and abs(error) <= two_sigma),
    )


@dataclass(frozen=True, slots=True)
class GroupTrack:
    """Waiting samples of one group, both sides, newest last."""

    estimates: tuple[Sample, ...] = ()
    truths: tuple[Sample, ...] = ()


@dataclass(frozen=True, slots=True)
class ErrorTrack:
    """Everything the monitor knows about estimation error, per axis (index as in AXES)."""

    stats: tuple[AxisStats, ...] = (AxisStats(),) * 6
    last_error: tuple[float, ...] = (math.nan,) * 6
    last_two_sigma: tuple[float, ...] = (math.nan,) * 6
    trend: tuple[tuple[tuple[float, float], ...], ...] = ((),) * 6
    """Per axis, (receive time s, error) pairs of the last TREND_WINDOW_S, oldest first."""
    groups: tuple[GroupTrack, GroupTrack] = field(default=(GroupTrack(), GroupTrack()))


def _time_gap_s(a: Sample, b: Sample) -> float:
    if a.time_s is None or b.time_s is None:
        return 0.0
    return abs(a.time_s - b.time_s)


def _best_match(sample: Sample, waiting: tuple[Sample, ...]) -> int | None:
    """Index of the waiting sample closest in time within tolerance (newest wins ties), or None."""
    best_index, best_gap_s = None, PAIR_TOLERANCE_S
    for index in range(len(waiting) - 1, -1, -1):
        gap_s = _time_gap_s(sample, waiting[index])
        if gap_s <= best_gap_s and (best_index is None or gap_s < best_gap_s):
            best_index, best_gap_s = index, gap_s
    return best_index


def _record_pair(track: ErrorTrack, axes: tuple[int, ...], estimate: Sample, truth: Sample,
                 now_s: float) -> ErrorTrack:
    stats, last_error, last_sigma, trend = list(track.stats), list(track.last_error), \
        list(track.last_two_sigma), list(track.trend)
    for k, axis in enumerate(axes):
        error = estimate.values[k] - truth.values[k]
        if axis in ATTITUDE_AXES:
            error = wrap_pi(error)
        if not math.isfinite(error):
            continue
        stats[axis] = _add_error(stats[axis], error, estimate.two_sigma[k])
        last_error[axis], last_sigma[axis] = error, estimate.two_sigma[k]
        trend[axis] = tuple(p for p in trend[axis] if p[0] > now_s - TREND_WINDOW_S) + ((now_s, error),)
    return replace(track, stats=tuple(stats), last_error=tuple(last_error),
                   last_two_sigma=tuple(last_sigma), trend=tuple(trend))


def add_sample(track: ErrorTrack, group: int, sample: Sample, is_truth: bool, now_s: float) -> ErrorTrack:
    """Add an estimate (is_truth False) or truth sample of group 0 (position) or 1 (attitude).

    Pairs it with the best waiting counterpart and records the error, or leaves it waiting.
    """
    waiting = track.groups[group]
    counterparts = waiting.estimates if is_truth else waiting.truths
    match = _best_match(sample, counterparts)
    if match is None:
        own = (waiting.truths if is_truth else waiting.estimates) + (sample,)
        own = own[-MAX_WAITING:]
        new_group = replace(waiting, truths=own) if is_truth else replace(waiting, estimates=own)
    else:
        other = counterparts[match]
        estimate, truth = (other, sample) if is_truth else (sample, other)
        track = _record_pair(track, GROUPS[group], estimate, truth, now_s)
        rest = counterparts[match + 1:]
        new_group = replace(waiting, estimates=rest) if is_truth else replace(waiting, truths=rest)
    groups = tuple(new_group if g == group else track.groups[g] for g in range(2))
    return replace(track, groups=groups)
