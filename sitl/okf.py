"""The paper's Optimal Kalman Filter, Eqs. 6-12, one 2-state filter per degree of freedom.

Per DOF i (x, y, z, phi, theta, psi) the model of Eq. 5 / Eq. 6 is
    x(k+1) = A x(k) + B u(k) + G w(k),   y(k) = C x(k) + v(k),
with x = [position, velocity] (m, m/s or rad, rad/s), A = [[1, T], [0, 1]], C = [1, 0], the
commanded acceleration as input u, B = [0, T]' (Eq. 5, Euler) or [T^2/2, T]' (exact zero-order
hold), and G = [T^2/2, T]' (w is a white acceleration, held over one period, variance Q_i).

Arrays: xh (..., 6, 2), P (..., 6, 2, 2), accelerations and measurements (..., 6); Q and R are
per-DOF variances (6,) or broadcastable. Closed form, no matrix inversion. The adaptive preset's
estimator (`adapt`) keeps its state in ad (..., 6, N_AD), columns sitl.kernels.AD_*.
"""

from __future__ import annotations

import enum
import math
from typing import Mapping, NamedTuple

import numpy as np

from sitl.kernels import (AD_DP00, AD_DP01, AD_DP11, AD_DX0, AD_DX1, AD_H00, AD_H01, AD_H11, AD_HIST, AD_INFO,
                          AD_J00, AD_J01, AD_J11, AD_LOG_Q, AD_M2, AD_M2_C, AD_M2_W, AD_GRAD_S, AD_INFO_S, AD_M2S,
                          AD_M2S_W, AD_NEW, AD_NIS, AD_R, AD_U1, AD_Y1, AD_Y2, N_AD)


class Preset(enum.IntEnum):
    """OKF_PRESET: where Q and R come from."""

    PAPER = 0
    """Q_i = R_i = 1 (Sec. 4.1)."""
    TUNED = 1
    """OKF_Q_*, OKF_R_* (sitl-batch: from the scenario's noise)."""
    ADAPTIVE = 2
    """Estimated online from the measurements, starting from Q_i = R_i = 1 (`adapt`)."""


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
    """The paper preset (Q_i = R_i = 1) or the tuned one (OKF_Q_*, OKF_R_*), see sitl.params; the
    adaptive preset starts from the paper's Q_i = R_i = 1 (its estimates live in the filter state)."""
    b_pos = 0.5 * T * T if p["okf_b"] else 0.0
    if int(p["filter"]) == Preset.TUNED:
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


# ----- the adaptive preset: Q and R estimated online, per DOF ---------------------------------------


class AdaptSettings(NamedTuple):
    """The adaptive estimator's constants for one period T (from OKF_AD_*, see sitl.params).

    lam_q, lam_r, lam_rs: forgetting factors 1 - T / window of Q's information, R's average and
    R's short average (`short_window_s`); jump: the ratio between the two that restarts both
    at the newest sample; gate: the NIS above which ln Q rises by `step`, the largest change of
    ln Q in one period (rate sqrt(T), see `adapt`); nis_high: the short-average NIS above which Q's information
    forgets with lam_rs; ln Q's floor and ceiling, R's floors (positions, angles) and ceiling;
    drift: the z-score of the short score average above which Q's information forgets with lam_rs;
    lnq_wide: the ln Q a restart of R's average raises ln Q to at least; floor: P(k|k) not below
    Q H + R J (`floor`).
    """

    on: bool
    lam_q: float
    lam_r: float
    lam_rs: float
    jump: float
    gate: float
    nis_high: float
    step: float
    lnq_min: float
    lnq_max: float
    r_min_pos: float
    r_min_ang: float
    r_max: float
    drift: float
    lnq_wide: float
    floor: bool


RESTART_SHARE = 5.0
"""R's short average remembers window / RESTART_SHARE (at least OKF_AD_SHORT_N periods)."""


def short_window_s(p: Mapping[str, float], T: float) -> float:
    """The memory (s) of the short averages: R window / RESTART_SHARE, and at least OKF_AD_SHORT_N
    periods (nu^2 / S and m^2 are one number a period: an average of n scatters by about
    sqrt(2 / n), so at T = 0.2 s the 1-s window holds 5). The default 5 keeps 1 s at T <= 0.2 s.
    10 (2 s at 0.2 s) was measured in docs/paper.md: fewer chance triggers of the guards, qstep's
    recovery 7 -> 2 s, but mostly because ln Q then falls more slowly from its start at 1 (at
    20 s it is 0.36 of the true Q, not at its floor), which costs 4.1 about 4 % of position RMS
    and biases the angles' R low by up to 2 (R subtracts T^4 Q / 2 with that Q)."""
    return max(p["ad_win_r"] / RESTART_SHARE, p["ad_short_n"] * T)


def adapt_settings(p: Mapping[str, float], T: float) -> AdaptSettings:
    """The settings of the adaptive preset (on when OKF_PRESET = adaptive)."""
    win_r = p["ad_win_r"]
    return AdaptSettings(int(p["filter"]) == Preset.ADAPTIVE, _forget(T, p["ad_win_q"]), _forget(T, win_r),
                         _forget(T, short_window_s(p, T)), p["ad_jump"], p["ad_gate"], p["ad_nis_high"],
                         p["ad_rate"] * math.sqrt(T),
                         math.log(p["ad_q_min"]), math.log(p["ad_q_max"]), p["ad_r_min_pos"], p["ad_r_min_ang"],
                         p["ad_r_max"], p["ad_drift"], math.log(p["ad_q_wide"]), bool(p["ad_p_floor"]))


def _forget(T: float, window_s: float) -> float:
    """1 - T / window, at least 0 (a window shorter than T keeps only the last sample)."""
    return max(0.0, 1.0 - T / window_s)


def initial_adaptive(batch_shape: tuple[int, ...], m: FilterModel) -> np.ndarray:
    """The estimator's state (..., 6, N_AD) at start: ln Q and R of the model (the paper's 1 for
    the adaptive preset), empty averages, no history, no sensitivities."""
    ad = np.zeros(batch_shape + (6, N_AD))
    ad[..., AD_LOG_Q] = np.log(m.Q)
    ad[..., AD_R] = m.R
    ad[..., AD_NIS] = 1.0
    ad[..., AD_M2_C] = 6.0
    ad[..., AD_NEW] = 2.0
    return ad


def noise(ad: np.ndarray, m: FilterModel, settings: AdaptSettings) -> FilterModel:
    """The model of this period: Q = exp(ln Q), R from the estimator's state when adaptive."""
    if not settings.on:
        return m
    return m._replace(Q=np.exp(ad[..., AD_LOG_Q]), R=ad[..., AD_R])


def adapt(ad: np.ndarray, Pp: np.ndarray, S: np.ndarray, nu: np.ndarray, y: np.ndarray, acc: np.ndarray,
          m: FilterModel, settings: AdaptSettings) -> np.ndarray:
    """The estimator's state for the next period (..., 6, N_AD), from this period's prior Pp,
    innovation nu, its variance S, measurement y and filter input acc = u(k-1); m carries the Q
    and R used this period (see `noise`).

    R, covariance matching of the second difference of the measurement, the model's input removed
    (ZOH, B = [b, T]'):  m(k) = y(k) - 2 y(k-1) + y(k-2) - T^2 u(k-2) - b (u(k-1) - u(k-2)),
    E[m^2] = 6 R + T^4 Q / 2 whatever the filter's gain; R = (avg m^2 - T^4 Q / 2) / 6, the Q term
    at most half of it, between the floor and the ceiling. The average forgets with lam_r;
    when its short average differs from the average so far by more than `jump`, both restart
    at the newest m^2. After a rise (a restart upwards from an average older than the short
    window), y(k-1) and y(k-2) of the first two samples were measured under the old noise: their
    m^2 hold 1 and 5 of the six R's, so R divides by the weighted average of these shares (column
    AD_M2_C) instead of 6, and no restart is tested on those two samples (with 6 R was 1/6, 1/2,
    2/3 of the new noise over the first three periods; a restart picked by one large m^2 would
    make it too large). A restart also raises ln Q to at least lnq_wide: the noise changed, and
    what was learnt about Q belongs to the old one (the start of Q's learning is then wide, not at
    the floor the quiet phase left it at; ln Q holds while R's average is young, as below).

    Q, recursive maximum likelihood of theta = ln Q (Gauss-Newton on the innovations' likelihood
    l = -1/2 (ln E + nu^2 / E), E below), with the sensitivities of the filter to theta:
        dx(k|k-1) = A dx,  dP(k|k-1) = A dP A' + G G' Q,  dS = dP00(k|k-1),  dnu = -dx0(k|k-1),
        dK = (dP(k|k-1) C' - K dS) / S,  dx = dx(k|k-1) + dK nu + K dnu,
        dP = dP(k|k-1) - K dP(k|k-1)_0' - dP(k|k-1)_0 K' + K K' dS,
        g = -1/2 [(1 - nu^2 / E) dE / E + 2 nu dnu / E],   I = lam_q I + 1/2 (dE / E)^2 + dnu^2 / E,
        theta += clip(g / I, -step, step), or + step when nu^2 > gate S (an innovation the model
        cannot explain: Q is too small), then between ln Q's floor and ceiling.
    E is the innovation variance the present Q and R predict for the gains the filter actually used:
        H(k|k-1) = A H A' + G G',  H = (I - K C) H(k|k-1) (I - K C)'   (d P / d Q, Q constant all along)
        J(k|k-1) = A J A',         J = (I - K C) J(k|k-1) (I - K C)' + K K'   (d P / d R)
        E = Q H00(k|k-1) + R (1 + J00(k|k-1)),  dE = d E / d ln Q = Q H00(k|k-1)
    with R the one S used. While Q and R hold, E = S once P(0) has decayed; after ln Q moved, S
    still carries the old Q in P (P follows a new Q only over the filter's time constant), so
    nu^2 / S stays above 1 after Q has reached the truth and the score against S keeps climbing
    (the overshoot after a process noise step); against E it does not. E > 0 (R >= its floor);
    a non-finite E falls back to S.
    step = rate sqrt(T), not rate T: one sample's information is proportional to T (the
    information per second about ln Q is the same at any T), so with I over a window of fixed
    seconds the steps g / I are a random walk whose noise per step grows as sqrt(T). A clip at
    rate T bites a share of that noise that grows as T falls, and a symmetric clip of a noisy step
    keeps little of its mean: at T = 0.01 s ln Q rose about 5 times slower per second than at
    0.2 s. A clip at rate sqrt(T) cuts the same share at any T.
    Two guards for transients: while R's average is younger than its short window (the start,
    a restart), theta holds (R is not known yet, a large innovation says nothing about Q); when
    the short average of nu^2 / E (forgetting lam_rs) exceeds nis_high, or the short average of the
    score g is far from 0 for its information (ln Q is off: g_s^2 (1 + lam_rs) > drift^2 I_s
    (1 - lam_rs), g_s and I_s the short averages of g and of one sample's information, z > drift
    for a z-score of the average), the information forgets with lam_rs instead of lam_q, so that
    Q moves within about the short window after a step, at any T.
    A non-finite measurement (or sensitivity) is not used. With a fixed preset the state carries
    the packed Q and R and no sensitivities.
    """
    T, b = m.T, m.b_pos
    g0, g1 = 0.5 * T * T, T
    out = ad.copy()
    finite = np.isfinite(y)
    with np.errstate(all="ignore"):
        # R: second differences
        use = finite & (ad[..., AD_HIST] >= 2.0)
        mm = (y - 2.0 * ad[..., AD_Y1] + ad[..., AD_Y2] - T * T * ad[..., AD_U1]
              - b * (acc - ad[..., AD_U1]))
        w = settings.lam_r * ad[..., AD_M2_W] + 1.0
        m2 = ad[..., AD_M2] + (mm * mm - ad[..., AD_M2]) / w
        ws = settings.lam_rs * ad[..., AD_M2S_W] + 1.0
        m2s = ad[..., AD_M2S] + (mm * mm - ad[..., AD_M2S]) / ws
        share = np.where(ad[..., AD_NEW] >= 2.0, 6.0, np.where(ad[..., AD_NEW] >= 1.0, 5.0, 1.0))
        m2c = ad[..., AD_M2_C] + (share - ad[..., AD_M2_C]) / w
        new = np.minimum(ad[..., AD_NEW] + 1.0, 2.0)
        rise = m2s > settings.jump * ad[..., AD_M2]
        jump = (rise | (settings.jump * m2s < ad[..., AD_M2])) & (ad[..., AD_NEW] >= 2.0)
        # a rise from an average older than its short window (not the start, not again after a restart)
        up = rise & (ad[..., AD_M2_W] > 0.0) & (ad[..., AD_M2_W] * (1.0 - settings.lam_rs) >= 1.0)
        m2, w = np.where(jump, mm * mm, m2), np.where(jump, 1.0, w)
        m2s, ws = np.where(jump, mm * mm, m2s), np.where(jump, 1.0, ws)
        m2c, new = np.where(jump, np.where(up, 1.0, 6.0), m2c), np.where(jump, np.where(up, 1.0, 2.0), new)
        use &= np.isfinite(m2) & np.isfinite(m2s)
        for col, val in ((AD_M2, m2), (AD_M2_W, w), (AD_M2S, m2s), (AD_M2S_W, ws), (AD_M2_C, m2c), (AD_NEW, new)):
            out[..., col] = np.where(use, val, ad[..., col])
        restarted = use & jump
        out[..., AD_Y2] = np.where(finite, ad[..., AD_Y1], ad[..., AD_Y2])
        out[..., AD_Y1] = np.where(finite, y, ad[..., AD_Y1])
        out[..., AD_HIST] = np.where(finite, np.where(ad[..., AD_HIST] >= 1.0, 2.0, 1.0), 0.0)
        out[..., AD_U1] = acc
        if not settings.on:
            out[..., AD_LOG_Q] = np.log(m.Q)
            out[..., AD_R] = m.R
            out[..., AD_DX0:AD_INFO + 1] = 0.0
            out[..., AD_GRAD_S] = out[..., AD_INFO_S] = 0.0
            out[..., AD_H00:AD_J11 + 1] = 0.0
            out[..., AD_NIS] = 1.0
            return out
        m2 = out[..., AD_M2]
        r_min = np.array([settings.r_min_pos] * 3 + [settings.r_min_ang] * 3)
        r_new = _clip(np.maximum(m2 - T * T * T * T * m.Q / 2.0, m2 / 2.0) / out[..., AD_M2_C], r_min,
                      settings.r_max)
        out[..., AD_R] = np.where(out[..., AD_M2_W] > 0.0, r_new, ad[..., AD_R])
        young = out[..., AD_M2_W] * (1.0 - settings.lam_rs) < 1.0
        # Q: recursive maximum likelihood of ln Q, from at least lnq_wide after a restart of R's average
        lnq0 = np.where(restarted & (settings.lnq_wide > ad[..., AD_LOG_Q]), settings.lnq_wide, ad[..., AD_LOG_Q])
        q = m.Q
        dxp0, dxp1 = ad[..., AD_DX0] + T * ad[..., AD_DX1], ad[..., AD_DX1]
        e00, e01, e11 = ad[..., AD_DP00], ad[..., AD_DP01], ad[..., AD_DP11]
        d00 = e00 + 2.0 * T * e01 + T * T * e11 + g0 * g0 * q
        d01 = e01 + T * e11 + g0 * g1 * q
        d11 = e11 + g1 * g1 * q
        h00 = ad[..., AD_H00] + 2.0 * T * ad[..., AD_H01] + T * T * ad[..., AD_H11] + g0 * g0
        h01 = ad[..., AD_H01] + T * ad[..., AD_H11] + g0 * g1
        h11 = ad[..., AD_H11] + g1 * g1
        j00 = ad[..., AD_J00] + 2.0 * T * ad[..., AD_J01] + T * T * ad[..., AD_J11]
        j01 = ad[..., AD_J01] + T * ad[..., AD_J11]
        j11 = ad[..., AD_J11]
        k0, k1, v = Pp[..., 0, 0] / S, Pp[..., 0, 1] / S, nu
        ds, dnu = d00, -dxp0
        dk0, dk1 = (d00 - k0 * ds) / S, (d01 - k1 * ds) / S
        n0, n1 = dxp0 + dk0 * v + k0 * dnu, dxp1 + dk1 * v + k1 * dnu
        n00 = d00 - 2.0 * k0 * d00 + k0 * k0 * ds
        n01 = d01 - (k1 * d00 + k0 * d01) + k0 * k1 * ds
        n11 = d11 - 2.0 * k1 * d01 + k1 * k1 * ds
        e, de = q * h00 + (S - Pp[..., 0, 0]) * (1.0 + j00), q * h00
        e, de = np.where(e > 0.0, e, S), np.where(e > 0.0, de, ds)
        grad = -0.5 * ((1.0 - v * v / e) * de / e + 2.0 * v * dnu / e)
        ls = settings.lam_rs
        nis = ls * ad[..., AD_NIS] + (1.0 - ls) * (v * v / e)
        one = 0.5 * (de / e) * (de / e) + dnu * dnu / e
        grad_s = ls * ad[..., AD_GRAD_S] + (1.0 - ls) * grad
        info_s = ls * ad[..., AD_INFO_S] + (1.0 - ls) * one
        drift = grad_s * grad_s * (1.0 + ls) > settings.drift * settings.drift * info_s * (1.0 - ls)
        lam = np.where((nis > settings.nis_high) | drift, ls, settings.lam_q)
        info = lam * ad[..., AD_INFO] + one
        step = np.where(info > 0.0, grad / info, 0.0)
        step = np.where(v * v > settings.gate * S, settings.step, step)
        step = np.where(young, 0.0, step)
        a = 1.0 - k0
        m00, m01, m11 = a * a * h00, a * (h01 - k1 * h00), h11 - 2.0 * k1 * h01 + k1 * k1 * h00
        l00, l01 = a * a * j00 + k0 * k0, a * (j01 - k1 * j00) + k0 * k1
        l11 = j11 - 2.0 * k1 * j01 + k1 * k1 * j00 + k1 * k1
        ok = (finite & np.isfinite(step) & np.isfinite(info + nis + grad_s + info_s)
              & np.isfinite(n0 + n1 + n00 + n01 + n11 + m00 + m01 + m11 + l00 + l01 + l11))
        step = _clip(step, -settings.step, settings.step)
        lnq = np.where(ok, lnq0 + step, lnq0)
        out[..., AD_LOG_Q] = _clip(lnq, settings.lnq_min, settings.lnq_max)
        restart = ~np.isfinite(dxp0 + dxp1 + d00 + d01 + d11)
        predicted = [np.where(restart, 0.0, a) for a in (dxp0, dxp1, d00, d01, d11)]
        for col, new, old in zip((AD_DX0, AD_DX1, AD_DP00, AD_DP01, AD_DP11), (n0, n1, n00, n01, n11), predicted):
            out[..., col] = np.where(ok, new, old)
        restart = ~np.isfinite(h00 + h01 + h11 + j00 + j01 + j11)
        predicted = [np.where(restart, 0.0, a) for a in (h00, h01, h11, j00, j01, j11)]
        for col, new, old in zip((AD_H00, AD_H01, AD_H11, AD_J00, AD_J01, AD_J11), (m00, m01, m11, l00, l01, l11),
                                 predicted):
            out[..., col] = np.where(ok, new, old)
        out[..., AD_INFO] = np.where(ok, info, ad[..., AD_INFO])
        out[..., AD_NIS] = np.where(ok, nis, ad[..., AD_NIS])
        out[..., AD_GRAD_S] = np.where(ok, grad_s, ad[..., AD_GRAD_S])
        out[..., AD_INFO_S] = np.where(ok, info_s, ad[..., AD_INFO_S])
    return out


def floor(P: np.ndarray, ad: np.ndarray, settings: AdaptSettings) -> np.ndarray:
    """P(k|k) (..., 6, 2, 2) not let below Q H + R J, with ln Q, R, H and J of the estimator state ad
    after `adapt` (the next period's Q and R): P + the positive part of D = Q H + R J - P.

    Q H + R J is the error covariance of the gains the filter actually used had the present Q and R
    been the noise all along (Joseph form: linear in the noise for any gain). With Q and R held, P is
    that plus what is left of P(0), so D <= 0 and nothing changes; when R (or Q) rises, P rises with it
    at once instead of following over the filter's time constant. That is the case when the noise
    switches on: the measurements were fused with the old, small R, whose estimate restarts
    within a sample, and P stayed at what the old noise gives (the whole-run NEES target in
    docs/paper.md). The positive part of the symmetric 2 x 2 D: D when both eigenvalues are >= 0,
    else hi (D - lo I) / (hi - lo) (hi v v', v the unit eigenvector of the larger eigenvalue hi),
    so P + D+ >= P and >= Q H + R J. Fixed presets, a non-finite D: P unchanged.
    """
    if not (settings.on and settings.floor):
        return P
    with np.errstate(all="ignore"):
        q, r = np.exp(ad[..., AD_LOG_Q]), ad[..., AD_R]
        a = q * ad[..., AD_H00] + r * ad[..., AD_J00] - P[..., 0, 0]
        b = q * ad[..., AD_H01] + r * ad[..., AD_J01] - P[..., 0, 1]
        d = q * ad[..., AD_H11] + r * ad[..., AD_J11] - P[..., 1, 1]
        mean, half = 0.5 * (a + d), np.sqrt(0.25 * (a - d) * (a - d) + b * b)
        hi, lo = mean + half, mean - half
        g = hi / (hi - lo)
        both = lo >= 0.0
        fa, fb, fd = np.where(both, a, g * (a - lo)), np.where(both, b, g * b), np.where(both, d, g * (d - lo))
        keep = (hi > 0.0) & np.isfinite(fa + fb + fd)
        fa, fb, fd = np.where(keep, fa, 0.0), np.where(keep, fb, 0.0), np.where(keep, fd, 0.0)
    return _sym(P[..., 0, 0] + fa, P[..., 0, 1] + fb, P[..., 1, 1] + fd)


def _clip(v: np.ndarray, low: float, high: float) -> np.ndarray:
    """min(max(v, low), high) with a NaN becoming `high`, as kernels._clip."""
    return np.where(v >= low, np.where(v <= high, v, high), np.where(np.isnan(v), high, low))
