"""Bad input on the wire: the vehicle rejects it (ACK / PARAM_VALUE as MAVLink prescribes, a
STATUSTEXT saying why), keeps flying its last valid setpoint and keeps streaming at rate."""

from __future__ import annotations

import math
import random

import pytest

from sitl import params as sp
from vehicle_client import (MASK_POSITION, MASK_VELOCITY, MODE_OFFBOARD, build_v2_frame, dist, f32, param_number,
                            mavlink, protocol, rate_counts)

HOLD_AT = (0.8, 0.8, -0.8)


def _flying_offboard(v):
    v.step(5)
    v.takeoff_to(0.8)
    v.enter_offboard(*HOLD_AT)
    v.until_true(lambda: dist(v.position_ned(), HOLD_AT) < 0.1, 15.0, "offboard at the hold point")
    v.advance(1.0)


def _still_fine(v, what: str):
    assert v.alive(), f"sitl-quad died after {what}:\n{v.stderr_tail()}"
    assert v.armed(), f"disarmed after {what}"
    assert v.mode() == MODE_OFFBOARD, f"left OFFBOARD after {what}: {v.describe_heartbeat()}"
    assert dist(v.truth_sim_state_ned(), HOLD_AT) < 0.1, f"true position {v.truth_sim_state_ned()} after {what}"
    pt = v.last["POSITION_TARGET_LOCAL_NED"]
    assert dist((pt.x, pt.y, pt.z), HOLD_AT) < 1e-3, f"setpoint changed to {pt.x, pt.y, pt.z} by {what}"


def _assert_rates(v, seconds: float = 5.0):
    k0 = v.k
    v.advance(seconds)
    counts = rate_counts(v.log, k0, v.k)
    span = (v.k - k0) * v.dt
    bad = {}
    for name, want in protocol.DEFAULT_STREAM_RATES_HZ.items():
        got = counts.get(name, 0) / span
        if want * span >= 2 and abs(got - want) > 0.2 * want:
            bad[name] = (round(got, 2), want)
    assert not bad, f"stream rates after bad input (Hz measured, wanted): {bad}"


def _said_something(v, k0: int, what: str):
    v.step(2)
    assert v.texts(k0), f"no STATUSTEXT saying why {what} was rejected"


def _frame(v, msg) -> bytes:
    buf = msg.pack(v.mav)
    v.mav.seq = (v.mav.seq + 1) % 256
    return buf


def test_every_bad_input_is_survived(vehicle):
    """All the bad inputs of the issue, one after the other, in offboard flight."""
    v = vehicle
    _flying_offboard(v)
    rnd = random.Random(1234)
    nan, inf = math.nan, math.inf

    # 1. random bytes
    for _ in range(40):
        v.send_raw(bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 300))))
    v.step(5)
    _still_fine(v, "random bytes")
    # 2. random bytes that start with the MAVLink 2 magic
    for _ in range(40):
        v.send_raw(b"\xfd" + bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 280))))
    v.step(5)
    _still_fine(v, "random bytes after 0xFD")
    # 3. truncated frames: a disarm and a far setpoint cut short
    disarm = _frame(v, v.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                 0, 21196, 0, 0, 0, 0, 0))
    far = _frame(v, v.setpoint_msg(5.0, 5.0, -3.0))
    for buf in (disarm, far):
        for cut in (1, 5, 10, len(buf) // 2, len(buf) - 1):
            v.send_raw(buf[:cut])
    v.step(5)
    _still_fine(v, "truncated frames")
    # 4. corrupted frames: bad CRC, flipped payload byte, lying length
    for buf in (disarm, far):
        v.send_raw(buf[:-1] + bytes([buf[-1] ^ 0x5A]))
        flipped = bytearray(buf)
        flipped[12] ^= 0xFF
        v.send_raw(bytes(flipped))
        lying = bytearray(buf)
        lying[1] = 255
        v.send_raw(bytes(lying))
    v.step(5)
    _still_fine(v, "frames with bad CRC / bad length")
    # 5. valid frames with unknown message ids
    for msgid in (12345, 0x7FFF01, 60001):
        v.send_raw(build_v2_frame(msgid, bytes(range(20)), seq=7))
    v.step(5)
    _still_fine(v, "unknown message ids")
    # 6. wrong target system: a disarm, a far setpoint, a PARAM_SET, a mode change
    k0 = v.k
    v.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196, target_system=42)
    v.send_setpoint(5.0, 5.0, -3.0, target_system=42)
    v.send(v.mav.param_set_encode(42, 1, b"MIS_TAKEOFF_ALT", 7.0, mavlink.MAV_PARAM_TYPE_REAL32))
    v.command_long(mavlink.MAV_CMD_DO_SET_MODE, 1 | 128, 4, 6, target_system=42)
    v.step(10)
    acks = [r.msg for r in v.log if r.k > k0 and r.type == "COMMAND_ACK"]
    assert all(a.result != mavlink.MAV_RESULT_ACCEPTED for a in acks), f"a command for system 42 was accepted: {acks}"
    _still_fine(v, "messages for system 42")
    v.param_read("MIS_TAKEOFF_ALT")
    assert v.wait_param("MIS_TAKEOFF_ALT").param_value == f32(2.5), "PARAM_SET for system 42 was applied"
    # 7. NaN / inf / out-of-range setpoints
    bad_setpoints = [
        dict(x=nan, y=0.8, z=-0.8),
        dict(x=0.8, y=inf, z=-0.8),
        dict(x=0.8, y=0.8, z=-inf),
        dict(x=1e9, y=0.8, z=-0.8),
        dict(x=0.8, y=0.8, z=-1e7),
        dict(vx=nan, mask=MASK_VELOCITY),
        dict(vx=1e6, mask=MASK_VELOCITY),
    ]
    for sp_kw in bad_setpoints:
        k0 = v.k
        v.send_setpoint(**sp_kw)
        v.step(1)
        _said_something(v, k0, f"setpoint {sp_kw}")
        v.advance(1.1)  # past any STATUSTEXT rate limit
        _still_fine(v, f"setpoint {sp_kw}")
    # 8. NaN / inf / out-of-range command parameters -> DENIED + STATUSTEXT, nothing changes
    bad_commands = [
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (nan,)),
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (7.0,)),
        (mavlink.MAV_CMD_DO_SET_MODE, (1 | 128, nan, 0)),
        (mavlink.MAV_CMD_DO_SET_MODE, (1 | 128, 99, 0)),
        (mavlink.MAV_CMD_DO_SET_MODE, (1 | 128, 4, 77)),
        (mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan, inf)),
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (mavlink.MAVLINK_MSG_ID_ATTITUDE, nan)),
        (mavlink.MAV_CMD_REQUEST_MESSAGE, (nan,)),
    ]
    for cmd, params in bad_commands:
        k0 = v.k
        r = v.ack(cmd, *params)
        assert r == mavlink.MAV_RESULT_DENIED, f"command {cmd}{params}: result {r}, want DENIED"
        _said_something(v, k0, f"command {cmd}{params}")
        v.advance(1.1)
        _still_fine(v, f"command {cmd}{params}")
    home = v.home()
    k0 = v.k
    v.command_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL, -1, 1, 0, nan,
                  x=int(95 * 1e7), y=int(round(home[1] * 1e7)), z=home[2] + 1)
    r = v.wait_ack(mavlink.MAV_CMD_DO_REPOSITION).result
    assert r == mavlink.MAV_RESULT_DENIED, f"DO_REPOSITION to latitude 95: result {r}"
    _said_something(v, k0, "DO_REPOSITION to latitude 95")
    v.advance(1.1)
    _still_fine(v, "DO_REPOSITION to latitude 95")
    # 9. NaN / inf / out-of-range parameter values -> current value echoed + STATUSTEXT
    for name, value in (("SMC_CZ", nan), ("SMC_ETA1", inf), ("QUAD_M", -5.0), ("SMC_K1", 1e30)):
        k0 = v.k
        v.param_set(name, value)
        pv = v.wait_param(name)
        assert param_number(pv) == f32(sp.BY_MAV_NAME[name].value), f"{name}={value} echoed {param_number(pv)}"
        _said_something(v, k0, f"PARAM_SET {name}={value}")
        v.advance(1.1)
        _still_fine(v, f"PARAM_SET {name}={value}")
    # the parser still works, and the streams are at rate
    v.send(v.mav.ping_encode(555, 9, 0, 0))
    v.until(lambda m: m.get_type() == "PING" and m.seq == 9, 0.1, "PING answered after all the bad input")
    _assert_rates(v)
    _still_fine(v, "everything")


def test_bad_crc_disarm_is_ignored(vehicle):
    v = vehicle
    _flying_offboard(v)
    buf = _frame(v, v.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                              0, 21196, 0, 0, 0, 0, 0))
    k0 = v.k
    v.send_raw(buf[:-2] + bytes([buf[-2] ^ 1, buf[-1]]))
    v.step(5)
    assert not [r for r in v.log if r.k > k0 and r.type == "COMMAND_ACK"], "a frame with a bad CRC was acted on"
    _still_fine(v, "a disarm with a bad CRC")


def test_valid_frame_after_garbage_in_the_same_datagram(vehicle):
    """Garbage then a valid PING in one datagram: the parser resynchronises on the magic byte."""
    v = vehicle
    v.step(5)
    ping = _frame(v, v.mav.ping_encode(777, 3, 0, 0))
    v.send_raw(b"\x00\x13garbage" + ping)
    v.until(lambda m: m.get_type() == "PING" and m.seq == 3, 0.1, "PING after garbage")


@pytest.mark.parametrize("mask", [0x0FFF, 0x0C3F])
def test_unsupported_type_masks_are_rejected_and_do_not_move(vehicle, mask):
    """Masks other than position / velocity / both (e.g. acceleration only) are refused with a
    STATUSTEXT and ignored."""
    v = vehicle
    _flying_offboard(v)
    k0 = v.k
    v.send(v.mav.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask,
                                                      5.0, 5.0, -3.0, 1.0, 1.0, 0.0, 2.0, 2.0, 0.0, 0.0, 0.0))
    v.step(1)
    _said_something(v, k0, f"type_mask {mask:#06x}")
    v.advance(1.0)
    _still_fine(v, f"type_mask {mask:#06x}")


@pytest.mark.parametrize("frame", [mavlink.MAV_FRAME_LOCAL_ENU, mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_GLOBAL])
def test_unsupported_setpoint_frame_is_rejected(vehicle, frame):
    v = vehicle
    _flying_offboard(v)
    k0 = v.k
    v.send(v.mav.set_position_target_local_ned_encode(0, 1, 1, frame,
                                                      MASK_POSITION, 3.0, 3.0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0))
    v.step(1)
    _said_something(v, k0, f"frame {frame} setpoint")
    assert any(f"frame {frame}" in t for t in v.texts(k0)), v.texts(k0)
    v.advance(1.0)
    _still_fine(v, f"a frame {frame} setpoint")


def test_command_for_another_component_is_not_executed(vehicle):
    """MAVLink routing: a command for (system 1, component 5) is not for the autopilot (component 1)."""
    v = vehicle
    _flying_offboard(v)
    k0 = v.k
    v.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196, target_component=5)
    v.command_long(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan, target_component=5)
    v.step(10)
    acks = [r.msg for r in v.log if r.k > k0 and r.type == "COMMAND_ACK"]
    assert all(a.result != mavlink.MAV_RESULT_ACCEPTED for a in acks), \
        f"the autopilot accepted commands addressed to component 5: {[(a.command, a.result) for a in acks]}"
    _still_fine(v, "commands for component 5")


def test_broadcast_command_is_executed(vehicle):
    """target_system 0 / target_component 0 is a broadcast: the autopilot answers it."""
    v = vehicle
    v.step(3)
    r = v.ack(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
              target_system=0, target_component=0)
    assert r == mavlink.MAV_RESULT_ACCEPTED


def test_tcp_clients_that_misbehave_do_not_hurt(start_vehicle):
    """Two TCP clients; one sends garbage and resets the connection, the other stops reading."""
    import socket
    import struct

    from vehicle_client import free_port

    tcp = free_port(socket.SOCK_STREAM)
    v = start_vehicle("--tcp", str(tcp))
    v.step(3)
    s1 = socket.create_connection(("127.0.0.1", tcp), timeout=5)
    s2 = socket.create_connection(("127.0.0.1", tcp), timeout=5)
    try:
        v.step(50)
        s1.sendall(b"\xfd\x09garbage" * 200)
        s1.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        s1.close()  # connection reset
        for _ in range(150):  # 30 s of sim time while s2 reads nothing
            v.step(10)
        assert v.alive(), v.stderr_tail()
        s2.settimeout(2.0)
        assert s2.recv(4096), "the quiet TCP client got nothing"
    finally:
        s1.close()
        s2.close()
    k0 = v.k
    v.step(60)
    assert len([r for r in v.log if r.k > k0 and r.type == "HEARTBEAT"]) >= 1, "UDP streams stopped"
