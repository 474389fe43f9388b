"""The adaptive filter preset live (lock-step): a PARAM_SET of SIM_NOISE_POS in flight is followed by
the filter without touching OKF_*, and ESTIMATOR_STATUS / ODOMETRY report the adapted covariances."""

from __future__ import annotations

import math
import statistics

import pytest

OKF_NAMES = ("OKF_PRESET", "OKF_Q_POS", "OKF_R_POS", "OKF_AD_WIN_Q", "OKF_AD_RMIN_POS")


def _reported(records) -> tuple[float, float]:
    """Medians of ODOMETRY's x variance (m^2) and ESTIMATOR_STATUS pos_horiz_accuracy (m)."""
    var_x = [r.msg.pose_covariance[0] for r in records if r.type == "ODOMETRY"]
    horiz = [r.msg.pos_horiz_accuracy for r in records if r.type == "ESTIMATOR_STATUS"]
    assert var_x and horiz, "no ODOMETRY or ESTIMATOR_STATUS in the window"
    return statistics.median(var_x), statistics.median(horiz)


def _okf_params(v) -> dict[str, float]:
    out = {}
    for name in OKF_NAMES:
        v.param_read(name)
        out[name] = v.wait_param(name).param_value
    return out


@pytest.mark.parametrize("preset, follows", [("adaptive", True), ("tuned", False)])
def test_the_reported_accuracy_follows_a_noise_change_in_flight_only_when_adaptive(start_vehicle, preset, follows):
    v = start_vehicle("--param", f"OKF_PRESET={preset}", "--param", "SIM_NOISE_POS=0.02")
    v.takeoff_to(1.0)
    v.advance(10.0)
    before = _reported(v.advance(5.0))
    okf_before = _okf_params(v)
    v.set_param_checked("SIM_NOISE_POS", 0.3)
    v.advance(15.0)
    after = _reported(v.advance(5.0))
    assert _okf_params(v) == okf_before  # nothing of the filter's own parameters changed
    assert math.isclose(after[1], math.sqrt(after[0]), rel_tol=0.5)  # both report the same filter
    if follows:
        assert after[0] > 10.0 * before[0] and after[1] > 3.0 * before[1], (before, after)
    else:
        assert after[0] < 2.0 * before[0] and after[1] < 1.5 * before[1], (before, after)
    assert v.alive()
