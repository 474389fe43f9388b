"""Filter, Eqs. 6-12: a hand-computed step, non-finite rejection, covariance health, NEES/NIS."""

import numpy as np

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


def test_covariance_symmetric_positive_definite_after_1e5_steps():
    m = _model(T=0.02, q=1e-6, r=1e4)
    xh, P = okf.initial((), 1e6)
    rng = np.random.default_rng(3)
    for _ in range(100_000):
        xh, P = okf.predict(xh, P, np.zeros(6), m)
        xh, P, _, _ = okf.update(xh, P, rng.normal(size=6), m)
    np.testing.assert_array_equal(P, np.swapaxes(P, -1, -2))
    assert np.all(np.linalg.eigvalsh(P) > 0)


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
