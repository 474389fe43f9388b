"""Pairing estimate and truth samples by vehicle time, and the running statistics."""

import math

import pytest

from gcs import estimation
from gcs.estimation import ErrorTrack, Sample, add_sample


def _feed(track, group, samples):
    for time_s, values, is_truth, sigma in samples:
        sample = Sample(time_s, values, sigma if sigma else (math.nan,) * 3)
        track = add_sample(track, group, sample, is_truth, now_s=time_s or 0.0)
    return track


def test_equal_times_pair_whichever_arrives_first():
    track = _feed(ErrorTrack(), 0, [
        (1.00, (1.0, 2.0, -1.0), False, (0.2, 0.2, 0.2)),
        (1.00, (0.9, 2.0, -1.0), True, None),
        (1.04, (1.1, 2.0, -1.0), True, None),          # truth first this time
        (1.04, (1.4, 2.0, -1.0), False, (0.2, 0.2, 0.2)),
    ])
    north = track.stats[0]
    assert north.samples == 2
    assert north.rms == pytest.approx(math.sqrt((0.1 ** 2 + 0.3 ** 2) / 2))
    assert north.mean == pytest.approx(0.2)
    assert north.max_abs_error == pytest.approx(0.3)
    assert (north.judged, north.inside_two_sigma) == (2, 1)
    assert track.last_error[0] == pytest.approx(0.3)


def test_samples_further_apart_than_the_tolerance_do_not_pair():
    track = _feed(ErrorTrack(), 0, [
        (1.00, (1.0, 0, 0), False, None),
        (1.00 + 2 * estimation.PAIR_TOLERANCE_S, (0.0, 0, 0), True, None),
    ])
    assert track.stats[0].samples == 0
    assert len(track.groups[0].estimates) == 1 and len(track.groups[0].truths) == 1


def test_the_nearest_waiting_sample_is_chosen_and_older_ones_dropped():
    track = _feed(ErrorTrack(), 0, [
        (1.000, (5.0, 0, 0), False, None),
        (1.006, (1.0, 0, 0), False, None),
        (1.005, (0.5, 0, 0), True, None),
    ])
    assert track.stats[0].samples == 1
    assert track.last_error[0] == pytest.approx(0.5)
    assert track.groups[0].estimates == []


def test_untimed_truth_pairs_with_the_newest_estimate():
    track = _feed(ErrorTrack(), 1, [
        (2.0, (0.1, 0.0, 0.0), False, None),
        (None, (0.0, 0.0, 0.0), True, None),
    ])
    assert track.stats[3].samples == 1 and track.last_error[3] == pytest.approx(0.1)


def test_angle_errors_wrap_around_pi():
    track = _feed(ErrorTrack(), 1, [
        (1.0, (0, 0, math.radians(179)), False, None),
        (1.0, (0, 0, math.radians(-179)), True, None),
    ])
    assert track.last_error[5] == pytest.approx(math.radians(-2))


def test_position_and_attitude_groups_are_independent():
    track = _feed(ErrorTrack(), 0, [(1.0, (1.0, 1.0, 1.0), False, None)])
    track = _feed(track, 1, [(1.0, (0.0, 0.0, 0.0), True, None)])
    assert all(s.samples == 0 for s in track.stats)


def test_waiting_lists_are_bounded():
    track = _feed(ErrorTrack(), 0, [(i * 1.0, (0, 0, 0), False, None) for i in range(3 * estimation.MAX_WAITING)])
    assert len(track.groups[0].estimates) == estimation.MAX_WAITING


def test_trend_keeps_only_the_window():
    track = ErrorTrack()
    for i in range(30):
        t = float(i)
        track = add_sample(track, 0, Sample(t, (0.01 * i, 0, 0)), False, now_s=t)
        track = add_sample(track, 0, Sample(t, (0.0, 0, 0)), True, now_s=t)
    times = [t for t, _ in track.trend[0]]
    assert times[-1] == 29.0 and times[0] > 29.0 - estimation.TREND_WINDOW_S
    assert track.stats[0].samples == 30


def test_predicted_sigma_is_the_root_mean_variance_over_the_samples_with_a_covariance():
    """The filter's own sigma beside the observed RMS, both over the samples that carried a 2-sigma."""
    track = _feed(ErrorTrack(), 0, [
        (1.0, (1.1, 0.0, 0.0), False, (0.2, 0.2, 0.2)),   # error 0.1, sigma 0.1
        (1.0, (1.0, 0.0, 0.0), True, None),
        (2.0, (1.3, 0.0, 0.0), False, (0.6, 0.6, 0.6)),   # error 0.3, sigma 0.3
        (2.0, (1.0, 0.0, 0.0), True, None),
        (3.0, (2.0, 0.0, 0.0), False, None),               # error 1.0 without a covariance
        (3.0, (1.0, 0.0, 0.0), True, None),
    ])
    north = track.stats[0]
    assert north.predicted_rms == pytest.approx(math.sqrt((0.1 ** 2 + 0.3 ** 2) / 2))
    assert north.judged_rms == pytest.approx(math.sqrt((0.1 ** 2 + 0.3 ** 2) / 2))
    assert north.rms == pytest.approx(math.sqrt((0.1 ** 2 + 0.3 ** 2 + 1.0) / 3))
    assert math.isnan(ErrorTrack().stats[0].predicted_rms)
