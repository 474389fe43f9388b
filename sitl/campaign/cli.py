"""sitl-batch: the paper's experiments (Section 4) as figures and numbers, and Monte Carlo campaigns.

    sitl-batch paper --scenario 4.1 --controller fixed --filter tuned --out out/4.1
    sitl-batch montecarlo --runs 20 --scenario 4.2 --out out/mc-4.2
    sitl-batch montecarlo --runs 100000 --scenario 4.2 --workers 2 --out out/mc-4.2
    sitl-batch sweep --param OKF_Q_FLOOR=1e-3,3e-3,1e-2 --runs 200 --scenario 4.2 --out out/sweep

    sitl-batch compare --runs 200 --scenario 4.2 --out docs/figures/presets/4.2

metrics.json of a paper, compare or montecarlo run carries, beside the figures of merit, "bound": per DOF the
achieved estimate RMS, the RMS the filter's own steady-state Riccati solution predicts, the matched
bound (true noise), NEES and NIS with their chi-square 95 % bands (sitl.campaign.metrics.bound_summary);
bound.png draws them.

montecarlo and sweep run their seeds in chunks (--chunk runs each), in this process, on a local
dask cluster (--workers W) or on a running one (--scheduler tcp://host:8786): docs/campaigns.md.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from rich.console import Console  # noqa: E402
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn  # noqa: E402

from sitl import okf, params, scenarios  # noqa: E402

from sitl.campaign import batch, chunks as campaign, metrics, sweep  # noqa: E402

log = logging.getLogger("sitl.campaign.batch")


def _ranged(name: str, symbol: str, kind=float):
    """An argparse type that checks the value against the declared range of `symbol`."""
    decl = params.BY_SYMBOL[symbol]

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} takes a number, got {text!r}") from None
        try:
            return decl.check(value)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{name} must be within [{decl.low:g}, {decl.high:g}] {decl.unit}, got {text}") from None

    return parse


def _positive_int(name: str, high: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} takes a whole number, got {text!r}") from None
        if not 1 <= value <= high:
            raise argparse.ArgumentTypeError(f"{name} must be within [1, {high}], got {value}")
        return value

    return parse


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed takes a whole number, got {text!r}") from None
    if not 0 <= value < 2 ** 32:
        raise argparse.ArgumentTypeError(f"--seed must be within [0, 2^32 - 1], got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sitl-batch", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--scenario", choices=sorted(scenarios.SCENARIOS), default="4.1")
    common.add_argument("--dt", type=_ranged("--dt", "dt"), default=0.2, help="control period T in s")
    common.add_argument("--seed", type=_seed, default=0, help="first seed")
    common.add_argument("--filter", choices=params.BY_SYMBOL["filter"].choices, default="tuned")
    common.add_argument("--controller", choices=params.BY_SYMBOL["controller"].choices, default="fixed")
    common.add_argument("--rotors", choices=params.BY_SYMBOL["rotor_clip"].choices, default="ideal",
                        help="what the plant does with a command that needs a negative squared rotor speed")
    common.add_argument("--okf-b", choices=params.BY_SYMBOL["okf_b"].choices, default="zoh",
                        help="the filter's input matrix: Euler (Eq. 5) or zero-order hold")
    common.add_argument("--config", type=Path, help="TOML file of parameter overrides")
    common.add_argument("--out", type=Path, required=True, help="output directory")
    sub.add_parser("paper", parents=[common], help="one run: figures like Figs. 2-9 and metrics.json")
    many = argparse.ArgumentParser(add_help=False)
    many.add_argument("--runs", type=_positive_int("--runs", MAX_RUNS), default=20, help="seeds per campaign")
    many.add_argument("--chunk", type=_positive_int("--chunk", MAX_RUNS),
                      help="runs per task (one vectorised batch); default from the measured batch cost")
    where = many.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int("--workers", 1024),
                       help="start a local dask cluster of W worker processes (needs the cluster extra)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="use the running dask scheduler at ADDRESS, e.g. tcp://host:8786")
    cmp_ = sub.add_parser("compare", parents=[common], help="the three filter presets on the same seeds")
    cmp_.add_argument("--runs", type=_positive_int("--runs", 100000), default=20)
    sub.add_parser("montecarlo", parents=[common, many],
                   help="N seeds in vectorised chunks: metrics.json and montecarlo.png")
    sw = sub.add_parser("sweep", parents=[common, many],
                        help="a grid of parameters, a Monte Carlo per cell: table.csv/json/md, sweep_*.png")
    sw.add_argument("--param", type=_axis, action="append", required=True, metavar="NAME=v1,v2,...",
                    help="a swept parameter (MAVLink name or symbol, docs/params.md); repeatable")
    return parser


MAX_RUNS = 10 ** 7


def _axis(text: str) -> sweep.Axis:
    try:
        return sweep.parse_axis(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--param {exc}") from None


def _base_params(args) -> dict[str, float]:
    """The flags' and --config's parameters, before the scenario derives the tuned filter's."""
    p = params.defaults()
    if args.config is not None:
        p = params.with_overrides(p, params.load_overrides(args.config))
    return params.with_overrides(p, {"dt": args.dt, "filter": args.filter, "controller": args.controller,
                                     "rotor_clip": args.rotors, "okf_b": args.okf_b})


def _params(args) -> dict[str, float]:
    return scenarios.scenario_params(_base_params(args), scenarios.SCENARIOS[args.scenario])


def _run_with_progress(p, scenario, seeds, label: str) -> batch.Trace:
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), transient=False) as bar:
        task = bar.add_task(label, total=scenarios.steps(scenario, p))
        return batch.run(p, scenario, seeds, progress=lambda k: bar.update(task, completed=k + 1))


def _config(args, scenario, seeds: range) -> dict[str, object]:
    return {"scenario": scenario.name, "dt": args.dt, "seeds": [seeds[0], seeds[-1]],
            "filter": args.filter, "controller": args.controller, "rotors": args.rotors, "okf_b": args.okf_b}


def _run_campaign(args, cells: list[dict[str, float]], seeds: range, spread: bool) -> list[campaign.CellResult]:
    """Every cell on `seeds`, in chunks, here or on the cluster the flags name, with a bar of runs."""
    periods = max(scenarios.steps(scenarios.SCENARIOS[args.scenario], p) for p in cells)
    client = None
    if args.workers is not None or args.scheduler is not None:
        client = campaign.connect(args.workers, args.scheduler)
    try:
        workers = None if client is None else max(1, sum(client.nthreads().values()))
        size = args.chunk or campaign.default_chunk(len(seeds), periods, workers)
        where = "in process" if client is None else f"on {workers} dask worker threads"
        cells_x = "" if len(cells) == 1 else f"{len(cells)} cells x "
        log.info("%s%d runs in chunks of %d, %s", cells_x, len(seeds), size, where)
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
        with Progress(*columns, console=Console(stderr=True), transient=False) as bar:
            task = bar.add_task(f"{args.command} {args.scenario} runs", total=len(cells) * len(seeds))
            return campaign.run_cells(cells, args.scenario, seeds, size, client=client, spread=spread,
                                      on_runs=lambda n: bar.advance(task, n))
    finally:
        if client is not None:
            campaign.close(client)


def _montecarlo(args, scenario, seeds: range, title: str) -> None:
    (cell,) = _run_campaign(args, [_params(args)], seeds, spread=True)
    result = metrics.summarise(cell.per_run)
    from sitl.campaign import figures

    figures.write_spread_figure(cell.spread, args.out, title, runs=len(seeds))
    if cell.bound is not None:
        from sitl.campaign import bound_sums

        result["bound"] = bound_sums.summary(cell.bound, args.dt, scenario.noise, scenario.proc_from_s)
    result["config"] = _config(args, scenario, seeds)
    (args.out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    log.info("wrote %s", args.out / "metrics.json")


def _sweep(args, scenario, seeds: range, title: str) -> None:
    base = _base_params(args)
    grid = sweep.cells(args.param)
    cells = [scenarios.scenario_params(params.with_overrides(base, cell), scenario) for cell in grid]
    results = _run_campaign(args, cells, seeds, spread=False)
    rows = sweep.summary_rows(args.param, grid, [r.per_run for r in results])
    config = _config(args, scenario, seeds)
    written = [sweep.write_csv(args.out / "table.csv", args.param, rows),
               sweep.write_json(args.out / "table.json", args.param, rows, config)]
    (args.out / "table.md").write_text(sweep.markdown(args.param, rows))
    from sitl.campaign import figures

    written += figures.write_sweep_figures(args.param, rows, args.out, title, sweep.TABLE_METRICS)
    log.info("wrote %s", ", ".join(str(p) for p in written + [args.out / "table.md"]))


def _compare(args, scenario) -> int:
    """Every filter preset on seeds seed..seed+runs-1, in this process: metrics.json
    {preset: summary with its bound} and bound.png."""
    from sitl.campaign import figures

    seeds = list(range(args.seed, args.seed + args.runs))
    result, bound = {}, {}
    for preset in params.BY_SYMBOL["filter"].choices:
        args.filter = preset
        trace = _run_with_progress(_params(args), scenario, seeds, f"{preset} {scenario.name} x{args.runs}")
        result[preset] = metrics.summarise(metrics.compute(trace))
        result[preset]["bound"] = bound[preset] = metrics.bound_summary(trace, args.dt, scenario.noise,
                                                                          scenario.proc_from_s)
    result["config"] = {"scenario": scenario.name, "dt": args.dt, "seeds": [seeds[0], seeds[-1]],
                        "controller": args.controller, "rotors": args.rotors, "okf_b": args.okf_b}
    figures.write_bound_figure(bound, args.out, f"scenario {scenario.name}, T = {args.dt:g} s, {args.runs} runs")
    (args.out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    log.info("wrote %s", args.out / "metrics.json")
    return 0


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = build_parser().parse_args(argv)
    try:
        p = _params(args)
        if args.command == "sweep":
            sweep.check_axes(args.param, tuned=int(p["filter"]) == okf.Preset.TUNED)
    except (ValueError, OSError) as exc:
        print(f"sitl-batch: error: {exc}", file=sys.stderr)
        return 2
    if importlib.util.find_spec("matplotlib") is None:
        print("sitl-batch: error: the figures need matplotlib: install the plots extra: pip install -e '.[plots]'",
              file=sys.stderr)
        return 2
    scenario = scenarios.SCENARIOS[args.scenario]
    title = f"scenario {scenario.name}, T = {args.dt:g} s, {args.controller} SMC, {args.filter} OKF"
    args.out.mkdir(parents=True, exist_ok=True)
    if args.command == "paper":
        seeds = range(args.seed, args.seed + 1)
        trace = _run_with_progress(p, scenario, list(seeds), f"paper {scenario.name}")
        from sitl.campaign import figures

        result = {k: v[0] for k, v in metrics.compute(trace).items()}
        figures.write_run_figures(trace, args.out, title)
        result["bound"] = metrics.bound_summary(trace, args.dt, scenario.noise, scenario.proc_from_s)
        figures.write_bound_figure({args.filter: result["bound"]}, args.out, title)
        result["config"] = _config(args, scenario, seeds)
        (args.out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
        log.info("wrote %s", args.out / "metrics.json")
        return 0
    if args.command == "compare":
        return _compare(args, scenario)
    seeds = range(args.seed, args.seed + args.runs)
    try:
        (_montecarlo if args.command == "montecarlo" else _sweep)(args, scenario, seeds, title)
    except campaign.MissingExtra as exc:
        flag = "--workers" if args.workers is not None else "--scheduler"
        print(f"sitl-batch: error: {flag} needs {exc}", file=sys.stderr)
        return 2
    except campaign.ClusterUnreachable as exc:
        print(f"sitl-batch: error: --scheduler: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
