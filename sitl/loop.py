"""The one step function: sense -> estimate -> control -> integrate, for every driver.

Batch runs, Monte Carlo campaigns, the real-time MAVLink loop and the tests all call `step`;
they differ only in the loop around it. Pure: no I/O, no clock; the random generator is passed in.
All arrays carry leading batch axes (`batch_shape`); everything is in the paper's frame (z up).
"""

from __future__ import annotations

from typing import Mapping, NamedTuple

import numpy as np

from sitl import okf, plant, sensors, smc


class VehicleState(NamedTuple):
    """What the onboard loop carries from one period to the next.

    k: index of the next sample, taken at simulated time t = k T (s); x (..., 12): the true plant state at t;
    xh (..., 6, 2), P (..., 6, 2, 2): the filter's x(k-1|k-1) and P(k-1|k-1);
    acc_cmd (..., 6): the accelerations the last command implies (the filter's input u(k-1));
    omega (..., 4): rotor speeds of the last command in rad/s; fault (...,): sticky, True once
    the controller produced a non-finite command (it is then replaced by zero thrust).
    """

    k: int
    x: np.ndarray
    xh: np.ndarray
    P: np.ndarray
    acc_cmd: np.ndarray
    omega: np.ndarray
    fault: np.ndarray


class Sample(NamedTuple):
    """One period's record, all at time t (s): the truth, the measurement y, the estimate
    x(k|k) with P(k|k), the innovation nu and its variance S, the command u, the sliding
    variables s."""

    t: float
    truth: np.ndarray
    y: np.ndarray
    est: np.ndarray
    P: np.ndarray
    nu: np.ndarray
    S: np.ndarray
    u: np.ndarray
    s: np.ndarray


def initial_state(p: Mapping[str, float], batch_shape: tuple[int, ...] = (),
                  x0: np.ndarray | None = None) -> VehicleState:
    """At rest at the origin (Sec. 4.1) or at x0, the filter at 0 with P = p0 I."""
    x = np.zeros(batch_shape + (12,)) if x0 is None else np.broadcast_to(x0, batch_shape + (12,)).copy()
    xh, P = okf.initial(batch_shape, p["p0"])
    return VehicleState(0, x, xh, P, np.zeros(batch_shape + (6,)), np.zeros(batch_shape + (4,)),
                        np.zeros(batch_shape, dtype=bool))


def estimate_vector(xh: np.ndarray) -> np.ndarray:
    """The filter's estimate (..., 6, 2) laid out like the plant state (..., 12)."""
    return np.concatenate([xh[..., 0], xh[..., 1]], axis=-1)


def above_ground(xh: np.ndarray) -> np.ndarray:
    """The estimate constrained by the ground plane: never below z = 0, never sinking there."""
    below = xh[..., 2, 0] < 0.0
    if not np.any(below):
        return xh
    out = xh.copy()
    out[..., 2, 0] = np.where(below, 0.0, xh[..., 2, 0])
    out[..., 2, 1] = np.where(below, np.maximum(xh[..., 2, 1], 0.0), xh[..., 2, 1])
    return out


def resting_on_ground(est: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """The filter's input where the estimate rests on the ground plane (z <= 2 cm) and the
    command would push it down: the ground holds it, so every acceleration is zero there."""
    resting = (est[..., 2] <= 0.02) & (acc[..., 2] < 0.0)
    return np.where(resting[..., None], 0.0, acc)


def step(s: VehicleState, ref: smc.Reference, p: Mapping[str, float], noise: sensors.NoiseModel,
         rng: np.random.Generator, armed: bool | np.ndarray = True) -> tuple[VehicleState, Sample]:
    """One control period T = p["dt"]: returns the next state and the record of this period.

    Where not `armed` the motors are off (u = 0) whatever the controller asks.
    """
    T = p["dt"]
    model = okf.model_from_params(p, T)
    batch = s.x.shape[:-1]
    t = s.k * T
    y = sensors.measure(s.x[..., plant.DOF_POS], t, noise, rng)  # sense
    xp, Pp = okf.predict(s.xh, s.P, s.acc_cmd, model)  # estimate, Eqs. 8-9
    xh, P, nu, S = okf.update(xp, Pp, y, model)  # Eqs. 10-12
    if p["ground"]:
        xh = above_ground(xh)
    est = estimate_vector(xh)
    with np.errstate(all="ignore"):
        u, sliding = smc.control(est, ref, s.omega, p, T)  # control, Eq. 4
    bad = ~np.all(np.isfinite(u), axis=-1)
    u = np.where((bad | ~np.asarray(armed, dtype=bool))[..., None], 0.0, u)
    delivered, omega = plant.applied_input(u, p)
    w = sensors.process(batch, t, noise, rng)
    with np.errstate(all="ignore"):
        x = plant.rk4(s.x, u, p, T, p["h_max"], w, ground=bool(p["ground"]))  # integrate
        acc_cmd = plant.accelerations(est, delivered, omega, p)
    acc_cmd = np.where(np.isfinite(acc_cmd), acc_cmd, 0.0)
    if p["ground"]:
        acc_cmd = resting_on_ground(est, acc_cmd)
    nxt = VehicleState(s.k + 1, x, xh, P, acc_cmd, omega, s.fault | bad)
    return nxt, Sample(t, s.x, y, est, P, nu, S, u, sliding)
