"""Figures of merit of a batch trace (Section 4 reproduced): one value per run.

Windows: estimation errors, NEES and NIS on t in [10, 40] s (noise on), tracking on
t in [20, 40] s, settling judged on t < 10 s (before the noise). Positions in m, angles in rad.
"""

from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np

from sitl import okf

from sitl.campaign import bound_sums, jsonvalues
from sitl.campaign.batch import Trace

SETTLE_BAND_M = 0.04
DIVERGED_POS_M = 10.0
"""A run whose position error exceeds this, or whose tilt exceeds pi/2, did not stay bounded."""


def _window(t: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return (t >= lo - 1e-9) & (t <= hi + 1e-9)


def per_run_mean(a: np.ndarray) -> np.ndarray:
    """The mean of a (runs, ...) over everything but the run axis, one run at a time.

    Each run's numbers are summed as one contiguous row, so run i's mean does not depend on
    the other runs in the batch (numpy picks its summation order from the array's shape and
    layout: a (1, K, c) and an (n, K, c) mean differ in the last bits)."""
    return np.array([np.mean(np.ascontiguousarray(row)) for row in a], dtype=float)


def _rms(err: np.ndarray) -> np.ndarray:
    """RMS over time and components of err (runs, K, c), NaN where a run is non-finite."""
    return np.sqrt(per_run_mean(err ** 2))


def settle_time(t: np.ndarray, pos_err: np.ndarray, before_s: float = 10.0) -> list[float | None]:
    """Per run: the first time after which all three |errors| stay within the band (t < before_s)."""
    keep = t < before_s
    inside = np.all(np.abs(pos_err[:, keep]) < SETTLE_BAND_M, axis=-1)
    out: list[float | None] = []
    for row in inside:
        outside = np.flatnonzero(~row)
        first = 0 if outside.size == 0 else outside[-1] + 1
        out.append(float(t[keep][first]) if first < row.size else None)
    return out


def compute(tr: Trace) -> dict[str, list]:
    """Every metric as a list over runs (JSON-ready; None where undefined); run i's values are
    the same whatever other runs share the trace."""
    with np.errstate(all="ignore"):
        pos_err = tr.truth[..., 0:3] - tr.ref[:, None, 0:3]
        tilt = np.arccos(np.clip(np.cos(tr.truth[..., 3]) * np.cos(tr.truth[..., 4]), -1, 1))
        finite = np.all(np.isfinite(tr.truth), axis=(1, 2))
        bounded = finite & (np.nanmax(np.abs(pos_err), axis=(1, 2)) < DIVERGED_POS_M) & (
            np.nanmax(tilt, axis=1) < np.pi / 2)
        stable = bounded & ~tr.fault
        noisy = _window(tr.t, 10.0, 40.0)
        track = _window(tr.t, 20.0, 40.0)
        err_state = np.stack([tr.est[..., 0:6] - tr.truth[..., 0:6],
                              tr.est[..., 6:12] - tr.truth[..., 6:12]], axis=-1)
        nees = okf.nees(err_state[:, noisy], tr.P[:, noisy])
        nis = okf.nis(tr.nu[:, noisy], tr.S[:, noisy])
        metrics = {
            "stable": stable.tolist(),
            "final_error_m": np.linalg.norm(pos_err[:, -1], axis=-1).tolist(),
            "settle_time_s": settle_time(tr.t, pos_err),
            "max_tilt_rad": np.nanmax(tilt, axis=1).tolist(),
            "rms_est_pos_m": _rms(tr.est[:, noisy, 0:3] - tr.truth[:, noisy, 0:3]).tolist(),
            "rms_meas_pos_m": _rms(tr.y[:, noisy, 0:3] - tr.truth[:, noisy, 0:3]).tolist(),
            "rms_est_ang_rad": _rms(tr.est[:, noisy, 3:6] - tr.truth[:, noisy, 3:6]).tolist(),
            "rms_meas_ang_rad": _rms(tr.y[:, noisy, 3:6] - tr.truth[:, noisy, 3:6]).tolist(),
            "track_rms_m": _rms(pos_err[:, track]).tolist(),
            "nees_mean": per_run_mean(nees).tolist(),
            "nis_mean": per_run_mean(nis).tolist(),
        }
    return {k: [jsonvalues.number(v) for v in vals] for k, vals in metrics.items()}


def _summary(per_run: Mapping[str, Sequence], stats: Mapping[str, Callable[[np.ndarray], float]]) -> dict[str, object]:
    """{name: stat(defined values)} and n_undefined for each metric (None when no run defines
    it), n_stable, runs. The metrics are lists (None where undefined) or arrays (NaN there)."""
    out: dict[str, object] = {}
    for key, vals in per_run.items():
        if key == "stable":
            continue
        a = np.asarray(vals, dtype=float)
        nums = a[~np.isnan(a)]
        row: dict[str, object] = {name: float(stat(nums)) if len(nums) else None for name, stat in stats.items()}
        row["n_undefined"] = len(vals) - len(nums)
        out[key] = row
    out["n_stable"] = int(np.sum(per_run["stable"]))
    out["runs"] = len(per_run["stable"])
    return out


def summarise(per_run: Mapping[str, Sequence]) -> dict[str, object]:
    """Monte Carlo summary: {"median", "min", "max", "n_undefined"} of each metric, n_stable, runs."""
    return _summary(per_run, {"median": np.median, "min": np.min, "max": np.max})


def quantiles(per_run: Mapping[str, Sequence], levels: Sequence[float] = (0.05, 0.95)) -> dict[str, object]:
    """Sweep summary: {"median", "q05", "q95", "n_undefined"} of each metric, n_stable, runs."""
    stats: dict[str, Callable[[np.ndarray], float]] = {"median": np.median}
    for level in levels:
        stats[f"q{round(100 * level):02d}"] = lambda a, level=level: np.quantile(a, level)
    return _summary(per_run, stats)


def bound_summary(tr: Trace, T: float, noise, proc_from_s: float | None = None) -> dict[str, object]:
    """The filter against its bound, per DOF (m, rad), over the steady window: see
    sitl.campaign.bound_sums.summary (a campaign in chunks adds the chunks' sums to the same block)."""
    return bound_sums.summary(bound_sums.of_trace(tr, T, noise, proc_from_s), T, noise, proc_from_s)
