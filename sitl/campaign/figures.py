"""PNG figures of one run, laid out like the paper's Figs. 2-5 (4.1) and 6-9 (4.2), of a Monte
Carlo's spread and of a sweep.

Needs matplotlib (the `plots` extra). Paper frame (z up), SI units.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from sitl.campaign.batch import Trace
from sitl.campaign.metrics import DIVERGED_POS_M

POS_LABELS = ("x (m)", "y (m)", "z (m)")
ANG_LABELS = ("phi (rad)", "theta (rad)", "psi (rad)")
S_LABELS = ("s1", "s2", "s3", "s4")
U_LABELS = ("u1 (N)", "u2 (N m)", "u3 (N m)", "u4 (N m)")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _dof_figure(plt, tr: Trace, run: int, cols: slice, labels, title: str):
    fig, axes = plt.subplots(len(labels), 1, sharex=True, figsize=(8, 2.2 * len(labels)))
    for i, (ax, label) in enumerate(zip(axes, labels)):
        j = cols.start + i
        ax.plot(tr.t, tr.y[run, :, j], ".", ms=2, color="0.6", label="measurement")
        ax.plot(tr.t, tr.truth[run, :, j], "-", lw=1.5, label="truth")
        ax.plot(tr.t, tr.est[run, :, j], "--", lw=1.2, label="OKF estimate")
        ax.axhline(tr.ref[run, j], color="k", lw=0.8, ls=":", label="reference")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=8, ncol=4)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t (s)")
    return fig


def _series_figure(plt, t, values: np.ndarray, labels, title: str):
    fig, axes = plt.subplots(len(labels), 1, sharex=True, figsize=(8, 2.0 * len(labels)))
    for i, (ax, label) in enumerate(zip(axes, labels)):
        ax.plot(t, values[:, i], lw=1.2)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t (s)")
    return fig


def diverged_at(tr: Trace, run: int) -> int | None:
    """The first sample index at which run `run` left the bounded region (None if it never did)."""
    with np.errstate(invalid="ignore"):
        err = np.abs(tr.truth[run, :, 0:3] - tr.ref[run, 0:3]).max(axis=-1)
        tilt = np.abs(tr.truth[run, :, 3:5]).max(axis=-1)
        bad = ~(np.isfinite(err) & (err < DIVERGED_POS_M) & (tilt < np.pi / 2))
    return int(np.argmax(bad)) if bad.any() else None


def _until(tr: Trace, k: int) -> Trace:
    """The first k samples of the trace (the reference and fault flags kept whole)."""
    return tr._replace(**{f: getattr(tr, f)[:, :k] for f in ("truth", "y", "est", "P", "nu", "S", "u", "s")},
                       t=tr.t[:k])


def write_run_figures(tr: Trace, out: Path, title: str, run: int = 0) -> list[Path]:
    """positions.png, angles.png, sliding.png, controls.png for run `run` of the trace.

    A run that diverged is drawn up to the moment it left the bounded region, and says so."""
    plt = _pyplot()
    out.mkdir(parents=True, exist_ok=True)
    k_end = diverged_at(tr, run)
    if k_end is not None:
        title += f"; diverged at t = {tr.t[k_end]:.1f} s"
        tr = _until(tr, max(k_end, 2))
    figures = {
        "positions.png": _dof_figure(plt, tr, run, slice(0, 3), POS_LABELS, f"Positions, {title}"),
        "angles.png": _dof_figure(plt, tr, run, slice(3, 6), ANG_LABELS, f"Euler angles, {title}"),
        "sliding.png": _series_figure(plt, tr.t, tr.s[run], S_LABELS, f"Sliding variables, {title}"),
        "controls.png": _series_figure(plt, tr.t, tr.u[run], U_LABELS, f"Controls, {title}"),
    }
    paths = []
    for name, fig in figures.items():
        fig.tight_layout()
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        paths.append(out / name)
    return paths


class Spread(NamedTuple):
    """What montecarlo.png draws: t (K,) in s, and per shown run (n, K) the position error
    |truth - reference| and the estimate's error |estimate - truth| in m."""

    t: np.ndarray
    err: np.ndarray
    est_err: np.ndarray


def spread(tr: Trace, runs: int | None = None) -> Spread:
    """The spread of the first `runs` runs of the trace (all of them by default)."""
    n = tr.truth.shape[0] if runs is None else min(runs, tr.truth.shape[0])
    truth = tr.truth[:n, :, 0:3]
    return Spread(tr.t.copy(), np.linalg.norm(truth - tr.ref[:n, None, 0:3], axis=-1),
                  np.linalg.norm(tr.est[:n, :, 0:3] - truth, axis=-1))


def write_spread_figure(sp: Spread, out: Path, title: str, runs: int | None = None) -> Path:
    """montecarlo.png: position error of every shown run against time, with their median;
    `runs` is the campaign's size when only its first runs are shown."""
    plt = _pyplot()
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for ax, data, label in ((axes[0], sp.err, "|truth - reference| (m)"),
                            (axes[1], sp.est_err, "|estimate - truth| (m)")):
        ax.plot(sp.t, data.T, color="C0", alpha=0.15, lw=0.8)
        ax.plot(sp.t, np.nanmedian(data, axis=0), color="k", lw=1.5, label="median")
        ax.set_ylabel(label)
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend()
    shown = sp.err.shape[0]
    count = f"{shown} runs" if runs is None or runs == shown else f"first {shown} of {runs} runs"
    axes[0].set_title(f"{title}: {count}")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    path = out / "montecarlo.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_sweep_figures(axes, rows, out: Path, title: str, shown: tuple[str, ...]) -> list[Path]:
    """sweep_NAME.png per swept parameter: each metric of `shown` (median and the 5-95 %
    band over the runs) against that parameter, one line per value of the other swept ones.

    axes: sweep.Axis of each swept parameter; rows: sweep.summary_rows (one per cell)."""
    plt = _pyplot()
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for axis in axes:
        name = axis.param.mav_name
        others = [a for a in axes if a is not axis]
        groups: dict[tuple, list] = {}
        for row in rows:
            groups.setdefault(tuple(row[a.param.mav_name] for a in others), []).append(row)
        ncols = 2
        nrows = (len(shown) + ncols - 1) // ncols
        fig, grid = plt.subplots(nrows, ncols, sharex=True, figsize=(10, 2.4 * nrows), squeeze=False)
        numeric = not axis.param.choices
        log_x = numeric and min(axis.values) > 0 and max(axis.values) >= 10 * min(axis.values)
        for ax, metric in zip(grid.flat, shown):
            for i, (key, members) in enumerate(groups.items()):
                members = sorted(members, key=lambda r: r[name])
                x = [r[name] if numeric else axis.values.index(r[name]) for r in members]
                stat = [r[metric] for r in members]
                med = [np.nan if s["median"] is None else s["median"] for s in stat]
                lo = [np.nan if s["q05"] is None else s["q05"] for s in stat]
                hi = [np.nan if s["q95"] is None else s["q95"] for s in stat]
                label = ", ".join(f"{a.param.mav_name}={a.label(v)}" for a, v in zip(others, key)) or "median"
                ax.plot(x, med, "o-", color=f"C{i % 10}", lw=1.4, ms=3, label=label)
                ax.fill_between(x, lo, hi, color=f"C{i % 10}", alpha=0.2, lw=0)
            ax.set_ylabel(metric, fontsize=8)
            ax.grid(alpha=0.3)
            if log_x:
                ax.set_xscale("log")
            if not numeric:
                ax.set_xticks(range(len(axis.values)), [axis.label(v) for v in axis.values])
        for ax in list(grid.flat)[len(shown):]:
            ax.set_visible(False)
        grid[0, 0].legend(fontsize=7)
        for ax in grid[-1]:
            ax.set_xlabel(f"{name} ({axis.param.unit})" if axis.param.unit else name)
        fig.suptitle(f"{title}: median and 5-95 % of the runs against {name}", fontsize=10)
        fig.tight_layout()
        path = out / f"sweep_{name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def write_bound_figure(summaries: dict[str, dict], out: Path, title: str) -> Path:
    """Achieved against predicted against matched RMS per DOF, one group of bars per preset:
    summaries maps a label to a metrics.bound_summary. Positions (m) and angles (rad) apart."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    labels = list(summaries)
    width = 0.8 / max(1, len(labels))
    for ax, dofs, unit in ((axes[0], range(0, 3), "m"), (axes[1], range(3, 6), "rad")):
        names = [summaries[labels[0]]["dof"][i] for i in dofs]
        for j, label in enumerate(labels):
            s = summaries[label]
            x = np.arange(len(names)) + (j - (len(labels) - 1) / 2) * width
            ax.bar(x, [s["achieved_rms"][i] or np.nan for i in dofs], width * 0.9, label=f"{label}: achieved")
            ax.plot(x, [s["predicted_rms"][i] or np.nan for i in dofs], "k_", ms=14, mew=2)
        matched = [summaries[labels[0]]["matched_rms"][i] for i in dofs]
        ax.plot(np.arange(len(names)), [np.nan if m is None else m for m in matched], "r*", ms=12, label="matched bound")
        ax.plot([], [], "k_", ms=14, mew=2, label="predicted (own DARE)")
        ax.set_xticks(np.arange(len(names)), names)
        ax.set_ylabel(f"estimate RMS ({unit})")
        ax.grid(alpha=0.3, axis="y")
    axes[1].legend(fontsize=7, loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "bound.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
