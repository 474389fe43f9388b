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


HOME = frames.Home(47.397742, 8.545594, 488.0)


def _fly(v, logs, periods, armed, record=None):
    """`periods` control periods of v, armed or disarmed (arm/disarm first), each logged by every
    FlightLog of logs (sync before, record after, as sitl.mav.server); record(v) after each."""
    v.arm() if armed else v.disarm(force=True)
    for _ in range(periods):
        for fl in logs:
            fl.sync(v.armed, int(round(v.t * 1e6)), v.p, v.boots)
        v.advance()
        for fl in logs:
            fl.sync(v.armed, int(round(v.last_sample_t * 1e6)), v.p, v.boots)
            fl.record(v, HOME)
        if record is not None:
            record(v)


def _clock():
    return lambda: datetime.datetime(2026, 1, 2, 3, 4, 5)


def test_flight_log_writes_one_file_per_armed_period(tmp_path):
    p = params.vehicle_defaults()
    v = Vehicle(p, np.random.default_rng(1))
    fl = FlightLog(tmp_path, 1, 1, 2, now=_clock())
    snaps = []

    def keep(v):
        if v.armed and len(fl.paths) == 1:
            snap = snapshot.take(v, HOME)
            snaps.append((snap.time_usec, snap.estimate.pos_ned_m, snap.truth.quat))

    _fly(v, [fl], 10, False)
    assert fl.paths == [], "a log before arming (SDLOG_MODE 0)"
    _fly(v, [fl], 49, True, keep)
    fl.text(6, "Armed", int(round(v.t * 1e6)))
    _fly(v, [fl], 1, True, keep)
    _fly(v, [fl], 10, False)
    _fly(v, [fl], 20, True)
    _fly(v, [fl], 5, False)
    assert not fl.active
    assert fl.paths == [tmp_path / "2026-01-02" / "03_04_05.ulg", tmp_path / "2026-01-02" / "03_04_05_1.ulg"]
    ulog = pyulog.ULog(str(fl.paths[0]))
    est = ulog.get_dataset("vehicle_local_position").data
    by_t = {t: (pos, q) for t, pos, q in snaps}
    t0 = snaps[0][0]
    assert [int(t) for t in est["timestamp"]] == list(range(t0, t0 + 51 * 20_000, 100_000))  # every 100 ms, to the disarming
    armed_t = est["timestamp"][:-1].tolist()  # the last sample is the disarming period's
    np.testing.assert_allclose(np.c_[est["x"], est["y"], est["z"]][:-1], [by_t[t][0] for t in armed_t], atol=1e-5)
    att_gt = ulog.get_dataset("vehicle_attitude_groundtruth").data
    assert np.array_equal(att_gt["timestamp"], est["timestamp"])  # every 100 ms, with the estimate
    np.testing.assert_allclose(att_gt["q[0]"][:-1], [by_t[t][1][0] for t in armed_t], atol=1e-6)
    status = ulog.get_dataset("vehicle_status").data
    assert list(status["arming_state"]) == [T.ARMING_STATE_ARMED, T.ARMING_STATE_DISARMED]
    assert list(status["nav_state"]) == [4, 4]
    battery = ulog.get_dataset("battery_status").data  # every 200 ms of 51 periods of 20 ms
    assert len(battery["timestamp"]) == 6 and all(0.0 < r <= 1.0 for r in battery["remaining"])
    assert len(ulog.get_dataset("actuator_outputs").data["timestamp"]) == 11  # every 100 ms
    assert [m.message for m in ulog.logged_messages] == ["Armed"]
    assert ulog.initial_parameters["SIM_DT"] == pytest.approx(p["dt"])
    assert ulog.initial_parameters["SDLOG_MODE"] == 0
    assert math.isclose(ulog.start_timestamp, snaps[0][0])


def test_the_new_topics_carry_the_vehicles_own_state(tmp_path):
    """vehicle_local_position_setpoint, actuator_outputs and estimator_okf against the vehicle's
    reference, rotor speeds and filter record of each period (in NED: frames' signs)."""
    p = params.with_overrides(params.vehicle_defaults(), {"filter": "adaptive"})
    v = Vehicle(p, np.random.default_rng(3))
    v.takeoff(2.0)
    fl = FlightLog(tmp_path, 1, 1, 2, now=_clock())
    seen = []

    def keep(v):
        s = v.last_sample
        seen.append((int(round(v.last_sample_t * 1e6)), v.ref.pos.copy(), v.ref.vel.copy(), v.ref.acc.copy(),
                     v.state.omega.copy(), s.nu.copy(), s.S.copy(), s.r.copy(), s.est.copy(), s.truth.copy()))

    _fly(v, [fl], 200, True, keep)
    fl.close()
    ulog = pyulog.ULog(str(fl.paths[0]))
    by_t = {t: row for t, *row in seen}
    sp = ulog.get_dataset("vehicle_local_position_setpoint").data
    assert len(sp["timestamp"]) == 40  # every 100 ms of 4 s
    for k, t in enumerate(sp["timestamp"].tolist()):
        pos, vel, acc = by_t[t][0], by_t[t][1], by_t[t][2]
        np.testing.assert_allclose([sp["x"][k], sp["y"][k], sp["z"][k]], frames.pos_ned_m(np.r_[pos, vel]), atol=1e-5)
        np.testing.assert_allclose([sp["vx"][k], sp["vy"][k], sp["vz"][k]], frames.vel_ned_m_s(np.r_[pos, vel]),
                                   atol=1e-5)
        np.testing.assert_allclose([sp[f"acceleration[{j}]"][k] for j in range(3)], frames.accel_ned_m_s2(acc),
                                   atol=1e-5)
        assert sp["yaw"][k] == pytest.approx(float(frames.wrap_pi_rad(-pos[5])), abs=1e-6)
        assert sp["yawspeed"][k] == pytest.approx(-vel[5], abs=1e-6)
        assert all(math.isnan(sp[f"thrust[{j}]"][k]) for j in range(3))
    assert float(np.min(sp["z"])) == pytest.approx(-2.0, abs=1e-3)  # the climb's reference reaches 2 m up
    act = ulog.get_dataset("actuator_outputs").data
    assert set(act["noutputs"].tolist()) == {4}
    for k, t in enumerate(act["timestamp"].tolist()):
        np.testing.assert_allclose([act[f"output[{j}]"][k] for j in range(4)], by_t[t][3], rtol=1e-6)
        assert all(act[f"output[{j}]"][k] == 0.0 for j in range(4, 16))
    assert float(np.min(act["output[0]"])) > 0.0
    okf = ulog.get_dataset("estimator_okf").data
    assert len(okf["timestamp"]) == 40
    for k, t in enumerate(okf["timestamp"].tolist()):
        nu, S, r = by_t[t][4], by_t[t][5], by_t[t][6]
        np.testing.assert_allclose([okf[f"innovation[{j}]"][k] for j in range(6)], nu * frames.DOF_SIGNS,
                                   rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose([okf[f"innovation_variance[{j}]"][k] for j in range(6)], S, rtol=1e-6)
        np.testing.assert_allclose([okf[f"test_ratio[{j}]"][k] for j in range(6)], nu * nu / S, rtol=1e-5, atol=1e-12)
        gain = np.array([okf[f"gain_pos[{j}]"][k] for j in range(6)])
        used_r = np.array([okf[f"r[{j}]"][k] for j in range(6)])
        np.testing.assert_allclose(gain, 1.0 - used_r / S, rtol=1e-4, atol=1e-6)  # K = (S - R) / S
        if t - 20_000 in by_t:  # the R this update used is the one the filter held after the last period
            np.testing.assert_allclose(used_r, by_t[t - 20_000][6], rtol=1e-6)
    assert np.all(np.array([okf[f"gain_vel[{j}]"] for j in range(6)]) > 0.0)
    assert np.all(np.array([okf[f"q[{j}]"] for j in range(6)]) > 0.0)
    est, truth = ulog.get_dataset("vehicle_local_position").data, ulog.get_dataset("vehicle_local_position_groundtruth").data
    err = np.c_[est["x"] - truth["x"], est["y"] - truth["y"], est["z"] - truth["z"]]
    own = np.array([frames.pos_ned_m(by_t[t][7]) - frames.pos_ned_m(by_t[t][8]) for t in est["timestamp"].tolist()])
    rms_file, rms_own = np.sqrt(np.mean(err ** 2, axis=0)), np.sqrt(np.mean(own ** 2, axis=0))
    np.testing.assert_allclose(rms_file, rms_own, rtol=1e-3, atol=1e-6)
    sigma = np.sqrt(np.mean(est["epv"][10:] ** 2))  # the filter's own 1-sigma of down
    assert 0.3 < rms_file[2] / sigma < 3.0, (rms_file, sigma)


def test_the_compiled_packing_writes_the_reference_bytes(tmp_path):
    v = Vehicle(params.vehicle_defaults(), np.random.default_rng(5))
    v.takeoff(1.5)
    compiled = FlightLog(tmp_path / "compiled", 1, 1, 2, now=_clock())
    reference = FlightLog(tmp_path / "reference", 1, 1, 2, now=_clock(), compiled=False)
    _fly(v, [compiled, reference], 150, True)
    for fl in (compiled, reference):
        fl.text(4, "a warning", int(round(v.t * 1e6)))
    _fly(v, [compiled, reference], 3, False)
    a, b = compiled.paths[0].read_bytes(), reference.paths[0].read_bytes()
    assert len(a) > 20_000 and a == b
    names = {d.name for d in pyulog.ULog(str(compiled.paths[0])).data_list}
    assert names == {t.name for t in T.TOPICS}


def test_a_flight_log_cut_at_a_random_byte_reads_up_to_the_cut(tmp_path):
    v = Vehicle(params.vehicle_defaults(), np.random.default_rng(2))
    fl = FlightLog(tmp_path, 1, 1, 2, now=_clock())
    _fly(v, [fl], 150, True)
    fl.close()
    data = fl.paths[0].read_bytes()
    full = _read(data)
    n_full = {d.name: len(d.data["timestamp"]) for d in full.data_list}
    first_data = data.index(bytes((0x2F, 0x73, 0x13, 0x20)))  # past the definitions: the first sync
    rng = random.Random(11)
    for cut in sorted(rng.randrange(first_data, len(data)) for _ in range(6)):
        part = _read(data[:cut])
        for d in part.data_list:
            n = len(d.data["timestamp"])
            assert n <= n_full[d.name]
            np.testing.assert_array_equal(d.data["timestamp"], full.get_dataset(d.name).data["timestamp"][:n])


def _modes(tmp_path, mode):
    p = params.with_overrides(params.vehicle_defaults(), {"SDLOG_MODE": mode})
    v = Vehicle(p, np.random.default_rng(1))
    clock = iter(datetime.datetime(2026, 1, 2, 3, 4, s) for s in range(60))
    return v, FlightLog(tmp_path, 1, 1, 2, now=lambda: next(clock))


def test_sdlog_mode_1_logs_from_boot_to_the_first_disarming(tmp_path):
    v, fl = _modes(tmp_path, 1)
    _fly(v, [fl], 10, False)
    assert fl.active and len(fl.paths) == 1, "no file at boot"
    _fly(v, [fl], 20, True)
    _fly(v, [fl], 5, False)
    assert not fl.active
    _fly(v, [fl], 20, True)  # then one file per armed period, as PX4
    _fly(v, [fl], 5, False)
    assert len(fl.paths) == 2 and not fl.active
    status = pyulog.ULog(str(fl.paths[0])).get_dataset("vehicle_status").data
    assert list(status["arming_state"]) == [1, 2, 1]
    assert len(pyulog.ULog(str(fl.paths[0])).get_dataset("vehicle_local_position").data["timestamp"]) == 7  # 31 periods, every 100 ms


def test_sdlog_mode_2_logs_from_boot_to_shutdown_and_a_reboot_starts_a_new_file(tmp_path):
    v, fl = _modes(tmp_path, 2)
    _fly(v, [fl], 5, False)
    _fly(v, [fl], 20, True)
    _fly(v, [fl], 5, False)
    assert fl.active and len(fl.paths) == 1, "closed at disarming"
    v.reboot()
    _fly(v, [fl], 5, False)
    assert fl.active and len(fl.paths) == 2
    fl.close()
    first = pyulog.ULog(str(fl.paths[0]))
    assert list(first.get_dataset("vehicle_status").data["arming_state"]) == [1, 2, 1]
    assert len(first.get_dataset("vehicle_local_position").data["timestamp"]) == 6  # 30 periods
    assert len(pyulog.ULog(str(fl.paths[1])).get_dataset("vehicle_local_position").data["timestamp"]) == 1  # 5 periods


def test_sdlog_mode_minus_1_writes_nothing(tmp_path):
    v, fl = _modes(tmp_path, -1)
    _fly(v, [fl], 5, False)
    _fly(v, [fl], 20, True)
    _fly(v, [fl], 5, False)
    assert fl.paths == [] and not list(tmp_path.rglob("*"))


def test_a_log_dir_that_cannot_be_written_leaves_the_flight_unlogged(tmp_path, caplog):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the log folder should be")
    v = Vehicle(params.vehicle_defaults(), np.random.default_rng(1))
    fl = FlightLog(blocker, 1, 1, 2)
    v.arm()
    v.advance()
    for _ in range(3):
        fl.sync(True, int(round(v.last_sample_t * 1e6)), v.p)
        fl.record(v, HOME)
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
    """A vehicle armed and one period on, its home, and a FlightLog in tmp_path that opened its file."""
    v = Vehicle(params.vehicle_defaults(), np.random.default_rng(1))
    fl = FlightLog(tmp_path, 1, 1, 2)
    v.arm()
    v.advance()
    fl.sync(True, int(round(v.last_sample_t * 1e6)), v.p)
    return v, HOME, fl, None


def test_a_failed_write_stops_the_log_and_never_the_vehicle(tmp_path, caplog):
    v, home, fl, _ = _armed_log(tmp_path)
    assert fl.active
    fl.writer.sink.close()
    fl.writer.sink = _FullDisk()
    for _ in range(80):  # past the first flush (1 s of 20 ms periods)
        v.advance()
        fl.sync(True, int(round(v.last_sample_t * 1e6)), v.p)
        fl.record(v, home)
    assert not fl.active and len(fl.paths) == 1, "no new file in the same armed period"
    assert "No space left on device" in caplog.text
    fl.close()
    assert pyulog.ULog(str(fl.paths[0])).initial_parameters, "what was flushed before the failure stays readable"


def test_a_parameter_changed_in_flight_is_logged_again(tmp_path):
    v, home, fl, _ = _armed_log(tmp_path)
    fl.record(v, home)
    p = dict(v.p, takeoff_alt=v.p["takeoff_alt"] + 1.5)
    fl.params_changed(p)
    fl.params_changed(p)  # nothing new the second time
    fl.close()
    ulog = pyulog.ULog(str(fl.paths[0]))
    changed = [(name, value) for _, name, value in ulog.changed_parameters]
    assert changed == [("MIS_TAKEOFF_ALT", pytest.approx(p["takeoff_alt"]))]
    assert ulog.initial_parameters["MIS_TAKEOFF_ALT"] == pytest.approx(v.p["takeoff_alt"])


def test_while_interpreted_the_reference_path_writes_the_compiled_bytes(tmp_path):
    """A paced sitl-quad runs interpreted until its kernels are compiled (sitl.mav.coldstart):
    its flight log then takes the reference path, with period_values interpreted; the file is
    the same as the compiled one, byte for byte."""
    from sitl import jit

    files = []
    for name, interpreting in (("compiled", False), ("interpreted", True)):
        v = Vehicle(params.vehicle_defaults(), np.random.default_rng(9))
        fl = FlightLog(tmp_path / name, 1, 1, 2, now=_clock())
        if interpreting:
            jit.use_interpreted()
        try:
            _fly(v, [fl], 60, True)
            fl.close()
        finally:
            jit.use_compiled()
        files.append(fl.paths[0].read_bytes())
    assert len(files[0]) > 8_000 and files[0] == files[1]


def test_each_row_of_a_fleet_logs_its_own_vehicle(tmp_path):
    from sitl.flight.vehicle import fleet_of

    fleet = fleet_of([params.vehicle_defaults() for _ in range(2)], [np.random.default_rng(s) for s in (1, 2)])
    logs = [FlightLog(tmp_path / str(i), i + 1, 1, 2, now=_clock()) for i in range(2)]
    seen = {0: {}, 1: {}}
    for v in fleet.vehicles:
        v.arm()
    for _ in range(30):
        fleet.step()
        for i, (v, fl) in enumerate(zip(fleet.vehicles, logs)):
            fl.sync(v.armed, int(round(v.last_sample_t * 1e6)), v.p, v.boots)
            fl.record(v, HOME)
            seen[i][int(round(v.last_sample_t * 1e6))] = snapshot.take(v, HOME).estimate.pos_ned_m
    for i, fl in enumerate(logs):
        fl.close()
        est = pyulog.ULog(str(fl.paths[0])).get_dataset("vehicle_local_position").data
        assert len(est["timestamp"]) == 6
        np.testing.assert_allclose(np.c_[est["x"], est["y"], est["z"]],
                                   [seen[i][t] for t in est["timestamp"].tolist()], atol=1e-5)
    a, b = (pyulog.ULog(str(fl.paths[0])).get_dataset("vehicle_local_position").data["x"] for fl in logs)
    assert not np.array_equal(a, b), "both files hold the same vehicle"
