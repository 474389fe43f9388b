"""Filter, Eqs. 6-12: a hand-computed step, the matrix equations on random inputs, non-finite
rejection, positive definiteness at the declared extremes, the Riccati steady state, NEES/NIS."""

import itertools

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from sitl import okf, params


def _model(T=0.2, b_pos=None, q=0.5, r=0.25):
    b_pos = 0.5 * T * T if b_pos is None else b_pos
    return okf.FilterModel(T, b_pos, np.full(6, q), np.full(6, r))


def test_one_step_by_hand():
    m = _model(T=0.5, b_pos=0.0, q=2.0, r=0.5)
    xh = np.zeros((6, 2))
    xh[:, 0], xh[:, 1] = 1.0, 2.0
    P = np.zeros((6, 2, 2))
    P[:] = np.eye(2)
    acc = np.full(6, 4.0)
    xp, Pp = okf.predict(xh, P, acc, m)
    # Eq. 8 with Euler B = [0, T]': pos = 1 + 0.5 * 2 = 2, vel = 2 + 0.5 * 4 = 4
    np.testing.assert_allclose(xp[0], [2.0, 4.0])
    # Eq. 9: A P A' = [[1 + T^2, T], [T, 1]] = [[1.25, 0.5], [0.5, 1]]; G Q G' with G = [T^2/2, T]
    # = 2 [[1/64, 1/16], [1/16, 1/4]]
    np.testing.assert_allclose(Pp[0], [[1.25 + 2 / 64, 0.5 + 2 / 16], [0.5 + 2 / 16, 1.0 + 0.5]])
    y = np.full(6, 3.0)
    x, Pu, nu, S = okf.update(xp, Pp, y, m)
    s = 1.28125 + 0.5  # Eq. 10: S = C P C' + R
    k = np.array([1.28125, 0.625]) / s
    np.testing.assert_allclose(S[0], s)
    np.testing.assert_allclose(nu[0], 1.0)
    np.testing.assert_allclose(x[0], [2.0 + k[0], 4.0 + k[1]])  # Eq. 11
    ikc = np.eye(2) - np.outer(k, [1.0, 0.0])
    joseph = ikc @ Pp[0] @ ikc.T + 0.5 * np.outer(k, k)
    np.testing.assert_allclose(Pu[0], joseph, rtol=1e-12)
    np.testing.assert_allclose(Pu[0], ikc @ Pp[0], rtol=1e-12)  # Eq. 12 at the optimal gain


def test_zoh_input_matrix_moves_position_by_half_a_t_squared():
    m = _model(T=0.2)
    xp, _ = okf.predict(np.zeros((6, 2)), np.tile(np.eye(2), (6, 1, 1)), np.full(6, 1.0), m)
    np.testing.assert_allclose(xp[:, 0], 0.02)


def test_non_finite_measurement_is_not_fused():
    m = _model()
    xp = np.ones((6, 2))
    Pp = np.tile(np.eye(2), (6, 1, 1))
    y = np.array([np.nan, np.inf, -np.inf, 1.5, 1.5, 1.5])
    x, P, nu, _ = okf.update(xp, Pp, y, m)
    np.testing.assert_array_equal(x[:3], xp[:3])
    np.testing.assert_array_equal(P[:3], Pp[:3])
    assert np.all(np.isnan(nu[:3])) and np.all(np.isfinite(x)) and np.all(x[3:, 0] > 1.0)


def _matrices(T, b_pos):
    """Eqs. 5-6 as 2x2 matrices: A, B, G, C."""
    A = np.array([[1.0, T], [0.0, 1.0]])
    B = np.array([[b_pos], [T]])
    G = np.array([[0.5 * T * T], [T]])
    C = np.array([[1.0, 0.0]])
    return A, B, G, C


def _spd(rng):
    L = rng.normal(size=(2, 2))
    return L @ L.T + 0.05 * np.eye(2)


def test_predict_and_update_match_the_matrix_equations_on_random_inputs():
    """Eqs. 8-12 written with numpy matrices, the gain by inversion, the Joseph form as products."""
    rng = np.random.default_rng(5)
    for trial in range(30):
        T = rng.uniform(0.001, 0.5)
        b_pos = 0.5 * T * T if trial % 2 else 0.0
        Q, R = rng.uniform(1e-3, 5.0, 6), rng.uniform(1e-3, 5.0, 6)
        m = okf.FilterModel(T, b_pos, Q, R)
        xh, acc, y = rng.normal(size=(6, 2)), rng.normal(size=6), rng.normal(size=6)
        P = np.stack([_spd(rng) for _ in range(6)])
        xp, Pp = okf.predict(xh, P, acc, m)
        x, Pu, nu, S = okf.update(xp, Pp, y, m)
        A, B, G, C = _matrices(T, b_pos)
        I = np.eye(2)
        for i in range(6):
            xp_i = A @ xh[i][:, None] + B * acc[i]  # Eq. 8
            Pp_i = A @ P[i] @ A.T + G * Q[i] @ G.T  # Eq. 9
            S_i = C @ Pp_i @ C.T + R[i]
            K = Pp_i @ C.T @ np.linalg.inv(S_i)  # Eq. 10
            nu_i = y[i] - C @ xp_i
            x_i = xp_i + K @ nu_i  # Eq. 11
            P_i = (I - K @ C) @ Pp_i @ (I - K @ C).T + K * R[i] @ K.T  # Eq. 12, Joseph
            np.testing.assert_allclose(xp[i], xp_i[:, 0], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(Pp[i], Pp_i, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(S[i], S_i[0, 0], rtol=1e-12)
            np.testing.assert_allclose(nu[i], nu_i[0, 0], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(x[i], x_i[:, 0], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(Pu[i], P_i, rtol=1e-10, atol=1e-12)


def test_nis_uses_the_prior_covariance_and_the_prior_innovation():
    """NIS = nu^2 / (C P(k|k-1) C' + R) with nu = y - C x(k|k-1): not the posterior's."""
    rng = np.random.default_rng(6)
    m = _model(T=0.1, q=0.7, r=0.4)
    xp = rng.normal(size=(6, 2))
    Pp = np.stack([_spd(rng) for _ in range(6)])
    y = rng.normal(size=6)
    x, P, nu, S = okf.update(xp, Pp, y, m)
    prior = (y - xp[:, 0]) ** 2 / (Pp[:, 0, 0] + m.R)
    np.testing.assert_allclose(okf.nis(nu, S), prior, rtol=1e-12)
    posterior = (y - x[:, 0]) ** 2 / (P[:, 0, 0] + m.R)
    assert np.all(np.abs(okf.nis(nu, S) - posterior) > 1e-3 * prior)


def test_covariance_stays_positive_definite_at_the_corners_of_the_declared_ranges():
    """1e4 steps at every corner of P0 (OKF_P0), Q (OKF_Q_*), R (OKF_R_*) and T (SIM_DT) as
    declared in sitl.params; P0 = 1e6 with R = 1e-12 is where (I - K C) P alone loses it."""
    lo_hi = {name: (params.BY_SYMBOL[name].low, params.BY_SYMBOL[name].high)
             for name in ("p0", "q_pos", "r_pos", "dt")}
    combos = list(itertools.product(lo_hi["p0"], lo_hi["q_pos"], lo_hi["r_pos"]))
    p0 = np.array([c[0] for c in combos])
    Q = np.repeat(np.array([c[1] for c in combos])[:, None], 6, axis=1)
    R = np.repeat(np.array([c[2] for c in combos])[:, None], 6, axis=1)
    rng = np.random.default_rng(3)
    for T in lo_hi["dt"]:
        m = okf.FilterModel(T, 0.5 * T * T, Q, R)
        xh = np.zeros((len(combos), 6, 2))
        P = np.zeros((len(combos), 6, 2, 2))
        P[..., 0, 0] = P[..., 1, 1] = p0[:, None]
        for _ in range(10_000):
            xh, P = okf.predict(xh, P, rng.normal(size=(len(combos), 6)), m)
            xh, P, _, _ = okf.update(xh, P, rng.normal(size=(len(combos), 6)), m)
            det = P[..., 0, 0] * P[..., 1, 1] - P[..., 0, 1] * P[..., 1, 0]
            assert np.all(P[..., 0, 0] > 0) and np.all(det > 0), f"T = {T}: P lost definiteness"
        assert np.all(np.linalg.eigvalsh(P) > 0)


@pytest.mark.parametrize("T", [0.02, 0.2])
def test_steady_state_covariance_solves_the_discrete_riccati_equation(T):
    Q = np.array([0.003, 1.0, 0.3, 1e-3, 10.0, 0.05])
    R = np.array([0.0033, 1.0, 0.01, 3e-5, 0.5, 2.0])
    m = okf.FilterModel(T, 0.5 * T * T, Q, R)
    xh, P = okf.initial((), 1.0)
    rng = np.random.default_rng(8)
    for _ in range(5000):
        xh, Pp = okf.predict(xh, P, np.zeros(6), m)
        xh, P, _, _ = okf.update(xh, Pp, rng.normal(size=6), m)
    A, _, G, C = _matrices(T, 0.0)
    for i in range(6):
        prior = solve_discrete_are(A.T, C.T, G * Q[i] @ G.T, np.array([[R[i]]]))
        posterior = prior - prior @ C.T @ C @ prior / (C @ prior @ C.T + R[i])
        np.testing.assert_allclose(Pp[i], prior, rtol=1e-8)
        np.testing.assert_allclose(P[i], posterior, rtol=1e-8)


def test_nees_and_nis_average_to_their_dimensions_on_a_matched_model():
    T, q, r = 0.1, 0.3, 0.05
    m = _model(T=T, q=q, r=r)
    rng = np.random.default_rng(4)
    n = 400
    truth = np.zeros((n, 6, 2))
    xh, P = okf.initial((n,), 1.0)
    truth[..., 0] = rng.normal(size=(n, 6))
    truth[..., 1] = rng.normal(size=(n, 6))
    nees, nis = [], []
    for k in range(200):
        w = rng.normal(0, np.sqrt(q), size=(n, 6))
        truth = np.stack([truth[..., 0] + T * truth[..., 1] + 0.5 * T * T * w, truth[..., 1] + T * w], -1)
        xh, P = okf.predict(xh, P, np.zeros((n, 6)), m)
        y = truth[..., 0] + rng.normal(0, np.sqrt(r), size=(n, 6))
        xh, P, nu, S = okf.update(xh, P, y, m)
        if k >= 20:
            nees.append(okf.nees(truth - xh, P).mean())
            nis.append(okf.nis(nu, S).mean())
    assert 1.9 < np.mean(nees) < 2.1
    assert 0.95 < np.mean(nis) < 1.05


def test_paper_preset_is_q_r_one_and_tuned_uses_the_declared_values():
    p = params.defaults()
    paper = okf.model_from_params({**p, "filter": 0}, 0.2)
    tuned = okf.model_from_params({**p, "filter": 1}, 0.2)
    np.testing.assert_array_equal(paper.Q, 1.0)
    np.testing.assert_array_equal(paper.R, 1.0)
    np.testing.assert_allclose(tuned.R[:3], p["r_pos"])
    np.testing.assert_allclose(tuned.R[3:], p["r_ang"])
