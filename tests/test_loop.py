"""The one step function: determinism, the paper's Section 4 numbers, the golden trace."""

import json
from pathlib import Path

import numpy as np
import pytest

from sitl import loop, params, plant, scenarios, smc
from sitl.sensors import SeededBatch


from sitl.campaign import batch, metrics

GOLDEN = Path(__file__).parent / "golden" / "trace_4.2_seed7.json"


def _summary(scenario, runs=20, **over):
    p = params.with_overrides(params.defaults(), over)
    p = scenarios.scenario_params(p, scenarios.SCENARIOS[scenario])
    return metrics.summarise(metrics.compute(batch.run(p, scenarios.SCENARIOS[scenario], range(runs))))


def _med(summary, key):
    return summary[key]["median"]


def test_same_seed_same_run_bit_for_bit_and_another_seed_differs():
    p = scenarios.scenario_params(params.defaults(), scenarios.SCENARIOS["4.2"])
    a = batch.run(p, scenarios.SCENARIOS["4.2"], [3, 4])
    b = batch.run(p, scenarios.SCENARIOS["4.2"], [3, 4])
    single = batch.run(p, scenarios.SCENARIOS["4.2"], [4])
    for field in ("truth", "est", "P", "u"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        np.testing.assert_array_equal(getattr(a, field)[1], getattr(single, field)[0])
    assert not np.array_equal(a.truth[0], a.truth[1])


@pytest.mark.parametrize("dt, block", [(0.2, 1 << 20), (0.2, 7 * 12 * 3), (0.002, 1 << 20)])
def test_batch_run_is_loop_step_period_by_period_bit_for_bit(dt, block, monkeypatch):
    """batch.run's compiled loop over periods (kernels.run_periods, draws ahead in blocks) against
    loop.step (the live vehicle's and the tests' step) period by period, every traced field; a
    block of 7 periods makes the periods cross block boundaries (an odd count: the state ends in
    the second set of arrays)."""
    monkeypatch.setattr(batch, "DRAWS_AHEAD", block)
    sc = scenarios.SCENARIOS["qstep"]
    sc = sc._replace(duration_s=50 * dt, noise=sc.noise._replace(start_s=10 * dt), proc_from_s=20 * dt)
    p = params.with_overrides(params.defaults(), {"dt": dt})
    seeds = [3, 4, 5]
    tr = batch.run(p, sc, seeds)
    state, ref = loop.initial_state(p, (3,)), smc.hold(scenarios.reference(sc, (3,)))
    rng = SeededBatch(seeds)
    for k in range(scenarios.steps(sc, p)):
        state, sample = loop.step(state, ref, p, scenarios.noise_at(sc, k * dt), rng)
        assert sample.t == tr.t[k]
        for name in batch.SAMPLE_SHAPES:
            assert getattr(sample, name).tobytes() == np.ascontiguousarray(getattr(tr, name)[:, k]).tobytes(), (k, name)
    np.testing.assert_array_equal(state.fault, tr.fault)


def _raw_command(sample, ref, omega_prev, p):
    """What Eq. 4 asks for at the period's estimate, before the loop checks it."""
    with np.errstate(all="ignore"):
        return smc.control(sample.est, ref, omega_prev, p, p["dt"])[0]


def _nan_reference(s, ref):
    return s, ref._replace(pos=np.array([np.nan, 0.0, 1.0, 0.0, 0.0, 0.0]))


def _infinite_reference_acceleration(s, ref):
    return s, ref._replace(acc=np.array([0.0, 0.0, np.inf, 0.0, 0.0, 0.0]))


def _nan_in_the_estimate(s, ref):
    xh = s.xh.copy()
    xh[4, 1] = np.nan  # theta' of the filter's x(k-1|k-1)
    return s._replace(xh=xh), ref


@pytest.mark.parametrize("form", ["paper", "fixed"])
@pytest.mark.parametrize("corrupt", [_nan_reference, _infinite_reference_acceleration, _nan_in_the_estimate])
def test_a_non_finite_command_is_replaced_by_zero_thrust_and_flagged_for_good(form, corrupt):
    p = params.with_overrides(params.defaults(), {"controller": form, "dt": 0.02})
    noise = scenarios.SCENARIOS["none"].noise
    rng = np.random.default_rng(0)
    hover = np.zeros(12)
    hover[2] = 1.0
    good = smc.hold(hover[0:6])
    s = loop.initial_state(p, x0=hover)
    for _ in range(5):
        s, sample = loop.step(s, good, p, noise, rng)
        assert sample.u[0] > 0.5 * p["m"] * p["g"] and not s.fault
    bad_s, bad_ref = corrupt(s, good)
    nxt, sample = loop.step(bad_s, bad_ref, p, noise, rng)
    assert not np.all(np.isfinite(_raw_command(sample, bad_ref, bad_s.omega, p)))  # the intermediate
    np.testing.assert_array_equal(sample.u, 0.0)  # what was applied
    np.testing.assert_array_equal(nxt.omega, 0.0)
    assert nxt.fault
    assert np.all(np.isfinite(nxt.x))
    falling = plant.rk4(bad_s.x, np.zeros(4), p, p["dt"], p["h_max"])  # the plant under zero thrust
    np.testing.assert_allclose(nxt.x, falling, rtol=1e-12, atol=1e-12)
    assert nxt.x[8] < s.x[8] - 0.9 * p["g"] * p["dt"]
    # the flag is sticky: a finite command again, still flagged
    nxt = nxt._replace(xh=s.xh, P=s.P)
    later, sample = loop.step(nxt, good, p, noise, rng)
    assert np.all(np.isfinite(_raw_command(sample, good, nxt.omega, p))) and sample.u[0] > 0
    assert later.fault


def test_the_printed_controller_diverging_at_the_paper_period_trips_the_fault():
    """The fault trips in the period whose raw command is non-finite, and not before."""
    p = params.with_overrides(params.defaults(), {"controller": "paper", "dt": 0.2})
    s = loop.initial_state(p)
    ref = smc.hold(np.array(scenarios.PAPER_REF))
    rng = np.random.default_rng(0)
    for _ in range(200):
        before = s
        s, sample = loop.step(s, ref, p, scenarios.SCENARIOS["none"].noise, rng)
        if not before.fault:
            finite = np.all(np.isfinite(_raw_command(sample, ref, before.omega, p)))
            assert bool(s.fault) == (not finite)
            if s.fault:
                np.testing.assert_array_equal(sample.u, 0.0)
    assert s.fault


def test_none_fixed_at_paper_period_settles():
    s = _summary("none", runs=1, dt=0.2, controller="fixed")
    assert s["n_stable"] == 1
    assert _med(s, "settle_time_s") <= 6.0
    assert _med(s, "final_error_m") < 0.01
    assert _med(s, "max_tilt_rad") < 0.1


def test_none_paper_form_flies_at_10_ms():
    s = _summary("none", runs=1, dt=0.01, controller="paper")
    assert s["n_stable"] == 1 and _med(s, "settle_time_s") <= 6.0 and _med(s, "max_tilt_rad") < 0.1


def test_paper_form_at_paper_period_diverges_visibly():
    s = _summary("none", runs=1, dt=0.2, controller="paper")
    assert s["n_stable"] == 0


@pytest.mark.parametrize("scenario,ratio,track", [("4.1", 0.7, 0.08), ("4.2", 0.8, 0.25)])
def test_section_4_at_paper_period_with_the_tuned_filter(scenario, ratio, track):
    s = _summary(scenario, dt=0.2, controller="fixed", filter="tuned")
    assert s["n_stable"] == 20
    assert _med(s, "rms_est_pos_m") <= ratio * _med(s, "rms_meas_pos_m")
    assert _med(s, "track_rms_m") <= track


@pytest.mark.parametrize("scenario", ["4.1", "4.2"])
def test_section_4_at_10_ms_filter_is_consistent(scenario):
    s = _summary(scenario, runs=20, dt=0.01, controller="fixed", filter="tuned")
    assert _med(s, "rms_est_pos_m") <= 0.35 * _med(s, "rms_meas_pos_m")
    assert 1.0 <= _med(s, "nees_mean") <= 3.0


def test_paper_filter_does_not_track_4_2():
    s = _summary("4.2", dt=0.2, controller="fixed", filter="paper")
    assert _med(s, "track_rms_m") > 1.0


def golden_trace() -> dict:
    """A short fixed-seed run of scenario 4.2 (first 80 periods at T = 0.2 s), rounded to 1e-9."""
    p = scenarios.scenario_params(params.defaults(), scenarios.SCENARIOS["4.2"])
    p["dt"] = 0.2
    sc = scenarios.SCENARIOS["4.2"]._replace(duration_s=16.0)
    tr = batch.run(p, sc, [7])
    pick = lambda a: np.round(a[0], 9).tolist()
    return {"t": np.round(tr.t, 9).tolist(), "truth": pick(tr.truth), "est": pick(tr.est), "u": pick(tr.u)}


def test_golden_trace_unchanged():
    """Regenerate after a reviewed behaviour change: python -m tests.test_loop"""
    want = json.loads(GOLDEN.read_text())
    got = golden_trace()
    for key in want:
        np.testing.assert_allclose(np.array(got[key]), np.array(want[key]), rtol=0, atol=2e-9, err_msg=key)


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps(golden_trace()) + "\n")
