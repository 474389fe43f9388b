"""The compiled kernels (sitl.kernels) against the numpy reference (sitl.plant, okf, smc, sensors).

The kernels are what every driver runs; the numpy functions are the readable form of the paper's
equations. These tests pin the two together on random states and inputs to 1e-12, and check what
the compiled path adds: one packed parameter array per parameter change, batch = single runs.
"""

import ast
from pathlib import Path

import numpy as np
import pytest

from sitl import kernels, loop, okf, packing, params, plant, scenarios, sensors, smc


from sitl.campaign import batch

TOL = dict(rtol=1e-12, atol=1e-12)
SEED = 20250101


def _params(**over):
    return params.with_overrides(params.defaults(), over)


def _random_states(rng, n, near_ground=False):
    x = rng.normal(scale=0.5, size=(n, 12))
    x[:, 3:5] = rng.uniform(-0.6, 0.6, (n, 2))
    x[:, 5] = rng.uniform(-4.0, 4.0, n)
    if near_ground:
        x[:, 2] = rng.uniform(-0.01, 0.01, n)
        x[:, 8] = rng.uniform(-0.5, 0.1, n)
    return x


def _random_inputs(rng, n, p):
    hover = p["m"] * p["g"]
    return np.stack([hover * rng.uniform(0.2, 1.8, n), *rng.normal(scale=2.0, size=(3, n))], axis=-1)


def _terms(u, p):
    c = packing.pack(p)
    delivered, omega, terms = np.empty(4), np.empty(4), np.empty(6)
    kernels.applied_input(u, c, delivered, omega)
    kernels.input_terms(delivered, omega, c, terms)
    return c, delivered, omega, terms


@pytest.mark.parametrize("clip", ["ideal", "clip"])
def test_rotor_inversion_and_accelerations_equal_the_reference(clip):
    rng = np.random.default_rng(SEED)
    p = _params(rotor_clip=clip)
    xs, us = _random_states(rng, 200), _random_inputs(rng, 200, p)
    for x, u in zip(xs, us):
        c, delivered, omega, terms = _terms(u, p)
        ref_delivered, ref_omega = plant.applied_input(u, p)
        np.testing.assert_allclose(delivered, ref_delivered, **TOL)
        np.testing.assert_allclose(omega, ref_omega, **TOL)
        acc = np.empty(6)
        kernels.accelerations(x, terms, c, acc)
        np.testing.assert_allclose(acc, plant.accelerations(x, ref_delivered, ref_omega, p), **TOL)
    assert clip == "ideal" or not np.array_equal(delivered, u)  # the clip case does clip


@pytest.mark.parametrize("ground", [0, 1])
def test_rk4_over_one_period_equals_the_reference(ground):
    rng = np.random.default_rng(SEED + 1)
    p = _params(ground=ground, dt=0.02)
    xs, us = _random_states(rng, 100, near_ground=bool(ground)), _random_inputs(rng, 100, p)
    ws = rng.uniform(-0.5, 0.5, (100, 6))
    touched = 0
    for x, u, w in zip(xs, us, ws):
        c, _, _, terms = _terms(u, p)
        out, acc0, acc = np.empty(12), np.empty(6), np.empty(6)
        kernels.rk4(x, terms, w, c, out, *(np.empty(12) for _ in range(5)), np.empty(6), acc0)
        want = plant.rk4(x, u, p, p["dt"], p["h_max"], w, ground=bool(ground))
        np.testing.assert_allclose(out, want, **TOL)
        kernels.accelerations(x, terms, c, acc)
        assert acc0.tobytes() == acc.tobytes()  # the first stage's accelerations, at x without w
        touched += bool(plant.on_ground(want))
    assert touched > 0 or not ground  # the ground case did hit the ground


def test_filter_predict_and_update_equal_the_reference_and_skip_a_non_finite_measurement():
    rng = np.random.default_rng(SEED + 2)
    p = _params(dt=0.02)
    c = packing.pack(p)
    model = okf.model_from_params(p, p["dt"])
    for _ in range(100):
        xh = rng.normal(size=(6, 2))
        L = rng.normal(size=(6, 2, 2))
        P = L @ L.swapaxes(-1, -2) + 0.01 * np.eye(2)
        acc, y = rng.normal(size=6), rng.normal(size=6)
        y[rng.integers(0, 6)] = np.nan
        xp, Pp = np.empty((6, 2)), np.empty((6, 2, 2))
        kernels.okf_predict(xh, P, acc, c, model.Q, xp, Pp)
        want_xp, want_Pp = okf.predict(xh, P, acc, model)
        np.testing.assert_allclose(xp, want_xp, **TOL)
        np.testing.assert_allclose(Pp, want_Pp, **TOL)
        got = (np.empty((6, 2)), np.empty((6, 2, 2)), np.empty(6), np.empty(6))
        kernels.okf_update(xp, Pp, y, model.R, *got)
        for g, w in zip(got, okf.update(want_xp, want_Pp, y, model)):
            np.testing.assert_allclose(g, w, **TOL)
        skipped = ~np.isfinite(y)
        np.testing.assert_array_equal(got[0][skipped], xp[skipped])  # not fused: the prediction stays


@pytest.mark.parametrize("form", ["paper", "fixed"])
@pytest.mark.parametrize("dt", [0.02, 0.2])
def test_controller_equals_the_reference(form, dt):
    rng = np.random.default_rng(SEED + 3)
    p = _params(controller=form, dt=dt)
    c = packing.pack(p)
    ref = smc.Reference(np.array(scenarios.PAPER_REF), rng.normal(scale=0.1, size=6), rng.normal(scale=0.1, size=6))
    limited = 0
    for est in _random_states(rng, 200) + np.array(scenarios.PAPER_REF * 2):
        omega_prev = rng.uniform(0.0, 3.0, 4)
        u, s, trig = np.empty(4), np.empty(4), np.empty(6)
        kernels.angles_trig(est, trig)
        kernels.control(est, trig, ref.pos, ref.vel, ref.acc, omega_prev, c, u, s, np.empty(6), np.empty(6), np.empty(4))
        want_u, want_s = smc.control(est, ref, omega_prev, p, dt)
        np.testing.assert_allclose(u, want_u, **TOL)
        np.testing.assert_allclose(s, want_s, **TOL)
        q3 = s[2] - p["c3"] * (ref.vel[4] - est[10]) - p["c4"] * (ref.pos[4] - est[4])  # x/y part of s3
        limited += form == "fixed" and bool(np.isclose(abs(q3), p["c4"] * p["tilt_max"]))
    assert form == "paper" or limited > 0  # the tilt limit was exercised


@pytest.mark.parametrize("over", [{}, {"ground": 1}, {"controller": "paper", "filter": "paper"},
                                  {"rotor_clip": "clip", "okf_b": "euler", "dt": 0.05},
                                  {"filter": "adaptive"}, {"filter": "adaptive", "dt": 0.01, "ad_rate": 5.0},
                                  {"filter": "adaptive", "okf_b": "euler", "ground": 1, "ad_win_q": 0.5}])
def test_one_period_equals_the_reference_period(over):
    """Each period from the same state: the compiled step and the numpy step agree to 1e-12."""
    p = _params(**over)
    noise = scenarios.SCENARIOS["4.2"].noise._replace(start_s=0.0)
    ref = smc.hold(np.array(scenarios.PAPER_REF))
    state = loop.initial_state(p)
    rng = np.random.default_rng(SEED + 4)
    for k in range(150):
        draw_state = rng.bit_generator.state
        nxt, sample = loop.step(state, ref, p, noise, rng)
        rng_ref = np.random.default_rng()
        rng_ref.bit_generator.state = draw_state
        want_nxt, want = loop.reference_step(state, ref, p, noise, rng_ref)
        assert rng_ref.bit_generator.state == rng.bit_generator.state  # the same draws, in the same order
        for name in loop.Sample._fields:
            np.testing.assert_allclose(getattr(sample, name), getattr(want, name), **TOL, err_msg=f"{name} at {k}")
        for name in loop.VehicleState._fields[1:]:
            np.testing.assert_allclose(getattr(nxt, name), getattr(want_nxt, name), **TOL, err_msg=f"{name} at {k}")
        state = nxt


@pytest.mark.parametrize("dt, on", [(0.2, 60), (0.01, 150)])
def test_a_noise_switch_on_after_exact_measurements_equals_the_reference(dt, on):
    """The adaptive preset across 4.2's switch-on (R's restart, its first two shares, ln Q raised to
    OKF_AD_Q_WIDE, P raised to Q H + R J): the compiled and the numpy period agree to 1e-12. The
    noise comes on at period `on`, when R's average is older than its short window (1 s)."""
    p = _params(filter="adaptive", dt=dt)
    noise = scenarios.SCENARIOS["4.2"].noise._replace(start_s=on * dt)
    ref = smc.hold(np.array(scenarios.PAPER_REF))
    state = loop.initial_state(p)
    rng = np.random.default_rng(SEED + 5)
    raised = restarted = 0
    for k in range(on + 30):
        draw_state = rng.bit_generator.state
        nxt, sample = loop.step(state, ref, p, noise, rng)
        rng_ref = np.random.default_rng()
        rng_ref.bit_generator.state = draw_state
        want_nxt, want = loop.reference_step(state, ref, p, noise, rng_ref)
        for name in loop.Sample._fields:
            np.testing.assert_allclose(getattr(sample, name), getattr(want, name), **TOL, err_msg=f"{name} at {k}")
        for name in loop.VehicleState._fields[1:]:
            np.testing.assert_allclose(getattr(nxt, name), getattr(want_nxt, name), **TOL, err_msg=f"{name} at {k}")
        model = okf.noise(state.ad, okf.model_from_params(p, dt), okf.adapt_settings(p, dt))
        unfloored = okf.update(*okf.predict(state.xh, state.P, state.acc_cmd, model), sample.y, model)[1]
        raised += bool(np.any(sample.P[:, 0, 0] > unfloored[:, 0, 0] * (1 + 1e-9)))
        restarted += bool(np.any(nxt.ad[:, kernels.AD_NEW] < 2.0))
        state = nxt
    assert restarted > 0 and raised > 0  # an upward restart and the floor were exercised


def test_covariance_floor_equals_the_reference_and_is_the_positive_part():
    """okf_floor on random P, Q, R, H, J: the numpy okf.floor to 1e-12; P + D+ is above P and above
    Q H + R J; where D = Q H + R J - P <= 0, P is unchanged."""
    rng = np.random.default_rng(SEED + 6)
    p = _params(filter="adaptive")
    c, settings = packing.pack(p), okf.adapt_settings(p, p["dt"])
    for _ in range(200):
        ad = np.zeros((6, kernels.N_AD))
        ad[:, kernels.AD_LOG_Q], ad[:, kernels.AD_R] = rng.normal(-2.0, 2.0, 6), np.exp(rng.normal(-5.0, 2.0, 6))
        h_cols = (kernels.AD_H00, kernels.AD_H01, kernels.AD_H11)
        j_cols = (kernels.AD_J00, kernels.AD_J01, kernels.AD_J11)
        for cols in (h_cols, j_cols):
            m = rng.normal(size=(6, 2, 2)) * np.exp(rng.normal(-3.0, 1.0, (6, 1, 1)))
            spd = m @ np.swapaxes(m, -1, -2)
            ad[:, cols[0]], ad[:, cols[1]], ad[:, cols[2]] = spd[:, 0, 0], spd[:, 0, 1], spd[:, 1, 1]
        m = rng.normal(size=(6, 2, 2)) * np.exp(rng.normal(-4.0, 2.0, (6, 1, 1)))
        P = m @ np.swapaxes(m, -1, -2) + 1e-9 * np.eye(2)
        want = okf.floor(P, ad, settings)
        got = P.copy()
        kernels.okf_floor(got, ad, c)
        np.testing.assert_allclose(got, want, **TOL)
        q, r = np.exp(ad[:, kernels.AD_LOG_Q]), ad[:, kernels.AD_R]
        honest = okf._sym(*(q * ad[:, h] + r * ad[:, j] for h, j in ((kernels.AD_H00, kernels.AD_J00),
                                                                     (kernels.AD_H01, kernels.AD_J01),
                                                                     (kernels.AD_H11, kernels.AD_J11))))
        scale = np.max(np.abs(want), axis=(1, 2))[:, None]
        assert np.all(np.linalg.eigvalsh(want - P) >= -1e-12 * scale)
        assert np.all(np.linalg.eigvalsh(want - honest) >= -1e-12 * scale)
        below = np.all(np.linalg.eigvalsh(honest - P) <= 0.0, axis=-1)
        np.testing.assert_array_equal(want[below], P[below])
    tuned = packing.pack(_params(filter="tuned"))
    got = P.copy()
    kernels.okf_floor(got, ad, tuned)
    np.testing.assert_array_equal(got, P)  # a fixed preset: no floor


def test_a_non_finite_command_gives_zero_thrust_and_a_sticky_fault():
    p = _params()
    state = loop.initial_state(p)._replace(omega=np.full(4, np.nan))
    ref = smc.hold(np.array(scenarios.PAPER_REF))
    state, sample = loop.step(state, ref, p, sensors.NoiseModel(), np.random.default_rng(0))
    assert np.array_equal(sample.u, np.zeros(4)) and bool(state.fault)
    state, sample = loop.step(state, ref, p, sensors.NoiseModel(), np.random.default_rng(0))
    assert np.all(np.isfinite(sample.u)) and sample.u[0] > 0 and bool(state.fault)


def test_disarmed_rows_of_a_batch_get_no_thrust():
    p = _params()
    state = loop.initial_state(p, (3,))
    ref = smc.hold(np.broadcast_to(np.array(scenarios.PAPER_REF), (3, 6)))
    _, sample = loop.step(state, ref, p, sensors.NoiseModel(), np.random.default_rng(0), armed=np.array([True, False, True]))
    assert sample.u[0, 0] > 0 and np.array_equal(sample.u[1], np.zeros(4)) and np.array_equal(sample.u[0], sample.u[2])


def test_batch_rows_are_bit_identical_to_single_runs_and_batch_shapes_broadcast():
    p = scenarios.scenario_params(_params(dt=0.05), scenarios.SCENARIOS["4.2"])
    sc = scenarios.SCENARIOS["4.2"]._replace(noise=scenarios.SCENARIOS["4.2"].noise._replace(start_s=0.0),
                                             duration_s=3.0)
    tr = batch.run(p, sc, [11, 12, 13])
    ref = smc.hold(np.array(sc.ref_pos))
    state, rng = loop.initial_state(p), np.random.default_rng(12)
    for k in range(tr.t.size):
        state, sample = loop.step(state, ref, p, sc.noise, rng)
        for name in ("truth", "y", "est", "P", "u"):
            np.testing.assert_array_equal(getattr(sample, name), getattr(tr, name)[1, k])
    grid = loop.initial_state(p, (2, 2))
    nxt, sample = loop.step(grid, smc.hold(np.array(sc.ref_pos)), p, sc.noise, np.random.default_rng(1))
    assert nxt.P.shape == (2, 2, 6, 2, 2) and sample.u.shape == (2, 2, 4) and nxt.fault.shape == (2, 2)


def test_seeded_batch_serves_each_generator_stream_in_order():
    seeded = sensors.SeededBatch([5, 6])
    seeded._ahead, seeded._used = np.empty((2, 16)), 16  # a tiny buffer: many refills
    got = np.concatenate([seeded.random((2, 6)) if k % 3 else seeded.uniform(-1.0, 1.0, (2, 5))
                          for k in range(60)], axis=1)
    want = []
    for seed in (5, 6):
        g = np.random.default_rng(seed)
        want.append(np.concatenate([g.random(6) if k % 3 else g.uniform(-1.0, 1.0, 5) for k in range(60)]))
    np.testing.assert_array_equal(got, np.stack(want))


def test_packed_parameters_follow_an_in_place_change_and_are_not_rebuilt_otherwise():
    packing.invalidate()  # the cache is bounded: earlier tests may have filled it
    p = _params()
    first = packing.packed(p)
    assert packing.packed(p) is first
    p["eta1"] = 3.0  # what PARAM_SET does to the live mapping
    changed = packing.packed(p)
    assert changed is not first and changed[kernels.ETA1] == 3.0
    p["eta1"] = params.defaults()["eta1"]
    assert packing.packed(p) is first  # back to a cached entry
    packing.invalidate()
    assert packing.packed(p) is not first and np.array_equal(packing.packed(p), first)


def test_packed_parameters_carry_the_fixed_form_gains_and_the_filter_model():
    p = _params(controller="fixed", dt=0.2)
    c = packing.pack(p)
    eta3, w3 = smc.attitude_gains(p, 0.2, p["c3"], p["c4"], p["eps3"], p["eta3"], p["phi3"])
    assert (c[kernels.ETA3], c[kernels.W3]) == (eta3, w3) and eta3 < p["eta3"]
    model = okf.model_from_params(p, 0.2)
    np.testing.assert_array_equal(c[kernels.Q0:kernels.Q0 + 6], model.Q)
    np.testing.assert_array_equal(c[kernels.R0:kernels.R0 + 6], model.R)
    assert c[kernels.N_STEPS] == 40 and c[kernels.H_STEP] == 0.2 / 40


def test_kernels_are_pure_and_compiled_with_a_disk_cache():
    tree = ast.parse(Path(kernels.__file__).read_text())
    imported = {a.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    assert imported <= {"__future__", "math", "numpy", "numba"}
    assert kernels.JIT["cache"] is True


def test_fleet_rows_are_the_single_vehicle_period_with_their_own_parameters_and_noise():
    """kernels.step_fleet is vehicle_period per row, each row with its own packed parameters and
    noise amplitudes: row i equals step_one with row i's inputs, bit for bit."""
    rng = np.random.default_rng(SEED)
    n = 5
    ps = [_params(K1=0.01 * (i + 1), noise_pos=0.05 * i) for i in range(n)]
    c = np.stack([packing.pack(p) for p in ps])
    x = _random_states(rng, n)
    xh, P = np.stack([okf.initial((), p["p0"])[0] for p in ps]), np.stack([okf.initial((), p["p0"])[1] for p in ps])
    acc, omega = rng.normal(size=(n, 6)), rng.uniform(300, 500, (n, 4))
    ref = rng.normal(size=(3, n, 6))
    ad = np.stack([okf.initial_adaptive((), okf.model_from_params(p, p["dt"])) for p in ps])
    armed = np.array([True, False, True, True, False])
    draws, on = rng.random((n, 12)), np.array([1.0, 0.0, 1.0, 1.0, 1.0])
    amp = rng.uniform(0.0, 0.2, (3, n))
    shapes = ((12,), (6, 2), (6, 2, 2), (6,), (4,), (6, kernels.N_AD), (6,), (12,), (6,), (6,), (4,), (4,), (6,))
    outs = [np.empty((n,) + s) for s in shapes]
    bad = np.empty(n, dtype=bool)
    kernels.step_fleet(x, xh, P, acc, omega, ad, *ref, armed, draws, on, *amp, c, *outs, bad)
    for i in range(n):
        one = [np.empty(s) for s in shapes]
        q, r = np.empty(6), np.empty(6)
        bad_i = kernels.step_one(x[i], xh[i], P[i], acc[i], omega[i], ad[i], ref[0, i], ref[1, i], ref[2, i],
                                 armed[i], draws[i], on[i], amp[0, i], amp[1, i], amp[2, i], c[i], *one, q, r,
                                 truth := np.empty(12))
        np.testing.assert_array_equal(truth, x[i])
        assert bad_i == bad[i]
        for got, want in zip(outs, one):
            np.testing.assert_array_equal(got[i], want)
        np.testing.assert_array_equal(q, np.exp(one[5][:, kernels.AD_LOG_Q]))
        np.testing.assert_array_equal(r, one[5][:, kernels.AD_R])
    assert not np.array_equal(outs[0][0], outs[0][2])
