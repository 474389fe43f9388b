"""gcs.fastwire against pymavlink's own parser: the same messages from the same datagrams."""

import pytest

from gcs import fastwire
from gcs.mav import mavlink

pytestmark = pytest.mark.skipif(not fastwire.AVAILABLE, reason="fastcrc is not installed")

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


def _fields(msg) -> dict:
    """Field name -> value (arrays as tuples) of a FastMessage or a pymavlink message."""
    if isinstance(msg, tuple):
        return {name: getattr(msg, name) for name in msg._fields[len(fastwire.HEADER_FIELDS):]}
    return {name: tuple(v) if isinstance(v, list) else v for name, v in msg.to_dict().items()
            if name != "mavpackettype"}


@pytest.mark.parametrize("name", fastwire.FAST_TYPES)
def test_every_fast_type_decodes_as_pymavlink_does(name):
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
        assert _fields(msg) == _fields(expected)


def test_other_types_bad_checksums_signed_and_cut_frames_go_to_pymavlink_in_order():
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


def test_a_udp_link_reads_datagrams_tags_link_and_source_and_answers_the_sender():
    import socket
    import time

    from gcs.link import Link
    from gcs.outgoing import GcsHeartbeat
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
