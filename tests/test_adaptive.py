"""The adaptive preset (okf.adapt, kernels.okf_adapt) in lock-step: it follows a noise step, its
guards hold (P positive definite, R and Q within their floors and ceilings whatever comes in), and
the bound's helpers agree with scipy."""

import numpy as np
import pytest

from sitl import kernels, loop, okf, params, scenarios, sensors, smc



from sitl.campaign import batch, bounds, metrics


def _params(**over):
    return params.with_overrides(params.defaults(), {"filter": "adaptive", "dt": 0.2, **over})


def _fly(p, noise_at, seconds, seed=0):
    """One vehicle holding the paper's reference; returns the samples."""
    ref = smc.hold(np.array(scenarios.PAPER_REF))
    state, rng, out = loop.initial_state(p), np.random.default_rng(seed), []
    for k in range(int(round(seconds / p["dt"]))):
        state, sample = loop.step(state, ref, p, noise_at(k * p["dt"]), rng)
        out.append(sample)
    return state, out


def test_adaptive_starts_from_one_and_finds_the_measurement_noise_and_follows_a_process_noise_step():
    p = _params()
    quiet = sensors.NoiseModel(0.1, 0.01, 0.0, 0.0)
    noisy = quiet._replace(proc_acc=0.5)
    state, samples = _fly(p, lambda t: quiet if t < 30.0 else noisy, 60.0)
    assert np.all(samples[0].q <= 1.0 + 1e-12)  # from Q = R = 1
    r_true = bounds.true_variances(quiet)[1]
    before = samples[int(29.0 / p["dt"])]
    np.testing.assert_allclose(before.r, r_true, rtol=0.5)  # R found within a factor 1.5
    q_before, q_true = before.q.copy(), 0.5 ** 2 / 3
    q_after = np.median([s.q for s in samples[-50:]], axis=0)
    assert np.all(q_before[3:] < q_true / 2.0)  # the angles' Q well below the coming step ...
    assert np.all(np.abs(np.log(q_after / q_true)) < np.log(3.0))  # ... followed it: every DOF within a factor 3


def _reference_periods(p, n, periods, draw):
    """The numpy reference filter and estimator (okf.predict, update, adapt) on n vehicles' DOFs;
    draw() gives each period's (input, measurement), each (n, 6). Yields P and ad after each period."""
    model = okf.model_from_params(p, p["dt"])
    settings = okf.adapt_settings(p, p["dt"])
    xh, P = okf.initial((n,), p["p0"])
    ad = okf.initial_adaptive((n,), model)
    for _ in range(periods):
        acc, y = draw()
        m = okf.noise(ad, model, settings)
        xp, Pp = okf.predict(xh, P, acc, m)
        xh, P, nu, S = okf.update(xp, Pp, y, m)
        ad = okf.adapt(ad, Pp, S, nu, y, acc, m, settings)
        P = okf.floor(P, ad, settings)
        yield P, ad


@pytest.mark.parametrize("y_scale", [0.0, 1e-9, 1e6])
def test_guards_keep_p_definite_and_q_r_within_their_bounds(y_scale):
    """Measurements that are exact, tiny or huge, with non-finite ones among them."""
    p = _params(ad_r_min_pos=1e-8, ad_r_min_ang=1e-8, ad_r_max=10.0, ad_q_min=1e-4, ad_q_max=100.0)
    rng = np.random.default_rng(1)

    def draw():
        acc, y = rng.normal(size=(4, 6)), y_scale * rng.normal(size=(4, 6))
        y[rng.random((4, 6)) < 0.05] = np.nan
        return acc, y

    for P, ad in _reference_periods(p, 4, 600, draw):
        det = P[..., 0, 0] * P[..., 1, 1] - P[..., 0, 1] ** 2
        assert np.all(P[..., 0, 0] > 0) and np.all(det > 0)
        q, r = np.exp(ad[..., kernels.AD_LOG_Q]), ad[..., kernels.AD_R]
        assert np.all((q >= 1e-4 * (1 - 1e-12)) & (q <= 100.0 * (1 + 1e-12)))
        assert np.all((r >= 1e-8) & (r <= 10.0))


def test_a_fixed_preset_carries_its_own_q_and_r_and_switching_to_adaptive_continues_from_them():
    p = params.with_overrides(params.defaults(), {"filter": "tuned", "dt": 0.2})
    state, samples = _fly(p, lambda t: sensors.NoiseModel(0.1, 0.01, 0.0, 0.0), 5.0)
    np.testing.assert_allclose(samples[-1].q, [p["q_pos"]] * 3 + [p["q_ang"]] * 3)
    np.testing.assert_allclose(samples[-1].r, [p["r_pos"]] * 3 + [p["r_ang"]] * 3)
    p["filter"] = okf.Preset.ADAPTIVE  # what PARAM_SET OKF_PRESET = 2 does in flight
    ref = smc.hold(np.array(scenarios.PAPER_REF))
    _, sample = loop.step(state, ref, p, sensors.NoiseModel(0.1, 0.01, 0.0, 0.0), np.random.default_rng(2))
    assert np.all(np.abs(np.log(sample.q / samples[-1].q)) <= p["ad_rate"] * np.sqrt(p["dt"]) + 1e-12)


def test_steady_rms_solves_the_riccati_equation_and_the_band_is_the_chi_square_one():
    T, q, r = 0.2, 0.5 ** 2 / 3, 0.1 ** 2 / 3
    m = okf.FilterModel(T, 0.5 * T * T, np.full(6, q), np.full(6, r))
    xh, P = okf.initial((), 1.0)
    for _ in range(3000):
        xh, Pp = okf.predict(xh, P, np.zeros(6), m)
        xh, P, _, _ = okf.update(xh, Pp, np.zeros(6), m)
    np.testing.assert_allclose(bounds.steady_rms(T, q, r), np.sqrt(P[0, 0, 0]), rtol=1e-9)
    lo, hi = bounds.chi2_band(1000, 2)
    assert abs(lo - 1.877) < 0.005 and abs(hi - 2.126) < 0.005  # the issue's [1.88, 2.13]
    assert bounds.matched_rms(T, scenarios.SCENARIOS["4.1"].noise) == [None] * 6


def test_noise_switching_on_after_exact_measurements_does_not_throw_q_up():
    """Exact measurements until 10 s, then 4.2's noise: R stays at its floor (never 0) before, Q
    holds while R's average restarts, so Q stays near the truth instead of running to the ceiling."""
    p = _params()
    noise = scenarios.SCENARIOS["4.2"].noise
    _, samples = _fly(p, lambda t: noise, 25.0)
    k_on = int(round(noise.start_s / p["dt"]))
    np.testing.assert_allclose(samples[k_on - 1].r, [p["ad_r_min_pos"]] * 3 + [p["ad_r_min_ang"]] * 3)
    q_true = bounds.true_variances(noise)[0]
    q_after = np.array([s.q for s in samples[k_on:]])
    assert np.all(q_after.max(axis=0) < 10.0 * q_true)


def test_h_and_j_are_the_responses_of_p_to_q_and_r_at_the_gains_used():
    """With Q and R held (floor = ceiling), P(k|k) is Q H + R J once P(0) has decayed: the E
    that ln Q's likelihood uses is then S itself (E differs from S only while Q or R moves)."""
    q, r = 0.05, 0.004
    p = _params(ad_q_min=q, ad_q_max=q, ad_r_min_pos=r, ad_r_min_ang=r, ad_r_max=r)
    rng = np.random.default_rng(3)
    for P, ad in _reference_periods(p, 2, 400, lambda: (np.zeros((2, 6)), 0.1 * rng.normal(size=(2, 6)))):
        pass
    H = ad[..., [kernels.AD_H00, kernels.AD_H01, kernels.AD_H11]]
    J = ad[..., [kernels.AD_J00, kernels.AD_J01, kernels.AD_J11]]
    np.testing.assert_allclose(q * H + r * J, P[..., [0, 0, 1], [0, 1, 1]], rtol=1e-9)


def test_after_a_process_noise_step_q_climbs_to_the_truth_without_running_away():
    """qstep in lock-step (20 vehicles, seeds 0..19): 5 s after the step the position Q is near the
    truth in the median and its upper tail stays below 5 x (against S, the lagging innovation
    variance, the score stays positive while P catches up: 9.9 x at the 90 % quantile)."""
    scenario = scenarios.SCENARIOS["qstep"]
    p = _params()
    trace = batch.run(p, scenario, list(range(20)))
    q_true = bounds.true_variances(scenario.noise)[0][:3]

    def ratio(t):
        return trace.q[:, int(round(t / p["dt"])), :3] / q_true

    assert np.median(ratio(19.8)) < 0.5  # below the coming step: nothing to find before it
    assert 0.3 < np.median(ratio(25.0)) < 3.0
    assert np.quantile(ratio(25.0), 0.9) < 5.0 and np.quantile(ratio(30.0), 0.9) < 5.0


@pytest.mark.parametrize("dt, runs", [(0.2, 40), (0.01, 20)])
def test_whole_run_nees_is_honest_from_the_switch_on(dt, runs):
    """4.2, seeds 0..runs-1: the median over runs of the NEES mean over the whole noisy run
    (metrics nees_mean, t in [10, 40] s) is inside [1.5, 2.5], as in the steady window. Before
    the covariance floor, R's restart shares and the restart of ln Q from OKF_AD_Q_WIDE it was
    2.91 (0.2 s) and 3.91 (0.01 s) over 200 runs: P stayed at what the noiseless phase gave while
    the first noisy measurements were fused with R at its floor, and at 0.01 s Q sat at its floor."""
    p = scenarios.scenario_params(_params(dt=dt), scenarios.SCENARIOS["4.2"])
    nees = metrics.compute(batch.run(p, scenarios.SCENARIOS["4.2"], list(range(runs))))["nees_mean"]
    assert 1.5 <= np.median(nees) <= 2.5


def test_r_restarts_unbiased_and_q_restarts_wide_when_the_noise_switches_on():
    """Exact measurements, then 4.2's measurement noise: the second differences of the first two
    noisy periods hold 1 and 5 of the six R's (y(k-1), y(k-2) are exact), so R is right on average
    from the first noisy period (with the share 6 throughout it was 1/6, 1/2, 2/3 of it), and ln Q
    restarts from at least OKF_AD_Q_WIDE (it held)."""
    p = _params(ad_q_wide=0.5, dt=0.05)  # T^4 Q / 2 small beside the angles' R whatever Q
    n, on = 400, 60
    amp = np.array([0.1] * 3 + [0.01] * 3)
    rng, k = np.random.default_rng(4), [0]

    def draw():
        k[0] += 1
        return np.zeros((n, 6)), amp * rng.uniform(-1.0, 1.0, (n, 6)) * (k[0] > on)

    r_true = amp ** 2 / 3.0
    history = [ad for _, ad in _reference_periods(p, n, on + 3, draw)]
    before = history[on - 1]
    assert np.all(np.exp(before[..., kernels.AD_LOG_Q]) < 0.2)  # Q on its way down from 1: nothing moves
    for ad in history[on:]:
        r = np.mean(ad[..., kernels.AD_R], axis=0) / r_true
        assert np.all(np.abs(r - 1.0) < 0.2), r
        assert np.all(np.exp(ad[..., kernels.AD_LOG_Q]) >= p["ad_q_wide"] * (1 - 1e-12))
