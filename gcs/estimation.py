"""Estimate-against-truth bookkeeping: pairing samples by vehicle time, per-axis error statistics.

No pymavlink and no clock. The six axes are the local NED position (north_m, east_m, down_m) and the
ZYX Euler attitude of the FRD body in NED (roll_rad, pitch_rad, yaw_rad). They travel in two groups,
position and attitude, because vehicles send them in different messages (LOCAL_POSITION_NED and
ATTITUDE) or together (ODOMETRY); each group is paired on its own. ErrorTrack is updated in place,
once per sample (see gcs.model for why the state is mutable); Sample is an immutable tuple.

Pairing: an estimate sample and a truth sample form one error sample when their vehicle times
(seconds since vehicle boot) differ by at most PAIR_TOLERANCE_S; each sample is used at most once.
A sample without a time (SIM_STATE carries none) pairs with the newest waiting counterpart.
Error = estimate - truth; angle errors are wrapped into [-pi, pi).

History: an ErrorTrack made with a PairHistory keeps every position pair (for gcs-plot and
gcs-monitor --plot); without one (the default) nothing grows with the length of the flight.
"""

from collections import deque
from dataclasses import dataclass, field
import math
from typing import NamedTuple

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


class Sample(NamedTuple):
    """Three axes of one group at one vehicle time.

    time_s: seconds since vehicle boot, or None when the message carries no time.
    values: the group's three values (m or rad). two_sigma: twice the standard deviation per axis from
    the estimator's covariance (same units; NaN when unknown; always NaN for truth).
    """

    time_s: float | None
    values: tuple[float, float, float]
    two_sigma: tuple[float, float, float] = NAN3


@dataclass(slots=True)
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
    sum_predicted_variance: float = 0.0
    """Sum over judged samples of the estimator's variance (two_sigma / 2)^2."""
    sum_judged_squared_error: float = 0.0
    """Sum over judged samples of error^2."""

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_squared_error / self.samples) if self.samples else math.nan

    @property
    def mean(self) -> float:
        return self.sum_error / self.samples if self.samples else math.nan

    @property
    def predicted_rms(self) -> float:
        """The RMS error the estimator predicts for itself: sqrt of its mean variance over the judged
        samples (the live filter's sigma, to set beside judged_rms)."""
        return math.sqrt(self.sum_predicted_variance / self.judged) if self.judged else math.nan

    @property
    def judged_rms(self) -> float:
        """The observed RMS error over the same judged samples as predicted_rms."""
        return math.sqrt(self.sum_judged_squared_error / self.judged) if self.judged else math.nan

    @property
    def inside_fraction(self) -> float:
        return self.inside_two_sigma / self.judged if self.judged else math.nan


def _add_error(stats: AxisStats, error: float, two_sigma: float) -> None:
    magnitude = abs(error)
    stats.samples += 1
    stats.sum_error += error
    stats.sum_squared_error += error * error
    if magnitude > stats.max_abs_error:
        stats.max_abs_error = magnitude
    if math.isfinite(two_sigma):
        stats.judged += 1
        stats.inside_two_sigma += magnitude <= two_sigma
        stats.sum_predicted_variance += 0.25 * two_sigma * two_sigma
        stats.sum_judged_squared_error += error * error


@dataclass(slots=True)
class GroupTrack:
    """Waiting samples of one group, both sides, newest last."""

    estimates: list[Sample] = field(default_factory=list)
    truths: list[Sample] = field(default_factory=list)


@dataclass(slots=True)
class PairHistory:
    """Every position pair, in pairing order: the parallel lists a plot is drawn from.

    time_s: when the pair was made (the caller's now_s: receive time, or the ULog timestamp, s);
    estimate, truth, two_sigma: (north, east, down) in m (two_sigma NaN where unknown).
    """

    time_s: list[float] = field(default_factory=list)
    estimate: list[tuple[float, float, float]] = field(default_factory=list)
    truth: list[tuple[float, float, float]] = field(default_factory=list)
    two_sigma: list[tuple[float, float, float]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.time_s)


def _six(value):
    return field(default_factory=lambda: [value] * 6)


@dataclass(slots=True)
class ErrorTrack:
    """Everything the monitor knows about estimation error, per axis (index as in AXES)."""

    stats: list[AxisStats] = field(default_factory=lambda: [AxisStats() for _ in AXES])
    last_error: list[float] = _six(math.nan)
    last_two_sigma: list[float] = _six(math.nan)
    trend: list[deque] = field(default_factory=lambda: [deque() for _ in AXES])
    """Per axis, (receive time s, error) pairs of the last TREND_WINDOW_S, oldest first."""
    groups: tuple[GroupTrack, GroupTrack] = field(default_factory=lambda: (GroupTrack(), GroupTrack()))
    history: PairHistory | None = None
    """Every position pair when set (see PairHistory); None keeps none."""


def _best_match(sample: Sample, waiting: list[Sample]) -> int | None:
    """Index of the waiting sample closest in time within tolerance (newest wins ties), or None."""
    time_s = sample.time_s
    best_index, best_gap_s = None, PAIR_TOLERANCE_S
    for index in range(len(waiting) - 1, -1, -1):
        other_s = waiting[index].time_s
        gap_s = 0.0 if time_s is None or other_s is None else abs(time_s - other_s)
        if gap_s <= best_gap_s and (best_index is None or gap_s < best_gap_s):
            best_index, best_gap_s = index, gap_s
            if gap_s == 0.0:
                break
    return best_index


def _record_pair(track: ErrorTrack, axes: tuple[int, ...], estimate: Sample, truth: Sample,
                 now_s: float) -> None:
    oldest_s = now_s - TREND_WINDOW_S
    history = track.history
    if history is not None and axes is POSITION_AXES:
        history.time_s.append(now_s)
        history.estimate.append(tuple(estimate.values))
        history.truth.append(tuple(truth.values))
        history.two_sigma.append(tuple(estimate.two_sigma))
    for k, axis in enumerate(axes):
        error = estimate.values[k] - truth.values[k]
        if axis in ATTITUDE_AXES:
            error = wrap_pi(error)
        if not math.isfinite(error):
            continue
        two_sigma = estimate.two_sigma[k]
        _add_error(track.stats[axis], error, two_sigma)
        track.last_error[axis], track.last_two_sigma[axis] = error, two_sigma
        trend = track.trend[axis]
        trend.append((now_s, error))
        while trend[0][0] <= oldest_s:
            trend.popleft()


def add_sample(track: ErrorTrack, group: int, sample: Sample, is_truth: bool, now_s: float) -> ErrorTrack:
    """Add an estimate (is_truth False) or truth sample of group 0 (position) or 1 (attitude).

    Pairs it with the best waiting counterpart and records the error, or leaves it waiting. Updates
    track in place and returns it.
    """
    waiting = track.groups[group]
    own, counterparts = (waiting.truths, waiting.estimates) if is_truth else (waiting.estimates, waiting.truths)
    match = _best_match(sample, counterparts) if counterparts else None
    if match is None:
        own.append(sample)
        if len(own) > MAX_WAITING:
            del own[0]
        return track
    other = counterparts[match]
    estimate, truth = (other, sample) if is_truth else (sample, other)
    _record_pair(track, GROUPS[group], estimate, truth, now_s)
    del counterparts[:match + 1]
    return track
