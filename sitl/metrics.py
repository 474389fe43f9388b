"""Figures of merit of a batch trace (Section 4 reproduced): one value per run.

Windows: estimation errors, NEES and NIS on t in [10, 40] s (noise on), tracking on
t in [20, 40] s, settling judged on t < 10 s (before the noise). Positions in m, angles in rad.
"""

from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np

from sitl import okf
from sitl.batch import Trace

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
    return {k: [_json_number(v) for v in vals] for k, vals in metrics.items()}


def _json_number(v):
    """JSON has no NaN or infinity: those become None."""
    if isinstance(v, (bool, type(None))):
        return v
    return float(v) if np.isfinite(v) else None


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


DOF_NAMES = ("x", "y", "z", "phi", "theta", "psi")
RECOVERY_BIN_S = 1.0
RECOVERY_FACTOR = 1.1
STEADY_AFTER_S = 10.0
"""The bound is a steady-state figure: bound_summary judges t in [last noise change + this, end]
(4.1, 4.2: [20, 40] s, as the tracking window; qstep: [30, 40] s), past the switch-on transient."""


def steady_from(noise, proc_from_s: float | None) -> float:
    """Start (s) of the steady window: STEADY_AFTER_S after the last change of the noise."""
    return max(noise.start_s, proc_from_s or 0.0) + STEADY_AFTER_S


def bound_summary(tr: Trace, T: float, noise, proc_from_s: float | None = None) -> dict[str, object]:
    """The filter against its bound, per DOF (m, rad): achieved RMS over runs and the steady
    window (`steady_from`), the RMS the filter predicts (sitl.bounds.predicted_rms on the Q, R it used), the
    matched bound (None where the scenario has no process or measurement noise), NEES / NIS means
    with their chi-square 95 % bands for the number of runs. With proc_from_s (a process noise
    step): the time after the step from which the 1-s ensemble RMS of every position DOF stays
    within RECOVERY_FACTOR of the matched bound (None if never)."""
    from sitl import bounds

    lo = steady_from(noise, proc_from_s)
    noisy = _window(tr.t, lo, float(tr.t[-1]))
    with np.errstate(all="ignore"):
        err = tr.est[:, noisy, 0:6] - tr.truth[:, noisy, 0:6]
        achieved = np.sqrt(np.mean(err ** 2, axis=(0, 1)))
        Q = np.exp(np.mean(np.log(tr.q[:, noisy]), axis=1))
        R = np.exp(np.mean(np.log(tr.r[:, noisy]), axis=1))
        err_state = np.stack([tr.est[:, noisy, 0:6] - tr.truth[:, noisy, 0:6],
                              tr.est[:, noisy, 6:12] - tr.truth[:, noisy, 6:12]], axis=-1)
        nees = okf.nees(err_state, tr.P[:, noisy])
        nis = okf.nis(tr.nu[:, noisy], tr.S[:, noisy])
    runs = tr.truth.shape[0]
    matched = bounds.matched_rms(T, noise)
    out: dict[str, object] = {
        "dof": list(DOF_NAMES),
        "achieved_rms": [_json_number(v) for v in achieved],
        "predicted_rms": [_json_number(v) for v in bounds.predicted_rms(T, Q, R)],
        "matched_rms": matched,
        "achieved_over_matched": [None if m is None else _json_number(a / m) for a, m in zip(achieved, matched)],
        "q_used": [_json_number(v) for v in np.median(Q, axis=0)],
        "r_used": [_json_number(v) for v in np.median(R, axis=0)],
        "nees": {"mean": _json_number(np.mean(nees)), "per_dof": [_json_number(v) for v in np.mean(nees, axis=(0, 1))],
                 "median_of_runs": _json_number(np.median(np.mean(nees, axis=(1, 2)))),
                 "band95": list(bounds.chi2_band(runs, 2))},
        "nis": {"mean": _json_number(np.mean(nis)), "per_dof": [_json_number(v) for v in np.mean(nis, axis=(0, 1))],
                "band95": list(bounds.chi2_band(runs, 1))},
        "runs": runs,
        "window_s": [lo, float(tr.t[-1])],
    }
    if proc_from_s is not None:
        out["recovery_s"] = recovery_time(tr, T, matched, proc_from_s)
    return out


def recovery_time(tr: Trace, T: float, matched: list, after_s: float) -> float | None:
    """Seconds after `after_s` from which every 1-s bin's ensemble RMS of each position DOF stays
    within RECOVERY_FACTOR times its matched bound (None when it never does)."""
    per_bin = max(1, int(round(RECOVERY_BIN_S / T)))
    start = int(np.searchsorted(tr.t, after_s - 1e-9))
    ok = []
    for k in range(start, tr.t.size - per_bin + 1, per_bin):
        with np.errstate(all="ignore"):
            rms = np.sqrt(np.mean((tr.est[:, k:k + per_bin, 0:3] - tr.truth[:, k:k + per_bin, 0:3]) ** 2, axis=(0, 1)))
        ok.append(all(m is not None and r <= RECOVERY_FACTOR * m for r, m in zip(rms, matched[:3])))
    for i in range(len(ok)):
        if all(ok[i:]):
            return float(i * per_bin * T)
    return None
