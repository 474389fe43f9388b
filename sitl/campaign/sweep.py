"""Parameter sweeps: a grid of declared parameters, every cell a Monte Carlo on the same seeds,
written as a table (CSV, JSON with medians and 5/95 % quantiles of each metric, Markdown).

    sitl-batch sweep --param SMC_FIX_MARGIN=0.1,0.25 --param OKF_Q_FLOOR=1e-3,3e-3,1e-2 \\
        --runs 200 --scenario 4.2 --out out/sweep
"""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path
from typing import Mapping, NamedTuple, Sequence

from sitl import params


from sitl.campaign import metrics

DERIVED_BY_TUNED = ("q_pos", "q_ang", "r_pos", "r_ang")
"""Set from the scenario's noise by the tuned preset (scenarios.scenario_params): sweeping them
there would change nothing; OKF_Q_FLOOR is the tuned filter's own knob."""

TABLE_METRICS = ("settle_time_s", "track_rms_m", "rms_est_pos_m", "rms_meas_pos_m", "rms_est_ang_rad",
                 "nees_mean", "nis_mean", "max_tilt_rad")
"""The metrics of table.md and of the figures (the CSV and JSON have every metric)."""

LEVELS = (0.05, 0.95)


class Axis(NamedTuple):
    """One swept parameter and its values (as stored: option values are their integers)."""

    param: params.Param
    values: tuple[float, ...]

    def label(self, value: float) -> str:
        return self.param.choice_name(value)


def parse_axis(text: str) -> Axis:
    """`NAME=v1,v2,...` (NAME a MAVLink name or a symbol; option values by name or number).

    ValueError names the parameter and its allowed range."""
    name, sep, raw = text.partition("=")
    param = params.BY_MAV_NAME.get(name.strip()) or params.BY_SYMBOL.get(name.strip())
    if not sep or not raw.strip():
        raise ValueError(f"takes NAME=v1,v2,..., got {text!r}")
    if param is None:
        raise ValueError(f"unknown parameter {name.strip()!r} (see docs/params.md)")
    values = []
    for item in raw.split(","):
        item = item.strip()
        try:
            value: object = float(item)
        except ValueError:
            value = item
        values.append(params.with_overrides({}, {param.symbol: value})[param.symbol])
    if len(set(values)) != len(values):
        raise ValueError(f"{param.mav_name}: a value is given twice in {raw!r}")
    return Axis(param, tuple(values))


def check_axes(axes: Sequence[Axis], tuned: bool) -> None:
    """ValueError for a parameter swept twice, or one the tuned preset overwrites."""
    symbols = [a.param.symbol for a in axes]
    for s in set(symbols):
        if symbols.count(s) > 1:
            raise ValueError(f"{params.BY_SYMBOL[s].mav_name} is swept twice")
    for a in axes:
        if tuned and a.param.symbol in DERIVED_BY_TUNED:
            raise ValueError(f"{a.param.mav_name} is set from the scenario's noise by the tuned filter: "
                             "sweep OKF_Q_FLOOR, or use --filter paper")


def cells(axes: Sequence[Axis]) -> list[dict[str, float]]:
    """The grid: one {symbol: value} per cell, the last axis varying fastest."""
    return [dict(zip((a.param.symbol for a in axes), combo)) for combo in itertools.product(*(a.values for a in axes))]


def summary_rows(axes: Sequence[Axis], grid: Sequence[Mapping[str, float]],
                 per_run: Sequence[Mapping[str, Sequence]]) -> list[dict[str, object]]:
    """One row per cell: the swept values (by MAVLink name) and metrics.quantiles of its runs."""
    rows = []
    for cell, runs in zip(grid, per_run):
        row: dict[str, object] = {a.param.mav_name: cell[a.param.symbol] for a in axes}
        row.update(metrics.quantiles(runs, LEVELS))
        rows.append(row)
    return rows


def _stat_names() -> tuple[str, ...]:
    return ("median",) + tuple(f"q{round(100 * q):02d}" for q in LEVELS)


def write_csv(path: Path, axes: Sequence[Axis], rows: Sequence[Mapping[str, object]]) -> Path:
    """table.csv: a row per cell, columns NAME..., runs, n_stable, METRIC_median/_q05/_q95."""
    names = [a.param.mav_name for a in axes]
    keys = [k for k, v in rows[0].items() if isinstance(v, dict)]
    header = names + ["runs", "n_stable"] + [f"{k}_{s}" for k in keys for s in _stat_names()]
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(header)
        for row in rows:
            stats = ["" if row[k][s] is None else repr(row[k][s]) for k in keys for s in _stat_names()]
            out.writerow([repr(row[n]) for n in names] + [row["runs"], row["n_stable"]] + stats)
    return path


def write_json(path: Path, axes: Sequence[Axis], rows: Sequence[Mapping[str, object]],
               config: Mapping[str, object]) -> Path:
    """table.json: {"config", "swept": {NAME: values}, "cells": rows}."""
    doc = {"config": dict(config), "swept": {a.param.mav_name: list(a.values) for a in axes}, "cells": list(rows)}
    path.write_text(json.dumps(doc, indent=2) + "\n")
    return path


def _cell(stats: Mapping[str, object] | None) -> str:
    if stats is None or stats["median"] is None:
        return "-"
    return f"{stats['median']:.3g} [{stats['q05']:.3g}, {stats['q95']:.3g}]"


def markdown(axes: Sequence[Axis], rows: Sequence[Mapping[str, object]]) -> str:
    """table.md: medians and [5 %, 95 %] quantiles of TABLE_METRICS, a row per cell."""
    names = [a.param.mav_name for a in axes]
    head = names + ["stable"] + list(TABLE_METRICS)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        swept = [a.label(row[a.param.mav_name]) for a in axes]
        lines.append("| " + " | ".join(swept + [f"{row['n_stable']}/{row['runs']}"]
                                       + [_cell(row.get(m)) for m in TABLE_METRICS]) + " |")
    return "\n".join(lines) + "\n"
