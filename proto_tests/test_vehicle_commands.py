"""Commands and request/response services: exactly one COMMAND_ACK each, UNSUPPORTED for unknown
commands, REQUEST_MESSAGE, mission, FTP, PING, TIMESYNC."""

from __future__ import annotations

import math
import struct

import pytest

from vehicle_client import GCS_COMPID, GCS_SYSID, drain_socket, mavlink

UNKNOWN_COMMANDS = (31000, 31010, 42424, 9999)


def _acks_for(v, command: int, since_k: int):
    return [r for r in v.log if r.k > since_k and r.type == "COMMAND_ACK" and r.msg.command == command]


def _one_ack(v, send, command: int, settle_steps: int = 25):
    """send(), then step once: the ACK must be there; step more: no second ACK."""
    k0 = v.k
    send()
    v.step(1)
    first = _acks_for(v, command, k0)
    assert first, f"no COMMAND_ACK for command {command} in the period after it was sent"
    v.step(settle_steps)
    acks = _acks_for(v, command, k0)
    assert len(acks) == 1, f"{len(acks)} COMMAND_ACKs for command {command}: {[a.msg for a in acks]}"
    ack = acks[0].msg
    assert ack.target_system in (0, GCS_SYSID), f"COMMAND_ACK addressed to system {ack.target_system}"
    return ack


def test_every_command_long_and_command_int_gets_exactly_one_ack(vehicle):
    v = vehicle
    v.step(5)
    nan = math.nan
    home = v.home()
    lat7, lon7 = int(round(home[0] * 1e7)), int(round(home[1] * 1e7))
    long_cmds = [
        (mavlink.MAV_CMD_REQUEST_MESSAGE, (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)),
        (mavlink.MAV_CMD_REQUEST_MESSAGE, (mavlink.MAVLINK_MSG_ID_HOME_POSITION,)),
        (mavlink.MAV_CMD_REQUEST_MESSAGE, (435,)),  # AVAILABLE_MODES: not served
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (mavlink.MAVLINK_MSG_ID_VFR_HUD, 500_000)),
        (mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, (1,)),
        (mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan, nan)),
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
        (mavlink.MAV_CMD_DO_SET_MODE, (1 | 128, 4, 3)),
        (mavlink.MAV_CMD_NAV_LAND, (0, 0, 0, nan, nan, nan, nan)),
        (mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, ()),
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0, 21196)),  # forced disarm
        (mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, (0, 0, 0, 0, 0, 0, 0)),
    ] + [(c, ()) for c in UNKNOWN_COMMANDS]
    for cmd, params in long_cmds:
        _one_ack(v, lambda: v.command_long(cmd, *params), cmd)
    int_cmds = [
        (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_FRAME_GLOBAL, (mavlink.MAVLINK_MSG_ID_HOME_POSITION,), 0, 0, 0),
        (mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL, (-1, 1, 0, nan), lat7, lon7, home[2] + 1.0),
        (31005, mavlink.MAV_FRAME_GLOBAL, (), 0, 0, 0.0),
    ]
    for cmd, frame, params, x, y, z in int_cmds:
        _one_ack(v, lambda: v.command_int(cmd, frame, *params, x=x, y=y, z=z), cmd)


@pytest.mark.parametrize("cmd", UNKNOWN_COMMANDS)
def test_unknown_command_long_is_unsupported(vehicle, cmd):
    v = vehicle
    v.step(2)
    ack = _one_ack(v, lambda: v.command_long(cmd, 1, 2, 3, 4, 5, 6, 7), cmd, settle_steps=5)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED, f"command {cmd}: result {ack.result}"


def test_unknown_command_int_is_unsupported(vehicle):
    v = vehicle
    v.step(2)
    ack = _one_ack(v, lambda: v.command_int(31000, mavlink.MAV_FRAME_GLOBAL, 1, 2, 3, 4, x=5, y=6, z=7.0),
                   31000, settle_steps=5)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED, ack


def test_request_autopilot_version(vehicle):
    v = vehicle
    v.step(2)
    k0 = v.k
    ack = _one_ack(v, lambda: v.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE,
                                             mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
                   mavlink.MAV_CMD_REQUEST_MESSAGE, settle_steps=3)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack
    avs = [r.msg for r in v.log if r.k > k0 and r.type == "AUTOPILOT_VERSION"]
    assert len(avs) == 1, f"{len(avs)} AUTOPILOT_VERSION messages"
    av = avs[0]
    assert av.get_srcSystem() == 1 and av.get_srcComponent() == 1
    assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2, f"capabilities {av.capabilities:#x}"


def test_request_home_position(vehicle):
    v = vehicle
    v.step(2)
    k0 = v.k
    ack = _one_ack(v, lambda: v.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE,
                                             mavlink.MAVLINK_MSG_ID_HOME_POSITION),
                   mavlink.MAV_CMD_REQUEST_MESSAGE, settle_steps=1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack
    hps = [r.msg for r in v.log if r.k > k0 and r.type == "HOME_POSITION"]
    assert hps, "REQUEST_MESSAGE(HOME_POSITION) answered without a HOME_POSITION"
    assert hps[0].latitude != 0 or hps[0].longitude != 0


@pytest.mark.parametrize("msgid", [435, 396, 60000])
def test_request_message_not_served_is_not_accepted(vehicle, msgid):
    v = vehicle
    v.step(2)
    ack = _one_ack(v, lambda: v.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, msgid),
                   mavlink.MAV_CMD_REQUEST_MESSAGE, settle_steps=3)
    assert ack.result != mavlink.MAV_RESULT_ACCEPTED, f"REQUEST_MESSAGE({msgid}) ACCEPTED but nothing to send"


@pytest.mark.parametrize("mission_type", [mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE,
                                          mavlink.MAV_MISSION_TYPE_RALLY])
def test_mission_request_list_gives_count_zero(vehicle, mission_type):
    v = vehicle
    v.step(2)
    v.send(v.mav.mission_request_list_encode(1, 1, mission_type))
    r = v.until(lambda m: m.get_type() == "MISSION_COUNT", 0.1, "MISSION_COUNT")
    assert r.msg.count == 0, r.msg
    assert r.msg.mission_type == mission_type, r.msg
    assert r.msg.target_system in (0, GCS_SYSID)
    # the GCS closes the (empty) transaction with a MISSION_ACK: absorbed without fuss
    v.send(v.mav.mission_ack_encode(1, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type))
    v.step(5)
    assert v.alive()


FTP_OPEN_FILE_RO = 4
FTP_LIST_DIRECTORY = 3
FTP_NAK = 129


def _ftp_payload(seq: int, opcode: int, data: bytes = b"", offset: int = 0) -> bytes:
    body = struct.pack("<HBBBBBBI", seq, 0, opcode, len(data), 0, 0, 0, offset) + data
    return body + bytes(251 - len(body))


@pytest.mark.parametrize("opcode,path,error", [(FTP_OPEN_FILE_RO, b"@PARAM/param.pck?withdefaults=1", 10),
                                               (FTP_LIST_DIRECTORY, b"/", 7)])
def test_ftp_gets_a_quick_nak(vehicle, opcode, path, error):
    """MAVProxy's parameter download over FTP: FileNotFound (10), so it falls back to the parameter
    protocol; ListDirectory is not served: UnknownCommand (7)."""
    v = vehicle
    v.step(2)
    k0 = v.k
    v.send(v.mav.file_transfer_protocol_encode(0, 1, 1, list(_ftp_payload(7, opcode, path))))
    v.step(1)
    replies = [r.msg for r in v.log if r.k > k0 and r.type == "FILE_TRANSFER_PROTOCOL"]
    assert replies, "no FILE_TRANSFER_PROTOCOL reply in the period after the request"
    payload = bytes(replies[0].payload)
    seq, session, op, size, req_opcode = struct.unpack("<HBBBB", payload[:6])
    assert op == FTP_NAK, f"FTP reply opcode {op}, want NAK (129)"
    assert req_opcode == opcode, f"FTP NAK req_opcode {req_opcode}, want {opcode}"
    assert (seq, size, payload[12]) == (8, 1, error), f"seq {seq}, size {size}, error {payload[12]}"
    assert replies[0].target_system in (0, GCS_SYSID)


def test_ping_is_answered(vehicle):
    v = vehicle
    v.step(2)
    v.send(v.mav.ping_encode(1234567, 42, 0, 0))
    r = v.until(lambda m: m.get_type() == "PING", 0.1, "PING reply")
    assert r.msg.seq == 42 and r.msg.time_usec == 1234567, r.msg
    assert r.msg.target_system == GCS_SYSID and r.msg.target_component == GCS_COMPID, r.msg


def test_timesync_is_answered(vehicle):
    v = vehicle
    v.step(2)
    v.send(v.mav.timesync_encode(0, 987654321))
    r = v.until(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 987654321, 0.1, "TIMESYNC reply")
    assert r.msg.tc1 != 0, r.msg


def test_gcs_heartbeat_is_accepted_silently(vehicle):
    v = vehicle
    v.step(2)
    k0 = v.k
    v.gcs_heartbeat()
    v.step(5)
    assert not [r for r in v.log if r.k > k0 and r.type == "COMMAND_ACK"]
    assert v.alive()


def test_replies_go_to_whoever_sent_the_request(vehicle):
    """A second client on another port: its PING, REQUEST_MESSAGE and PARAM_REQUEST_READ are
    answered to its own address."""
    import socket as _socket

    from pymavlink.dialects.v20 import all as dialect

    v = vehicle
    v.step(2)
    other = _socket.socket(_socket.AF_INET, _socket.SOCK_DGRAM)
    try:
        other.bind(("127.0.0.1", 0))
        other.setblocking(False)
        enc = dialect.MAVLink(None, srcSystem=254, srcComponent=191)
        for msg in (enc.ping_encode(31337, 5, 0, 0),
                    enc.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0),
                    enc.param_request_read_encode(1, 1, b"QUAD_M", -1)):
            other.sendto(msg.pack(enc), v.vehicle_addr)
            enc.seq += 1
        v.step(3)
        got = drain_socket(other, dialect.MAVLink(None))
        types = {m.get_type() for m in got}
        for want in ("PING", "COMMAND_ACK", "AUTOPILOT_VERSION", "PARAM_VALUE"):
            assert want in types, f"the second client got no {want} (got {sorted(types)})"
        ping = next(m for m in got if m.get_type() == "PING")
        assert ping.target_system == 254 and ping.target_component == 191 and ping.seq == 5
    finally:
        other.close()
