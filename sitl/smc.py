"""The sliding-mode controller of Eq. 4 (Table 2), in the paper's frame (world z up).

Inputs are the filter's estimate (never the truth): `est` (..., 12) laid out like the plant state,
the reference `ref` (positions, rates, accelerations of the six DOFs, each (..., 6)), and the
rotor speeds of the previous period (for Omega_r, which Eq. 4 needs but which depends on u(k)).
Output u (..., 4) = [u1 (N), u2, u3, u4 (N m)] and the sliding variables s (..., 4).

Two forms (parameter `controller`), derived in docs/paper.md:
- paper (0): Eq. 4 with its misprints corrected (I_c3 -> I_y / c3, I_c7 -> I_x / c7, the
  c4 (theta_d'' - theta'') and c8 (phi_d'' - phi'') terms are the derivatives of c4 (theta_d -
  theta) and c8 (phi_d - phi), i.e. first derivatives, and the disturbance terms d_i are the
  exact cancellations of Eq. 2), sgn() switching, no limits.
- fixed (1): the same surfaces and reaching law, made safe for sampling at T: the attitude
  reaching gains are lowered so that (c4/c3 + eta + eps/phi) T <= 2 (1 - fix_margin) (the
  sampled double integrator's limit is 2), sat(s/phi) replaces sgn(s), x/y errors are taken in
  the heading frame (so any yaw works), the attitude the x/y channels ask for is limited to
  tilt_max, and thrust is kept >= 0.
"""

from __future__ import annotations

from typing import Mapping, NamedTuple

import numpy as np

from sitl.plant import accelerations


class Reference(NamedTuple):
    """Desired values of the six DOFs [x, y, z, phi, theta, psi]: each (..., 6), paper frame."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray


def hold(pos_d: np.ndarray) -> Reference:
    """A constant reference at pos_d (..., 6) (rates and accelerations zero)."""
    pos_d = np.asarray(pos_d, dtype=float)
    return Reference(pos_d, np.zeros_like(pos_d), np.zeros_like(pos_d))


def _switch(s: np.ndarray, width: float, fixed: bool) -> np.ndarray:
    """sgn(s) (paper) or the boundary-layer sat(s / width) (fixed)."""
    return np.clip(s / width, -1.0, 1.0) if fixed else np.sign(s)


def attitude_gains(p: Mapping[str, float], T: float, c_rate: float, c_ang: float, eps: float,
                   eta: float, width: float) -> tuple[float, float]:
    """(eta, boundary layer) of the fixed form so that (c_ang/c_rate + eta + eps/width) T stays
    within 2 (1 - fix_margin): eta is lowered first, then the boundary layer widened."""
    budget = 2.0 * (1.0 - p["fix_margin"]) / T - c_ang / c_rate
    eta_fixed = float(np.clip(budget - eps / width, 0.0, eta))
    rest = budget - eta_fixed
    width_fixed = width if rest * width >= eps else (eps / rest if rest > 0 else np.inf)
    return eta_fixed, width_fixed


def control(est: np.ndarray, ref: Reference, omega_prev: np.ndarray, p: Mapping[str, float],
            T: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 4: (u (..., 4), s (..., 4) = [s1, s2, s3, s4]) from the estimate."""
    fixed = bool(p["controller"])
    m, g, Ix, Iy, Iz, Jr = p["m"], p["g"], p["Ix"], p["Iy"], p["Iz"], p["Jr"]
    phi, theta, psi = est[..., 3], est[..., 4], est[..., 5]
    xd_, yd_, zd_ = est[..., 6], est[..., 7], est[..., 8]
    phid, thetad, psid = est[..., 9], est[..., 10], est[..., 11]
    e = ref.pos - est[..., 0:6]  # (q_d - q)
    ed = ref.vel - est[..., 6:12]  # (q_d' - q')
    omega_r = omega_prev[..., 0] - omega_prev[..., 1] + omega_prev[..., 2] - omega_prev[..., 3]

    eta1, eta2, eta3, eta4 = p["eta1"], p["eta2"], p["eta3"], p["eta4"]
    w1, w2, w3, w4 = p["phi1"], p["phi2"], p["phi3"], p["phi4"]
    if fixed:
        eta3, w3 = attitude_gains(p, T, p["c3"], p["c4"], p["eps3"], eta3, w3)
        eta4, w4 = attitude_gains(p, T, p["c7"], p["c8"], p["eps4"], eta4, w4)

    # altitude, Eq. 4 u1 with d1 = K3 z'
    s1 = p["cz"] * e[..., 2] + ed[..., 2]
    u1 = (m * (p["cz"] * ed[..., 2] + ref.acc[..., 2] + g + p["eps1"] * _switch(s1, w1, fixed)
               + eta1 * s1) + p["K3"] * zd_) / (np.cos(phi) * np.cos(theta))
    if fixed:
        u1 = np.maximum(u1, 0.0)

    # yaw, Eq. 4 u4 with d2 = -phi' theta' (Ix - Iy) + K6 psi' (printed phi' psi': misprint)
    s2 = p["cpsi"] * e[..., 5] + ed[..., 5]
    u4 = (Iz * (p["cpsi"] * ed[..., 5] + ref.acc[..., 5] + p["eps2"] * _switch(s2, w2, fixed)
                + eta2 * s2) - phid * thetad * (Ix - Iy) + p["K6"] * psid)

    # x and y accelerations the estimate implies with u1(k) (Eq. 1), for the c1 x'' and c5 y'' terms
    u_now = np.stack([u1, np.zeros_like(u1), np.zeros_like(u1), u4], axis=-1)
    acc = accelerations(est, u_now, omega_prev, p)
    ea = ref.acc[..., 0:2] - acc[..., 0:2]  # (x_d'' - x''), (y_d'' - y'')
    ex, ey, exd, eyd, exa, eya = e[..., 0], e[..., 1], ed[..., 0], ed[..., 1], ea[..., 0], ea[..., 1]
    if fixed:
        cpsi, spsi = np.cos(psi), np.sin(psi)
        ex, ey = cpsi * ex + spsi * ey, -spsi * ex + cpsi * ey
        exd, eyd = cpsi * exd + spsi * eyd, -spsi * exd + cpsi * eyd
        exa, eya = cpsi * exa + spsi * eya, -spsi * exa + cpsi * eya
        heading = 1.0
    else:
        heading = np.cos(psi)
    thrust = np.where(u1 > 1e-6, u1, 1e-6) if fixed else u1
    c1 = p["k1"] * m / (thrust * np.cos(phi) * heading)  # Table 2
    c2 = p["k2"] * m / (thrust * np.cos(phi) * heading)
    c5 = -p["k5"] * m / (thrust * heading)
    c6 = -p["k6"] * m / (thrust * heading)

    # pitch / x: q3 = c1 (x_d' - x') + c2 (x_d - x), its derivative dq3
    q3, dq3 = c1 * exd + c2 * ex, c1 * exa + c2 * exd
    q4, dq4 = c5 * eyd + c6 * ey, c5 * eya + c6 * eyd
    if fixed:
        q3, dq3 = _limit_tilt(q3, dq3, p["c4"] * p["tilt_max"])
        q4, dq4 = _limit_tilt(q4, dq4, p["c8"] * p["tilt_max"])
    s3 = q3 + p["c3"] * ed[..., 4] + p["c4"] * e[..., 4]
    u3 = (Iy / p["c3"] * (dq3 + p["c3"] * ref.acc[..., 4] + p["c4"] * ed[..., 4]
                          + p["eps3"] * _switch(s3, w3, fixed) + eta3 * s3)
          - phid * psid * (Iz - Ix) + Jr * phid * omega_r + p["K5"] * thetad)  # d3 (+ K5 theta')
    s4 = q4 + p["c7"] * ed[..., 3] + p["c8"] * e[..., 3]
    u2 = (Ix / p["c7"] * (dq4 + p["c7"] * ref.acc[..., 3] + p["c8"] * ed[..., 3]
                          + p["eps4"] * _switch(s4, w4, fixed) + eta4 * s4)
          - thetad * psid * (Iy - Iz) - Jr * thetad * omega_r + p["K4"] * phid)  # d4 corrected

    return np.stack([u1, u2, u3, u4], axis=-1), np.stack([s1, s2, s3, s4], axis=-1)


def _limit_tilt(q: np.ndarray, dq: np.ndarray, q_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Saturate the x/y part of s3 or s4 at q_max (= c4 tilt_max); a saturated part is constant."""
    over = np.abs(q) > q_max
    return np.where(over, np.sign(q) * q_max, q), np.where(over, 0.0, dq)
