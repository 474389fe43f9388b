"""sitl-batch: the paper's experiments (Section 4) as figures and numbers, and Monte Carlo campaigns.

    sitl-batch paper --scenario 4.1 --controller fixed --filter tuned --out out/4.1
    sitl-batch montecarlo --runs 20 --scenario 4.2 --out out/mc-4.2
    sitl-batch compare --runs 200 --scenario 4.2 --out docs/figures/presets-4.2

metrics.json carries, beside the figures of merit, "bound": per DOF the achieved estimate RMS, the
RMS the filter's own steady-state Riccati solution predicts, the matched bound (true noise), NEES
and NIS with their chi-square 95 % bands (sitl.metrics.bound_summary); bound.png draws them.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from rich.console import Console  # noqa: E402
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn  # noqa: E402

from sitl import batch, metrics, params, scenarios  # noqa: E402

log = logging.getLogger("sitl.batch")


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
    mc = sub.add_parser("montecarlo", parents=[common], help="N seeds in one vectorised batch")
    mc.add_argument("--runs", type=_positive_int("--runs", 100000), default=20)
    cmp_ = sub.add_parser("compare", parents=[common], help="the three filter presets on the same seeds")
    cmp_.add_argument("--runs", type=_positive_int("--runs", 100000), default=20)
    return parser


def _params(args) -> dict[str, float]:
    p = params.defaults()
    if args.config is not None:
        p = params.with_overrides(p, params.load_overrides(args.config))
    p = params.with_overrides(p, {"dt": args.dt, "filter": args.filter, "controller": args.controller,
                                  "rotor_clip": args.rotors, "okf_b": args.okf_b})
    return batch.scenario_params(p, scenarios.SCENARIOS[args.scenario])


def _run_with_progress(p, scenario, seeds, label: str) -> batch.Trace:
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), transient=False) as bar:
        task = bar.add_task(label, total=scenarios.steps(scenario, p))
        return batch.run(p, scenario, seeds, progress=lambda k: bar.update(task, completed=k + 1))


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = build_parser().parse_args(argv)
    try:
        p = _params(args)
    except (ValueError, OSError) as exc:
        print(f"sitl-batch: error: {exc}", file=sys.stderr)
        return 2
    scenario = scenarios.SCENARIOS[args.scenario]
    if args.command == "compare":
        return _compare(args, scenario)
    runs = 1 if args.command == "paper" else args.runs
    seeds = list(range(args.seed, args.seed + runs))
    title = f"scenario {scenario.name}, T = {args.dt:g} s, {args.controller} SMC, {args.filter} OKF"
    trace = _run_with_progress(p, scenario, seeds, f"{args.command} {scenario.name} x{runs}")
    per_run = metrics.compute(trace)
    args.out.mkdir(parents=True, exist_ok=True)
    from sitl import figures

    if args.command == "paper":
        result = {k: v[0] for k, v in per_run.items()}
        figures.write_run_figures(trace, args.out, title)
    else:
        result = metrics.summarise(per_run)
        figures.write_spread_figure(trace, args.out, title)
    result["bound"] = metrics.bound_summary(trace, args.dt, scenario.noise, scenario.proc_from_s)
    figures.write_bound_figure({args.filter: result["bound"]}, args.out, title)
    result["config"] = {"scenario": scenario.name, "dt": args.dt, "seeds": [seeds[0], seeds[-1]],
                        "filter": args.filter, "controller": args.controller, "rotors": args.rotors,
                        "okf_b": args.okf_b}
    (args.out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    log.info("wrote %s", args.out / "metrics.json")
    return 0


def _compare(args, scenario) -> int:
    """Every filter preset on seeds seed..seed+runs-1: metrics.json {preset: summary} and bound.png."""
    from sitl import figures

    seeds = list(range(args.seed, args.seed + args.runs))
    result, bound = {}, {}
    for preset in params.BY_SYMBOL["filter"].choices:
        args.filter = preset
        p = _params(args)
        trace = _run_with_progress(p, scenario, seeds, f"{preset} {scenario.name} x{args.runs}")
        result[preset] = metrics.summarise(metrics.compute(trace))
        result[preset]["bound"] = bound[preset] = metrics.bound_summary(trace, args.dt, scenario.noise,
                                                                          scenario.proc_from_s)
    result["config"] = {"scenario": scenario.name, "dt": args.dt, "seeds": [seeds[0], seeds[-1]],
                        "controller": args.controller, "rotors": args.rotors, "okf_b": args.okf_b}
    args.out.mkdir(parents=True, exist_ok=True)
    figures.write_bound_figure(bound, args.out, f"scenario {scenario.name}, T = {args.dt:g} s, {args.runs} runs")
    (args.out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    log.info("wrote %s", args.out / "metrics.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
