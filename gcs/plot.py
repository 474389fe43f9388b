"""gcs-plot FILE: one PNG of how the filter did, from a gcs-monitor tlog or a sitl-quad ULog.

Per axis (north, east, down): the estimate against the truth with the filter's 2-sigma band, and
the error against its +-2 sigma; under them the NEES (3 dof) against its chi-square 95 % band. A
fleet tlog without --system gives the fleet's distribution instead: per axis the median and 95th
percentile of |error| over the vehicles, and of the NEES. The data come from gcs.plotdata; here is
only matplotlib (the `plots` extra; its Agg canvas, no screen, no pyplot state) and the command line.
gcs-monitor --plot draws the same figure from its own run (figure_for, write_png).
"""

from __future__ import annotations

import argparse
import io
import math
import os
import sys

import numpy as np

from gcs import plotdata
from gcs.plotdata import AXES, Flight, PlotDataError, Track

PLOTS_HINT = "pip install 'sitl-quad[plots]'"
FIGSIZE_IN = (11.0, 10.0)
DPI = 80
"""880 x 800 pixels: readable, and a PNG of a few tens of kB."""
TRUTH_COLOUR, ESTIMATE_COLOUR, ERROR_COLOUR = "black", "tab:blue", "tab:red"
SIGMA_COLOUR, BAND_COLOUR = "0.45", "tab:green"


def missing_plot_modules(path: str | None = None) -> str | None:
    """None when matplotlib (and, for a .ulg, pyulog) import; else the one-line message naming the extra."""
    needed = ["matplotlib"] + (["pyulog"] if path and path.lower().endswith(".ulg") else [])
    for module in needed:
        try:
            __import__(module)
        except ImportError:
            return f"{module} is not installed: {PLOTS_HINT}"
    return None


def _new_figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    grid = figure.add_gridspec(4, 2, height_ratios=(1, 1, 1, 1.1))
    return figure, grid


def _share(values: np.ndarray) -> str:
    return f"{100.0 * np.mean(values):.0f} %" if len(values) else "-"


def _nees_panel(ax, time_s: np.ndarray, series: list[tuple[str, np.ndarray, dict]], what: str) -> None:
    low, high = plotdata.nees_band()
    ax.set_label("nees")
    ax.axhspan(low, high, color=BAND_COLOUR, alpha=0.15,
               label=f"χ² {plotdata.CONFIDENCE:.0%} band, {plotdata.NEES_DOF} dof: {low:.2f} .. {high:.2f}")
    for label, values, style in series:
        ax.plot(time_s, values, label=label, **style)
    first = series[0][1]
    finite = first[np.isfinite(first)]
    inside = _share((finite >= low) & (finite <= high))
    mean = f"{np.mean(finite):.2f}" if len(finite) else "-"
    ax.set_title(f"NEES of the position ({plotdata.NEES_DOF} dof){what}: mean {mean} (consistent: "
                 f"{plotdata.NEES_DOF}), {inside} inside the band", fontsize=10)
    top = max(1.5 * high, 1.1 * float(np.percentile(finite, 99.5))) if len(finite) else 1.5 * high
    ax.set_ylim(0.0, top)
    ax.set_xlabel("time since the log's start (s)")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)


def _error_limit(error: np.ndarray, two_sigma: np.ndarray) -> float | None:
    """The error panel's half height (m): room for nearly all errors and the settled 2-sigma, so
    that the filter's large start-up 2-sigma does not squash the rest (it runs off the top)."""
    parts = [np.percentile(np.abs(v[np.isfinite(v)]), q) for v, q in ((error, 99.5), (two_sigma, 75.0))
             if np.isfinite(v).any()]
    limit = 1.5 * max(parts) if parts else 0.0
    return limit if math.isfinite(limit) and limit > 0.0 else None


def draw_track(track: Track, title: str, sigma_note: str):
    """The figure of one vehicle; every panel's Axes is labelled '<axis>/estimate', '<axis>/error' or
    'nees', every line by what it is ('truth', 'estimate', 'error', '+2σ', '-2σ', 'NEES')."""
    figure, grid = _new_figure()
    t = track.time_s
    error, two_sigma = track.error, track.two_sigma
    for k, axis in enumerate(AXES):
        left = figure.add_subplot(grid[k, 0])
        left.set_label(f"{axis}/estimate")
        estimate = track.estimate[:, k]
        left.fill_between(t, estimate - two_sigma[:, k], estimate + two_sigma[:, k], color=ESTIMATE_COLOUR,
                          alpha=0.25, linewidth=0, label="estimate ±2σ")
        left.plot(t, track.truth[:, k], color=TRUTH_COLOUR, linewidth=1.0, label="truth")
        left.plot(t, estimate, color=ESTIMATE_COLOUR, linewidth=0.8, label="estimate")
        left.set_ylabel(f"{axis} (m)")
        left.set_title(f"{axis}: estimate and truth (local NED)", fontsize=10)
        left.legend(loc="best", fontsize=8)
        left.grid(alpha=0.3)
        right = figure.add_subplot(grid[k, 1], sharex=left)
        right.set_label(f"{axis}/error")
        right.plot(t, two_sigma[:, k], color=SIGMA_COLOUR, linewidth=0.8, linestyle="--", label="+2σ")
        right.plot(t, -two_sigma[:, k], color=SIGMA_COLOUR, linewidth=0.8, linestyle="--", label="-2σ")
        right.plot(t, error[:, k], color=ERROR_COLOUR, linewidth=0.8, label="error")
        judged = np.isfinite(two_sigma[:, k])
        rms = math.sqrt(np.mean(error[:, k] ** 2)) if len(t) else math.nan
        right.set_title(f"{axis} error = estimate - truth: RMS {rms:.4f} m, "
                        f"{_share(np.abs(error[judged, k]) <= two_sigma[judged, k])} inside ±2σ", fontsize=10)
        right.set_ylabel("m")
        limit = _error_limit(error[:, k], two_sigma[:, k])
        if limit is not None:
            right.set_ylim(-limit, limit)
        right.legend(loc="lower right", ncol=3, fontsize=8)
        right.grid(alpha=0.3)
    nees_ax = figure.add_subplot(grid[3, :])
    _nees_panel(nees_ax, t, [("NEES", track.nees, {"color": ESTIMATE_COLOUR, "linewidth": 0.7})], "")
    figure.suptitle(f"{title} · system {track.system_id} · {len(t)} pairs\n{sigma_note}", fontsize=11)
    return figure


def draw_fleet(distribution: plotdata.FleetDistribution, vehicles: int, title: str, sigma_note: str):
    """The fleet's figure: per axis an Axes labelled '<axis>/fleet' with lines 'median |error|',
    '95th percentile |error|', 'median 2σ'; the NEES Axes 'nees' with 'median NEES', '95th percentile NEES'."""
    figure, grid = _new_figure()
    t = distribution.time_s
    for k, axis in enumerate(AXES):
        ax = figure.add_subplot(grid[k, :])
        ax.set_label(f"{axis}/fleet")
        ax.plot(t, distribution.median_two_sigma[:, k], color=SIGMA_COLOUR, linestyle="--", linewidth=0.9,
                label="median 2σ")
        ax.plot(t, distribution.p95_abs_error[:, k], color=ERROR_COLOUR, linewidth=0.9,
                label="95th percentile |error|")
        ax.plot(t, distribution.median_abs_error[:, k], color=ESTIMATE_COLOUR, linewidth=0.9, label="median |error|")
        ax.set_ylabel(f"|{axis} error| (m)")
        ax.set_title(f"{axis}: |estimate - truth| across the fleet, per {plotdata.FLEET_BIN_S:g} s", fontsize=10)
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    nees_ax = figure.add_subplot(grid[3, :])
    _nees_panel(nees_ax, t, [
        ("median NEES", distribution.median_nees, {"color": ESTIMATE_COLOUR, "linewidth": 0.9}),
        ("95th percentile NEES", distribution.p95_nees, {"color": ERROR_COLOUR, "linewidth": 0.9})],
                " across the fleet (median)")
    figure.suptitle(f"{title} · fleet of {vehicles} vehicles\n{sigma_note}", fontsize=11)
    return figure


def figure_for(flight: Flight, system: int | None = None, window: tuple[float, float] | None = None,
               title: str | None = None):
    """The figure of a flight: one vehicle (system, or the only one), else the fleet's distribution.
    window: (start s, end s) from the log's start. Raises PlotDataError when nothing is left to draw."""
    if window is not None:
        whole = flight
        flight = flight.window(*window)
        if not any(len(t.time_s) for t in flight.tracks.values()):
            spans = [(t.time_s[0], t.time_s[-1]) for t in whole.tracks.values() if len(t.time_s)]
            raise PlotDataError(f"argument --window: no pair between {window[0]:g} and {window[1]:g} s "
                                f"(the log has pairs from {min(a for a, _ in spans):.1f} to "
                                f"{max(b for _, b in spans):.1f} s)")
    title = title or flight.source
    if window is not None:
        title += f" · {window[0]:g} .. {window[1]:g} s"
    if system is not None:
        if system not in flight.tracks:
            raise PlotDataError(f"argument --system: no pairs of system {system} (systems with pairs: "
                                f"{', '.join(map(str, sorted(flight.tracks))) or 'none'})")
        return draw_track(flight.tracks[system], title, flight.sigma_note)
    tracks = [t for t in flight.tracks.values() if len(t.time_s)]
    if len(tracks) == 1:
        return draw_track(tracks[0], title, flight.sigma_note)
    return draw_fleet(plotdata.fleet_distribution(tracks), len(tracks), title, flight.sigma_note)


PNG_COLOURS = 128
"""The PNG is saved with a palette of this many colours (Pillow's quantize; matplotlib depends on
Pillow): a third of the size of matplotlib's full-colour PNG, and the eye sees no difference."""


def write_png(figure, path: str) -> None:
    from PIL import Image

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    buffer.seek(0)
    with Image.open(buffer) as image:
        image.convert("RGB").quantize(PNG_COLOURS).save(path, format="PNG", optimize=True)


def _window(text: str) -> tuple[float, float]:
    """An argparse type: A:B, seconds from the log's start, 0 <= A < B (either side may be empty)."""
    start, colon, end = text.partition(":")
    try:
        if not colon:
            raise ValueError
        window = (float(start) if start.strip() else 0.0, float(end) if end.strip() else math.inf)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A:B in seconds from the log's start, got {text!r}") from None
    if not (0.0 <= window[0] < window[1]) or math.isnan(window[0]):
        raise argparse.ArgumentTypeError(f"expected A:B with 0 <= A < B (seconds from the log's start), got {text!r}")
    return window


def _system(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"expected a system id 1-255, got {text!r}")
    return value


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        """One line, naming the flag: `gcs-plot: error: argument --window: ...`, exit status 2."""
        self.exit(2, f"{self.prog}: error: {message}\n")


def _build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="gcs-plot", description="Plot the position estimate against the truth, its error and NEES, "
                "from a gcs-monitor .tlog or a sitl-quad .ulg, into one PNG. See docs/gcs.md, 'Logs and plots'.")
    p.add_argument("file", metavar="FILE",
                   help="a .tlog recorded by gcs-monitor --tlog, or a .ulg from sitl-quad --log-dir")
    p.add_argument("--out", metavar="FILE.png", help="the PNG to write (default: FILE with .png)")
    p.add_argument("--window", type=_window, metavar="A:B", help="only seconds A to B from the log's start")
    p.add_argument("--system", type=_system, metavar="N", help="one vehicle of a fleet tlog (default: the only one, "
                   "or the fleet's error distribution)")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    missing = missing_plot_modules(args.file)
    if missing:
        print(f"gcs-plot: {missing}", file=sys.stderr)
        return 2
    if not os.path.isfile(args.file):
        parser.error(f"argument FILE: no such file {args.file!r}")
    out = args.out or os.path.splitext(args.file)[0] + ".png"
    if not out.lower().endswith(".png"):
        parser.error(f"argument --out: must name a .png file, got {out!r}")
    if args.system is not None and args.file.lower().endswith(".ulg"):
        parser.error("argument --system: a ULog holds one vehicle; --system is for a fleet tlog")
    try:
        figure = figure_for(plotdata.load(args.file), args.system, args.window)
        write_png(figure, out)
    except PlotDataError as error:
        print(f"gcs-plot: error: {error}", file=sys.stderr)
        return 1 if not str(error).startswith("argument") else 2
    except OSError as error:
        print(f"gcs-plot: error: argument --out: cannot write {out}: {error.strerror or error}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
