"""MAVLink 2 signing against the real sitl-quad, with pymavlink's own signing on the client side.

The vehicle is started with `--signing-key PASSPHRASE` (SHA-256 of it, as MAVProxy's `signing
setup`) or keyed over the wire with SETUP_SIGNING; the client signs with mavutil's setup_signing.
"""

from __future__ import annotations

import hashlib
import json
import math
import time

from vehicle_client import MODE_HOLD, mavlink

PASSPHRASE = "correct horse battery staple"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()
OTHER_KEY = hashlib.sha256(b"not the key").digest()
EPOCH_2015 = 1420070400


def now_ticks() -> int:
    return int((time.time() - EPOCH_2015) * 1e5)


def sign_with(v, key: bytes | None, link_id: int = 1, timestamp: int | None = None) -> None:
    """The client's frames from now on: signed with key (None: unsigned)."""
    if key is None:
        v.conn.mav.signing.sign_outgoing = False
        return
    v.conn.setup_signing(key, sign_outgoing=True, link_id=link_id, initial_timestamp=timestamp)


def frame(msg, key: bytes, link_id: int = 1, timestamp: int | None = None) -> bytes:
    """msg packed and signed by a separate encoder (system 255, component 190), so that the
    client's own parser keeps its key."""
    enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    enc.signing.secret_key, enc.signing.sign_outgoing, enc.signing.link_id = key, True, link_id
    enc.signing.timestamp = now_ticks() if timestamp is None else timestamp
    return msg.pack(enc)


def text_after(v, k: int, words: str, timeout: float = 1.0):
    return v.until(lambda m: m.get_type() == "STATUSTEXT" and words in m.text and v.k >= k, timeout,
                   f"STATUSTEXT with {words!r}").msg


def assert_no_ack(v, command: int, seconds: float = 1.0) -> None:
    got = v.advance(seconds)
    acks = [r.msg for r in got if r.type == "COMMAND_ACK" and r.msg.command == command]
    assert not acks, f"the vehicle acted on a frame it should have dropped: {acks}"


def arm_command(v):
    return v.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)


def arm_disarm_signed(v) -> bytes:
    """Sign with KEY, arm and disarm (both accepted); returns the ARM frame as sent (for replays)."""
    sign_with(v, KEY)
    v.step(5)
    arm = arm_command(v)
    v.send(arm)
    captured = bytes(arm.get_msgbuf())
    assert v.wait_ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED
    assert v.arm(False) == mavlink.MAV_RESULT_ACCEPTED
    return captured


def test_signed_link_flies_and_the_vehicle_signs_what_it_sends(start_vehicle):
    v = start_vehicle("--signing-key", PASSPHRASE)
    assert "signing on" in v.stdout_all
    sign_with(v, KEY)
    hb = v.heartbeat()
    assert hb.get_signed(), "the vehicle's HEARTBEAT is not signed with the key"
    v.takeoff_to(1.0)
    home = v.home()
    lat = home[0] + math.degrees(2.0 / 6378137.0)
    assert v.ack(mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, home[1], home[2] + 1.0) \
        == mavlink.MAV_RESULT_ACCEPTED
    v.until_true(lambda: abs(v.position_ned()[0] - 2.0) < 0.15, 10.0, "north 2 m")
    assert v.armed() and v.mode() == MODE_HOLD
    unsigned = [r for r in v.log if not r.msg.get_signed()]
    assert not unsigned, f"{len(unsigned)} unsigned frames from a signing vehicle, e.g. {unsigned[0].msg}"


def test_unsigned_and_wrongly_signed_commands_are_dropped_while_the_vehicle_streams(start_vehicle):
    v = start_vehicle("--signing-key", KEY.hex())
    v.step(5)
    v.send(arm_command(v))  # unsigned
    assert_no_ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert not v.armed()
    assert "Dropped unsigned msg 76 (1 so far)" in v.texts()
    v.send_raw(frame(arm_command(v), OTHER_KEY))
    assert_no_ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert not v.armed()
    assert any(t.startswith("Dropped bad signature msg 76") for t in v.texts()), v.texts()[-5:]
    v.until(lambda m: m.get_type() == "SYS_STATUS", 1.5, "SYS_STATUS")
    assert v.last["SYS_STATUS"].errors_comm == 2, "the vehicle's drop count (SYS_STATUS.errors_comm)"
    # a flood of unsigned frames: dropped and counted, one STATUSTEXT per cause per second at most
    k0 = v.k
    for _ in range(200):
        v.send(v.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    v.advance(1.0)
    assert len([t for t in v.texts(k0) if t.startswith("Dropped unsigned")]) <= 1
    assert v.alive()
    sign_with(v, KEY)
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED, "the right key cannot arm"


def test_replayed_backwards_and_stale_frames_are_dropped(start_vehicle):
    v = start_vehicle("--signing-key", PASSPHRASE)
    captured = arm_disarm_signed(v)
    v.wait_armed(False)
    v.send_raw(captured)  # the same bytes again
    assert_no_ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert not v.armed()
    assert any(t.startswith("Dropped replayed msg 76") for t in v.texts()), v.texts()[-5:]
    # the same stream with a timestamp that went backwards
    hb = v.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    v.send(hb)
    v.send_raw(frame(arm_command(v), KEY, timestamp=_timestamp(hb) - 1))
    assert_no_ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    # a new stream (link id 7) starting two minutes in the past
    v.send_raw(frame(arm_command(v), KEY, link_id=7, timestamp=now_ticks() - 120 * 100_000))
    assert_no_ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert any(t.startswith("Dropped stale msg 76") for t in v.texts()), v.texts()[-5:]
    assert not v.armed()
    v.send_raw(frame(arm_command(v), KEY, link_id=8))  # a new stream at the wall clock: accepted
    assert v.wait_ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED


def test_unsigned_setup_signing_from_the_network_cannot_take_the_link(start_vehicle):
    """A hostile UDP peer's unsigned SETUP_SIGNING is refused (one STATUSTEXT a second at most,
    counted in SYS_STATUS errors_comm): the operator's unsigned commands still work."""
    v = start_vehicle()
    v.step(5)
    k0 = v.k
    for _ in range(20):
        v.send_raw(frame(v.mav.setup_signing_encode(1, 1, list(OTHER_KEY), now_ticks()), OTHER_KEY))
        v.send(v.mav.setup_signing_encode(1, 1, list(OTHER_KEY), now_ticks()))
        v.step(1)
    v.step(10)
    refusals = [t for t in v.texts(k0) if t.startswith("Signing setup refused")]
    assert len(refusals) == 1, f"{len(refusals)} refusal texts in 0.6 s, want one: {v.texts(k0)}"
    assert not [t for t in v.texts(k0) if "Signing enabled" in t]
    k1 = v.k
    status = v.until(lambda m: m.get_type() == "SYS_STATUS" and v.k > k1, 2.0, "SYS_STATUS").msg
    assert status.errors_comm == 40, f"errors_comm {status.errors_comm}, want the 40 refused SETUP_SIGNINGs"
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED, "the vehicle no longer obeys its unsigned operator"
    assert v.arm(False) == mavlink.MAV_RESULT_ACCEPTED


def test_setup_signing_over_the_secure_tcp_link_and_rotation_signed_over_udp(start_vehicle):
    """The key is set over TCP (the wired port); the UDP ground station then needs it, and may
    rotate it with a SETUP_SIGNING signed with the current key."""
    import socket

    from vehicle_client import free_port

    tcp = free_port(socket.SOCK_STREAM)
    v = start_vehicle("--tcp", str(tcp))
    v.step(5)
    wired = socket.create_connection(("127.0.0.1", tcp), timeout=5)
    try:
        enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        wired.sendall(v.mav.setup_signing_encode(1, 1, list(KEY), now_ticks()).pack(enc))
        text_after(v, v.k, "Signing enabled", timeout=2.0)
    finally:
        wired.close()
    v.send(arm_command(v))  # unsigned over UDP: dropped now
    assert_no_ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    sign_with(v, KEY)
    v.step(2)
    k = v.k
    v.send_raw(frame(v.mav.setup_signing_encode(1, 1, list(OTHER_KEY), now_ticks()), KEY))  # signed with KEY
    sign_with(v, OTHER_KEY)  # what the vehicle sends from its next period on
    text_after(v, k, "Signing enabled")
    v.send_raw(frame(arm_command(v), KEY))  # the old key no longer commands
    assert_no_ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    sign_with(v, OTHER_KEY)
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED, "the rotated key is not in force"


def test_setup_signing_keys_a_disarmed_vehicle_and_is_refused_while_armed(start_vehicle):
    """With --signing-setup any (the operator's choice), an unsigned SETUP_SIGNING keys the vehicle
    over UDP too."""
    v = start_vehicle("--signing-setup", "any")
    v.step(5)
    v.send(v.mav.setup_signing_encode(1, 1, list(KEY), now_ticks()))
    text_after(v, v.k, "Signing enabled")
    v.send(arm_command(v))  # unsigned: dropped now
    assert_no_ack(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    sign_with(v, KEY)
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED
    k = v.k
    v.send(v.mav.setup_signing_encode(1, 1, list(OTHER_KEY), now_ticks()))
    text_after(v, k, "Won't setup signing when armed")
    assert v.arm(False) == mavlink.MAV_RESULT_ACCEPTED, "the old key stopped working"
    v.wait_armed(False)
    v.conn.mav.signing.allow_unsigned_callback = lambda mav, msg_id: True  # the vehicle will stop signing
    v.send(v.mav.setup_signing_encode(1, 1, [0] * 32, 0))  # signed with the key: signing off
    text_after(v, v.k, "Signing disabled")
    sign_with(v, None)
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED, "unsigned commands refused after signing was turned off"


def test_key_and_timestamps_persist_across_a_restart(start_vehicle, tmp_path):
    store = tmp_path / "signing.json"
    v = start_vehicle("--signing-key", PASSPHRASE, "--signing-store", str(store))
    captured = arm_disarm_signed(v)
    v.advance(0.5)
    last_seen = v.conn.mav.signing.stream_timestamps[(0, 1, 1)]  # the vehicle's own stream
    v.close()
    saved = json.loads(store.read_text())
    assert saved["key"] == KEY.hex() and saved["timestamp"] >= last_seen
    assert {"link_id": 1, "system": 255, "component": 190} .items() <= saved["streams"][0].items()
    assert (store.stat().st_mode & 0o777) == 0o600

    w = start_vehicle("--signing-store", str(store))  # no --signing-key: the stored one
    assert "signing on" in w.stdout_all
    w.step(5)
    w.send(arm_command(w))  # unsigned
    assert_no_ack(w, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    w.send_raw(captured)  # signed with the key before the restart: its stream was kept
    assert_no_ack(w, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert any(t.startswith("Dropped replayed") for t in w.texts()), w.texts()[-5:]
    sign_with(w, KEY)
    assert w.arm() == mavlink.MAV_RESULT_ACCEPTED
    first_after = min(r.msg.get_msgbuf() and _timestamp(r.msg) for r in w.log if r.msg.get_signed())
    assert first_after > last_seen, "the vehicle's timestamp went back after the restart"


def _timestamp(msg) -> int:
    buf = bytes(msg.get_msgbuf())
    return int.from_bytes(buf[-12:-6], "little")


def test_bad_signing_flags_name_the_flag(tmp_path):
    from vehicle_client import run_cli

    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    r = run_cli(["--signing-store", str(bad)])
    assert r.returncode == 2 and "argument --signing-store" in r.stderr, r.stderr
    r = run_cli(["--signing-key", ""])
    assert r.returncode == 2 and "argument --signing-key" in r.stderr, r.stderr


