"""gcs-plot and gcs-monitor --plot on one real flight: gcs-monitor --sitl --paper 4.1 at --speed 3
with --tlog, --plot and the vehicle's --log-dir. The figures' lines are compared with the logs read
independently: pymavlink's tlog reader (pairs of ODOMETRY and HIL_STATE_QUATERNION at equal
time_usec, vehicle_client's flat-earth formula) and pyulog. Data, not pixels.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from gcs_helpers import Processes, monitor_env, ned_from_geodetic, read_tlog_messages

pytest.importorskip("matplotlib")
pyulog = pytest.importorskip("pyulog")

from gcs import plot, plotdata  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
AXES = ("north", "east", "down")


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    directory = tmp_path_factory.mktemp("plot-flight")
    paths = {"tlog": directory / "flight.tlog", "live": directory / "live.png", "logs": directory / "logs"}
    processes = Processes(directory)
    try:
        monitor = processes.monitor("--duration", "9", "--tlog", str(paths["tlog"]), "--plot", str(paths["live"]),
                                    "--sitl", "--paper", "4.1", "--speed", "3", "--seed", "2",
                                    "--log-dir", str(paths["logs"]))
        paths["code"] = monitor.wait_exit(120)
        paths["output"] = monitor.output()
    finally:
        processes.stop_all()
    paths["ulogs"] = sorted(paths["logs"].rglob("*.ulg"))
    return paths


def _axes(figure, label):
    (ax,) = [a for a in figure.axes if a.get_label() == label]
    return ax


def drawn(figure) -> dict[str, np.ndarray]:
    """time (n,), estimate, truth, two_sigma (n, 3) and nees (n,) as the figure's lines hold them."""
    lines = {}
    for k, axis in enumerate(AXES):
        for label in (f"{axis}/estimate", f"{axis}/error"):
            for line in _axes(figure, label).get_lines():
                lines[(axis, line.get_label())] = np.asarray(line.get_ydata(), dtype=float)
        if k == 0:
            (first,) = [l for l in _axes(figure, "north/estimate").get_lines() if l.get_label() == "estimate"]
            time_s = np.asarray(first.get_xdata(), dtype=float)
    (nees,) = [l for l in _axes(figure, "nees").get_lines() if l.get_label() == "NEES"]
    return {"time_s": time_s,
            "estimate": np.column_stack([lines[(a, "estimate")] for a in AXES]),
            "truth": np.column_stack([lines[(a, "truth")] for a in AXES]),
            "error": np.column_stack([lines[(a, "error")] for a in AXES]),
            "two_sigma": np.column_stack([lines[(a, "+2σ")] for a in AXES]),
            "nees": np.asarray(nees.get_ydata(), dtype=float)}


def tlog_pairs(path) -> dict[tuple, list]:
    """Independently: ODOMETRY and HIL_STATE_QUATERNION of system 1 at equal time_usec, after
    HOME_POSITION, keyed by the estimate's (x, y, z); each value a list of (time s from the log's
    start, truth NED m, 2-sigma m)."""
    messages = read_tlog_messages(path)
    start_s = messages[0]._timestamp
    home, odometry, truth, pairs = None, {}, {}, {}
    for msg in messages:
        if msg.get_srcSystem() != 1:
            continue
        kind = msg.get_type()
        if kind == "HOME_POSITION":
            home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
        elif kind == "ODOMETRY":
            odometry[msg.time_usec] = msg
        elif kind == "HIL_STATE_QUATERNION" and home is not None:
            truth[msg.time_usec] = (msg, ned_from_geodetic(msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3, home))
    for time_usec, (true_msg, ned) in truth.items():
        odo = odometry.get(time_usec)
        if odo is None:
            continue
        sigma = tuple(2.0 * np.sqrt(odo.pose_covariance[i]) for i in (0, 6, 11))
        when_s = max(odo._timestamp, true_msg._timestamp) - start_s
        pairs.setdefault((odo.x, odo.y, odo.z), []).append((when_s, ned, sigma))
    return pairs


def _middle_half(time_s: np.ndarray) -> tuple[float, float]:
    """A window over the middle half of the pairs' span (where the pairs start depends on the load)."""
    span = time_s[-1] - time_s[0]
    return float(time_s[0] + span / 4), float(time_s[0] + 3 * span / 4)


def test_the_flight_left_a_tlog_a_ulog_and_the_monitors_picture(flight):
    assert flight["code"] == 0, flight["output"][-3000:]
    assert "plot written to" in flight["output"]
    assert flight["live"].read_bytes()[:8] == PNG_MAGIC
    assert len(flight["ulogs"]) == 1, flight["ulogs"]


def test_gcs_plot_of_the_tlog_draws_the_pairs_pymavlink_reads(flight, tmp_path):
    done = subprocess.run([sys.executable, "-m", "gcs.plot", str(flight["tlog"]), "--out", str(tmp_path / "t.png")],
                          capture_output=True, text=True, timeout=120, env=monitor_env())
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "t.png").read_bytes()[:8] == PNG_MAGIC
    lines = drawn(plot.figure_for(plotdata.load(str(flight["tlog"]))))
    pairs = tlog_pairs(flight["tlog"])
    independent = sum(len(v) for v in pairs.values())
    n = len(lines["time_s"])
    assert independent > 100 and 0.95 * independent <= n <= independent + 5, (n, independent)
    first_s = min(when_s for v in pairs.values() for when_s, _, _ in v)
    for row in range(n):
        candidates = pairs.get(tuple(lines["estimate"][row]), [])
        if lines["time_s"][row] < first_s:  # SIM_STATE pairs while no HIL_STATE_QUATERNION had come
            continue
        assert any(abs(when_s - lines["time_s"][row]) < 1e-5  # s since the epoch as float64: 1e-6 s apart
                   and np.allclose(ned, lines["truth"][row], rtol=0, atol=1e-6)
                   and np.allclose(sigma, lines["two_sigma"][row], rtol=1e-9, atol=0)
                   for when_s, ned, sigma in candidates), (row, candidates)
    np.testing.assert_allclose(lines["error"], lines["estimate"] - lines["truth"], rtol=0, atol=1e-12)
    expected_nees = np.sum((lines["error"] / (lines["two_sigma"] / 2)) ** 2, axis=1)
    np.testing.assert_allclose(lines["nees"], expected_nees, rtol=1e-9)
    start_s, end_s = _middle_half(lines["time_s"])
    cut = drawn(plot.figure_for(plotdata.load(str(flight["tlog"])), window=(start_s, end_s)))
    inside = (lines["time_s"] >= start_s) & (lines["time_s"] <= end_s)
    assert 0 < inside.sum() < n
    np.testing.assert_array_equal(cut["time_s"], lines["time_s"][inside])
    np.testing.assert_array_equal(cut["estimate"], lines["estimate"][inside])


def test_gcs_plot_of_the_ulog_draws_its_estimate_and_groundtruth(flight, tmp_path):
    path = flight["ulogs"][0]
    done = subprocess.run([sys.executable, "-m", "gcs.plot", str(path), "--window", "1:",
                           "--out", str(tmp_path / "u.png")],
                          capture_output=True, text=True, timeout=120, env=monitor_env())
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "u.png").read_bytes()[:8] == PNG_MAGIC
    ulog = pyulog.ULog(str(path))
    est = ulog.get_dataset("vehicle_local_position").data
    true = ulog.get_dataset("vehicle_local_position_groundtruth").data
    time_s = (est["timestamp"] - ulog.start_timestamp) / 1e6
    lines = drawn(plot.figure_for(plotdata.load(str(path))))
    assert len(time_s) > 100
    np.testing.assert_allclose(lines["time_s"], time_s, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(lines["estimate"], np.column_stack([est["x"], est["y"], est["z"]]))
    truth_by_time = dict(zip(true["timestamp"], zip(true["x"], true["y"], true["z"])))
    np.testing.assert_array_equal(lines["truth"], np.array([truth_by_time[t] for t in est["timestamp"]]))
    horizontal = 2.0 * est["eph"].astype(float) / np.sqrt(2.0)
    np.testing.assert_allclose(lines["two_sigma"], np.column_stack([horizontal, horizontal, 2.0 * est["epv"]]),
                               rtol=1e-12)
    start_s, end_s = _middle_half(time_s)
    cut = drawn(plot.figure_for(plotdata.load(str(path)), window=(start_s, end_s)))
    inside = (time_s >= start_s) & (time_s <= end_s)
    assert 0 < inside.sum() < len(time_s)
    np.testing.assert_allclose(cut["time_s"], time_s[inside], rtol=0, atol=1e-9)
