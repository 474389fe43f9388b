"""The one step function: sense -> estimate -> control -> integrate, for every driver.

Batch runs, Monte Carlo campaigns, the real-time MAVLink loop and the tests all call `step`;
they differ only in the loop around it. Pure: no I/O, no clock; the random generator is passed in.
All arrays carry leading batch axes (`batch_shape`); everything is in the paper's frame (z up).
"""

from __future__ import annotations

from typing import Mapping, NamedTuple

import numpy as np

from sitl import kernels, okf, packing, plant, sensors, smc


class VehicleState(NamedTuple):
    """What the onboard loop carries from one period to the next.

    k: index of the next sample, taken at simulated time t = k T (s); x (..., 12): the true plant state at t;
    xh (..., 6, 2), P (..., 6, 2, 2): the filter's x(k-1|k-1) and P(k-1|k-1);
    acc_cmd (..., 6): the accelerations the last command implies (the filter's input u(k-1));
    omega (..., 4): rotor speeds of the last command in rad/s; fault (...,): sticky, True once
    the controller produced a non-finite command (it is then replaced by zero thrust);
    ad (..., 6, N_AD): the adaptive preset's noise estimator (columns sitl.kernels.AD_*; with a fixed
    preset it carries that preset's Q and R).
    """

    k: int
    x: np.ndarray
    xh: np.ndarray
    P: np.ndarray
    acc_cmd: np.ndarray
    omega: np.ndarray
    fault: np.ndarray
    ad: np.ndarray


class Sample(NamedTuple):
    """One period's record, all at time t (s): the truth, the measurement y, the estimate
    x(k|k) with P(k|k), the innovation nu and its variance S, the command u, the sliding
    variables s, the truth's accelerations."""

    t: float
    truth: np.ndarray
    y: np.ndarray
    est: np.ndarray
    P: np.ndarray
    nu: np.ndarray
    S: np.ndarray
    u: np.ndarray
    s: np.ndarray
    truth_acc: np.ndarray | None = None
    """(..., 6) Eqs. 1-2 on the truth with the input the rotors delivered, without the process
    noise (m/s^2, rad/s^2): what vehicle.truth_accelerations() recomputes."""
    q: np.ndarray | None = None
    """(..., 6) the Q_i the filter holds for the next period ((m/s^2)^2, (rad/s^2)^2)."""
    r: np.ndarray | None = None
    """(..., 6) the R_i the filter holds for the next period (m^2, rad^2)."""


def initial_state(p: Mapping[str, float], batch_shape: tuple[int, ...] = (),
                  x0: np.ndarray | None = None) -> VehicleState:
    """At rest at the origin (Sec. 4.1) or at x0, the filter at 0 with P = p0 I (the adaptive
    preset from Q = R = 1)."""
    x = np.zeros(batch_shape + (12,)) if x0 is None else np.array(np.broadcast_to(x0, batch_shape + (12,)), dtype=float)
    xh, P = okf.initial(batch_shape, p["p0"])
    ad = okf.initial_adaptive(batch_shape, okf.model_from_params(p, p["dt"]))
    return VehicleState(0, x, xh, P, np.zeros(batch_shape + (6,)), np.zeros(batch_shape + (4,)),
                        np.zeros(batch_shape, dtype=bool), ad)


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
         rng: np.random.Generator, armed: bool | np.ndarray = True,
         record: Sample | None = None) -> tuple[VehicleState, Sample]:
    """One control period T = p["dt"]: returns the next state and the record of this period.

    `record`: arrays to write this period's record into instead of new ones (truth, y, est, P,
    nu, S, u, s, truth_acc, q, r; t is ignored), e.g. rows of a preallocated trace (a batch: one
    batch axis, C-contiguous float64 rows); its P also becomes the next state's P (never written
    again by later periods).

    Where not `armed` the motors are off (u = 0) whatever the controller asks. Runs the compiled
    kernel (sitl.kernels) on the packed parameters (built once per parameter change); the numpy
    `reference_step` gives the same numbers to rounding (tests/test_kernels.py). The generator
    gives, per period and vehicle, six uniform draws for the measurement, then six for the
    process noise (rng.random: uniform(-1, 1) is -1 + 2 random(), draw for draw).
    """
    c = packing.packed(p)
    t = s.k * p["dt"]
    on = 1.0 if t >= noise.start_s else 0.0
    batch = s.x.shape[:-1]
    if not batch:
        return _step_one(s, ref, c, noise, rng.random((12,)), on, armed, t, record)
    return _step_batch(s, ref, c, noise, rng, on, armed, t, batch, record)


def _step_one(s, ref, c, noise, draws, on, armed, t, record=None):
    if record is None:
        truth = s.x
        out = (np.empty(12), np.empty((6, 2)), np.empty((6, 2, 2)), np.empty(6), np.empty(4), np.empty((6, kernels.N_AD)))
        rec = (np.empty(6), np.empty(12), np.empty(6), np.empty(6), np.empty(4), np.empty(4), np.empty(6), np.empty(6),
               np.empty(6))
    else:
        truth = record.truth  # the kernel copies x into it
        out = (np.empty(12), np.empty((6, 2)), record.P, np.empty(6), np.empty(4), np.empty((6, kernels.N_AD)))
        rec = (record.y, record.est, record.nu, record.S, record.u, record.s, record.truth_acc, record.q, record.r)
    bad = kernels.step_one(s.x, s.xh, s.P, s.acc_cmd, s.omega, s.ad, _f64(ref.pos), _f64(ref.vel), _f64(ref.acc),
                           bool(armed), draws, on, noise.meas_pos_m, noise.meas_ang_rad, noise.proc_acc, c,
                           *out, *rec, truth)
    nxt = VehicleState(s.k + 1, out[0], out[1], out[2], out[3], out[4], np.True_ if bad else s.fault,
                       out[5])  # fault: sticky; no numpy op per period
    return nxt, Sample(t, truth, rec[0], rec[1], out[2], rec[2], rec[3], rec[4], rec[5], rec[6], rec[7], rec[8])


def _noise_of(ad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Q, R) (..., 6) held in the estimator's state (kernels.noise_of)."""
    batch = ad.shape[:-2]
    q, r = np.empty(batch + (6,)), np.empty(batch + (6,))
    kernels.noise_of(np.ascontiguousarray(ad).reshape(-1, 6, kernels.N_AD), q.reshape(-1, 6), r.reshape(-1, 6))
    return q, r


def _step_batch(s, ref, c, noise, rng, on, armed, t, batch, record=None):
    n = int(np.prod(batch))

    def rows(a, *shape):
        if not (type(a) is np.ndarray and a.shape == batch + shape and a.dtype == np.float64 and a.flags.c_contiguous):
            a = np.ascontiguousarray(np.broadcast_to(a, batch + shape), dtype=np.float64)
        return a.reshape((n,) + shape)

    draws = np.concatenate([rng.random(batch + (6,)), rng.random(batch + (6,))], axis=-1).reshape(n, 12)
    armed_rows = np.ascontiguousarray(np.broadcast_to(np.asarray(armed, dtype=bool), batch)).reshape(n)
    shapes = ((12,), (6, 2), (6, 2, 2), (6,), (4,), (6, kernels.N_AD), (6,), (12,), (6,), (6,), (4,), (4,), (6,))
    x_rows = rows(s.x, 12)
    if record is None:
        outs = [np.empty((n,) + shape) for shape in shapes]
        truth = x_rows
    else:
        outs = [np.empty((n,) + shape) for shape in shapes[:6]]
        outs[2] = record.P
        outs += [record.y, record.est, record.nu, record.S, record.u, record.s, record.truth_acc]
        truth = record.truth
    bad = np.empty(n, dtype=bool)
    kernels.step_batch(x_rows, rows(s.xh, 6, 2), rows(s.P, 6, 2, 2), rows(s.acc_cmd, 6),
                       rows(s.omega, 4), rows(s.ad, 6, kernels.N_AD), rows(ref.pos, 6), rows(ref.vel, 6),
                       rows(ref.acc, 6), armed_rows, draws, on, noise.meas_pos_m, noise.meas_ang_rad,
                       noise.proc_acc, c, *outs, bad, truth)
    x, xh, P, acc_cmd, omega, ad, y, est, nu, S, u, sliding, truth_acc = (
        a.reshape(batch + shape) for a, shape in zip(outs, shapes))
    nxt = VehicleState(s.k + 1, x, xh, P, acc_cmd, omega, s.fault | bad.reshape(batch), ad)
    if record is None:
        return nxt, Sample(t, s.x, y, est, P, nu, S, u, sliding, truth_acc, *_noise_of(ad))
    kernels.noise_of(ad, record.q, record.r)
    return nxt, record._replace(t=t)


def _f64(a) -> np.ndarray:
    """a as a C-contiguous float64 array (itself when it already is one: the usual case)."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=np.float64)


def reference_step(s: VehicleState, ref: smc.Reference, p: Mapping[str, float], noise: sensors.NoiseModel,
                   rng: np.random.Generator, armed: bool | np.ndarray = True,
                   record: Sample | None = None) -> tuple[VehicleState, Sample]:
    """`step` on the numpy reference (sitl.plant, okf, smc, sensors): slow, readable, the same
    numbers to rounding and the same draws. For the tests that pin the kernels and the benchmark.
    `record`: as in `step`, filled by copying."""
    nxt, sample = _reference_step(s, ref, p, noise, rng, armed)
    if record is None:
        return nxt, sample
    for name in Sample._fields[1:]:
        if getattr(sample, name) is not None:
            np.copyto(getattr(record, name), getattr(sample, name))
    return nxt, record._replace(t=sample.t)


def _reference_step(s, ref, p, noise, rng, armed):
    T = p["dt"]
    settings = okf.adapt_settings(p, T)
    model = okf.noise(s.ad, okf.model_from_params(p, T), settings)
    batch = s.x.shape[:-1]
    t = s.k * T
    y = sensors.measure(s.x[..., plant.DOF_POS], t, noise, rng)  # sense
    xp, Pp = okf.predict(s.xh, s.P, s.acc_cmd, model)  # estimate, Eqs. 8-9
    xh, P, nu, S = okf.update(xp, Pp, y, model)  # Eqs. 10-12
    ad = okf.adapt(s.ad, Pp, S, nu, y, s.acc_cmd, model, settings)  # the adaptive preset's next Q, R
    P = okf.floor(P, ad, settings)  # not below what the present Q and R give at the gains used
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
        truth_acc = plant.accelerations(s.x, delivered, omega, p)
    acc_cmd = np.where(np.isfinite(acc_cmd), acc_cmd, 0.0)
    if p["ground"]:
        acc_cmd = resting_on_ground(est, acc_cmd)
    nxt = VehicleState(s.k + 1, x, xh, P, acc_cmd, omega, s.fault | bad, ad)
    return nxt, Sample(t, s.x, y, est, P, nu, S, u, sliding, truth_acc, *_noise_of(ad))


def invalidate() -> None:
    """Drop the cached packed parameters (PARAM_SET may call this; a changed value is also seen
    without it, as the cache is keyed on the values)."""
    packing.invalidate()
