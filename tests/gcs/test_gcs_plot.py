"""gcs-plot's data and command line on hand-built tlogs (the real flight is proto_tests/test_gcs_plot.py).

The figures are checked by the arrays their lines hold, never by pixels.
"""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs import estimation, plotdata
from gcs.tlog import TlogWriter
from tests.gcs.gcs_wire import HOME_LAT_E7, Sender

pytest.importorskip("matplotlib")
from gcs import plot  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
PAIRS = 40
PERIOD_S = 0.02
VARIANCE_M2 = 0.01 ** 2


def _lines(figure, axes_label: str) -> dict:
    (ax,) = [a for a in figure.axes if a.get_label() == axes_label]
    return {line.get_label(): np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines()}


def _x(figure, axes_label: str, line_label: str) -> np.ndarray:
    (ax,) = [a for a in figure.axes if a.get_label() == axes_label]
    (line,) = [l for l in ax.get_lines() if l.get_label() == line_label]
    return np.asarray(line.get_xdata(), dtype=float)


def write_fleet_tlog(path: Path, north_errors_m: dict[int, float], start_s: float = 1000.0) -> None:
    """A tlog of vehicles hovering at home (truth NED 0, 0, 0), each estimate off by its own
    north error, with variance VARIANCE_M2 per axis; records PERIOD_S apart from start_s."""
    clock = [start_s]
    writer = TlogWriter(str(path), clock=lambda: clock[0])
    senders = {s: Sender(system=s) for s in north_errors_m}
    for s, sender in senders.items():
        writer.write(sender.heartbeat().get_msgbuf())
        writer.write(sender.home().get_msgbuf())
    for k in range(PAIRS):
        clock[0] = start_s + (k + 1) * PERIOD_S
        time_usec = 1_000_000 + k * 20_000
        for s, sender in senders.items():
            writer.write(sender.hil_state(time_usec).get_msgbuf())
            writer.write(sender.odometry(time_usec, (north_errors_m[s], 0.0, 0.0),
                                         variances=(VARIANCE_M2,) * 3 + (1e-4,) * 3).get_msgbuf())
    writer.close()


def test_a_pair_history_keeps_every_position_pair_only_when_asked():
    plain, kept = estimation.ErrorTrack(), estimation.ErrorTrack(history=estimation.PairHistory())
    for track in (plain, kept):
        estimation.add_sample(track, 0, estimation.Sample(1.0, (1.0, 2.0, 3.0), (0.2, 0.2, 0.4)), False, 5.0)
        estimation.add_sample(track, 0, estimation.Sample(1.0, (0.9, 2.0, 3.5)), True, 5.5)
        estimation.add_sample(track, 1, estimation.Sample(1.0, (0.1, 0.0, 0.0)), False, 5.5)
        estimation.add_sample(track, 1, estimation.Sample(1.0, (0.0, 0.0, 0.0)), True, 5.5)
    assert plain.history is None
    history = kept.history
    assert len(history) == 1, "the attitude pair is not a position pair"
    assert history.time_s == [5.5] and history.estimate == [(1.0, 2.0, 3.0)]
    assert history.truth == [(0.9, 2.0, 3.5)] and history.two_sigma == [(0.2, 0.2, 0.4)]
    assert kept.stats[0].samples == plain.stats[0].samples == 1


def test_nees_and_its_chi_square_band():
    low, high = plotdata.nees_band()
    assert low == pytest.approx(0.2158, abs=1e-4) and high == pytest.approx(9.3484, abs=1e-4)
    error = np.array([[0.1, -0.2, 0.0], [0.1, 0.1, 0.1], [0.1, 0.1, 0.1]])
    two_sigma = np.array([[0.2, 0.2, 0.4], [0.2, math.nan, 0.2], [0.2, 0.0, 0.2]])
    values = plotdata.nees(error, two_sigma)
    assert values[0] == pytest.approx(1.0 + 4.0 + 0.0)
    assert math.isnan(values[1]) and math.isnan(values[2]), "an unknown or zero sigma makes the NEES unknown"


def test_one_vehicle_tlog_is_drawn_as_recorded(tmp_path):
    tlog = tmp_path / "one.tlog"
    write_fleet_tlog(tlog, {1: 0.01})
    flight = plotdata.load(str(tlog))
    assert list(flight.tracks) == [1]
    figure = plot.figure_for(flight)
    north = _lines(figure, "north/estimate")
    assert len(north["estimate"]) == PAIRS
    np.testing.assert_allclose(north["estimate"], 0.01, rtol=1e-6)
    np.testing.assert_allclose(north["truth"], 0.0, atol=1e-9)
    error = _lines(figure, "north/error")
    np.testing.assert_allclose(error["error"], 0.01, rtol=1e-6)
    np.testing.assert_allclose(error["+2σ"], 0.02, rtol=1e-6)
    np.testing.assert_allclose(error["-2σ"], -0.02, rtol=1e-6)
    nees = _lines(figure, "nees")["NEES"]
    np.testing.assert_allclose(nees, 1.0, rtol=1e-5)  # (0.01 / 0.01)^2 + 0 + 0
    np.testing.assert_allclose(_x(figure, "nees", "NEES"), (np.arange(PAIRS) + 1) * PERIOD_S, atol=1e-5)


def test_the_window_cuts_and_an_empty_window_is_named(tmp_path):
    tlog = tmp_path / "one.tlog"
    write_fleet_tlog(tlog, {1: 0.01})
    flight = plotdata.load(str(tlog))
    figure = plot.figure_for(flight, window=(0.2, 0.5))
    x = _x(figure, "north/error", "error")
    assert len(x) == 16 and x.min() >= 0.2 - 1e-9 and x.max() <= 0.5 + 1e-9
    with pytest.raises(plotdata.PlotDataError, match=r"^argument --window: no pair between 5 and 6 s"):
        plot.figure_for(flight, window=(5.0, 6.0))


def test_a_fleet_tlog_gives_the_fleets_distribution_or_one_vehicle(tmp_path):
    tlog = tmp_path / "fleet.tlog"
    write_fleet_tlog(tlog, {1: 0.01, 2: 0.02, 3: -0.03})
    flight = plotdata.load(str(tlog))
    assert sorted(flight.tracks) == [1, 2, 3]
    figure = plot.figure_for(flight)
    north = _lines(figure, "north/fleet")
    np.testing.assert_allclose(north["median |error|"], 0.02, rtol=1e-5)
    pooled = np.repeat([0.01, 0.02, 0.03], 10)  # every vehicle's pairs of a bin count, as many each
    np.testing.assert_allclose(north["95th percentile |error|"], np.percentile(pooled, 95), rtol=1e-5)
    np.testing.assert_allclose(north["median 2σ"], 0.02, rtol=1e-5)
    np.testing.assert_allclose(_lines(figure, "east/fleet")["median |error|"], 0.0, atol=1e-9)
    nees = _lines(figure, "nees")
    np.testing.assert_allclose(nees["median NEES"], 4.0, rtol=1e-4)
    np.testing.assert_allclose(nees["95th percentile NEES"], np.percentile(np.repeat([1.0, 4.0, 9.0], 10), 95),
                               rtol=1e-4)
    one = plot.figure_for(flight, system=3)
    np.testing.assert_allclose(_lines(one, "north/error")["error"], -0.03, rtol=1e-5)
    with pytest.raises(plotdata.PlotDataError, match=r"argument --system: no pairs of system 9 .*1, 2, 3"):
        plot.figure_for(flight, system=9)


def _run(args: list[str], blocker: str = "") -> subprocess.CompletedProcess:
    code = (f"import sys, runpy; {blocker}"
            f"sys.argv = ['gcs-plot'] + {args!r}; runpy.run_module('gcs.plot', run_name='__main__')")
    env = {"PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO, env=env)


def test_the_command_writes_a_png_next_to_the_log(tmp_path):
    tlog = tmp_path / "one.tlog"
    write_fleet_tlog(tlog, {1: 0.01})
    done = _run([str(tlog)])
    assert done.returncode == 0, done.stderr
    png = tmp_path / "one.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("window", ["3", "5:2", "a:b", "-1:2"])
def test_a_bad_window_is_one_line_naming_the_flag(window, tmp_path, capsys):
    tlog = tmp_path / "one.tlog"
    write_fleet_tlog(tlog, {1: 0.01})
    with pytest.raises(SystemExit) as exited:
        plot.main([str(tlog), "--window", window])
    assert exited.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gcs-plot: error: argument --window: "), lines
    assert not (tmp_path / "one.png").exists()


def test_a_window_without_pairs_writes_nothing(tmp_path, capsys):
    tlog = tmp_path / "one.tlog"
    write_fleet_tlog(tlog, {1: 0.01})
    assert plot.main([str(tlog), "--window", "50:60", "--out", str(tmp_path / "x.png")]) == 2
    assert "gcs-plot: error: argument --window: no pair between 50 and 60 s" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_without_matplotlib_the_command_names_the_extra_and_exits_2(tmp_path):
    tlog = tmp_path / "one.tlog"
    write_fleet_tlog(tlog, {1: 0.01})
    done = _run([str(tlog)], blocker="sys.modules['matplotlib'] = None; ")
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == ["gcs-plot: matplotlib is not installed: pip install 'sitl-quad[plots]'"]
    assert not (tmp_path / "one.png").exists()
    monitor = subprocess.run([sys.executable, "-c", "import sys, runpy; sys.modules['matplotlib'] = None; "
                              "sys.argv = ['gcs-monitor', '--replay', sys.argv[1], '--plot', 'x.png']; "
                              "runpy.run_module('gcs', run_name='__main__')", str(tlog)],
                             capture_output=True, text=True, timeout=120, cwd=tmp_path,
                             env={"PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
    assert monitor.returncode == 2
    assert "gcs-monitor: error: argument --plot: matplotlib is not installed: pip install 'sitl-quad[plots]'" \
        in monitor.stderr


def test_a_replay_with_plot_draws_what_gcs_plot_draws(tmp_path):
    from gcs.runner import Monitor, RunOptions, run_headless
    from gcs.sources import ReplaySource

    tlog = tmp_path / "fleet.tlog"
    write_fleet_tlog(tlog, {1: 0.01, 2: 0.02})
    source = ReplaySource(str(tlog), speed=None)
    png = tmp_path / "live.png"
    monitor = Monitor(source, RunOptions(title="t", connect=str(tlog), headless=True, replay=True,
                                         plot_path=str(png)))
    run_headless(monitor)
    source.close()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    live = plotdata.flight_from_fleet(monitor.fleet, monitor.state.started_s, "live")
    recorded = plotdata.load(str(tlog))
    assert sorted(live.tracks) == sorted(recorded.tracks) == [1, 2]
    for system, track in recorded.tracks.items():
        for name in ("time_s", "estimate", "truth", "two_sigma"):
            np.testing.assert_array_equal(getattr(live.tracks[system], name), getattr(track, name))


def test_a_file_that_is_not_a_ulog_is_one_line_and_exit_1(tmp_path, capsys):
    pytest.importorskip("pyulog")
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"not a ULog at all" * 20)
    assert plot.main([str(bad)]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"gcs-plot: error: cannot read {bad} as a ULog"), lines
    assert not (tmp_path / "bad.png").exists()
