"""Measurement and process noise of Section 4, with the random generator passed in.

Uniform noise of amplitude a on [-a, a] has variance a^2 / 3. Both noises are drawn every control
period, always (scaled by 0 before they are switched on), so that a run's random stream does not
depend on when noise starts: the same seed gives the same run, bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class NoiseModel(NamedTuple):
    """Noise amplitudes (half-widths of uniform distributions) and their start time.

    meas_pos_m, meas_ang_rad: on the measured positions and Euler angles.
    proc_acc: on the six accelerations, in m/s^2 (x, y, z) and rad/s^2 (phi, theta, psi), held
    over one control period.
    start_s: simulated time at which both switch on.
    """

    meas_pos_m: float = 0.0
    meas_ang_rad: float = 0.0
    proc_acc: float = 0.0
    start_s: float = 0.0


def measure(dof_pos: np.ndarray, t: float, noise: NoiseModel, rng: np.random.Generator) -> np.ndarray:
    """y(k) = C x(k) + v(k) (Eq. 6): the six DOF positions (..., 6) plus uniform noise."""
    amp = np.array([noise.meas_pos_m] * 3 + [noise.meas_ang_rad] * 3) * (t >= noise.start_s)
    return dof_pos + amp * rng.uniform(-1.0, 1.0, size=dof_pos.shape)


def process(shape: tuple[int, ...], t: float, noise: NoiseModel, rng: np.random.Generator) -> np.ndarray:
    """w (..., 6): the acceleration disturbance for one control period."""
    amp = noise.proc_acc * (t >= noise.start_s)
    return amp * rng.uniform(-1.0, 1.0, size=shape + (6,))
