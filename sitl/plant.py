"""The quadrotor plant of the paper, Eqs. 1-3, in the paper's frame (world z up).

State x (..., 12) = [x, y, z, phi, theta, psi, x', y', z', phi', theta', psi']: positions in m,
Z-Y-X Euler angles in rad, their time derivatives in m/s and rad/s (Euler-angle rates, not body
rates). Input u (..., 4) = [u1 (N), u2, u3, u4 (N m)]. Every function broadcasts over leading
batch axes. Parameters come as a mapping of the paper's symbols (sitl.params.defaults()).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

POS = slice(0, 3)
ANG = slice(3, 6)
VEL = slice(6, 9)
RATE = slice(9, 12)
DOF_POS = slice(0, 6)
"""The six degrees of freedom [x, y, z, phi, theta, psi] ..."""
DOF_VEL = slice(6, 12)
"""... and their rates."""


def mixer_matrix(p: Mapping[str, float]) -> np.ndarray:
    """The (4, 4) matrix of Eq. 3: u = M [Omega1^2, ..., Omega4^2]."""
    b, l, d = p["b"], p["l"], p["d"]
    return np.array([
        [b, b, b, b],
        [0.0, -b * l, 0.0, b * l],
        [-b * l, 0.0, b * l, 0.0],
        [d, -d, d, -d],
    ])


def rotor_speeds_squared(u: np.ndarray, p: Mapping[str, float]) -> np.ndarray:
    """Inverse of Eq. 3: squared rotor speeds (rad^2/s^2) for u, unclipped (may be negative)."""
    b, l, d = p["b"], p["l"], p["d"]
    u1, u2, u3, u4 = np.moveaxis(np.asarray(u, dtype=float), -1, 0)
    common_13 = (u1 / b + u4 / d) / 4.0
    common_24 = (u1 / b - u4 / d) / 4.0
    return np.stack([
        common_13 - u3 / (2.0 * b * l),
        common_24 - u2 / (2.0 * b * l),
        common_13 + u3 / (2.0 * b * l),
        common_24 + u2 / (2.0 * b * l),
    ], axis=-1)


def mix(omega_sq: np.ndarray, p: Mapping[str, float]) -> np.ndarray:
    """Eq. 3: u from squared rotor speeds (..., 4)."""
    return np.einsum("ij,...j->...i", mixer_matrix(p), omega_sq)


def applied_input(u: np.ndarray, p: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """(u as the rotors deliver it, rotor speeds Omega in rad/s) for a commanded u.

    With p["rotor_clip"] == 0 ("ideal") the plant applies u as Eqs. 1-2 do, and Omega is taken
    from the squared speeds clipped at 0 only for the gyroscopic term. With 1 ("clip") a negative
    squared speed is clipped to 0 and u is what the clipped rotors give (Eq. 3 forwards).
    """
    omega_sq = np.maximum(rotor_speeds_squared(u, p), 0.0)
    delivered = mix(omega_sq, p) if p["rotor_clip"] else np.asarray(u, dtype=float)
    return delivered, np.sqrt(omega_sq)


def accelerations(x: np.ndarray, u: np.ndarray, omega: np.ndarray, p: Mapping[str, float]) -> np.ndarray:
    """Eqs. 1-2: the six second derivatives [x'', y'', z'', phi'', theta'', psi''] (..., 6).

    `u` is the input the rotors deliver, `omega` (..., 4) the rotor speeds in rad/s.
    """
    return _accelerations(x, _input_terms(u, omega, p), p)


def _input_terms(u: np.ndarray, omega: np.ndarray, p: Mapping[str, float]) -> tuple:
    """The parts of Eqs. 1-2 that depend only on the input: constant over a control period."""
    omega_r = omega[..., 0] - omega[..., 1] + omega[..., 2] - omega[..., 3]  # Omega_r, Sec. 2
    return (u[..., 0] / p["m"], u[..., 1] / p["Ix"], u[..., 2] / p["Iy"], u[..., 3] / p["Iz"],
            p["Jr"] / p["Ix"] * omega_r, p["Jr"] / p["Iy"] * omega_r)


def _accelerations(x: np.ndarray, terms: tuple, p: Mapping[str, float]) -> np.ndarray:
    thrust_m, roll_in, pitch_in, yaw_in, gyro_x, gyro_y = terms
    m, Ix, Iy, Iz = p["m"], p["Ix"], p["Iy"], p["Iz"]
    c = np.cos(x[..., 3:6])
    s = np.sin(x[..., 3:6])
    cphi, cth, cpsi = c[..., 0], c[..., 1], c[..., 2]
    sphi, sth, spsi = s[..., 0], s[..., 1], s[..., 2]
    phid, thetad, psid = x[..., 9], x[..., 10], x[..., 11]
    out = np.empty(x.shape[:-1] + (6,))
    out[..., 0] = (cphi * sth * cpsi + sphi * spsi) * thrust_m - p["K1"] / m * x[..., 6]  # Eq. 1
    out[..., 1] = (cphi * sth * spsi - sphi * cpsi) * thrust_m - p["K2"] / m * x[..., 7]  # Eq. 1
    out[..., 2] = cphi * cth * thrust_m - p["g"] - p["K3"] / m * x[..., 8]  # Eq. 1
    out[..., 3] = thetad * psid * ((Iy - Iz) / Ix) + gyro_x * thetad + roll_in - p["K4"] / Ix * phid  # Eq. 2
    out[..., 4] = phid * psid * ((Iz - Ix) / Iy) - gyro_y * phid + pitch_in - p["K5"] / Iy * thetad  # Eq. 2
    out[..., 5] = phid * thetad * ((Ix - Iy) / Iz) + yaw_in - p["K6"] / Iz * psid  # Eq. 2
    return out


def derivative(x: np.ndarray, u: np.ndarray, p: Mapping[str, float],
               w: np.ndarray | float = 0.0) -> np.ndarray:
    """x' for the commanded input u, plus an additive acceleration disturbance w (..., 6)."""
    delivered, omega = applied_input(u, p)
    return _derivative(x, _input_terms(delivered, omega, p), p, w)


def _derivative(x, terms, p, w):
    return np.concatenate([x[..., DOF_VEL], _accelerations(x, terms, p) + w], axis=-1)


def rk4(x: np.ndarray, u: np.ndarray, p: Mapping[str, float], period: float, h_max: float,
        w: np.ndarray | float = 0.0, ground: bool = False) -> np.ndarray:
    """Integrate over one control period with u and w held (zero-order hold).

    Fixed-step classical RK4 with n = ceil(period / h_max) equal steps, so the integration step
    is decoupled from the control period. With `ground`, the plane z = 0 is solid (see
    `ground_contact`) after every step.
    """
    delivered, omega = applied_input(u, p)
    terms = _input_terms(delivered, omega, p)
    n = max(1, int(np.ceil(period / h_max - 1e-9)))
    h = period / n
    for _ in range(n):
        k1 = _derivative(x, terms, p, w)
        k2 = _derivative(x + 0.5 * h * k1, terms, p, w)
        k3 = _derivative(x + 0.5 * h * k2, terms, p, w)
        k4 = _derivative(x + h * k3, terms, p, w)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if ground:
            x = ground_contact(x)
    return x


def ground_contact(x: np.ndarray) -> np.ndarray:
    """Project a state below or on the ground plane z = 0 onto it.

    A vehicle at z <= 0 moving down rests: z = 0, level (phi = theta = 0), no horizontal or
    angular motion and no downward speed. Yaw is kept. States above ground are returned as they are.
    """
    touching = (x[..., 2] <= 0.0) & (x[..., 8] <= 0.0)
    if not np.any(touching):
        return x
    rest = x.copy()
    rest[..., 2] = 0.0
    rest[..., 3:5] = 0.0
    rest[..., 6:12] = 0.0
    return np.where(touching[..., None], rest, x)


def on_ground(x: np.ndarray) -> np.ndarray:
    """True where the vehicle rests on the ground plane (z <= 1 mm, not climbing)."""
    return (x[..., 2] <= 1e-3) & (x[..., 8] <= 1e-6)
