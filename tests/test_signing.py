"""sitl.mav.signing in memory: drop causes, the forged-frame fix over pymavlink, the store file."""

import json

import pytest

from sitl.mav.mavlink import mavlink
from sitl.mav.signing import Drop, Signing, Store, key_from_text, ticks_from_unix

KEY = key_from_text("k" * 10)
NOW_S = 1.8e9  # a fixed wall clock (Unix s)


def signed(msg, key=KEY, link_id=1, timestamp=None, sysid=255) -> bytes:
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
    enc.signing.secret_key, enc.signing.sign_outgoing, enc.signing.link_id = key, True, link_id
    enc.signing.timestamp = ticks_from_unix(NOW_S) if timestamp is None else timestamp
    return msg.pack(enc)


def heartbeat():
    return mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)


def parse(signing: Signing, frame: bytes):
    (msg,) = signing.parser().parse_buffer(frame)
    return msg


def test_key_text_is_hex_or_a_sha256_passphrase():
    assert key_from_text("00" * 32) == bytes(32)
    assert key_from_text("zz" * 32) != bytes(32) and len(key_from_text("zz" * 32)) == 32
    with pytest.raises(ValueError):
        key_from_text("")


def test_each_cause_is_counted_and_the_good_frame_passes():
    s = Signing(KEY, clock=lambda: NOW_S)
    t0 = ticks_from_unix(NOW_S)
    assert parse(s, signed(heartbeat(), timestamp=t0)).get_type() == "HEARTBEAT"
    assert parse(s, signed(heartbeat(), timestamp=t0)).get_type() == "BAD_DATA"  # same timestamp again
    assert parse(s, heartbeat().pack(mavlink.MAVLink(None, 255, 190))).get_type() == "BAD_DATA"
    assert parse(s, signed(heartbeat(), key=bytes(32), timestamp=t0 + 5)).get_type() == "BAD_DATA"
    assert parse(s, signed(heartbeat(), link_id=9, timestamp=t0 - 61 * 100_000)).get_type() == "BAD_DATA"
    assert dict(s.drops) == {Drop.REPLAYED: 1, Drop.UNSIGNED: 1, Drop.BAD_SIGNATURE: 1, Drop.STALE: 1}
    radio = mavlink.MAVLink_radio_status_message(0, 0, 0, 0, 0, 0, 0).pack(mavlink.MAVLink(None, 3, 68))
    assert parse(s, radio).get_type() == "RADIO_STATUS"  # unsigned, but from a radio


def test_a_forged_frame_neither_locks_a_stream_out_nor_grows_the_table():
    s = Signing(KEY, clock=lambda: NOW_S)
    t0 = ticks_from_unix(NOW_S)
    assert parse(s, signed(heartbeat(), timestamp=t0)).get_type() == "HEARTBEAT"
    # wrong key, timestamp far in the future: pymavlink alone would keep that timestamp for the stream
    assert parse(s, signed(heartbeat(), key=bytes(32), timestamp=t0 + 10 ** 9)).get_type() == "BAD_DATA"
    assert parse(s, signed(heartbeat(), key=bytes(32), sysid=42, timestamp=t0)).get_type() == "BAD_DATA"
    assert parse(s, signed(heartbeat(), timestamp=t0 + 1)).get_type() == "HEARTBEAT"
    assert set(s.state.stream_timestamps) == {(1, 255, 190)}


def test_off_accepts_everything_and_setup_turns_it_on_and_off(tmp_path):
    store = Store(tmp_path / "s.json")
    s = Signing(None, store, clock=lambda: NOW_S)
    assert not s.enabled
    assert parse(s, heartbeat().pack(mavlink.MAVLink(None, 255, 190))).get_type() == "HEARTBEAT"
    s.set_key(KEY, ticks_from_unix(NOW_S) + 500)
    assert s.enabled and s.state.timestamp == ticks_from_unix(NOW_S) + 500
    assert json.loads((tmp_path / "s.json").read_text())["key"] == KEY.hex()
    s.set_key(bytes(32), 0)
    assert not s.enabled and json.loads((tmp_path / "s.json").read_text())["key"] is None


def test_the_store_round_trips_and_a_bad_file_is_an_error(tmp_path):
    path = tmp_path / "s.json"
    s = Signing(KEY, Store(path), clock=lambda: NOW_S)
    t0 = ticks_from_unix(NOW_S)
    parse(s, signed(heartbeat(), timestamp=t0 + 10))
    s.save()
    later = Signing(None, Store(path), clock=lambda: NOW_S - 3600)  # a clock an hour behind
    assert later.enabled and later.state.secret_key == KEY
    assert later.state.timestamp >= t0 + 10 and later.state.stream_timestamps == {(1, 255, 190): t0 + 10}
    assert parse(later, signed(heartbeat(), timestamp=t0 + 10)).get_type() == "BAD_DATA"  # replay after restart
    path.write_text('{"key": "abcd", "timestamp": 1}')
    with pytest.raises(ValueError, match="not a signing store"):
        Store(path).load()
    path.write_text("nonsense")
    with pytest.raises(ValueError, match="cannot read"):
        Store(path).load()
    assert Store(tmp_path / "missing.json").load() is None


def test_a_store_that_cannot_be_written_is_logged_not_raised(tmp_path, caplog):
    s = Signing(KEY, Store(tmp_path / "no-such-dir" / "s.json"), clock=lambda: NOW_S)
    s.save()
    assert "cannot write" in caplog.text


def test_a_dropped_frames_bad_data_carries_its_cause_for_the_fleet():
    s = Signing(KEY, clock=lambda: NOW_S)
    msg = parse(s, heartbeat().pack(mavlink.MAVLink(None, 255, 190)))
    assert msg.get_type() == "BAD_DATA" and msg.signing_drop == (Drop.UNSIGNED, mavlink.MAVLINK_MSG_ID_HEARTBEAT)
    assert not hasattr(parse(s, signed(heartbeat())), "signing_drop")
    other = Signing(KEY, clock=lambda: NOW_S)
    other.record(*msg.signing_drop)
    assert other.dropped == 1 and other.last_drop == msg.signing_drop


def test_a_fleet_has_one_key_and_a_state_per_member(tmp_path):
    from sitl.mav.signing import FleetSigning

    now = [NOW_S]
    fleet = FleetSigning(KEY, Store(tmp_path / "s.json"), clock=lambda: now[0])
    network, a, b = fleet.network(), fleet.vehicle(), fleet.vehicle()
    t0 = ticks_from_unix(NOW_S)
    assert parse(network, signed(heartbeat(), timestamp=t0)).get_type() == "HEARTBEAT"
    assert set(network.state.stream_timestamps) == {(1, 255, 190)} and not a.state.stream_timestamps
    a.state.timestamp += 300_000  # ahead of the clock by 3 s (frames sent)
    now[0] += 2.0
    fleet.tick()
    assert a.state.timestamp == t0 + 300_000 and b.state.timestamp == ticks_from_unix(NOW_S + 2.0)
    new = key_from_text("new key")
    assert a.may_set_key(signed=True, secure_link=False)
    a.set_key(new, 0)
    assert {m.state.secret_key for m in (network, a, b)} == {new} and not network.state.stream_timestamps
    assert json.loads((tmp_path / "s.json").read_text())["key"] == new.hex()
    b.set_key(bytes(32), 0)
    assert not (fleet.enabled or network.enabled or a.enabled)
    assert FleetSigning(None, Store(tmp_path / "s.json")).key is None
