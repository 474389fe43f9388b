"""Telemetry logs: the standard record format, read back by pymavlink, flushed within a second; read_tlog
gives what pymavlink's own log reader gives."""

import json
import struct

import pytest

from gcs import tlog
from gcs.mav import mavlink, mavutil
from gcs.model import GcsState, apply
from gcs.summary import build_summary
from gcs.tlog import TlogWriter, read_tlog
from tests.gcs.gcs_wire import Sender


class FakeClock:
    def __init__(self, now_s=1_700_000_000.0):
        self.now_s = now_s

    def __call__(self):
        return self.now_s


def _write(path, clock, count=5):
    vehicle = Sender()
    writer = TlogWriter(str(path), clock=clock)
    frames = []
    for i in range(count):
        frames.append(vehicle.frame(vehicle.mav.heartbeat_encode(2, 12, 1, 0, 3)))
        writer.write(frames[-1])
        clock.now_s += 0.1
    return writer, frames


def test_records_are_big_endian_microseconds_then_the_frame(tmp_path):
    clock = FakeClock()
    writer, frames = _write(tmp_path / "a.tlog", clock, count=2)
    writer.close()
    data = (tmp_path / "a.tlog").read_bytes()
    assert struct.unpack(">Q", data[:8])[0] == int(1_700_000_000.0 * 1e6)
    assert data[8:8 + len(frames[0])] == frames[0]
    assert len(data) == 16 + sum(len(f) for f in frames)


def _pymavlink_records(path):
    """(msg._timestamp, msg) of every record, through pymavlink's own log reader."""
    log = mavutil.mavlink_connection(str(path))
    records = []
    while (msg := log.recv_msg()) is not None:
        records.append((msg._timestamp, msg))
    log.close()
    return records


def test_pymavlink_reads_the_log_back(tmp_path):
    writer, frames = _write(tmp_path / "b.tlog", FakeClock(), count=5)
    writer.close()
    beats = [m for _, m in _pymavlink_records(tmp_path / "b.tlog") if m.get_type() == "HEARTBEAT"]
    assert [m.get_seq() for m in beats] == [0, 1, 2, 3, 4]
    assert beats[1]._timestamp - beats[0]._timestamp == pytest.approx(0.1)
    assert [m.get_seq() for _, m in read_tlog(str(tmp_path / "b.tlog"))] == [0, 1, 2, 3, 4]


def _mixed_log(path, clock):
    """A log of several message types from two systems, the last frame in MAVLink 1."""
    vehicle, gcs = Sender(), Sender(system=255, component=190)
    writer = TlogWriter(str(path), clock=clock)
    builds = [
        lambda: vehicle.mav.heartbeat_encode(2, 12, 129, 0, 4),
        lambda: vehicle.mav.attitude_encode(10, 0.1, -0.2, 0.3, 0, 0, 0),
        lambda: vehicle.mav.sys_status_encode(1, 1, 1, 100, 16200, -1, 100, 0, 0, 0, 0, 0, 0),
        lambda: vehicle.mav.statustext_encode(6, b"hello", 0, 0),
        lambda: gcs.mav.heartbeat_encode(6, 8, 0, 0, 4),
        lambda: vehicle.mav.vfr_hud_encode(1.0, 1.0, 90, 50, 488.0, 0.0),
    ]
    for i in range(60):
        sender = gcs if i % 6 == 4 else vehicle
        writer.write(sender.frame(builds[i % 6]()))
        clock.now_s += 0.01
    legacy = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    writer.write(legacy.heartbeat_encode(2, 12, 129, 0, 4).pack(legacy, force_mavlink1=True))
    writer.close()


def _header(msg):
    return (msg.get_type(), msg.get_msgId(), msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq(),
            bytes(msg.get_msgbuf()))


def test_read_tlog_gives_what_pymavlink_gives(tmp_path):
    path = tmp_path / "mixed.tlog"
    _mixed_log(path, FakeClock())
    ours, theirs = list(read_tlog(str(path))), _pymavlink_records(path)
    assert len(ours) == len(theirs) == 61
    for (our_time, our_msg), (their_time, their_msg) in zip(ours, theirs):
        assert our_time == pytest.approx(their_time, abs=1e-6)
        assert _header(our_msg) == _header(their_msg)
        assert our_msg.to_dict() == their_msg.to_dict()


def test_undecoded_types_keep_their_header(tmp_path):
    path = tmp_path / "mixed.tlog"
    _mixed_log(path, FakeClock())
    ours = list(read_tlog(str(path), decode_types={"ATTITUDE"}))
    theirs = _pymavlink_records(path)
    assert [_header(m) for _, m in ours] == [_header(m) for _, m in theirs]
    kinds = {type(m).__name__ for _, m in ours if m.get_type() != "ATTITUDE"}
    assert kinds == {"HeaderOnly"}
    assert all(m.roll == pytest.approx(0.1) for _, m in ours if m.get_type() == "ATTITUDE")


def test_garbage_between_records_is_one_bad_frame_then_the_log_goes_on(tmp_path):
    path = tmp_path / "g.tlog"
    writer, frames = _write(path, FakeClock(), count=4)
    writer.close()
    data = path.read_bytes()
    record = 8 + len(frames[0])
    corrupt_crc = bytearray(data[record:2 * record])
    corrupt_crc[-1] ^= 0xFF
    path.write_bytes(data[:record] + b"\x00garbage!" + bytes(corrupt_crc) + data[2 * record:])
    kinds = [m.get_type() for _, m in read_tlog(str(path))]
    assert kinds == ["HEARTBEAT", "BAD_DATA", "BAD_DATA", "HEARTBEAT", "HEARTBEAT"]


def test_flushed_at_least_every_flush_period(tmp_path):
    clock = FakeClock()
    path = tmp_path / "c.tlog"
    writer = TlogWriter(str(path), clock=clock)
    writer.write(b"\xfd" + bytes(20))
    assert path.stat().st_size == 0  # still buffered
    clock.now_s += tlog.FLUSH_PERIOD_S
    writer.flush_if_due()
    assert path.stat().st_size == 8 + 21
    writer.close()


def test_truncated_last_record_ends_the_log(tmp_path):
    writer, frames = _write(tmp_path / "d.tlog", FakeClock(), count=3)
    writer.close()
    data = (tmp_path / "d.tlog").read_bytes()
    (tmp_path / "d.tlog").write_bytes(data[:-5])
    assert len(list(read_tlog(str(tmp_path / "d.tlog")))) == 2


def test_summary_is_strict_json_and_names_units():
    vehicle = Sender()
    state = apply(GcsState(started_s=0.0), vehicle.heartbeat(), 1.0)
    summary = build_summary(state, 2.0, setpoints_sent=0, connect="udpin:0.0.0.0:14550")
    text = json.dumps(summary, allow_nan=False)
    assert summary["vehicle"]["autopilot"] == "PX4" and summary["link"]["heartbeats"] == 1
    assert summary["error"]["north"]["unit"] == "m" and summary["error"]["yaw"]["unit"] == "rad"
    assert summary["error"]["north"]["rms"] is None and "truth_distance_to_setpoint_m" in text


def test_summary_has_null_for_a_non_finite_vehicle_setpoint():
    vehicle = Sender()
    state = apply(GcsState(started_s=0.0), vehicle.heartbeat(), 1.0)
    state = apply(state, vehicle("position_target_local_ned", 0, 1, 3576, float("-inf"), float("nan"), -1.0,
                                 0, 0, 0, 0, 0, 0, 0, 0), 1.1)
    summary = json.loads(json.dumps(build_summary(state, 2.0, 0, "x"), allow_nan=False))
    assert summary["final"]["vehicle_setpoint_ned_m"] == [None, None, -1.0]
    assert summary["final"]["truth_distance_to_setpoint_m"] is None
