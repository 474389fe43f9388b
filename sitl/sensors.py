"""Measurement and process noise of Section 4, with the random generator passed in.

Uniform noise of amplitude a on [-a, a] has variance a^2 / 3. Both noises are drawn every control
period, always (scaled by 0 before they are switched on), so that a run's random stream does not
depend on when noise starts: the same seed gives the same run, bit for bit.

`SeededBatch` and `DrawnAhead` draw each generator's stream ahead in blocks and serve it in
order (the same numbers as call by call): a fleet's rows and loop.step's batches use them
(batch.run fills its own blocks, the same numbers: sitl.campaign.batch).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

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


class SeededBatch:
    """A stand-in for np.random.Generator over a batch: row i of every draw comes from its own
    generator (seeded with seeds[i]), so a run does not depend on the others in its batch.

    Each generator's stream is drawn ahead in blocks (one call per generator per block, not one
    per period) and served in order: row i gets exactly the numbers generators[i].random would
    give call by call, and uniform(low, high) = low + (high - low) random(), as numpy computes it.
    """

    BUFFER_DOUBLES = 1 << 22
    """About how many draws are held ahead for the whole batch (32 MB)."""

    def __init__(self, seeds: Sequence[int]):
        self._start([np.random.default_rng(int(s)) for s in seeds])

    @classmethod
    def of_generators(cls, generators: Sequence[np.random.Generator]) -> "SeededBatch":
        """Over generators that already exist (a fleet's vehicles' own): row i is generators[i]."""
        out = cls.__new__(cls)
        out._start(list(generators))
        return out

    def _start(self, generators: list[np.random.Generator]) -> None:
        self.generators = generators
        self._ahead = np.empty((len(self.generators), max(64, self.BUFFER_DOUBLES // max(1, len(self.generators)))))
        self._used = self._ahead.shape[1]

    def random(self, size: tuple[int, ...]) -> np.ndarray:
        """Draws in [0, 1) of shape `size`, whose first axis is the batch axis."""
        m = math.prod(size[1:])
        width = self._ahead.shape[1]
        if m > width:
            return np.stack([g.random(size[1:]) for g in self.generators])
        if self._used + m > width:
            left = width - self._used
            self._ahead[:, :left] = self._ahead[:, self._used:]
            for g, row in zip(self.generators, self._ahead):
                g.random(out=row[left:])
            self._used = 0
        out = self._ahead[:, self._used:self._used + m].reshape(size).copy()
        self._used += m
        return out

    def uniform(self, low: float, high: float, size: tuple[int, ...]) -> np.ndarray:
        """Uniform draws on [low, high) of shape `size` (the first axis is the batch axis)."""
        return low + (high - low) * self.random(size)


class DrawnAhead:
    """One generator's stream drawn ahead in blocks, served call by call: random(size) gives
    exactly what generator.random(size) would (a block of doubles is the same stream as the
    calls it replaces), for a fraction of the per-call cost. SeededBatch of one generator would
    do the same with a batch axis to add and strip and a copy per call; this serves views of
    blocks it never overwrites (a new block is a new array): 0.7 us a period against 1.15 us."""

    BLOCK_DOUBLES = 1 << 14

    def __init__(self, seed: int, generator: np.random.Generator | None = None):
        self.generator = np.random.default_rng(int(seed)) if generator is None else generator
        self._ahead = np.empty(0)
        self._used = 0

    @classmethod
    def of_generator(cls, generator: np.random.Generator) -> "DrawnAhead":
        """Over a generator that already exists (a fleet of one's vehicle's own)."""
        return cls(0, generator)

    def random(self, size: tuple[int, ...]) -> np.ndarray:
        m = math.prod(size)
        if self._used + m > self._ahead.size:
            left = self._ahead[self._used:]
            self._ahead = np.concatenate([left, self.generator.random(max(self.BLOCK_DOUBLES, m))])
            self._used = 0
        out = self._ahead[self._used:self._used + m].reshape(size)
        self._used += m
        return out

    def uniform(self, low: float, high: float, size: tuple[int, ...]) -> np.ndarray:
        return low + (high - low) * self.random(size)
