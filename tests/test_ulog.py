"""The ULog writer and the flight log, read back with pyulog (PX4's own ULog reader)."""

from __future__ import annotations

import datetime
import io
import math
import random

import numpy as np
import pytest

pyulog = pytest.importorskip("pyulog")

from sitl import frames, params  # noqa: E402
from sitl.flight.types import Mode  # noqa: E402
from sitl.flight.vehicle import Vehicle  # noqa: E402
from sitl.mav import snapshot  # noqa: E402
from sitl.mav.flightlog import FlightLog, log_path  # noqa: E402
from sitl.ulog import topics as T  # noqa: E402
from sitl.ulog.writer import MAGIC, Writer, parameter_entry  # noqa: E402

N = 50
T0_US = 3_000_000
DT_US = 20_000


def _write_short_log(sink) -> Writer:
    """N periods of estimate and truth with known values, every parameter, two strings."""
    entries = [parameter_entry(d.mav_name, d.integer, d.value) for d in params.PARAMS]
    w = Writer(sink, T0_US, T.TOPICS, [("char[]", "sys_name", "sitl-quad")], entries)
    lp, gt = T.MSG_ID["vehicle_local_position"], T.MSG_ID["vehicle_local_position_groundtruth"]
    att = T.MSG_ID["vehicle_attitude"]
    w.log_string(6, T0_US, "Armed by external command")
    for k in range(N):
        t = T0_US + k * DT_US
        common = (True, True, True, True)
        w.data(lp, t, t, *common, 0.1 * k, -0.2 * k, -0.01 * k, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.5,
               True, True, 47.0, 8.0, 488.0, 0.1, 0.2, 0.3, 0.4)
        w.data(gt, t, t, *common, 0.1 * k + 0.05, -0.2 * k, -0.01 * k, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.5,
               True, True, 47.0, 8.0, 488.0, 0.0, 0.0, 0.0, 0.0)
        w.data(att, t, t, 1.0, 0.0, 0.0, 0.0)
        w.tick(t)
    w.log_string(4, T0_US + N * DT_US, "Disarmed")
    return w


def _read(data: bytes) -> pyulog.ULog:
    return pyulog.ULog(io.BytesIO(data))


def test_a_short_log_reads_back_with_pyulog():
    sink = io.BytesIO()
    w = _write_short_log(sink)
    w.flush()
    data = sink.getvalue()
    assert data.startswith(MAGIC + b"\x01")
    ulog = _read(data)
    names = {d.name for d in ulog.data_list}
    assert names == {"vehicle_local_position", "vehicle_local_position_groundtruth", "vehicle_attitude"}
    assert set(ulog.message_formats) == {t.name for t in T.TOPICS}
    fields = {name: {(f[0], f[1], f[2]) for f in fmt.fields} for name, fmt in ulog.message_formats.items()}
    for topic in ("vehicle_local_position", "vehicle_local_position_groundtruth"):
        assert {("uint64_t", 0, "timestamp")} | {("float", 0, a) for a in ("x", "y", "z", "vx", "vy", "vz")} \
            <= fields[topic]
    assert ("float", 4, "q") in fields["vehicle_attitude"] and ("float", 4, "q") in fields["vehicle_attitude_groundtruth"]
    assert {("uint8_t", 0, "arming_state"), ("uint8_t", 0, "nav_state")} <= fields["vehicle_status"]
    assert {("float", 0, f) for f in ("voltage_v", "current_a", "remaining")} <= fields["battery_status"]
    est = ulog.get_dataset("vehicle_local_position").data
    truth = ulog.get_dataset("vehicle_local_position_groundtruth").data
    assert len(est["timestamp"]) == len(truth["timestamp"]) == N
    assert list(est["timestamp"]) == [T0_US + k * DT_US for k in range(N)]
    np.testing.assert_allclose(est["x"], 0.1 * np.arange(N), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(truth["x"] - est["x"], 0.05, atol=1e-5)
    np.testing.assert_allclose(est["vz"], 3.0)
    assert est["ref_lat"][0] == 47.0 and est["eph"][0] == pytest.approx(0.1)
    q = ulog.get_dataset("vehicle_attitude").data
    assert [q[f"q[{i}]"][0] for i in range(4)] == [1.0, 0.0, 0.0, 0.0]
    for d in params.PARAMS:
        assert d.mav_name in ulog.initial_parameters, d.mav_name
        value = ulog.initial_parameters[d.mav_name]
        if d.integer:
            assert isinstance(value, int) and value == int(d.value)
        else:
            assert value == pytest.approx(d.value, rel=1e-6)
    assert ulog.msg_info_dict["sys_name"] == "sitl-quad"
    texts = [(m.log_level_str(), m.message) for m in ulog.logged_messages]
    assert texts == [("INFO", "Armed by external command"), ("WARNING", "Disarmed")]
    assert ulog.start_timestamp == T0_US


def test_the_writer_flushes_once_per_second_of_log_time():
    sink = io.BytesIO()
    w = Writer(sink, 0, T.TOPICS)
    header = len(sink.getvalue())
    w.data(T.MSG_ID["vehicle_attitude"], 10, 10, 1.0, 0.0, 0.0, 0.0)
    assert not w.tick(999_999) and len(sink.getvalue()) == header
    assert w.tick(1_000_000) and len(sink.getvalue()) > header


def test_a_file_cut_at_a_random_byte_reads_up_to_the_cut():
    sink = io.BytesIO()
    _write_short_log(sink).flush()
    data = sink.getvalue()
    full = len(_read(data).get_dataset("vehicle_local_position").data["timestamp"])
    header_end = data.index(b"vehicle_local_position:") + 600  # past the definitions
    rng = random.Random(7)
    counts = []
    for cut in sorted(rng.randrange(header_end, len(data)) for _ in range(8)):
        ulog = _read(data[:cut])
        lp = [d for d in ulog.data_list if d.name == "vehicle_local_position"]
        n = len(lp[0].data["timestamp"]) if lp else 0
        counts.append(n)
        assert n <= full
        if lp:
            np.testing.assert_allclose(lp[0].data["x"], 0.1 * np.arange(n), atol=1e-6)
    assert counts == sorted(counts) and counts[-1] > 0


def test_log_path_names_files_as_px4_and_never_overwrites(tmp_path):
    when = datetime.datetime(2026, 12, 18, 16, 5, 9, tzinfo=datetime.timezone.utc)
    first = log_path(tmp_path, when)
    assert first == tmp_path / "2026-12-18" / "16_05_09.ulg"
    first.parent.mkdir(parents=True)
    first.write_bytes(b"")
    assert log_path(tmp_path, when) == tmp_path / "2026-12-18" / "16_05_09_1.ulg"


def test_flight_log_writes_one_file_per_armed_period_from_the_snapshot(tmp_path):
    p = params.vehicle_defaults()
    v = Vehicle(p, np.random.default_rng(1))
    home = frames.Home(47.397742, 8.545594, 488.0)
    clock = iter([datetime.datetime(2026, 1, 2, 3, 4, 5), datetime.datetime(2026, 1, 2, 3, 4, 5)])
    fl = FlightLog(tmp_path, 1, 1, 2, now=lambda: next(clock))
    snaps = []
    for period in range(2):
        for k in range(60):
            armed = k < 50
            v.advance()
            snap = snapshot.take(v, home)
            fl.sync(armed, snap.time_usec, v.p)
            if k == 0:
                fl.text(6, "Armed", snap.time_usec)
            fl.record(snap, armed, Mode.HOLD if armed else Mode.READY)
            if period == 0 and armed:
                snaps.append((snap.time_usec, snap.estimate.pos_ned_m, snap.truth.quat))
    assert not fl.active
    assert fl.paths == [tmp_path / "2026-01-02" / "03_04_05.ulg", tmp_path / "2026-01-02" / "03_04_05_1.ulg"]
    ulog = pyulog.ULog(str(fl.paths[0]))
    est = ulog.get_dataset("vehicle_local_position").data
    assert len(est["timestamp"]) == 51  # 50 armed periods and the one that disarmed
    assert [int(t) for t in est["timestamp"][:50]] == [t for t, _, _ in snaps]
    np.testing.assert_allclose(np.c_[est["x"], est["y"], est["z"]][:50], [pos for _, pos, _ in snaps], atol=1e-5)
    att_gt = ulog.get_dataset("vehicle_attitude_groundtruth").data
    np.testing.assert_allclose(att_gt["q[0]"][:50], [q[0] for _, _, q in snaps], atol=1e-6)
    status = ulog.get_dataset("vehicle_status").data
    assert list(status["arming_state"]) == [T.ARMING_STATE_ARMED, T.ARMING_STATE_DISARMED]
    assert list(status["nav_state"]) == [4, 4]
    battery = ulog.get_dataset("battery_status").data  # every 200 ms of 51 periods of 20 ms
    assert len(battery["timestamp"]) == 6 and all(0.0 < r <= 1.0 for r in battery["remaining"])
    assert [m.message for m in ulog.logged_messages] == ["Armed"]
    assert ulog.initial_parameters["SIM_DT"] == pytest.approx(p["dt"])
    assert math.isclose(ulog.start_timestamp, snaps[0][0])


def test_a_log_dir_that_cannot_be_written_leaves_the_flight_unlogged(tmp_path, caplog):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the log folder should be")
    v = Vehicle(params.vehicle_defaults(), np.random.default_rng(1))
    fl = FlightLog(blocker, 1, 1, 2)
    v.advance()
    snap = snapshot.take(v, frames.Home(47.0, 8.0, 500.0))
    for _ in range(3):
        fl.sync(True, snap.time_usec, v.p)
        fl.record(snap, True, Mode.HOLD)
    assert not fl.active and fl.paths == []
    assert caplog.text.count("this flight is not logged") == 1, "tried again in the same armed period"


class _FullDisk:
    def write(self, data):
        raise OSError(28, "No space left on device")

    def flush(self):
        pass

    def close(self):
        pass


def _armed_log(tmp_path):
    """A vehicle one period on, its home, and a FlightLog in tmp_path that opened its file (armed)."""
    v = Vehicle(params.vehicle_defaults(), np.random.default_rng(1))
    home = frames.Home(47.0, 8.0, 500.0)
    fl = FlightLog(tmp_path, 1, 1, 2)
    v.advance()
    snap = snapshot.take(v, home)
    fl.sync(True, snap.time_usec, v.p)
    return v, home, fl, snap


def test_a_failed_write_stops_the_log_and_never_the_vehicle(tmp_path, caplog):
    v, home, fl, snap = _armed_log(tmp_path)
    assert fl.active
    fl.writer.sink.close()
    fl.writer.sink = _FullDisk()
    for _ in range(80):  # past the first flush (1 s of 20 ms periods)
        v.advance()
        snap = snapshot.take(v, home)
        fl.sync(True, snap.time_usec, v.p)
        fl.record(snap, True, Mode.HOLD)
    assert not fl.active and len(fl.paths) == 1, "no new file in the same armed period"
    assert "No space left on device" in caplog.text
    fl.close()
    assert pyulog.ULog(str(fl.paths[0])).initial_parameters, "what was flushed before the failure stays readable"


def test_a_parameter_changed_in_flight_is_logged_again(tmp_path):
    v, home, fl, snap = _armed_log(tmp_path)
    fl.record(snap, True, Mode.HOLD)
    p = dict(v.p, takeoff_alt=v.p["takeoff_alt"] + 1.5)
    fl.params_changed(p)
    fl.params_changed(p)  # nothing new the second time
    fl.close()
    ulog = pyulog.ULog(str(fl.paths[0]))
    changed = [(name, value) for _, name, value in ulog.changed_parameters]
    assert changed == [("MIS_TAKEOFF_ALT", pytest.approx(p["takeoff_alt"]))]
    assert ulog.initial_parameters["MIS_TAKEOFF_ALT"] == pytest.approx(v.p["takeoff_alt"])
