"""Telemetry logs: the standard record format, read back by pymavlink, flushed within a second."""

import json
import struct

import pytest

from gcs import tlog
from gcs.mav import mavutil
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


def test_pymavlink_reads_the_log_back(tmp_path):
    writer, frames = _write(tmp_path / "b.tlog", FakeClock(), count=5)
    writer.close()
    log = mavutil.mavlink_connection(str(tmp_path / "b.tlog"))
    beats = []
    while True:
        msg = log.recv_match(type="HEARTBEAT")
        if msg is None:
            break
        beats.append(msg)
    assert [m.get_seq() for m in beats] == [0, 1, 2, 3, 4]
    assert beats[1]._timestamp - beats[0]._timestamp == pytest.approx(0.1)
    assert [m.get_seq() for _, m in read_tlog(str(tmp_path / "b.tlog"))] == [0, 1, 2, 3, 4]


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
