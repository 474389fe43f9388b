"""Log download (sitl.mav.logproto) on a folder of fake .ulg files: the list, a whole file in
90-byte LOG_DATAs over several periods, ranges and requests past the end, bad requests, erase."""

from __future__ import annotations

import os

import pytest

from sitl.mav import logproto
from sitl.mav.logproto import DATA_BYTES, LogData, LogEntry, LogServer


@pytest.fixture
def log_dir(tmp_path):
    files = {"2026-12-18/10_00_00.ulg": bytes(range(256)) * 3 + b"end",  # 771 bytes
             "2026-12-18/09_00_00.ulg": b"U" * 180,  # exactly two chunks
             "2026-12-17/23_59_59.ulg": b"",
             "2026-12-18/notes.txt": b"not a log"}
    for i, (rel, data) in enumerate(files.items()):
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        os.utime(path, (1_700_000_000 + i, 1_700_000_000 + i))
    return tmp_path


def drain(server: LogServer, budget: int = logproto.MESSAGES_PER_PERIOD) -> tuple[list, int]:
    out, periods = [], 0
    while server.busy:
        sent = server.pump(budget)
        assert len(sent) <= budget
        out += sent
        periods += 1
        assert periods < 10_000
    return out, periods


def download(server: LogServer, log_id: int, ofs: int = 0, count: int = 0xFFFFFFFF) -> bytes:
    assert server.request_data(log_id, ofs, count) is None
    msgs, _ = drain(server)
    data = b""
    for m in msgs:
        assert isinstance(m, LogData) and m.id == log_id and m.ofs == ofs + len(data)
        assert m.count == len(m.data) <= DATA_BYTES
        data += m.data
    return data


def test_the_list_is_every_ulg_oldest_first_with_0_based_ids_sizes_and_mtimes(log_dir):
    s = LogServer(log_dir)
    s.request_list(0, 0xFFFF)
    entries, _ = drain(s)
    assert [type(e) for e in entries] == [LogEntry] * 3
    assert [e.id for e in entries] == [0, 1, 2]
    assert {(e.num_logs, e.last_log_num) for e in entries} == {(3, 2)}
    assert [e.size for e in entries] == [0, 180, 771]
    assert [e.time_utc for e in entries] == [1_700_000_002, 1_700_000_001, 1_700_000_000]


def test_a_part_of_the_list_is_clamped_to_the_last_id(log_dir):
    s = LogServer(log_dir)
    s.request_list(0, 0xFFFF)
    drain(s)
    s.request_list(1, 1)
    assert [(e.id, e.last_log_num) for e in drain(s)[0]] == [(1, 1)]
    s.request_list(7, 9)
    assert [(e.id, e.last_log_num) for e in drain(s)[0]] == [(2, 2)]


@pytest.mark.parametrize("log_dir_arg", [None, "missing"])
def test_no_logs_is_one_entry_with_num_logs_0(tmp_path, log_dir_arg):
    s = LogServer(None if log_dir_arg is None else tmp_path / log_dir_arg)
    s.request_list(0, 0xFFFF)
    assert drain(s)[0] == [LogEntry(0, 0, 0, 0, 0)]
    assert s.request_data(0, 0, 90) == "bad id"
    assert not s.busy


def test_a_whole_file_comes_in_90_byte_chunks_over_several_periods(log_dir):
    s = LogServer(log_dir)
    s.request_list(0, 0xFFFF)
    drain(s)
    assert s.request_data(2, 0, 0xFFFFFFFF) is None
    msgs, periods = drain(s, budget=3)
    assert periods == 3  # 9 chunks, 3 per period
    assert [m.count for m in msgs] == [90] * 8 + [51]
    assert b"".join(m.data for m in msgs) == (log_dir / "2026-12-18/10_00_00.ulg").read_bytes()
    assert download(s, 1) == b"U" * 180  # another id: another file


def test_a_file_of_whole_chunks_ends_at_its_size_and_a_later_request_gets_count_0(log_dir):
    s = LogServer(log_dir)
    s.request_list(0, 0xFFFF)
    drain(s)
    assert s.request_data(1, 0, 0xFFFFFFFF) is None
    assert [m.count for m in drain(s)[0]] == [90, 90]
    assert s.request_data(1, 180, 90) is None
    assert drain(s)[0] == [LogData(1, 180, 0, b"")]
    assert s.request_data(1, 0xFFFFFFFF, 0xFFFFFFFF) is None
    assert drain(s)[0] == [LogData(1, 0xFFFFFFFF, 0, b"")]
    assert s.request_data(0, 0, 10) is None  # the empty file
    assert drain(s)[0] == [LogData(0, 0, 0, b"")]


def test_a_range_is_what_was_asked_cut_at_the_end(log_dir):
    s = LogServer(log_dir)
    s.request_list(0, 0xFFFF)
    drain(s)
    whole = (log_dir / "2026-12-18/10_00_00.ulg").read_bytes()
    assert download(s, 2, 100, 10) == whole[100:110]
    assert download(s, 2, 700, 1000) == whole[700:]
    assert s.request_data(2, 5, 0) is None
    assert drain(s)[0] == [LogData(2, 5, 0, b"")]


def test_data_before_a_list_or_of_an_unknown_id_is_ignored(log_dir):
    s = LogServer(log_dir)
    assert s.request_data(0, 0, 90) == "no list"
    s.request_list(0, 0xFFFF)
    drain(s)
    assert s.request_data(3, 0, 90) == "bad id"
    assert s.request_data(0xFFFF, 0, 90) == "bad id"
    assert not s.busy
    s.end()
    assert s.request_data(0, 0, 90) == "no list"


def test_a_file_being_written_is_served_up_to_its_size_at_the_list(log_dir):
    path = log_dir / "2026-12-18/10_00_00.ulg"
    s = LogServer(log_dir)
    s.request_list(0, 0xFFFF)
    drain(s)
    before = path.read_bytes()
    with open(path, "ab") as f:
        f.write(b"more flushed later")
    assert download(s, 2) == before
    s.request_list(0, 0xFFFF)
    assert drain(s)[0][2].size == len(before) + 18
    assert download(s, 2) == before + b"more flushed later"


def test_a_file_gone_after_the_list_ends_the_transfer_with_count_0(log_dir):
    s = LogServer(log_dir)
    s.request_list(0, 0xFFFF)
    drain(s)
    (log_dir / "2026-12-18/10_00_00.ulg").unlink()
    assert s.request_data(2, 0, 1000) is None
    assert drain(s)[0] == [LogData(2, 0, 0, b"")]


def test_erase_deletes_every_log_and_day_folder_and_the_list(log_dir):
    s = LogServer(log_dir)
    s.request_list(0, 0xFFFF)
    drain(s)
    assert s.erase() == 4
    assert list(log_dir.iterdir()) == []
    assert s.request_data(0, 0, 90) == "no list"
    s.request_list(0, 0xFFFF)
    assert drain(s)[0] == [LogEntry(0, 0, 0, 0, 0)]


def test_a_list_request_stops_a_download_and_a_data_request_stops_a_listing(log_dir):
    s = LogServer(log_dir)
    s.request_list(0, 0xFFFF)
    drain(s)
    s.request_data(2, 0, 0xFFFFFFFF)
    s.pump(1)
    s.request_list(0, 0xFFFF)
    assert all(isinstance(m, LogEntry) for m in drain(s)[0])
    s.request_list(0, 0xFFFF)
    s.pump(1)
    assert s.request_data(1, 0, 0xFFFFFFFF) is None
    assert all(isinstance(m, LogData) for m in drain(s)[0])
