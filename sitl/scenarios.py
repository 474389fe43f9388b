"""The paper's experiments (Section 4) and the noiseless baseline, as data.

Every scenario starts at rest at the origin and holds the reference [0.8, 0.8, 0.8] m,
[0, 0, 0] rad for 200 samples of T = 0.2 s (40 s), in the paper's frame (z up).
"""

from __future__ import annotations

from typing import Mapping, NamedTuple

import numpy as np

from sitl import okf
from sitl.sensors import NoiseModel


class Scenario(NamedTuple):
    """name, the reference of the six DOFs (m, rad), the noise, and the duration in s."""

    name: str
    ref_pos: tuple[float, ...]
    noise: NoiseModel
    duration_s: float = 40.0
    proc_from_s: float | None = None
    """When set, the process noise is off before this simulated time (s), on after it."""


PAPER_REF = (0.8, 0.8, 0.8, 0.0, 0.0, 0.0)
NOISE_START_S = 10.0

SCENARIOS = {
    "none": Scenario("none", PAPER_REF, NoiseModel()),
    "4.1": Scenario("4.1", PAPER_REF, NoiseModel(0.1, 0.01, 0.0, NOISE_START_S)),
    "4.2": Scenario("4.2", PAPER_REF, NoiseModel(0.1, 0.01, 0.5, NOISE_START_S)),
    "qstep": Scenario("qstep", PAPER_REF, NoiseModel(0.1, 0.01, 0.5, NOISE_START_S), proc_from_s=20.0),
}
"""qstep: 4.1's measurement noise from 10 s, and the process noise of 4.2 from 20 s (a filter tuned
for either half is mistuned for the other)."""


def noise_at(scenario: Scenario, t: float) -> NoiseModel:
    """The scenario's noise model at simulated time t (s): without process noise before proc_from_s."""
    if scenario.proc_from_s is not None and t < scenario.proc_from_s:
        return scenario.noise._replace(proc_acc=0.0)
    return scenario.noise

def tuned_filter(noise: NoiseModel, q_floor: float) -> dict[str, float]:
    """The tuned filter's Q and R for a noise model: uniform +-a has variance a^2 / 3.

    q_floor ((m/s^2)^2 and (rad/s^2)^2, the parameter OKF_Q_FLOOR) is added to Q for what the
    per-DOF model leaves out (coupling, drag, the continuous plant): it is the whole Q when a
    scenario has no process noise. Without measurement noise R keeps the declared default
    (a filter needs R > 0).
    """
    out: dict[str, float] = {
        "q_pos": noise.proc_acc ** 2 / 3.0 + q_floor,
        "q_ang": noise.proc_acc ** 2 / 3.0 + q_floor,
    }
    if noise.meas_pos_m > 0:
        out["r_pos"] = noise.meas_pos_m ** 2 / 3.0
    if noise.meas_ang_rad > 0:
        out["r_ang"] = noise.meas_ang_rad ** 2 / 3.0
    return out


def reference(scenario: Scenario, batch_shape: tuple[int, ...] = ()) -> np.ndarray:
    """The scenario's DOF reference broadcast to (..., 6)."""
    return np.broadcast_to(np.array(scenario.ref_pos, dtype=float), batch_shape + (6,))


def steps(scenario: Scenario, p: Mapping[str, float]) -> int:
    """Number of control periods in the scenario at T = p["dt"]."""
    return int(round(scenario.duration_s / p["dt"]))


def scenario_params(base: Mapping[str, float], scenario: Scenario) -> dict[str, float]:
    """The parameters for a scenario: the tuned filter takes Q and R from the scenario's noise
    (and Q's floor from OKF_Q_FLOOR); the paper's and the adaptive preset know nothing of it."""
    p = dict(base)
    if int(p["filter"]) == okf.Preset.TUNED:
        p.update(tuned_filter(scenario.noise, p["q_floor"]))
    return p
