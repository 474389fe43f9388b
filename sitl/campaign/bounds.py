"""The linear bound of the per-DOF filter: steady-state covariances from the discrete Riccati equation.

For one DOF the filter's model (Eqs. 5-9) is x(k+1) = A x(k) + B u(k) + G w(k), y = C x + v with
A = [[1, T], [0, 1]], G = [T^2/2, T]', C = [1, 0], Var w = Q, Var v = R. Its steady-state prior
covariance solves the DARE  P = A P A' - A P C' (C P C' + R)^-1 C P A' + G Q G'
(scipy.linalg.solve_discrete_are); the posterior is P - P C' C P / (C P C' + R), and sqrt of its
(0, 0) element is the RMS of the position (or angle) estimate the filter predicts for itself.

- predicted: the DARE on the Q, R the filter used (for the adaptive preset, the ones it held,
  per run, geometric mean over the window);
- matched: the DARE with the scenario's true noise, Q = a_w^2 / 3 and R = a_v^2 / 3 (uniform
  +-a), the best any linear filter can do on this model; undefined (None) where the scenario's
  process or measurement noise is zero (the bound tends to 0 there).

NEES (2 states) and NIS (1) averaged over N runs and the window are compared with the chi-square
95 % band of a mean of N independent samples: chi2(0.025 / 0.975, N d) / N.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.stats import chi2

from sitl.sensors import NoiseModel


def steady_posterior_var(T: float, q: float, r: float) -> float:
    """P(k|k)[0, 0] at steady state for one DOF (m^2 or rad^2), Q = q, R = r > 0."""
    A = np.array([[1.0, T], [0.0, 1.0]])
    G = np.array([[0.5 * T * T], [T]])
    C = np.array([[1.0, 0.0]])
    prior = solve_discrete_are(A.T, C.T, q * (G @ G.T), np.array([[r]]))
    return float(prior[0, 0] - prior[0, 0] ** 2 / (prior[0, 0] + r))


def steady_rms(T: float, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """sqrt(P00(k|k)) per entry of Q, R (same shape), from the DARE."""
    Q, R = np.broadcast_arrays(np.asarray(Q, dtype=float), np.asarray(R, dtype=float))
    out = np.array([steady_posterior_var(T, q, r) for q, r in zip(Q.ravel(), R.ravel())]).reshape(Q.shape)
    return np.sqrt(out)


def true_variances(noise: NoiseModel) -> tuple[np.ndarray, np.ndarray]:
    """(Q (6,), R (6,)): the scenario's process and measurement variances (uniform +-a: a^2 / 3)."""
    q = np.full(6, noise.proc_acc ** 2 / 3.0)
    r = np.array([noise.meas_pos_m ** 2 / 3.0] * 3 + [noise.meas_ang_rad ** 2 / 3.0] * 3)
    return q, r


def matched_rms(T: float, noise: NoiseModel) -> list[float | None]:
    """Per DOF the matched filter's steady-state RMS, None where the true Q or R is zero."""
    q, r = true_variances(noise)
    return [float(steady_rms(T, qi, ri)) if qi > 0 and ri > 0 else None for qi, ri in zip(q, r)]


def predicted_rms(T: float, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Per DOF (6,) the RMS the filter predicts: Q, R (runs, 6) the variances each run used;
    the DARE per run, then the root of the mean over runs of P00."""
    return np.sqrt(np.mean(steady_rms(T, Q, R) ** 2, axis=0))


def chi2_band(n_runs: int, dim: int, level: float = 0.95) -> tuple[float, float]:
    """The two-sided band of the mean of n_runs chi-square(dim) samples."""
    tail = (1.0 - level) / 2.0
    dof = n_runs * dim
    return float(chi2.ppf(tail, dof) / n_runs), float(chi2.ppf(1.0 - tail, dof) / n_runs)
