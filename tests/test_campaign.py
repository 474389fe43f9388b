"""Campaigns in chunks: the same numbers run by run whatever the chunking or the workers, on a
real dask LocalCluster of worker processes; a killed worker's chunk is run again; sweeps write
their table and figures."""

from __future__ import annotations

import csv
import functools
import json
import os
import sys

import numpy as np
import pytest

from sitl import params, scenarios


from sitl.campaign import batch, cli as batch_cli, bound_sums, chunks as campaign, metrics

distributed = pytest.importorskip("distributed", reason="needs the cluster extra (dask[distributed])")

SCENARIO = "4.2"


def _params(**overrides) -> dict[str, float]:
    p = params.with_overrides(params.defaults(), {"dt": 0.2, **overrides})
    return scenarios.scenario_params(p, scenarios.SCENARIOS[SCENARIO])


def _one_batch(p, seeds) -> dict[str, np.ndarray]:
    """The single-process path: every seed in one vectorised batch."""
    per_run = metrics.compute(batch.run(p, scenarios.SCENARIOS[SCENARIO], list(seeds)))
    return {k: np.asarray(v, dtype=bool if k == "stable" else float) for k, v in per_run.items()}


def _assert_same_runs(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    assert got.keys() == want.keys()
    for k in want:
        assert np.array_equal(got[k], want[k], equal_nan=True), k


@pytest.fixture(scope="module")
def client():
    """Two worker processes, one thread each (what --workers 2 starts)."""
    c = campaign.connect(workers=2)
    yield c
    campaign.close(c)


def test_two_workers_in_chunks_of_7_match_one_batch_run_by_run(client):
    p, seeds = _params(), range(100, 140)
    (cell,) = campaign.run_cells([p], SCENARIO, seeds, 7, client=client)
    want = _one_batch(p, seeds)
    _assert_same_runs(cell.per_run, want)
    assert metrics.summarise(cell.per_run) == metrics.summarise(metrics.compute(
        batch.run(p, scenarios.SCENARIOS[SCENARIO], list(seeds))))
    assert want["stable"].all() and np.all(np.isfinite(want["track_rms_m"]))


@pytest.mark.parametrize("size", [1, 3, 13])
def test_in_process_chunks_match_one_batch(size):
    p, seeds = _params(), range(5, 18)
    (cell,) = campaign.run_cells([p], SCENARIO, seeds, size)
    _assert_same_runs(cell.per_run, _one_batch(p, seeds))


def _dies_once(marker: str, *args):
    """The chunk task, except that the first call anywhere kills its own worker process."""
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return campaign.run_chunk(*args)
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    os._exit(1)


def test_a_killed_worker_has_its_chunk_run_again(client, tmp_path):
    marker = tmp_path / "killed"
    p, seeds = _params(), range(0, 12)
    before = set(client.run(os.getpid).values())
    (cell,) = campaign.run_cells([p], SCENARIO, seeds, 4, client=client,
                                 task=functools.partial(_dies_once, str(marker)))
    killed = int(marker.read_text())
    assert killed in before
    _assert_same_runs(cell.per_run, _one_batch(p, seeds))
    client.wait_for_workers(2, timeout=60)
    assert killed not in set(client.run(os.getpid).values())


def test_diverging_runs_are_results_counted_unstable(client):
    p = _params(controller="paper")  # Eq. 4 as printed diverges at T = 0.2 s
    (cell,) = campaign.run_cells([p], SCENARIO, range(6), 3, client=client)
    summary = metrics.summarise(cell.per_run)
    assert summary["runs"] == 6 and summary["n_stable"] == 0


class _CountingClient:
    """The real client, counting chunks submitted and not yet collected."""

    def __init__(self, client):
        self.client, self.submitted, self.most_outstanding, self.collected = client, 0, 0, 0

    def nthreads(self):
        return self.client.nthreads()

    def submit(self, *args, **kw):
        self.submitted += 1
        self.most_outstanding = max(self.most_outstanding, self.submitted - self.collected)
        return self.client.submit(*args, **kw)


def test_chunks_are_submitted_lazily_with_a_bounded_queue(client):
    counting = _CountingClient(client)

    def collected(n):
        counting.collected += 1

    campaign.run_cells([_params()], SCENARIO, range(20), 2, client=counting, in_flight=3, on_runs=collected)
    assert counting.submitted == 10 and counting.collected == 10
    assert counting.most_outstanding == 3


def test_default_chunk_fits_the_trace_budget_and_feeds_every_worker():
    periods = scenarios.steps(scenarios.SCENARIOS["4.2"], {"dt": 0.01})
    size = campaign.default_chunk(10 ** 6, periods)
    assert size * periods * batch.TRACE_BYTES_PER_PERIOD_RUN <= campaign.TRACE_BUDGET_BYTES
    for runs, workers in ((40, 2), (1000, 2), (10 ** 5, 8), (7, 4)):
        chunks = -(-runs // campaign.default_chunk(runs, 200, workers))
        assert chunks >= min(runs, workers), (runs, workers)
        if runs >= 1000:
            assert chunks >= campaign.CHUNKS_PER_WORKER * workers, (runs, workers)
    assert campaign.default_chunk(3, 200) == 3


def test_sweep_of_2_by_2_cells_writes_its_table_and_figures(tmp_path):
    out = tmp_path / "sweep"
    rc = batch_cli.main(["sweep", "--scenario", SCENARIO, "--runs", "10", "--chunk", "4", "--out", str(out),
                         "--param", "SMC_FORM=paper,fixed", "--param", "OKF_Q_FLOOR=1e-3,1e-2"])
    assert rc == 0
    with open(out / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["SMC_FORM"], r["OKF_Q_FLOOR"]) for r in rows] == [
        ("0.0", "0.001"), ("0.0", "0.01"), ("1.0", "0.001"), ("1.0", "0.01")]
    assert [int(r["n_stable"]) for r in rows] == [0, 0, 10, 10]
    table = json.loads((out / "table.json").read_text())
    assert table["swept"] == {"SMC_FORM": [0.0, 1.0], "OKF_Q_FLOOR": [0.001, 0.01]}
    fixed = table["cells"][2]["track_rms_m"]
    assert fixed["q05"] <= fixed["median"] <= fixed["q95"]
    want = _one_batch(_params(controller="fixed", q_floor=1e-3), range(10))
    assert fixed["median"] == float(np.median(want["track_rms_m"]))
    assert table["cells"][0]["track_rms_m"]["median"] is None  # every paper-form run diverged
    assert "| paper | 0.001 | 0/10 |" in (out / "table.md").read_text()
    for name in ("SMC_FORM", "OKF_Q_FLOOR"):
        assert (out / f"sweep_{name}.png").stat().st_size > 10_000


def test_sweep_rejects_a_parameter_the_tuned_filter_sets(tmp_path, capsys):
    rc = batch_cli.main(["sweep", "--runs", "2", "--out", str(tmp_path), "--param", "OKF_Q_POS=1e-3,1e-2"])
    assert rc == 2 and "OKF_Q_FLOOR" in capsys.readouterr().err


def test_sweep_values_outside_the_range_name_the_flag(tmp_path, capsys):
    with pytest.raises(SystemExit):
        batch_cli.main(["sweep", "--runs", "2", "--out", str(tmp_path), "--param", "SMC_FIX_MARGIN=0.1,2"])
    err = capsys.readouterr().err
    assert "--param" in err and "SMC_FIX_MARGIN" in err and "0.95" in err


def test_a_cluster_flag_without_dask_names_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed now raises ImportError
    rc = batch_cli.main(["montecarlo", "--runs", "2", "--workers", "2", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "--workers" in err and ".[cluster]" in err


def test_an_unreachable_scheduler_is_named(tmp_path, capsys, monkeypatch):
    import socket

    monkeypatch.setattr(campaign, "CONNECT_TIMEOUT_S", 2.0)
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rc = batch_cli.main(["montecarlo", "--runs", "2", "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "--scheduler" in err and f"127.0.0.1:{port}" in err


def test_montecarlo_on_workers_writes_the_same_metrics_json_as_in_process(tmp_path):
    args = ["montecarlo", "--scenario", SCENARIO, "--runs", "9", "--chunk", "4"]
    assert batch_cli.main(args + ["--out", str(tmp_path / "here")]) == 0
    assert batch_cli.main(args + ["--workers", "2", "--out", str(tmp_path / "cluster")]) == 0
    here = (tmp_path / "here" / "metrics.json").read_text()
    assert here == (tmp_path / "cluster" / "metrics.json").read_text()
    assert json.loads(here)["runs"] == 9 and (tmp_path / "cluster" / "montecarlo.png").exists()


def _assert_close_block(got, want, rel=1e-9):
    """Two bound blocks equal up to floating rounding (None where the other is None)."""
    if isinstance(want, dict):
        assert got.keys() == want.keys()
        for k in want:
            _assert_close_block(got[k], want[k], rel)
    elif isinstance(want, list):
        assert len(got) == len(want)
        for g, w in zip(got, want):
            _assert_close_block(g, w, rel)
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=rel, abs=0.0)
    else:
        assert got == want


@pytest.mark.parametrize("size", [2, 5])
def test_chunked_bound_sums_give_the_bound_block_of_one_batch(size):
    """A process noise step (recovery bins) and the adaptive preset (Q, R vary per run)."""
    scenario = scenarios.SCENARIOS["qstep"]
    p = scenarios.scenario_params(params.with_overrides(params.defaults(), {"dt": 0.2, "filter": "adaptive"}), scenario)
    seeds = range(3, 10)
    (cell,) = campaign.run_cells([p], "qstep", seeds, size)
    got = bound_sums.summary(cell.bound, 0.2, scenario.noise, scenario.proc_from_s)
    want = metrics.bound_summary(batch.run(p, scenario, list(seeds)), 0.2, scenario.noise, scenario.proc_from_s)
    _assert_close_block(got, want)
    assert got["runs"] == 7 and got["recovery_bins"] and got["nees"]["mean"] > 0.0


def test_bound_sums_of_a_run_do_not_depend_on_its_chunk():
    """Run 4's per-run rows are the same bits in a chunk of 1 and in a chunk of 6."""
    p, scenario = _params(filter="adaptive"), scenarios.SCENARIOS[SCENARIO]
    alone = bound_sums.of_trace(batch.run(p, scenario, [4]), 0.2, scenario.noise)
    among = bound_sums.of_trace(batch.run(p, scenario, [1, 2, 3, 4, 5, 6]), 0.2, scenario.noise)
    for field in ("nees_run", "log_q_run", "log_r_run"):
        assert np.array_equal(getattr(alone, field)[0], getattr(among, field)[3]), field


def test_bound_block_matches_the_direct_formulas_on_one_batch():
    """achieved RMS and NEES mean as plain numpy over runs and the steady window [20, 40] s."""
    p, scenario = _params(), scenarios.SCENARIOS[SCENARIO]
    tr = batch.run(p, scenario, [0, 1, 2])
    block = metrics.bound_summary(tr, 0.2, scenario.noise)
    keep = tr.t >= 20.0 - 1e-9
    err = tr.est[:, keep, 0:6] - tr.truth[:, keep, 0:6]
    assert block["achieved_rms"] == pytest.approx(np.sqrt(np.mean(err ** 2, axis=(0, 1))), rel=1e-12)
    e = np.stack([err, tr.est[:, keep, 6:12] - tr.truth[:, keep, 6:12]], axis=-1)
    from sitl import okf

    assert block["nees"]["mean"] == pytest.approx(float(np.mean(okf.nees(e, tr.P[:, keep]))), rel=1e-12)


def test_montecarlo_metrics_json_carries_the_bound_block(tmp_path):
    args = ["montecarlo", "--scenario", "qstep", "--filter", "adaptive", "--runs", "5", "--chunk", "2",
            "--out", str(tmp_path)]
    assert batch_cli.main(args) == 0
    block = json.loads((tmp_path / "metrics.json").read_text())["bound"]
    assert block["runs"] == 5 and block["window_s"][0] == 30.0
    assert len(block["recovery_bins"]) >= 19 and all(v > 0 for v in block["achieved_rms"])


def test_montecarlo_metrics_json_is_byte_identical_whatever_the_chunking_and_workers(client, tmp_path):
    """The same campaign in one chunk in process, in chunks of 7 and 3 in process, and in chunks of
    7 on two dask workers writes the same metrics.json, byte for byte (the bound block's sums
    exactly rounded over the runs; the issue's 0.04037950578753686 / ...865 differed here)."""
    common = ["montecarlo", "--scenario", "4.2", "--filter", "adaptive", "--runs", "40", "--seed", "0"]
    outs = {}
    for name, extra in (("one", ["--chunk", "40"]), ("in7", ["--chunk", "7"]), ("in3", ["--chunk", "3"]),
                        ("dask7", ["--chunk", "7", "--scheduler", client.scheduler.address])):
        out = tmp_path / name
        assert batch_cli.main(common + extra + ["--out", str(out)]) == 0
        outs[name] = (out / "metrics.json").read_bytes()
    assert json.loads(outs["one"])["bound"]["runs"] == 40
    for name, data in outs.items():
        assert data == outs["one"], f"metrics.json of {name} differs from the one-chunk campaign"
