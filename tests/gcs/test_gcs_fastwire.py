"""gcs.fastwire against pymavlink, both of its paths.

Live datagrams: every fast type decodes as pymavlink's parser decodes the same frame; other types,
bad checksums, signed and cut frames go to pymavlink, in order; a real UDP link reads through it.
Tlogs: the same records and field values as pymavlink on the benchmark's PX4-like log, MAVLink 1
frames, trimmed and overlong payloads, signed frames, random corruption, garbage and a cut log; and
the same headless summary for a whole replay."""

import importlib.util
import json
import random
import socket
import struct
import time
from pathlib import Path

import pytest

from gcs import fastwire
from gcs.link import Link
from gcs.mav import mavlink
from gcs.model import USED_TYPES
from gcs.outgoing import GcsHeartbeat
from gcs.tlog import read_tlog
from pymavlink.generator.mavcrc import x25crc_slow
from tests.gcs.fastwire_reference import assert_same_records, pymavlink_everything, replay_summary, same_value

REPO = Path(__file__).resolve().parents[2]
STAMP_US = 1_700_000_000_000_000
FAST_NAMES = {f"fast {name}" for name in fastwire.MODEL_FIELDS}
TYPE_VALUES = {"uint8_t": 7, "int8_t": -3, "uint16_t": 513, "int16_t": -300, "uint32_t": 70000, "int32_t": -123456,
               "uint64_t": 2 ** 40 + 5, "int64_t": -(2 ** 35), "float": 1.25, "double": -2.5}


def _values(cls, bump: int) -> list:
    """A value for every field of the message class (arrays filled), different per field."""
    out = []
    for i, (name, kind) in enumerate(zip(cls.fieldnames, cls.fieldtypes)):
        length = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        base = TYPE_VALUES[kind]
        value = base + (i + bump if isinstance(base, int) and base > 0 else 0) if not isinstance(base, float) \
            else base * (i + 1)
        out.append([value] * length if length else value)
    return out


def _frame(mav, cls, bump: int = 0) -> bytes:
    msg = cls(*_values(cls, bump))
    data = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return data


def _slow(parser):
    return lambda data: parser.parse_buffer(data) or []


@pytest.mark.parametrize("name", fastwire.FAST_TYPES)
def test_every_fast_type_of_a_datagram_decodes_as_pymavlink_does(name):
    cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
    mav = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
    mav.seq = 200
    frames = [_frame(mav, cls), _frame(mav, cls, bump=1)]
    zeros = cls(*[[0] * len(v) if isinstance(v, list) else 0 for v in _values(cls, 0)])
    frames.append(bytes(zeros.pack(mav)))  # every trailing zero cut: one payload byte left
    reference = mavlink.MAVLink(None)
    for frame in frames:
        expected = reference.parse_buffer(frame)[0]
        got = fastwire.decode_datagram(frame, 3, ("127.0.0.1", 9), _slow(mavlink.MAVLink(None)))
        assert len(got) == 1 and type(got[0]).__name__ == f"Fast{name}", "decoded here, not by pymavlink"
        msg = got[0]
        assert msg.get_type() == name and msg.get_msgId() == cls.id and not msg.get_signed()
        assert (msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq()) == \
            (expected.get_srcSystem(), expected.get_srcComponent(), expected.get_seq())
        assert msg.get_msgbuf() == frame and msg.gcs_link == 3 and msg.gcs_source == ("127.0.0.1", 9)
        assert tuple(msg.fields()) == fastwire.decoded_fields(name)
        for field, value in msg.fields().items():
            assert same_value(value, getattr(expected, field)), f"{name}.{field}"


def test_decoded_fields_are_every_field_the_model_reads():
    """The model's high-rate types carry what gcs.model reads, its other types every field, the types
    it does not read none (their header counts)."""
    assert set(fastwire.MODEL_FIELDS) <= set(fastwire.FAST_TYPES) and set(fastwire.MODEL_FIELDS) <= USED_TYPES
    for name in fastwire.FAST_TYPES:
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
        fields = fastwire.decoded_fields(name)
        if name in fastwire.MODEL_FIELDS:
            assert fields and set(fields) < set(cls.ordered_fieldnames)
        elif name in USED_TYPES:
            assert fields == tuple(cls.ordered_fieldnames)
        else:
            assert fields == ()
        unpacker, _ = fastwire.fields_struct(cls, fields)
        assert unpacker.size == cls.unpacker.size


def test_other_types_bad_checksums_signed_and_cut_frames_of_a_datagram_go_to_pymavlink_in_order():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    heartbeat = _frame(mav, mavlink.MAVLink_heartbeat_message)
    text = bytes(mav.statustext_encode(6, b"hello", 0, 0).pack(mav))
    attitude = _frame(mav, mavlink.MAVLink_attitude_message)
    bad = bytearray(_frame(mav, mavlink.MAVLink_attitude_message))
    bad[-1] ^= 0xFF
    signer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key, signer.signing.sign_outgoing = bytes(32), True
    signed = bytes(signer.heartbeat_encode(2, 12, 0, 0, 0).pack(signer))
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    got = fastwire.decode_datagram(heartbeat + text + attitude, 0, None, _slow(parser))
    assert [m.get_type() for m in got] == ["HEARTBEAT", "STATUSTEXT", "ATTITUDE"]
    assert isinstance(got[0], tuple) and not isinstance(got[1], tuple) and isinstance(got[2], tuple)
    assert got[1].text == "hello"
    got = fastwire.decode_datagram(attitude + bytes(bad) + heartbeat, 0, None, _slow(parser))
    assert [m.get_type() for m in got][:2] == ["ATTITUDE", "BAD_DATA"]
    assert not any(isinstance(m, tuple) for m in got[1:]), "after a bad frame pymavlink reads the rest"
    got = fastwire.decode_datagram(signed, 0, None, _slow(parser))
    assert not isinstance(got[0], tuple)
    got = fastwire.decode_datagram(heartbeat[:-3], 0, None, _slow(parser))
    assert not any(isinstance(m, tuple) for m in got)
    v1 = bytes(mav.attitude_encode(5, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav, force_mavlink1=True))
    got = fastwire.decode_datagram(v1 + attitude, 0, None, _slow(mavlink.MAVLink(None)))
    assert [m.get_type() for m in got] == ["ATTITUDE", "ATTITUDE"] and not any(isinstance(m, tuple) for m in got)


def test_a_udp_link_reads_datagrams_tags_link_and_source_and_answers_the_sender():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    link = Link(f"udpin:127.0.0.1:{port}", index=2)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(5.0)
    try:
        assert link.fast
        mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
        heartbeat = _frame(mav, mavlink.MAVLink_heartbeat_message)
        text = bytes(mav.statustext_encode(6, b"two in one", 0, 0).pack(mav))
        vehicle.sendto(heartbeat + text, ("127.0.0.1", port))
        deadline, got = time.monotonic() + 5.0, []
        while len(got) < 2 and time.monotonic() < deadline:
            got += link.receive()
            time.sleep(0.01)
        assert [m.get_type() for m in got] == ["HEARTBEAT", "STATUSTEXT"]
        assert {m.gcs_link for m in got} == {2} and {m.gcs_source for m in got} == {vehicle.getsockname()}
        link.send(GcsHeartbeat(), 7, 1)
        reply, _ = vehicle.recvfrom(1024)
        answer = mavlink.MAVLink(None).parse_buffer(reply)[0]
        assert answer.get_type() == "HEARTBEAT" and answer.type == mavlink.MAV_TYPE_GCS
    finally:
        vehicle.close()
        link.close()


def _bench():
    spec = importlib.util.spec_from_file_location("bench_gcs", REPO / "benchmarks" / "bench_gcs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def px4_log(tmp_path_factory):
    """The benchmark's PX4-like log, 6000 records (every default stream, the GCS's own messages)."""
    path = tmp_path_factory.mktemp("fast") / "px4.tlog"
    _bench().write_px4_like_tlog(str(path), 6000)
    return path


def _write(path, frames, start_us=STAMP_US, step_us=1000):
    with open(path, "wb") as out:
        for i, frame in enumerate(frames):
            out.write(struct.pack(">Q", start_us + i * step_us) + bytes(frame))
    return path


def _vehicle_messages(mav):
    """One of each fast type, with values that fill every field the model reads (and NaNs)."""
    nan = float("nan")
    cov = [0.01 * (i + 1) for i in range(21)]
    return [
        mav.attitude_encode(1234, 0.1, -0.2, 3.0, 0.5, 0.6, 0.7),
        mav.local_position_ned_encode(1234, 1.5, -2.5, -3.5, 0.1, 0.2, 0.3),
        mav.odometry_encode(2**40 + 17, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, 1.0, 2.0, -3.0,
                            [0.9, 0.1, -0.2, 0.3], 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, cov, [nan] + [0.0] * 20, 3,
                            mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, 90),
        mav.local_position_ned_cov_encode(99, 1, 1, 2, 3, 0, 0, 0, 0, 0, 0, [i / 7 for i in range(45)]),
        mav.hil_state_quaternion_encode(2**33, [0.5, 0.5, -0.5, 0.5], 0.1, 0.2, 0.3, -473977420, 85455940, -12000,
                                        1, -2, 3, 10, 11, -4, 5, -6),
        mav.sim_state_encode(1, 0, 0, 0, 0.1, 0.2, -3.1, 0, 0, -9.8, 0, 0, 0, 47.39, 8.54, 490.5, 0, 0, 0, 0, 0,
                             -473977421, 85455941),
        mav.position_target_local_ned_encode(77, 1, 3576, 0.8, 0.8, -0.8, 0, 0, 0, 0, 0, 0, nan, 0),
    ]


def _frames(mav, messages, mavlink1=False):
    frames = []
    for msg in messages:
        frames.append(bytes(msg.pack(mav, force_mavlink1=mavlink1)))
        mav.seq = (mav.seq + 1) % 256
    return frames


def _reframe_v2(frame: bytes, payload: bytes) -> bytes:
    """frame with another payload, its length and CRC made valid for it."""
    msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
    head = bytes([0xFD, len(payload)]) + frame[2:10]
    crc = x25crc_slow(bytearray(head[1:] + payload + bytes([mavlink.mavlink_map[msg_id].crc_extra]))).crc
    return head + payload + struct.pack("<H", crc)


def test_px4_like_log_decodes_as_pymavlink(px4_log):
    kinds = assert_same_records(px4_log)
    assert FAST_NAMES <= set(kinds)
    assert kinds["header only"] > 0 and kinds["pymavlink STATUSTEXT"] > 0 and kinds["fast HEARTBEAT"] > 0


def test_every_type_decoded_when_asked_for_all(px4_log):
    kinds = assert_same_records(px4_log, decode_types=None)
    assert "header only" not in kinds and kinds["pymavlink GPS_RAW_INT"] > 0


def test_mavlink1_frames(tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    messages = [m for m in _vehicle_messages(mav) if m.id < 256]
    frames = _frames(mav, messages, mavlink1=True)
    assert all(frame[0] == 0xFE for frame in frames)
    kinds = assert_same_records(_write(tmp_path / "v1.tlog", frames))
    assert kinds["fast SIM_STATE"] == 1 and kinds["fast ATTITUDE"] == 1


def test_trimmed_and_overlong_payloads(tmp_path):
    """MAVLink 2 trims trailing zeros (zero-filled back); a payload cut into a field is zero-filled as
    pymavlink does; a payload longer than the message is cut to its length."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    trimmed = _frames(mav, [mav.sim_state_encode(1, 0, 0, 0, 0.1, 0.2, 0.3, 0, 0, 0, 0, 0, 0, 47.4, 8.5, 488.0,
                                                 0, 0, 0, 0, 0, 0, 0),
                            mav.attitude_encode(5, 0.1, 0.2, 0.3, 0, 0, 0)])
    assert trimmed[0][1] < mavlink.mavlink_map[108].unpacker.size and trimmed[1][1] == 16
    full = _frames(mav, _vehicle_messages(mav))
    cut = [_reframe_v2(frame, frame[10:10 + length]) for frame in full for length in (1, 5, 14, frame[1] - 3)]
    longer = [_reframe_v2(frame, frame[10:-2] + b"\x55" * 7) for frame in full]
    kinds = assert_same_records(_write(tmp_path / "cut.tlog", trimmed + cut + longer))
    assert sum(kinds.values()) == len(trimmed + cut + longer) and FAST_NAMES <= set(kinds)


def test_signed_frames_decode_without_a_key(tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = bytes(range(32)), True, 3
    mav.signing.timestamp = 1_000_000
    frames = _frames(mav, _vehicle_messages(mav) + [mav.heartbeat_encode(2, 12, 129, 0, 4)])
    assert all(frame[2] & mavlink.MAVLINK_IFLAG_SIGNED for frame in frames)
    kinds = assert_same_records(_write(tmp_path / "signed.tlog", frames))
    assert FAST_NAMES <= set(kinds)
    assert not any(m.get_signed() for _, m in fastwire.read_tlog_fast(str(tmp_path / "signed.tlog"), USED_TYPES))


def test_bad_crc_unknown_id_and_other_incompat_flags_go_to_pymavlink(tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    good = _frames(mav, _vehicle_messages(mav) + [mav.vfr_hud_encode(1, 1, 90, 50, 488, 0)])
    bad_crc = [frame[:-1] + bytes([frame[-1] ^ 0x01]) for frame in good]
    bad_payload = [frame[:12] + bytes([frame[12] ^ 0x80]) + frame[13:] for frame in good]
    unknown = [bytes(frame[:7]) + b"\x3f\x42\x0f" + frame[10:] for frame in good[:2]]
    flagged = [frame[:2] + b"\x02" + frame[3:] for frame in good[:2]]
    path = _write(tmp_path / "bad.tlog", good + bad_crc + bad_payload + unknown + flagged)
    kinds = assert_same_records(path)
    assert kinds["pymavlink BAD_DATA"] == 2 * len(good) + len(flagged)
    assert sum(v for k, v in kinds.items() if k.startswith("pymavlink UNKNOWN")) == len(unknown)
    vfr = [m for _, m in fastwire.read_tlog_fast(str(path), USED_TYPES) if m.get_type() == "VFR_HUD"]
    assert len(vfr) == 1  # the corrupted copies of a type the model does not read are dropped too


@pytest.mark.parametrize("seed", range(6))
def test_random_corruption(px4_log, tmp_path, seed):
    rng = random.Random(seed)
    data = bytearray(px4_log.read_bytes()[:120_000])
    for _ in range(150):
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    for _ in range(5):
        at = rng.randrange(len(data))
        data[at:at] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
    path = tmp_path / "corrupt.tlog"
    path.write_bytes(bytes(data[:-rng.randrange(1, 30)]))
    kinds = assert_same_records(path)
    assert kinds["pymavlink BAD_DATA"] > 0 and len(FAST_NAMES & set(kinds)) >= 5


def test_garbage_first_and_a_cut_last_record(px4_log, tmp_path):
    data = px4_log.read_bytes()[:20_000]
    path = tmp_path / "g.tlog"
    path.write_bytes(b"\x00\x01garbage" + data[:-7])
    kinds = assert_same_records(path)
    first_s, first = next(fastwire.read_tlog_fast(str(path), USED_TYPES))
    assert first.get_type() == "BAD_DATA" and first_s == next(read_tlog(str(path)))[0]
    assert kinds["pymavlink BAD_DATA"] == 1


def _summary(path, tmp_path, reader) -> str:
    return replay_summary(path, reader, tmp_path / f"summary-{reader.__name__}.json")


def test_headless_replay_summary_is_pymavlinks(px4_log, tmp_path):
    """A whole replay, clean and corrupted: the summary of the fast path is the summary of a replay
    with every frame decoded by pymavlink, and on the clean log also that of the previous replay
    reader (read_tlog with HeaderOnly for the types the model does not read)."""
    ours = _summary(px4_log, tmp_path, fastwire.read_tlog_fast)
    assert ours == _summary(px4_log, tmp_path, pymavlink_everything) == _summary(px4_log, tmp_path, read_tlog)
    summary = json.loads(ours)
    assert summary["error"]["north"]["samples"] > 0 and summary["link"]["messages"] > 5000
    rng = random.Random(7)
    data = bytearray(px4_log.read_bytes())
    for _ in range(300):
        data[rng.randrange(len(data))] ^= 0x10
    corrupt = tmp_path / "corrupt.tlog"
    corrupt.write_bytes(bytes(data))
    ours = _summary(corrupt, tmp_path, fastwire.read_tlog_fast)
    assert ours == _summary(corrupt, tmp_path, pymavlink_everything)
    assert json.loads(ours)["link"]["bad_frames"] > 0


@pytest.mark.parametrize("content", [b"", bytes(range(1, 200)), b"\xfd" * 5])
def test_empty_garbage_only_and_tiny_logs(tmp_path, content):
    path = tmp_path / "odd.tlog"
    path.write_bytes(content)
    assert sum(assert_same_records(path).values()) == len(list(read_tlog(str(path))))
