"""Log download over MAVLink (sitl.mav.logproto) with raw pymavlink against a lock-step sitl-quad
with --log-dir: a flight's ULog listed, downloaded byte for byte (also while it is being written),
requests past the end and of unknown ids, erase; without --log-dir the list is empty."""

from __future__ import annotations

import math

from vehicle_client import MODE_LAND, mavlink

ALL = 0xFFFFFFFF


def list_logs(v, start: int = 0, end: int = 0xFFFF) -> list:
    since = v.k
    v.send(mavlink.MAVLink_log_request_list_message(1, 1, start, end))
    v.until(lambda m: m.get_type() == "LOG_ENTRY" and m.id == m.last_log_num, 2.0, "the last LOG_ENTRY")
    return [r.msg for r in v.of_type("LOG_ENTRY", since)]


def request_data(v, log_id: int, ofs: int, count: int) -> list:
    """The LOG_DATAs answering one request, up to the first shorter than 90 bytes or the count."""
    since = v.k
    v.send(mavlink.MAVLink_log_request_data_message(1, 1, log_id, ofs, count))
    got = 0

    def done(m) -> bool:
        nonlocal got
        if m.get_type() != "LOG_DATA":
            return False
        got += m.count
        return m.count < 90 or got >= count

    v.until(done, 30.0, "the last LOG_DATA")
    return [r.msg for r in v.of_type("LOG_DATA", since)]


def joined(msgs: list, ofs: int = 0) -> bytes:
    data = b""
    for m in msgs:
        assert m.ofs == ofs + len(data), (m.ofs, ofs, len(data))
        data += bytes(m.data[:m.count])
    return data


def test_a_flight_log_is_listed_downloaded_byte_for_byte_and_erased(start_vehicle, tmp_path):
    v = start_vehicle("--log-dir", str(tmp_path), "--seed", "3")
    v.step(5)
    assert [(e.id, e.num_logs) for e in list_logs(v)] == [(0, 0)]
    v.takeoff_to(1.0)
    v.advance(2.0)
    (live,) = list_logs(v)  # the file being written: what was flushed so far
    assert (live.id, live.num_logs, live.last_log_num) == (0, 1, 0) and live.size > 0
    while_armed = joined(request_data(v, 0, 0, ALL))
    assert len(while_armed) == live.size
    nan = math.nan
    assert v.ack(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan) == mavlink.MAV_RESULT_ACCEPTED
    v.wait_mode(MODE_LAND, 1.5)
    v.wait_armed(False, 15.0)
    v.advance(0.5)
    (path,) = tmp_path.rglob("*.ulg")
    on_disk = path.read_bytes()
    assert on_disk[:live.size] == while_armed

    (entry,) = list_logs(v)
    assert entry.size == len(on_disk) > live.size
    assert abs(entry.time_utc - int(path.stat().st_mtime)) <= 1
    since = v.k
    msgs = request_data(v, 0, 0, ALL)
    assert len(msgs) == math.ceil(len(on_disk) / 90) and all(m.id == 0 for m in msgs)
    assert joined(msgs) == on_disk
    per_period: dict[int, int] = {}
    for r in v.of_type("LOG_DATA", since):  # until() steps one period at a time
        per_period[r.k] = per_period.get(r.k, 0) + 1
    assert len(per_period) == math.ceil(len(msgs) / 40) and max(per_period.values()) == 40

    part = request_data(v, 0, 1000, 300)
    assert joined(part, 1000) == on_disk[1000:1300]
    (past,) = request_data(v, 0, len(on_disk), 90)
    assert (past.ofs, past.count) == (len(on_disk), 0)

    since = v.k
    v.send(mavlink.MAVLink_log_request_data_message(1, 1, 7, 0, 90))
    v.until(lambda m: m.get_type() == "STATUSTEXT" and "no such log" in m.text, 1.0, "the bad id's STATUSTEXT")
    assert not v.of_type("LOG_DATA", since)

    v.send(mavlink.MAVLink_log_request_end_message(1, 1))
    v.send(mavlink.MAVLink_log_erase_message(1, 1))
    v.step(2)
    assert not path.exists() and not list(tmp_path.iterdir())
    assert [(e.id, e.num_logs, e.size) for e in list_logs(v)] == [(0, 0, 0)]


def test_without_a_log_dir_the_list_is_empty(vehicle):
    vehicle.step(2)
    assert [(e.id, e.num_logs, e.last_log_num, e.size) for e in list_logs(vehicle)] == [(0, 0, 0, 0)]
    since = vehicle.k
    vehicle.send(mavlink.MAVLink_log_request_data_message(1, 1, 0, 0, 90))
    vehicle.send(mavlink.MAVLink_log_erase_message(1, 1))
    vehicle.step(5)
    assert not vehicle.of_type("LOG_DATA", since)
    assert vehicle.alive()
