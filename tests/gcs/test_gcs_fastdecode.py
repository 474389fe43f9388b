"""gcs.fastdecode against pymavlink: the same records and field values on the benchmark's PX4-like log,
MAVLink 1 frames, trimmed and overlong payloads, signed frames, random corruption, garbage and a cut
log; and the same headless summary for a whole replay."""

import importlib.util
import json
import random
import struct
from pathlib import Path

import pytest

from gcs import fastdecode
from gcs.mav import mavlink
from gcs.model import USED_TYPES
from gcs.tlog import read_tlog
from pymavlink.generator.mavcrc import x25crc_slow
from tests.gcs.fastdecode_reference import assert_same_records, pymavlink_everything, replay_summary

REPO = Path(__file__).resolve().parents[2]
STAMP_US = 1_700_000_000_000_000
FAST_NAMES = {f"fast {cls.TYPE}" for cls in fastdecode.FAST_TYPES}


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
    assert kinds["header only"] > 0 and kinds["pymavlink STATUSTEXT"] > 0 and kinds["pymavlink HEARTBEAT"] > 0


def test_every_type_decoded_when_asked_for_all(px4_log):
    kinds = assert_same_records(px4_log, decode_types=None)
    assert "header only" not in kinds and kinds["pymavlink GPS_RAW_INT"] > 0


def test_fast_types_are_what_the_model_reads_at_a_high_rate():
    assert {cls.TYPE for cls in fastdecode.FAST_TYPES} <= USED_TYPES
    for cls in fastdecode.FAST_TYPES:
        assert fastdecode.fields_struct(cls).size == mavlink.mavlink_map[cls.MSG_ID].unpacker.size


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
    assert not any(m.get_signed() for _, m in fastdecode.read_tlog_fast(str(tmp_path / "signed.tlog"), USED_TYPES))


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
    vfr = [m for _, m in fastdecode.read_tlog_fast(str(path), USED_TYPES) if m.get_type() == "VFR_HUD"]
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
    first_s, first = next(fastdecode.read_tlog_fast(str(path), USED_TYPES))
    assert first.get_type() == "BAD_DATA" and first_s == next(read_tlog(str(path)))[0]
    assert kinds["pymavlink BAD_DATA"] == 1


def _summary(path, tmp_path, reader) -> str:
    return replay_summary(path, reader, tmp_path / f"summary-{reader.__name__}.json")


def test_headless_replay_summary_is_pymavlinks(px4_log, tmp_path):
    """A whole replay, clean and corrupted: the summary of the fast path is the summary of a replay
    with every frame decoded by pymavlink, and on the clean log also that of the previous replay
    reader (read_tlog with HeaderOnly for the types the model does not read)."""
    ours = _summary(px4_log, tmp_path, fastdecode.read_tlog_fast)
    assert ours == _summary(px4_log, tmp_path, pymavlink_everything) == _summary(px4_log, tmp_path, read_tlog)
    summary = json.loads(ours)
    assert summary["error"]["north"]["samples"] > 0 and summary["link"]["messages"] > 5000
    rng = random.Random(7)
    data = bytearray(px4_log.read_bytes())
    for _ in range(300):
        data[rng.randrange(len(data))] ^= 0x10
    corrupt = tmp_path / "corrupt.tlog"
    corrupt.write_bytes(bytes(data))
    ours = _summary(corrupt, tmp_path, fastdecode.read_tlog_fast)
    assert ours == _summary(corrupt, tmp_path, pymavlink_everything)
    assert json.loads(ours)["link"]["bad_frames"] > 0


@pytest.mark.parametrize("content", [b"", bytes(range(1, 200)), b"\xfd" * 5])
def test_empty_garbage_only_and_tiny_logs(tmp_path, content):
    path = tmp_path / "odd.tlog"
    path.write_bytes(content)
    assert sum(assert_same_records(path).values()) == len(list(read_tlog(str(path))))
