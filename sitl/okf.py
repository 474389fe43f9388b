"""The paper's Optimal Kalman Filter, Eqs. 6-12, one 2-state filter per degree of freedom.

Per DOF i (x, y, z, phi, theta, psi) the model of Eq. 5 / Eq. 6 is
    x(k+1) = A x(k) + B u(k) + G w(k),   y(k) = C x(k) + v(k),
with x = [position, velocity] (m, m/s or rad, rad/s), A = [[1, T], [0, 1]], C = [1, 0], the
commanded acceleration as input u, B = [0, T]' (Eq. 5, Euler) or [T^2/2, T]' (exact zero-order
hold), and G = [T^2/2, T]' (w is a white acceleration, held over one period, variance Q_i).

Arrays: xh (..., 6, 2), P (..., 6, 2, 2), accelerations and measurements (..., 6); Q and R are
per-DOF variances (6,) or broadcastable. Closed form, no matrix inversion.
"""

from __future__ import annotations

from typing import Mapping, NamedTuple

import numpy as np


class FilterModel(NamedTuple):
    """The per-DOF filter constants for one control period T (s)."""

    T: float
    b_pos: float
    """First element of B: 0 (Eq. 5) or T^2/2 (zero-order hold)."""
    Q: np.ndarray
    """(6,) acceleration noise variances."""
    R: np.ndarray
    """(6,) measurement noise variances."""


def model_from_params(p: Mapping[str, float], T: float) -> FilterModel:
    """The paper preset (Q_i = R_i = 1) or the tuned one (OKF_Q_*, OKF_R_*), see sitl.params."""
    b_pos = 0.5 * T * T if p["okf_b"] else 0.0
    if p["filter"]:
        Q = np.array([p["q_pos"]] * 3 + [p["q_ang"]] * 3)
        R = np.array([p["r_pos"]] * 3 + [p["r_ang"]] * 3)
    else:
        Q, R = np.ones(6), np.ones(6)
    return FilterModel(T, b_pos, Q, R)


def initial(batch_shape: tuple[int, ...], p0: float) -> tuple[np.ndarray, np.ndarray]:
    """x(0|0) = 0 and P(0|0) = p0 I for every DOF (Sec. 4.1: P_i(0) = 1)."""
    xh = np.zeros(batch_shape + (6, 2))
    P = np.zeros(batch_shape + (6, 2, 2))
    P[..., 0, 0] = P[..., 1, 1] = p0
    return xh, P


def predict(xh: np.ndarray, P: np.ndarray, acc: np.ndarray, m: FilterModel) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. 8-9: x(k|k-1) = A x(k-1|k-1) + B u(k-1);  P(k|k-1) = A P A' + G Q G'."""
    T = m.T
    pos, vel = xh[..., 0], xh[..., 1]
    xp = np.stack([pos + T * vel + m.b_pos * acc, vel + T * acc], axis=-1)  # Eq. 8
    p00, p01, p11 = P[..., 0, 0], P[..., 0, 1], P[..., 1, 1]
    g0, g1 = 0.5 * T * T, T
    a00 = p00 + 2.0 * T * p01 + T * T * p11 + g0 * g0 * m.Q  # Eq. 9
    a01 = p01 + T * p11 + g0 * g1 * m.Q
    a11 = p11 + g1 * g1 * m.Q
    return xp, _sym(a00, a01, a11)


def update(xp: np.ndarray, Pp: np.ndarray, y: np.ndarray, m: FilterModel
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eqs. 10-12 with the Joseph form. Returns (x(k|k), P(k|k), innovation, its variance S).

    A non-finite measurement is not fused: that DOF keeps its prediction (innovation NaN).
    """
    p00, p01, p11 = Pp[..., 0, 0], Pp[..., 0, 1], Pp[..., 1, 1]
    valid = np.isfinite(y)
    S = p00 + m.R  # C P C' + R
    k0, k1 = p00 / S, p01 / S  # Eq. 10
    nu = np.where(valid, y - xp[..., 0], 0.0)
    x = xp + np.stack([k0 * nu, k1 * nu], axis=-1)  # Eq. 11
    # Eq. 12, Joseph form: (I - K C) P (I - K C)' + K R K'
    j00 = (1 - k0) ** 2 * p00 + k0 * k0 * m.R
    j01 = (1 - k0) * (p01 - k1 * p00) + k0 * k1 * m.R
    j11 = p11 - 2.0 * k1 * p01 + k1 * k1 * p00 + k1 * k1 * m.R
    P = np.where(valid[..., None, None], _sym(j00, j01, j11), Pp)
    return x, P, np.where(valid, nu, np.nan), S


def _sym(a00: np.ndarray, a01: np.ndarray, a11: np.ndarray) -> np.ndarray:
    """A symmetric (..., 2, 2) array from its three distinct elements."""
    return np.stack([np.stack([a00, a01], -1), np.stack([a01, a11], -1)], -2)


def nees(err: np.ndarray, P: np.ndarray) -> np.ndarray:
    """e' P^-1 e per DOF for errors (..., 6, 2) against covariances (..., 6, 2, 2)."""
    p00, p01, p11 = P[..., 0, 0], P[..., 0, 1], P[..., 1, 1]
    det = p00 * p11 - p01 * p01
    e0, e1 = err[..., 0], err[..., 1]
    return (p11 * e0 * e0 - 2.0 * p01 * e0 * e1 + p00 * e1 * e1) / det


def nis(nu: np.ndarray, S: np.ndarray) -> np.ndarray:
    """nu^2 / S per DOF (innovation against the prior's C P C' + R)."""
    return nu * nu / S
