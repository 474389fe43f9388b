"""The compiled onboard loop: Eqs. 1-12 and one whole control period, for one vehicle or a batch.

This is the one implementation the drivers run (sitl.loop.step calls `step_one` or `step_batch`).
Written per vehicle on scalars and tiny arrays, compiled with numba (`@njit(cache=True)`); the
batch kernel loops over the batch axis and calls the same per-vehicle code, so run i of a batch
is bit-identical to a single run with the same draws. The numpy functions of sitl.plant, sitl.okf
and sitl.smc are the readable reference; tests/test_kernels.py pins these kernels to them.

Frame and units as in sitl.plant (paper frame, world z up): state x (12,) = [x, y, z, phi, theta,
psi, x', y', z', phi', theta', psi'] (m, rad, m/s, rad/s), input u (4,) = [u1 (N), u2, u3, u4
(N m)]. Filter xh (6, 2) = per DOF [position, velocity], P (6, 2, 2). Parameters arrive packed in
a float array `c` built by sitl.packing (indices below), once per parameter change.

Pure: no I/O, no clock, no random generator (the uniform draws in [0, 1) are passed in).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

JIT = {"cache": True, "error_model": "numpy", "nogil": True}
"""numpy's error model: x / 0 gives inf or NaN as in the reference, instead of raising."""

# ----- packed parameters: index of each entry of `c` (see sitl.packing.pack) ------------------------
(M, G, IX, IY, IZ, JR, B, L, D,
 K1_M, K2_M, K3_M, K4_IX, K5_IY, K6_IZ,  # drag over mass or inertia (Eqs. 1-2)
 A_X, A_Y, A_Z,  # (Iy - Iz) / Ix, (Iz - Ix) / Iy, (Ix - Iy) / Iz (Eq. 2)
 JR_IX, JR_IY,  # Jr / Ix, Jr / Iy (gyroscopic terms of Eq. 2)
 K3, K4, K5, K6,
 ROTOR_CLIP, GROUND, PERIOD, H_STEP, N_STEPS,
 FIXED, CZ, CPSI, EPS1, EPS2, EPS3, EPS4, ETA1, ETA2, ETA3, ETA4, W1, W2, W3, W4,
 SK1, SK2, SK5, SK6, C3, C4, C7, C8, TILT_MAX,
 B_POS, Q0) = range(55)
"""ETA3/ETA4 and W3/W4 are the effective reaching gains and boundary layers (the fixed form lowers
them, smc.attitude_gains); Q0..Q0+5 and R0..R0+5 are the filter's Q_i and R_i (Eqs. 9-10)."""
R0 = Q0 + 6
(AD_ON, AD_LAM_Q, AD_LAM_R, AD_LAM_RS, AD_JUMP, AD_GATE, AD_NIS_HIGH, AD_STEP, AD_LNQ_MIN, AD_LNQ_MAX,
 AD_R_MIN_POS, AD_R_MIN_ANG, AD_R_MAX, AD_DRIFT, AD_LNQ_WIDE, AD_FLOOR) = range(R0 + 6, R0 + 22)
"""The adaptive preset's settings (sitl.okf.AdaptSettings, in that order): on (1.0 / 0.0), the
forgetting factors 1 - T / window of Q, of R and of R's short average, the restart ratio, the NIS
gate, the short-average NIS above which Q's information forgets fast, the largest step of ln Q, ln Q's floor and ceiling, R's floors (positions, angles) and ceiling, the drift score above which
Q's information forgets fast, the ln Q that a restart of R's average raises ln Q to at least, and
the covariance floor P >= Q H + R J (1.0 / 0.0)."""
N_PACKED = AD_FLOOR + 1

# ----- the adaptive noise estimator's state: columns of `ad` (6, N_AD), one row per DOF -----------
(AD_LOG_Q, AD_R, AD_M2, AD_M2_W, AD_M2S, AD_M2S_W, AD_Y1, AD_Y2, AD_U1, AD_HIST,
 AD_DX0, AD_DX1, AD_DP00, AD_DP01, AD_DP11, AD_INFO, AD_NIS, AD_GRAD_S, AD_INFO_S,
 AD_H00, AD_H01, AD_H11, AD_J00, AD_J01, AD_J11, AD_M2_C, AD_NEW) = range(27)
N_AD = 27
"""ln Q and R the filter uses next period; the long and short weighted averages of the squared
second difference m^2 and their weight sums; y(k-1), y(k-2), u(k-2) and how many of the last
measurements were finite (0..2); d x(k|k) / d ln Q, d P(k|k) / d ln Q (p00, p01, p11); the
Fisher information of ln Q with forgetting; the short averages of nu^2 / E, of the score of ln Q
and of its one-sample information; H = d P(k|k) / d Q and J = d P(k|k) / d R at the gains the
filter used (p00, p01, p11), for the innovation variance E (see sitl.okf.adapt); the weighted
average of E[m^2] / R over the samples in m^2's average (6, less just after an upward restart)
and how many samples followed the last upward restart (0..2, 2 for "all of them new")."""

# ----- the plant, Eqs. 1-3 -----------------------------------------------------------------------


@njit(**JIT)
def _not_below_zero(v):
    """np.maximum(v, 0.0) on a scalar: NaN stays NaN."""
    return 0.0 if v < 0.0 else v


@njit(**JIT)
def applied_input(u, c, delivered, omega):
    """Inverse of Eq. 3, clipped at 0, and the input the rotors deliver (see plant.applied_input).

    Writes delivered (4,) = u (ideal) or M Omega^2 (clip), omega (4,) = rotor speeds (rad/s).
    """
    b, bl2 = c[B], 2.0 * c[B] * c[L]
    common_13 = (u[0] / b + u[3] / c[D]) / 4.0
    common_24 = (u[0] / b - u[3] / c[D]) / 4.0
    w0 = _not_below_zero(common_13 - u[2] / bl2)  # Omega_1^2
    w1 = _not_below_zero(common_24 - u[1] / bl2)  # Omega_2^2
    w2 = _not_below_zero(common_13 + u[2] / bl2)  # Omega_3^2
    w3 = _not_below_zero(common_24 + u[1] / bl2)  # Omega_4^2
    if c[ROTOR_CLIP] != 0.0:  # Eq. 3 forwards: u = M Omega^2
        bl, d = c[B] * c[L], c[D]
        delivered[0] = b * w0 + b * w1 + b * w2 + b * w3
        delivered[1] = 0.0 * w0 + (-bl) * w1 + 0.0 * w2 + bl * w3
        delivered[2] = (-bl) * w0 + 0.0 * w1 + bl * w2 + 0.0 * w3
        delivered[3] = d * w0 + (-d) * w1 + d * w2 + (-d) * w3
    else:
        for i in range(4):
            delivered[i] = u[i]
    omega[0], omega[1], omega[2], omega[3] = math.sqrt(w0), math.sqrt(w1), math.sqrt(w2), math.sqrt(w3)


@njit(**JIT)
def input_terms(u, omega, c, terms):
    """The parts of Eqs. 1-2 held over a period: [u1/m, u2/Ix, u3/Iy, u4/Iz, Jr/Ix Omega_r, Jr/Iy Omega_r]."""
    omega_r = omega[0] - omega[1] + omega[2] - omega[3]  # Omega_r, Sec. 2
    terms[0] = u[0] / c[M]
    terms[1] = u[1] / c[IX]
    terms[2] = u[2] / c[IY]
    terms[3] = u[3] / c[IZ]
    terms[4] = c[JR_IX] * omega_r
    terms[5] = c[JR_IY] * omega_r


@njit(**JIT)
def accelerations(x, terms, c, out):
    """Eqs. 1-2: out (6,) = [x'', y'', z'', phi'', theta'', psi''] of state x under `terms`."""
    accelerations_at(x, math.cos(x[3]), math.sin(x[3]), math.cos(x[4]), math.sin(x[4]), math.cos(x[5]),
                     math.sin(x[5]), terms, c, out)


@njit(**JIT)
def angles_trig(x, out):
    """out (6,) = [cos phi, sin phi, cos theta, sin theta, cos psi, sin psi] of the state (or estimate) x (12,)."""
    out[0], out[1] = math.cos(x[3]), math.sin(x[3])
    out[2], out[3] = math.cos(x[4]), math.sin(x[4])
    out[4], out[5] = math.cos(x[5]), math.sin(x[5])


@njit(**JIT)
def accelerations_at(x, cphi, sphi, cth, sth, cpsi, spsi, terms, c, out):
    """accelerations with the cosines and sines of x's angles given (computed once, used twice)."""
    phid, thetad, psid = x[9], x[10], x[11]
    thrust_m = terms[0]
    out[0] = (cphi * sth * cpsi + sphi * spsi) * thrust_m - c[K1_M] * x[6]  # Eq. 1
    out[1] = (cphi * sth * spsi - sphi * cpsi) * thrust_m - c[K2_M] * x[7]  # Eq. 1
    out[2] = cphi * cth * thrust_m - c[G] - c[K3_M] * x[8]  # Eq. 1
    out[3] = thetad * psid * c[A_X] + terms[4] * thetad + terms[1] - c[K4_IX] * phid  # Eq. 2
    out[4] = phid * psid * c[A_Y] - terms[5] * phid + terms[2] - c[K5_IY] * thetad  # Eq. 2
    out[5] = phid * thetad * c[A_Z] + terms[3] - c[K6_IZ] * psid  # Eq. 2


@njit(**JIT)
def _derivative(x, terms, w, c, acc, out):
    """x' (12,) = [x[6:12], Eqs. 1-2 + w]; `acc` (6,) is scratch."""
    accelerations(x, terms, c, acc)
    for i in range(6):
        out[i] = x[6 + i]
        out[6 + i] = acc[i] + w[i]


@njit(**JIT)
def ground_contact(x):
    """In place: a state on or below z = 0 moving down rests there (see plant.ground_contact)."""
    if x[2] <= 0.0 and x[8] <= 0.0:
        x[2] = 0.0
        x[3] = 0.0
        x[4] = 0.0
        for i in range(6, 12):
            x[i] = 0.0


@njit(**JIT)
def rk4(x, terms, w, c, out, k1, k2, k3, k4, xs, acc, acc0):
    """Classical RK4 over one period, N_STEPS equal steps H_STEP, u and w held (plant.rk4).

    k1..k4, xs (12,) and acc (6,) are scratch: the stages, the stage state, the accelerations
    (separate arrays, not rows of one: a view costs two atomic reference counts a call). acc0 (6,)
    receives Eqs. 1-2 at x itself without w (the first stage's accelerations).
    """
    n, h = int(c[N_STEPS]), c[H_STEP]
    half, sixth = 0.5 * h, h / 6.0
    for i in range(12):
        out[i] = x[i]
    for step in range(n):
        _derivative(out, terms, w, c, acc, k1)
        if step == 0:
            for i in range(6):
                acc0[i] = acc[i]
        for i in range(12):
            xs[i] = out[i] + half * k1[i]
        _derivative(xs, terms, w, c, acc, k2)
        for i in range(12):
            xs[i] = out[i] + half * k2[i]
        _derivative(xs, terms, w, c, acc, k3)
        for i in range(12):
            xs[i] = out[i] + h * k3[i]
        _derivative(xs, terms, w, c, acc, k4)
        for i in range(12):
            out[i] = out[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if c[GROUND] != 0.0:
            ground_contact(out)


# ----- the filter, Eqs. 8-12 ---------------------------------------------------------------------


@njit(**JIT)
def filter_noise(ad, c, Q, R):
    """The Q_i, R_i of this period: the adaptive estimates (ad) or the packed ones (okf.noise)."""
    for i in range(6):
        if c[AD_ON] != 0.0:
            Q[i], R[i] = math.exp(ad[i, AD_LOG_Q]), ad[i, AD_R]
        else:
            Q[i], R[i] = c[Q0 + i], c[R0 + i]


@njit(**JIT)
def okf_predict(xh, P, acc, c, Q, xp, Pp):
    """Eqs. 8-9 per DOF: x(k|k-1) = A x + B u, P(k|k-1) = A P A' + G Q G' (okf.predict)."""
    T = c[PERIOD]
    g0, g1 = 0.5 * T * T, T
    for i in range(6):
        pos, vel, a, q = xh[i, 0], xh[i, 1], acc[i], Q[i]
        xp[i, 0] = pos + T * vel + c[B_POS] * a  # Eq. 8
        xp[i, 1] = vel + T * a
        p00, p01, p11 = P[i, 0, 0], P[i, 0, 1], P[i, 1, 1]
        a00 = p00 + 2.0 * T * p01 + T * T * p11 + g0 * g0 * q  # Eq. 9
        a01 = p01 + T * p11 + g0 * g1 * q
        a11 = p11 + g1 * g1 * q
        Pp[i, 0, 0], Pp[i, 0, 1], Pp[i, 1, 0], Pp[i, 1, 1] = a00, a01, a01, a11


@njit(**JIT)
def okf_update(xp, Pp, y, R, xh, P, nu, S):
    """Eqs. 10-12, Joseph form, per DOF (okf.update). A non-finite y_i is not fused: DOF i keeps
    its prediction and nu_i is NaN."""
    for i in range(6):
        p00, p01, p11, r = Pp[i, 0, 0], Pp[i, 0, 1], Pp[i, 1, 1], R[i]
        s = p00 + r  # C P C' + R
        k0, k1 = p00 / s, p01 / s  # Eq. 10
        S[i] = s
        if math.isfinite(y[i]):
            v = y[i] - xp[i, 0]
            xh[i, 0] = xp[i, 0] + k0 * v  # Eq. 11
            xh[i, 1] = xp[i, 1] + k1 * v
            a = 1 - k0  # Eq. 12, Joseph form: (I - K C) P (I - K C)' + K R K'
            j00 = a * a * p00 + k0 * k0 * r
            j01 = a * (p01 - k1 * p00) + k0 * k1 * r
            j11 = p11 - 2.0 * k1 * p01 + k1 * k1 * p00 + k1 * k1 * r
            P[i, 0, 0], P[i, 0, 1], P[i, 1, 0], P[i, 1, 1] = j00, j01, j01, j11
            nu[i] = v
        else:
            xh[i, 0], xh[i, 1] = xp[i, 0] + k0 * 0.0, xp[i, 1] + k1 * 0.0
            P[i, 0, 0], P[i, 0, 1], P[i, 1, 0], P[i, 1, 1] = p00, p01, Pp[i, 1, 0], p11
            nu[i] = np.nan


@njit(**JIT)
def _clip(v, low, high):
    """min(max(v, low), high): a NaN becomes `high` (never NaN out)."""
    if v >= low:
        return v if v <= high else high
    return low if v < low else high


@njit(**JIT)
def okf_adapt(ad, Pp, S, nu, y, acc, c, Q, ad_out):
    """The adaptive preset's noise estimates for the next period, per DOF (okf.adapt).

    Pp, S, nu: this period's prior covariance, innovation variance and innovation; y the
    measurement, acc the filter's input u(k-1), Q the process variance used this period.
    """
    T, b = c[PERIOD], c[B_POS]
    g0, g1 = 0.5 * T * T, T
    for i in range(6):
        for j in range(N_AD):
            ad_out[i, j] = ad[i, j]
        finite = math.isfinite(y[i])
        restarted = False
        # R: covariance matching of the second difference m = y(k) - 2 y(k-1) + y(k-2) - model input
        if finite and ad[i, AD_HIST] >= 2.0:
            m = y[i] - 2.0 * ad[i, AD_Y1] + ad[i, AD_Y2] - T * T * ad[i, AD_U1] - b * (acc[i] - ad[i, AD_U1])
            w = c[AD_LAM_R] * ad[i, AD_M2_W] + 1.0
            m2 = ad[i, AD_M2] + (m * m - ad[i, AD_M2]) / w
            ws = c[AD_LAM_RS] * ad[i, AD_M2S_W] + 1.0
            m2s = ad[i, AD_M2S] + (m * m - ad[i, AD_M2S]) / ws
            # E[m^2] / R of this sample: 6, or 1 and 5 for the first two after a rise (y(k-1), y(k-2) were
            # measured under the old, smaller noise); no restart on those two (an average of one or two
            # samples, and a restart picked by a large m^2 would make R too large)
            share = 6.0 if ad[i, AD_NEW] >= 2.0 else (5.0 if ad[i, AD_NEW] >= 1.0 else 1.0)
            m2c = ad[i, AD_M2_C] + (share - ad[i, AD_M2_C]) / w
            new = min(ad[i, AD_NEW] + 1.0, 2.0)
            moved = m2s > c[AD_JUMP] * ad[i, AD_M2] or c[AD_JUMP] * m2s < ad[i, AD_M2]
            if moved and ad[i, AD_NEW] >= 2.0:  # moved (not within two samples of a rise): restart at m^2
                # a rise from an average older than its short window (not the start, not again after a
                # restart: a restart picked by one large m^2 is no rise at this sample)
                up = (m2s > c[AD_JUMP] * ad[i, AD_M2] and ad[i, AD_M2_W] > 0.0
                      and ad[i, AD_M2_W] * (1.0 - c[AD_LAM_RS]) >= 1.0)
                m2 = m2s = m * m
                w = ws = 1.0
                m2c, new = (1.0, 1.0) if up else (6.0, 2.0)
                restarted = True
            if math.isfinite(m2) and math.isfinite(m2s):
                ad_out[i, AD_M2], ad_out[i, AD_M2_W], ad_out[i, AD_M2S], ad_out[i, AD_M2S_W] = m2, w, m2s, ws
                ad_out[i, AD_M2_C], ad_out[i, AD_NEW] = m2c, new
            else:
                restarted = False
        if finite:
            ad_out[i, AD_Y2], ad_out[i, AD_Y1] = ad[i, AD_Y1], y[i]
            ad_out[i, AD_HIST] = 2.0 if ad[i, AD_HIST] >= 1.0 else 1.0
        else:
            ad_out[i, AD_HIST] = 0.0
        ad_out[i, AD_U1] = acc[i]
        if c[AD_ON] == 0.0:  # a fixed preset: carry its Q, R, no sensitivities
            ad_out[i, AD_LOG_Q], ad_out[i, AD_R] = math.log(c[Q0 + i]), c[R0 + i]
            for j in (AD_DX0, AD_DX1, AD_DP00, AD_DP01, AD_DP11, AD_INFO, AD_GRAD_S, AD_INFO_S,
                      AD_H00, AD_H01, AD_H11, AD_J00, AD_J01, AD_J11):
                ad_out[i, j] = 0.0
            ad_out[i, AD_NIS] = 1.0
            continue
        if ad_out[i, AD_M2_W] > 0.0:
            m2 = ad_out[i, AD_M2]
            r_min = c[AD_R_MIN_POS] if i < 3 else c[AD_R_MIN_ANG]
            r = max(m2 - T * T * T * T * Q[i] / 2.0, m2 / 2.0) / ad_out[i, AD_M2_C]
            ad_out[i, AD_R] = _clip(r, r_min, c[AD_R_MAX])
        # R's average younger than its short window (start, restart): Q holds, R is not known yet
        young = ad_out[i, AD_M2_W] * (1.0 - c[AD_LAM_RS]) < 1.0
        # Q: recursive maximum likelihood of ln Q (Gauss-Newton on the innovations' likelihood)
        q, s = Q[i], S[i]
        lnq0 = ad[i, AD_LOG_Q]  # a restart of R's average (the noise changed): Q is not known either
        if restarted and c[AD_LNQ_WIDE] > lnq0:
            lnq0 = c[AD_LNQ_WIDE]
        dxp0, dxp1 = ad[i, AD_DX0] + T * ad[i, AD_DX1], ad[i, AD_DX1]  # d x(k|k-1) / d ln Q
        e00, e01, e11 = ad[i, AD_DP00], ad[i, AD_DP01], ad[i, AD_DP11]
        d00 = e00 + 2.0 * T * e01 + T * T * e11 + g0 * g0 * q  # d P(k|k-1) / d ln Q
        d01 = e01 + T * e11 + g0 * g1 * q
        d11 = e11 + g1 * g1 * q
        # the prior's responses to a constant Q and R over the whole history, at the gains used
        h00 = ad[i, AD_H00] + 2.0 * T * ad[i, AD_H01] + T * T * ad[i, AD_H11] + g0 * g0  # A H A' + G G'
        h01 = ad[i, AD_H01] + T * ad[i, AD_H11] + g0 * g1
        h11 = ad[i, AD_H11] + g1 * g1
        j00 = ad[i, AD_J00] + 2.0 * T * ad[i, AD_J01] + T * T * ad[i, AD_J11]  # A J A'
        j01 = ad[i, AD_J01] + T * ad[i, AD_J11]
        j11 = ad[i, AD_J11]
        if finite:
            k0, k1, v = Pp[i, 0, 0] / s, Pp[i, 0, 1] / s, nu[i]
            ds, dnu = d00, -dxp0
            dk0, dk1 = (d00 - k0 * ds) / s, (d01 - k1 * ds) / s
            n0, n1 = dxp0 + dk0 * v + k0 * dnu, dxp1 + dk1 * v + k1 * dnu
            n00 = d00 - 2.0 * k0 * d00 + k0 * k0 * ds
            n01 = d01 - (k1 * d00 + k0 * d01) + k0 * k1 * ds
            n11 = d11 - 2.0 * k1 * d01 + k1 * k1 * ds
            # E: the innovation variance if Q and R had been the present ones all along (S lags)
            e, de = q * h00 + (s - Pp[i, 0, 0]) * (1.0 + j00), q * h00
            if not e > 0.0:
                e, de = s, ds
            grad = -0.5 * ((1.0 - v * v / e) * de / e + 2.0 * v * dnu / e)
            ls = c[AD_LAM_RS]
            nis = ls * ad[i, AD_NIS] + (1.0 - ls) * (v * v / e)
            one = 0.5 * (de / e) * (de / e) + dnu * dnu / e  # this sample's information
            grad_s = ls * ad[i, AD_GRAD_S] + (1.0 - ls) * grad
            info_s = ls * ad[i, AD_INFO_S] + (1.0 - ls) * one
            drift = grad_s * grad_s * (1.0 + ls) > c[AD_DRIFT] * c[AD_DRIFT] * info_s * (1.0 - ls)
            lam = ls if nis > c[AD_NIS_HIGH] or drift else c[AD_LAM_Q]  # S too small, or ln Q off: forget fast
            info = lam * ad[i, AD_INFO] + one
            step = grad / info if info > 0.0 else 0.0
            if v * v > c[AD_GATE] * s:  # far outside what the model allows: Q is too small
                step = c[AD_STEP]
            if young:
                step = 0.0
            a = 1.0 - k0  # H, J posterior: (I - K C) H (I - K C)', (I - K C) J (I - K C)' + K K'
            m00, m01, m11 = a * a * h00, a * (h01 - k1 * h00), h11 - 2.0 * k1 * h01 + k1 * k1 * h00
            l00, l01 = a * a * j00 + k0 * k0, a * (j01 - k1 * j00) + k0 * k1
            l11 = j11 - 2.0 * k1 * j01 + k1 * k1 * j00 + k1 * k1
            if (math.isfinite(step) and math.isfinite(info + nis + grad_s + info_s)
                    and math.isfinite(n0 + n1 + n00 + n01 + n11 + m00 + m01 + m11 + l00 + l01 + l11)):
                step = _clip(step, -c[AD_STEP], c[AD_STEP])
                ad_out[i, AD_H00], ad_out[i, AD_H01], ad_out[i, AD_H11] = m00, m01, m11
                ad_out[i, AD_J00], ad_out[i, AD_J01], ad_out[i, AD_J11] = l00, l01, l11
                ad_out[i, AD_LOG_Q] = _clip(lnq0 + step, c[AD_LNQ_MIN], c[AD_LNQ_MAX])
                ad_out[i, AD_DX0], ad_out[i, AD_DX1] = n0, n1
                ad_out[i, AD_DP00], ad_out[i, AD_DP01], ad_out[i, AD_DP11] = n00, n01, n11
                ad_out[i, AD_INFO], ad_out[i, AD_NIS] = info, nis
                ad_out[i, AD_GRAD_S], ad_out[i, AD_INFO_S] = grad_s, info_s
                continue
        if not math.isfinite(dxp0 + dxp1 + d00 + d01 + d11):  # a non-finite sensitivity restarts it
            dxp0 = dxp1 = d00 = d01 = d11 = 0.0
        if not math.isfinite(h00 + h01 + h11 + j00 + j01 + j11):
            h00 = h01 = h11 = j00 = j01 = j11 = 0.0
        ad_out[i, AD_H00], ad_out[i, AD_H01], ad_out[i, AD_H11] = h00, h01, h11
        ad_out[i, AD_J00], ad_out[i, AD_J01], ad_out[i, AD_J11] = j00, j01, j11
        ad_out[i, AD_DX0], ad_out[i, AD_DX1] = dxp0, dxp1  # not fused (or not finite): predicted only
        ad_out[i, AD_DP00], ad_out[i, AD_DP01], ad_out[i, AD_DP11] = d00, d01, d11
        ad_out[i, AD_LOG_Q] = _clip(lnq0, c[AD_LNQ_MIN], c[AD_LNQ_MAX])


@njit(**JIT)
def okf_floor(P, ad, c):
    """In place, per DOF: P(k|k) += the positive part of (Q H + R J - P(k|k)), with the Q, R, H, J
    of the estimator state ad after okf_adapt (okf.floor). Adaptive preset only."""
    if c[AD_ON] == 0.0 or c[AD_FLOOR] == 0.0:
        return
    for i in range(6):
        q, r = math.exp(ad[i, AD_LOG_Q]), ad[i, AD_R]
        # D = Q H + R J - P; its positive part: D (both eigenvalues >= 0), or hi v v' (v hi's unit eigenvector)
        a = q * ad[i, AD_H00] + r * ad[i, AD_J00] - P[i, 0, 0]
        b = q * ad[i, AD_H01] + r * ad[i, AD_J01] - P[i, 0, 1]
        d = q * ad[i, AD_H11] + r * ad[i, AD_J11] - P[i, 1, 1]
        mean, half = 0.5 * (a + d), math.sqrt(0.25 * (a - d) * (a - d) + b * b)
        hi, lo = mean + half, mean - half
        if not hi > 0.0:
            continue
        if lo >= 0.0:
            fa, fb, fd = a, b, d
        else:
            g = hi / (hi - lo)  # hi times the projector (D - lo I) / (hi - lo) on hi's eigenvector
            fa, fb, fd = g * (a - lo), g * b, g * (d - lo)
        if math.isfinite(fa + fb + fd):
            P[i, 0, 0] += fa
            P[i, 0, 1] += fb
            P[i, 1, 0] += fb
            P[i, 1, 1] += fd


# ----- the controller, Eq. 4 ---------------------------------------------------------------------


@njit(**JIT)
def _switch(s, width, fixed):
    """sgn(s) (paper) or sat(s / width) (fixed); NaN stays NaN."""
    if fixed:
        v = s / width
        return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else (0.0 if s == 0.0 else s))


@njit(**JIT)
def _limit_tilt(q, dq, q_max):
    """Saturate the x/y part of s3 or s4 at q_max (smc._limit_tilt)."""
    if abs(q) > q_max:
        return (1.0 if q > 0.0 else -1.0) * q_max, 0.0
    return q, dq


@njit(**JIT)
def control(est, trig, ref_pos, ref_vel, ref_acc, omega_prev, c, u, s, terms, acc, now):
    """Eq. 4 from the estimate est (12,): writes u (4,) and s (4,) = [s1, s2, s3, s4] (smc.control).

    trig (6,): angles_trig(est). terms (6,), acc (6,) and now (4,) are scratch (the input terms, the
    accelerations of Eq. 1 at u1(k) and that input).
    """
    fixed = c[FIXED] != 0.0
    m, g, Ix, Iy, Iz, Jr = c[M], c[G], c[IX], c[IY], c[IZ], c[JR]
    phid, thetad, psid = est[9], est[10], est[11]
    e3, e4, e5 = ref_pos[3] - est[3], ref_pos[4] - est[4], ref_pos[5] - est[5]  # (q_d - q)
    ed2, ed3, ed4, ed5 = ref_vel[2] - est[8], ref_vel[3] - est[9], ref_vel[4] - est[10], ref_vel[5] - est[11]
    omega_r = omega_prev[0] - omega_prev[1] + omega_prev[2] - omega_prev[3]

    # altitude, Eq. 4 u1 with d1 = K3 z'
    s1 = c[CZ] * (ref_pos[2] - est[2]) + ed2
    u1 = (m * (c[CZ] * ed2 + ref_acc[2] + g + c[EPS1] * _switch(s1, c[W1], fixed) + c[ETA1] * s1)
          + c[K3] * est[8]) / (trig[0] * trig[2])  # cos phi cos theta
    if fixed:
        u1 = _not_below_zero(u1)

    # yaw, Eq. 4 u4 with d2 = -phi' theta' (Ix - Iy) + K6 psi'
    s2 = c[CPSI] * e5 + ed5
    u4 = (Iz * (c[CPSI] * ed5 + ref_acc[5] + c[EPS2] * _switch(s2, c[W2], fixed) + c[ETA2] * s2)
          - phid * thetad * (Ix - Iy) + c[K6] * psid)

    # x and y accelerations the estimate implies with u1(k) (Eq. 1), for the c1 x'' and c5 y'' terms
    now[0], now[1], now[2], now[3] = u1, 0.0, 0.0, u4
    input_terms(now, omega_prev, c, terms)
    accelerations_at(est, trig[0], trig[1], trig[2], trig[3], trig[4], trig[5], terms, c, acc)
    ex, ey = ref_pos[0] - est[0], ref_pos[1] - est[1]
    exd, eyd = ref_vel[0] - est[6], ref_vel[1] - est[7]
    exa, eya = ref_acc[0] - acc[0], ref_acc[1] - acc[1]  # (x_d'' - x''), (y_d'' - y'')
    if fixed:  # errors in the heading frame
        cpsi, spsi = trig[4], trig[5]
        ex, ey = cpsi * ex + spsi * ey, -spsi * ex + cpsi * ey
        exd, eyd = cpsi * exd + spsi * eyd, -spsi * exd + cpsi * eyd
        exa, eya = cpsi * exa + spsi * eya, -spsi * exa + cpsi * eya
        heading = 1.0
        thrust = u1 if u1 > 1e-6 else 1e-6
    else:
        heading = trig[4]
        thrust = u1
    cos_phi = trig[0]
    c1 = c[SK1] * m / (thrust * cos_phi * heading)  # Table 2
    c2 = c[SK2] * m / (thrust * cos_phi * heading)
    c5 = -c[SK5] * m / (thrust * heading)
    c6 = -c[SK6] * m / (thrust * heading)

    # pitch / x: q3 = c1 (x_d' - x') + c2 (x_d - x), its derivative dq3
    q3, dq3 = c1 * exd + c2 * ex, c1 * exa + c2 * exd
    q4, dq4 = c5 * eyd + c6 * ey, c5 * eya + c6 * eyd
    if fixed:
        q3, dq3 = _limit_tilt(q3, dq3, c[C4] * c[TILT_MAX])
        q4, dq4 = _limit_tilt(q4, dq4, c[C8] * c[TILT_MAX])
    s3 = q3 + c[C3] * ed4 + c[C4] * e4
    u3 = (Iy / c[C3] * (dq3 + c[C3] * ref_acc[4] + c[C4] * ed4 + c[EPS3] * _switch(s3, c[W3], fixed)
                        + c[ETA3] * s3)
          - phid * psid * (Iz - Ix) + Jr * phid * omega_r + c[K5] * thetad)  # d3 (+ K5 theta')
    s4 = q4 + c[C7] * ed3 + c[C8] * e3
    u2 = (Ix / c[C7] * (dq4 + c[C7] * ref_acc[3] + c[C8] * ed3 + c[EPS4] * _switch(s4, c[W4], fixed)
                        + c[ETA4] * s4)
          - thetad * psid * (Iy - Iz) - Jr * thetad * omega_r + c[K4] * phid)  # d4 corrected
    u[0], u[1], u[2], u[3] = u1, u2, u3, u4
    s[0], s[1], s[2], s[3] = s1, s2, s3, s4


# ----- one control period ------------------------------------------------------------------------


@njit(**JIT)
def scratch():
    """The scratch arrays of vehicle_period, in its order (k1 .. Pp)."""
    return (np.empty(12), np.empty(12), np.empty(12), np.empty(12), np.empty(12), np.empty(6), np.empty(6),
            np.empty(6), np.empty(6), np.empty(6), np.empty(6), np.empty(4), np.empty(4), np.empty(6), np.empty(6),
            np.empty((6, 2)), np.empty((6, 2, 2)))


@njit(**JIT)
def vehicle_period(x, xh, P, acc_cmd, omega, ad, ref_pos, ref_vel, ref_acc, armed, draws, on, amp_pos, amp_ang,
                   amp_acc, c, x_out, xh_out, P_out, acc_out, omega_out, ad_out, y, est, nu, S, u, s, truth_acc,
                   k1, k2, k3, k4, xs, rk_acc, Q, R, trig, c_terms, c_acc, now, delivered, terms, w, xp, Pp):
    """One period of one vehicle: sense -> estimate -> control -> integrate (see sitl.loop.step).

    draws (12,): uniform draws in [0, 1), the first six for the measurement, the last six for
    the process noise; on: 1.0 once the noise is on, else 0.0; amp_*: their half-widths.
    ad (6, N_AD): the adaptive noise estimator's state (the columns AD_* above).
    Writes the next state (x_out, xh_out, P_out, acc_out, omega_out, ad_out) and this period's record
    (y, est, nu, S, u, s, truth_acc = Eqs. 1-2 on the truth with the delivered input, without w).
    k1 .. Pp are scratch (scratch() makes them: separate arrays, as a view of one would cost two
    atomic reference counts a period). Returns True when the controller's
    command was not finite.
    """
    for i in range(6):  # sense, Eq. 6: y = C x + v, v uniform on [-a, a]
        amp = (amp_pos if i < 3 else amp_ang) * on
        y[i] = x[i] + amp * (-1.0 + 2.0 * draws[i])
    filter_noise(ad, c, Q, R)
    okf_predict(xh, P, acc_cmd, c, Q, xp, Pp)  # estimate, Eqs. 8-9
    okf_update(xp, Pp, y, R, xh_out, P_out, nu, S)  # Eqs. 10-12
    okf_adapt(ad, Pp, S, nu, y, acc_cmd, c, Q, ad_out)  # the adaptive preset's Q, R for the next period
    okf_floor(P_out, ad_out, c)  # P not below what the present Q and R give at the gains used
    if c[GROUND] != 0.0 and xh_out[2, 0] < 0.0:  # never below the ground, never sinking there
        xh_out[2, 0] = 0.0
        xh_out[2, 1] = _not_below_zero(xh_out[2, 1])
    for i in range(6):
        est[i], est[6 + i] = xh_out[i, 0], xh_out[i, 1]
    angles_trig(est, trig)  # of the estimate's angles: for the controller and the filter's next input

    control(est, trig, ref_pos, ref_vel, ref_acc, omega, c, u, s, c_terms, c_acc, now)  # Eq. 4
    bad = False
    for i in range(4):
        if not math.isfinite(u[i]):
            bad = True
    if bad or not armed:  # a non-finite command becomes zero thrust
        for i in range(4):
            u[i] = 0.0

    applied_input(u, c, delivered, omega_out)
    input_terms(delivered, omega_out, c, terms)
    for i in range(6):
        w[i] = amp_acc * on * (-1.0 + 2.0 * draws[6 + i])
    rk4(x, terms, w, c, x_out, k1, k2, k3, k4, xs, rk_acc, truth_acc)  # integrate; truth_acc: Eqs. 1-2 at x

    accelerations_at(est, trig[0], trig[1], trig[2], trig[3], trig[4], trig[5], terms, c, acc_out)  # u(k)
    for i in range(6):
        if not math.isfinite(acc_out[i]):
            acc_out[i] = 0.0
    if c[GROUND] != 0.0 and est[2] <= 0.02 and acc_out[2] < 0.0:  # the ground holds it
        for i in range(6):
            acc_out[i] = 0.0
    return bad


@njit(**JIT)
def noise_of(ad, q, r):
    """Q = exp(ln Q) and R held in the estimator states ad (n, 6, N_AD), into q, r (n, 6)."""
    for i in range(ad.shape[0]):
        for j in range(6):
            q[i, j] = math.exp(ad[i, j, AD_LOG_Q])
            r[i, j] = ad[i, j, AD_R]


@njit(**JIT)
def noise_of_one(ad, q, r):
    """noise_of for one estimator state ad (6, N_AD) into q, r (6,)."""
    for j in range(6):
        q[j] = math.exp(ad[j, AD_LOG_Q])
        r[j] = ad[j, AD_R]


@njit(**JIT)
def step_one(x, xh, P, acc_cmd, omega, ad, ref_pos, ref_vel, ref_acc, armed, draws, on, amp_pos, amp_ang,
             amp_acc, c, x_out, xh_out, P_out, acc_out, omega_out, ad_out, y, est, nu, S, u, s, truth_acc, q, r,
             truth):
    """vehicle_period for one vehicle (arrays without a batch axis), then the Q, R (6,) it holds
    for the next period into q, r (noise_of_one); truth (12,) receives a copy of x (x itself
    when the caller keeps x as the record's truth)."""
    for i in range(12):
        truth[i] = x[i]
    bad = vehicle_period(x, xh, P, acc_cmd, omega, ad, ref_pos, ref_vel, ref_acc, armed, draws, on, amp_pos,
                         amp_ang, amp_acc, c, x_out, xh_out, P_out, acc_out, omega_out, ad_out, y, est, nu, S,
                         u, s, truth_acc, *scratch())
    noise_of_one(ad_out, q, r)
    return bad


@njit(**JIT)
def step_batch(x, xh, P, acc_cmd, omega, ad, ref_pos, ref_vel, ref_acc, armed, draws, on, amp_pos, amp_ang,
               amp_acc, c, x_out, xh_out, P_out, acc_out, omega_out, ad_out, y, est, nu, S, u, s, truth_acc, bad,
               truth):
    """vehicle_period for every row of a batch (the first axis of every array; armed (n,) bool);
    truth (n, 12) receives a copy of x (x itself when the caller keeps x as the truth)."""
    k1, k2, k3, k4, xs, rk_acc, Q, R, trig, c_terms, c_acc, now, delivered, terms, w, xp, Pp = scratch()
    for i in range(x.shape[0]):
        for j in range(12):
            truth[i, j] = x[i, j]
        bad[i] = vehicle_period(x[i], xh[i], P[i], acc_cmd[i], omega[i], ad[i], ref_pos[i], ref_vel[i],
                                ref_acc[i], armed[i], draws[i], on, amp_pos, amp_ang, amp_acc, c, x_out[i],
                                xh_out[i], P_out[i], acc_out[i], omega_out[i], ad_out[i], y[i], est[i], nu[i],
                                S[i], u[i], s[i], truth_acc[i], k1, k2, k3, k4, xs, rk_acc, Q, R, trig, c_terms, c_acc, now,
                                delivered, terms, w, xp, Pp)


@njit(**JIT)
def step_fleet(x, xh, P, acc_cmd, omega, ad, ref_pos, ref_vel, ref_acc, armed, draws, on, amp_pos, amp_ang,
               amp_acc, c, x_out, xh_out, P_out, acc_out, omega_out, ad_out, y, est, nu, S, u, s, truth_acc, bad):
    """vehicle_period for every row of a fleet: as step_batch, but every vehicle has its own noise
    (on, amp_pos, amp_ang, amp_acc: (n,)) and its own packed parameters (c: (n, N_PACKED))."""
    k1, k2, k3, k4, xs, rk_acc, Q, R, trig, c_terms, c_acc, now, delivered, terms, w, xp, Pp = scratch()
    for i in range(x.shape[0]):
        bad[i] = vehicle_period(x[i], xh[i], P[i], acc_cmd[i], omega[i], ad[i], ref_pos[i], ref_vel[i],
                                ref_acc[i], armed[i], draws[i], on[i], amp_pos[i], amp_ang[i], amp_acc[i], c[i],
                                x_out[i], xh_out[i], P_out[i], acc_out[i], omega_out[i], ad_out[i], y[i], est[i],
                                nu[i], S[i], u[i], s[i], truth_acc[i], k1, k2, k3, k4, xs, rk_acc, Q, R, trig, c_terms, c_acc, now,
                                delivered, terms, w, xp, Pp)


@njit(**JIT)
def run_periods(x, xh, P0, acc_cmd, omega, ad, fault, ref_pos, ref_vel, ref_acc, draws, on, amp_pos, amp_ang,
                amp_acc, c, k0, k1, truth, y, est, P, nu, S, u, s, q, r):
    """Periods k0..k1-1 of a batch that holds its reference, every vehicle through vehicle_period,
    each period's record written into the vehicle-major trace (n, K, ...): truth, y, est, P, nu, S,
    u, s, q, r (the rows of loop.Sample; the truth's accelerations are not kept).

    The state (x, xh, P0, acc_cmd, omega, ad: (n, ...); fault (n,) bool, sticky) is advanced in
    place. draws (n, (k1 - k0) 12): each vehicle's uniform draws of these periods in its stream's
    order (12 a period: six for the measurement, six for the process noise); on, amp_pos, amp_ang,
    amp_acc (K,): the noise of each period. One vehicle at a time runs the block's periods, in
    order, on its own draws: run i is a single run of its seed. Its state lives in two sets of
    small arrays between the periods, read from one and written to the other in turn (no array
    view or rebinding per period: each costs two atomic reference counts).
    """
    n = x.shape[0]
    xa, xha, Pa, acca, omegaa, ada = (np.empty(12), np.empty((6, 2)), np.empty((6, 2, 2)), np.empty(6), np.empty(4),
                                      np.empty((6, N_AD)))
    xb, xhb, Pb, accb, omegab, adb = (np.empty(12), np.empty((6, 2)), np.empty((6, 2, 2)), np.empty(6), np.empty(4),
                                      np.empty((6, N_AD)))
    rp, rv, ra, dr = np.empty(6), np.empty(6), np.empty(6), np.empty(12)
    yl, estl, nul, Sl, ul, sl, truth_acc, ql, rl = (np.empty(6), np.empty(12), np.empty(6), np.empty(6), np.empty(4),
                                                   np.empty(4), np.empty(6), np.empty(6), np.empty(6))
    st1, st2, st3, st4, xs, rk_acc, Q, R, trig, c_terms, c_acc, now, delivered, terms, w, xp, Pp = scratch()
    for i in range(n):
        xa[:] = x[i]
        xha[:] = xh[i]
        Pa[:] = P0[i]
        acca[:] = acc_cmd[i]
        omegaa[:] = omega[i]
        ada[:] = ad[i]
        rp[:] = ref_pos[i]
        rv[:] = ref_vel[i]
        ra[:] = ref_acc[i]
        di = draws[i]
        tr_truth, tr_y, tr_est, tr_P, tr_nu, tr_S = truth[i], y[i], est[i], P[i], nu[i], S[i]
        tr_u, tr_s, tr_q, tr_r = u[i], s[i], q[i], r[i]
        for k in range(k0, k1):
            j = (k - k0) * 12
            for m in range(12):
                dr[m] = di[j + m]
            if (k - k0) % 2 == 0:  # from the a arrays to the b arrays, or back
                bad = vehicle_period(xa, xha, Pa, acca, omegaa, ada, rp, rv, ra, True, dr, on[k], amp_pos[k],
                                     amp_ang[k], amp_acc[k], c, xb, xhb, Pb, accb, omegab, adb, yl, estl, nul, Sl, ul,
                                     sl, truth_acc, st1, st2, st3, st4, xs, rk_acc, Q, R, trig, c_terms, c_acc, now,
                                     delivered, terms, w, xp, Pp)
                noise_of_one(adb, ql, rl)
                _record(k, xa, Pb, yl, estl, nul, Sl, ul, sl, ql, rl, tr_truth, tr_y, tr_est, tr_P, tr_nu, tr_S, tr_u,
                        tr_s, tr_q, tr_r)
            else:
                bad = vehicle_period(xb, xhb, Pb, accb, omegab, adb, rp, rv, ra, True, dr, on[k], amp_pos[k],
                                     amp_ang[k], amp_acc[k], c, xa, xha, Pa, acca, omegaa, ada, yl, estl, nul, Sl, ul,
                                     sl, truth_acc, st1, st2, st3, st4, xs, rk_acc, Q, R, trig, c_terms, c_acc, now,
                                     delivered, terms, w, xp, Pp)
                noise_of_one(ada, ql, rl)
                _record(k, xb, Pa, yl, estl, nul, Sl, ul, sl, ql, rl, tr_truth, tr_y, tr_est, tr_P, tr_nu, tr_S, tr_u,
                        tr_s, tr_q, tr_r)
            if bad:
                fault[i] = True
        if (k1 - k0) % 2 == 1:  # the last period wrote the b arrays
            xa[:], xha[:], Pa[:], acca[:], omegaa[:], ada[:] = xb, xhb, Pb, accb, omegab, adb
        x[i] = xa
        xh[i] = xha
        P0[i] = Pa
        acc_cmd[i] = acca
        omega[i] = omegaa
        ad[i] = ada


@njit(**JIT)
def _record(k, x, P, y, est, nu, S, u, s, q, r, t_truth, t_y, t_est, t_P, t_nu, t_S, t_u, t_s, t_q, t_r):
    """Row k of one vehicle's trace (run_periods): the truth x at the period's start and its record."""
    for m in range(12):
        t_truth[k, m] = x[m]
        t_est[k, m] = est[m]
    for m in range(6):
        t_y[k, m], t_nu[k, m], t_S[k, m], t_q[k, m], t_r[k, m] = y[m], nu[m], S[m], q[m], r[m]
        t_P[k, m, 0, 0], t_P[k, m, 0, 1], t_P[k, m, 1, 0], t_P[k, m, 1, 1] = P[m, 0, 0], P[m, 0, 1], P[m, 1, 0], P[m, 1, 1]
    for m in range(4):
        t_u[k, m], t_s[k, m] = u[m], s[m]
