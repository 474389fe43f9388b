"""The filter against its bound from per-run pieces, so that a campaign in chunks gets the same
"bound" block as one batch, to the bit (sitl.campaign.metrics.bound_summary is `summary(of_trace(...))`).

A chunk reduces its trace to `BoundSums`: per run, over the steady window, the sums of the
squared estimate errors per DOF, of NEES and of NIS per DOF, and per 1-s bin after a process
noise step the sums of the squared position errors; its NEES mean, its mean ln Q and ln R. Each
run's row is computed on that run alone (the same bits in any chunk); `combine` concatenates
chunks in seed order; `summary` reduces over runs with exactly rounded sums (math.fsum), so the
block depends neither on the chunking nor on the order of the runs. Units: m and rad,
(m/s^2)^2, m^2 (angles: rad).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from sitl import okf

from sitl.campaign import bounds, jsonvalues
from sitl.campaign.batch import Trace
from sitl.sensors import NoiseModel

DOF_NAMES = ("x", "y", "z", "phi", "theta", "psi")
STEADY_AFTER_S = 10.0
"""The bound is a steady-state figure: the sums cover t in [last noise change + this, end]
(4.1, 4.2: [20, 40] s, as the tracking window; qstep: [30, 40] s), past the switch-on transient."""
RECOVERY_BIN_S = 1.0
RECOVERY_WINDOW_S = 3.0
"""recovery_s judges the ensemble RMS over a moving window of this many 1-s bins (see `recovery`)."""
RECOVERY_FACTOR = 1.1


class BoundSums(NamedTuple):
    """The pieces of the bound block, one row per run (in seed order)."""

    window_s: tuple[float, float]
    samples: int
    """Run-samples in the steady window (runs x periods)."""
    sq_err: np.ndarray
    """(runs, 6) each run's sum of squared estimate errors over the window (m^2, rad^2)."""
    nees: np.ndarray
    """(runs, 6) each run's sum of NEES over the window."""
    nis: np.ndarray
    """(runs, 6) each run's sum of NIS over the window."""
    nees_run: np.ndarray
    """(runs,) each run's NEES mean over the window and the DOFs."""
    log_q_run: np.ndarray
    """(runs, 6) each run's mean ln Q over the window."""
    log_r_run: np.ndarray
    """(runs, 6) each run's mean ln R over the window."""
    bin_sq_err: np.ndarray
    """(runs, bins, 3) each run's sums of squared position errors per 1-s bin from the process
    noise step (m^2); (runs, 0, 3) without a step."""
    bin_samples: np.ndarray
    """(bins,) run-samples per bin."""


def exact_sum(rows: np.ndarray) -> np.ndarray:
    """The sum over axis 0 (runs), exactly rounded (math.fsum) in every other position: the same
    bits in whatever order or grouping the runs come."""
    rows = np.asarray(rows, dtype=float)
    flat = rows.reshape(rows.shape[0], -1)
    return np.array([math.fsum(flat[:, j]) for j in range(flat.shape[1])], dtype=float).reshape(rows.shape[1:])


def steady_from(noise: NoiseModel, proc_from_s: float | None) -> float:
    """Start (s) of the steady window: STEADY_AFTER_S after the last change of the noise."""
    return max(noise.start_s, proc_from_s or 0.0) + STEADY_AFTER_S


def _row_means(a: np.ndarray) -> np.ndarray:
    """Mean over axis 1 of (runs, K, c), one contiguous run at a time (the same bits whatever
    other runs share the array; see metrics.per_run_mean)."""
    return np.array([np.mean(np.ascontiguousarray(row), axis=0) for row in a], dtype=float).reshape(
        (a.shape[0],) + a.shape[2:])


def _run_sums(a: np.ndarray) -> np.ndarray:
    """Each run's sum over time of (runs, K, c), one contiguous run at a time: (runs, c)."""
    return np.array([np.sum(np.ascontiguousarray(row), axis=0) for row in a], dtype=float).reshape(
        (a.shape[0],) + a.shape[2:])


def of_trace(tr: Trace, T: float, noise: NoiseModel, proc_from_s: float | None = None) -> BoundSums:
    """A batch's sums over the steady window (`steady_from`) and, with proc_from_s, per 1-s bin
    after the step."""
    lo = steady_from(noise, proc_from_s)
    keep = (tr.t >= lo - 1e-9) & (tr.t <= float(tr.t[-1]) + 1e-9)
    runs = tr.truth.shape[0]
    with np.errstate(all="ignore"):
        err = tr.est[:, keep, 0:6] - tr.truth[:, keep, 0:6]
        err_state = np.stack([err, tr.est[:, keep, 6:12] - tr.truth[:, keep, 6:12]], axis=-1)
        nees = okf.nees(err_state, tr.P[:, keep])
        nis = okf.nis(tr.nu[:, keep], tr.S[:, keep])
        bins_sq, bins_n = np.zeros((runs, 0, 3)), np.zeros(0, dtype=int)
        if proc_from_s is not None:
            per_bin = max(1, int(round(RECOVERY_BIN_S / T)))
            start = int(np.searchsorted(tr.t, proc_from_s - 1e-9))
            starts = range(start, tr.t.size - per_bin + 1, per_bin)
            pos_err = tr.est[:, :, 0:3] - tr.truth[:, :, 0:3]
            bins_sq = np.stack([_run_sums(pos_err[:, k:k + per_bin] ** 2) for k in starts], axis=1) \
                if len(starts) else bins_sq
            bins_n = np.full(len(starts), runs * per_bin, dtype=int)
        return BoundSums((lo, float(tr.t[-1])), runs * int(np.sum(keep)), _run_sums(err ** 2), _run_sums(nees),
                         _run_sums(nis),
                         np.array([np.mean(np.ascontiguousarray(row)) for row in nees], dtype=float).reshape(runs),
                         _row_means(np.log(tr.q[:, keep])), _row_means(np.log(tr.r[:, keep])), bins_sq, bins_n)


ROW_FIELDS = ("sq_err", "nees", "nis", "nees_run", "log_q_run", "log_r_run", "bin_sq_err")
"""The fields with one row per run."""


def combine(parts: Sequence[BoundSums]) -> BoundSums:
    """Several chunks of the same scenario and period as one, their runs in the order given (seed
    order); the sample counts are added (integers: exact)."""
    first = parts[0]
    rows = {f: np.concatenate([getattr(p, f) for p in parts]) for f in ROW_FIELDS}
    return first._replace(samples=sum(p.samples for p in parts), bin_samples=np.sum([p.bin_samples for p in parts],
                                                                                    axis=0), **rows)


def summary(s: BoundSums, T: float, noise: NoiseModel, proc_from_s: float | None = None) -> dict[str, object]:
    """The bound block, per DOF (m, rad): achieved RMS over runs and the steady window, the RMS the
    filter predicts (bounds.predicted_rms on each run's geometric-mean Q, R), the matched bound
    (None where the scenario has no process or measurement noise), NEES / NIS means with their
    chi-square 95 % bands for the number of runs. With proc_from_s: recovery_s (`recovery`) and
    recovery_bin_s (the strict 1-s form, `recovery` with a window of one bin)."""
    runs = int(s.nees_run.size)
    bin_sq_err = exact_sum(s.bin_sq_err)
    with np.errstate(all="ignore"):
        achieved = np.sqrt(exact_sum(s.sq_err) / s.samples)
        Q, R = np.exp(s.log_q_run), np.exp(s.log_r_run)
        nees, nis = exact_sum(s.nees) / s.samples, exact_sum(s.nis) / s.samples
    matched = bounds.matched_rms(T, noise)
    out: dict[str, object] = {
        "dof": list(DOF_NAMES),
        "achieved_rms": [jsonvalues.number(v) for v in achieved],
        "predicted_rms": [jsonvalues.number(v) for v in bounds.predicted_rms(T, Q, R)],
        "matched_rms": matched,
        "achieved_over_matched": [None if m is None else jsonvalues.number(a / m) for a, m in zip(achieved, matched)],
        "q_used": [jsonvalues.number(v) for v in np.median(Q, axis=0)],
        "r_used": [jsonvalues.number(v) for v in np.median(R, axis=0)],
        "nees": {"mean": jsonvalues.number(np.mean(nees)), "per_dof": [jsonvalues.number(v) for v in nees],
                 "median_of_runs": jsonvalues.number(np.median(s.nees_run)),
                 "band95": list(bounds.chi2_band(runs, 2))},
        "nis": {"mean": jsonvalues.number(np.mean(nis)), "per_dof": [jsonvalues.number(v) for v in nis],
                "band95": list(bounds.chi2_band(runs, 1))},
        "runs": runs,
        "window_s": list(s.window_s),
    }
    if proc_from_s is not None:
        out["recovery_s"] = recovery(bin_sq_err, s.bin_samples, matched, T, RECOVERY_WINDOW_S)
        out["recovery_bin_s"] = recovery(bin_sq_err, s.bin_samples, matched, T, RECOVERY_BIN_S)
        with np.errstate(all="ignore"):
            ratio = np.sqrt(bin_sq_err / s.bin_samples[:, None]) / np.array(
                [np.nan if m is None else m for m in matched[:3]])
        out["recovery_bins"] = [jsonvalues.number(v) for v in np.max(ratio, axis=1)]
    return out


def recovery(bin_sq_err: np.ndarray, bin_samples: np.ndarray, matched: list, T: float,
             window_s: float) -> float | None:
    """Seconds after the process noise step from which the ensemble RMS of each position DOF over
    every later moving window of `window_s` (whole 1-s bins) stays within RECOVERY_FACTOR times
    its matched bound (None when it never does, or there is no bound).

    A 3-s window (recovery_s) asks that the estimate be back at the bound, not that no single 1-s
    bin of 200 runs x 5 samples stray past 1.1 by chance: a bin's RMS itself scatters by a few
    percent (in qstep one bin at 36 s reached 1.12-1.13 for the adaptive preset, 1.07 for the tuned one
    on the same seeds, 16 s after the step). bin_sq_err (bins, 3): the sums of squared position
    errors over the runs per bin (m^2); bin_samples (bins,): run-samples per bin."""
    if any(m is None for m in matched[:3]) or bin_samples.size == 0:
        return None
    width = max(1, int(round(window_s / RECOVERY_BIN_S)))
    limit = (RECOVERY_FACTOR * np.array(matched[:3])) ** 2
    ok = []
    for i in range(bin_samples.size - width + 1):
        with np.errstate(all="ignore"):
            ms = np.sum(bin_sq_err[i:i + width], axis=0) / np.sum(bin_samples[i:i + width])
        ok.append(bool(np.all(ms <= limit)))
    per_bin = max(1, int(round(RECOVERY_BIN_S / T)))
    for i in range(len(ok)):
        if all(ok[i:]):
            return float(i * per_bin * T)
    return None
