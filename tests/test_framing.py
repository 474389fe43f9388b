"""Packing once for many endpoints writes exactly what each endpoint's own encoder would."""

import numpy as np

from sitl.mav import framing
from sitl.mav.mavlink import mavlink

M = mavlink


class _Capture:
    closed = False
    quiet = False

    def __init__(self, sysid=7, compid=1):
        self.mav = M.MAVLink(self, srcSystem=sysid, srcComponent=compid)
        self.frames: list[bytes] = []

    def write(self, buf):
        self.frames.append(bytes(buf))


def _messages(rng):
    enc = M.MAVLink(None)
    for _ in range(40):
        a = rng.normal(size=8).tolist()
        yield enc.attitude_encode(int(rng.integers(0, 2 ** 32)), *a[:6])
        yield enc.global_position_int_encode(int(rng.integers(0, 2 ** 32)), *rng.integers(-2 ** 31, 2 ** 31, 4).tolist(),
                                             *rng.integers(-2 ** 15, 2 ** 15, 3).tolist(), int(rng.integers(0, 36000)))
        yield enc.heartbeat_encode(2, 12, 129, int(rng.integers(0, 2 ** 32)), 4)
        yield enc.statustext_encode(6, b"x" * int(rng.integers(0, 51)), 0, 0)  # trailing-zero truncation


def test_one_pack_resequenced_per_endpoint_equals_each_endpoints_own_send():
    rng = np.random.default_rng(3)
    shared = [_Capture() for _ in range(3)]
    own = [_Capture() for _ in range(3)]
    for i, c in enumerate(shared + own):
        c.mav.seq = (40 * (i % 3)) % 256  # endpoints out of step, as after a reply to one of them
    for n, msg in enumerate(_messages(rng)):
        framing.send_to_all(msg, shared)
        for c in own:
            c.mav.send(msg)
        if n % 7 == 0:  # a reply to one endpoint only: its numbers move ahead of the others'
            reply = M.MAVLink(None).ping_encode(n, n, 0, 0)
            shared[1].mav.send(reply)
            own[1].mav.send(reply)
    for a, b in zip(shared, own):
        assert a.frames == b.frames
        assert (a.mav.seq, a.mav.total_packets_sent, a.mav.total_bytes_sent) == \
            (b.mav.seq, b.mav.total_packets_sent, b.mav.total_bytes_sent)
    parser = M.MAVLink(None)
    decoded = [m for f in shared[2].frames for m in parser.parse_buffer(f) or []]
    assert len(decoded) == len(shared[2].frames) and parser.total_receive_errors == 0


def test_a_signing_endpoint_packs_for_itself():
    key = bytes(range(32))
    plain, signed = _Capture(), _Capture()
    signed.mav.signing.secret_key, signed.mav.signing.sign_outgoing = key, True
    msg = M.MAVLink(None).heartbeat_encode(2, 12, 0, 0, 3)
    framing.send_to_all(msg, [plain, signed])
    assert len(signed.frames[0]) == len(plain.frames[0]) + 13  # the 13-byte signature
    assert signed.frames[0][2] & M.MAVLINK_IFLAG_SIGNED and not plain.frames[0][2] & M.MAVLINK_IFLAG_SIGNED


def test_frame_equals_pymavlinks_pack_for_every_stream_message():
    """Every message the vehicle streams (all-zero payloads included) frames as pymavlink packs it."""
    from sitl import frames, params
    from sitl.mav import streams
    from sitl.mav.link import Link
    from sitl.mav.server import Identity, Server
    from sitl.flight.vehicle import Vehicle

    v = Vehicle(params.defaults(), np.random.default_rng(1), paper="4.1")
    server = Server(v, Link([]), Identity(3, 1, M.MAV_AUTOPILOT_PX4, frames.Home(47, 8, 500)))
    packing = framing.PackingEncoder()
    for k in range(60):
        server.period()
        snap, st = server.snapshot(), server.status()
        for name, fn in streams.STREAMS.items():
            msg = fn(snap, st, server.mav)
            ref = M.MAVLink(None, srcSystem=3, srcComponent=1)
            ref.seq = k % 256
            want = msg.pack(ref)
            assert framing.frame(msg, k % 256, 3, 1) == want, name
            assert framing.frame(fn(snap, st, packing), k % 256, 3, 1) == want, name
    zero = M.MAVLink(None).attitude_encode(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # a one-byte payload on the wire
    ref = M.MAVLink(None, srcSystem=1, srcComponent=1)
    ref.seq = 9
    assert framing.frame(zero, 9, 1, 1) == zero.pack(ref) and len(framing.frame(zero, 9, 1, 1)) == 10 + 1 + 2


def _random_args(cls, rng):
    """Encode arguments for cls in declaration order: in-range values of each field's type."""
    ranges = {"b": (-128, 127), "B": (0, 255), "h": (-2 ** 15, 2 ** 15 - 1), "H": (0, 2 ** 16 - 1),
              "i": (-2 ** 31, 2 ** 31 - 1), "I": (0, 2 ** 32 - 1), "q": (-2 ** 63, 2 ** 63 - 1), "Q": (0, 2 ** 64 - 1)}
    native = dict(zip(cls.ordered_fieldnames, zip(cls.native_format[1:].decode(), cls.array_lengths)))

    def one(kind):
        if kind in "fd":
            return float(np.float32(rng.normal() * 100.0))
        lo, hi = ranges[kind]
        return int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if kind == "Q" else np.int64))

    args = []
    for name in cls.fieldnames:
        kind, length = native[name]
        if kind == "c":
            args.append(bytes(rng.integers(33, 126, int(rng.integers(0, max(length, 1) + 1))).tolist()))
        elif length:
            args.append([one(kind) for _ in range(length)])
        else:
            args.append(one(kind))
    return args


def test_the_packing_encoder_serialises_every_common_message_as_pymavlink_does():
    """Every message of the common dialect with random in-range fields (arrays, strings and
    extension fields included): the same frame as pymavlink's own pack."""
    rng = np.random.default_rng(11)
    packing, enc = framing.PackingEncoder(), M.MAVLink(None, srcSystem=9, srcComponent=190)
    for cls in M.mavlink_map.values():
        name = cls.msgname.lower() + "_encode"
        for _ in range(3):
            args = _random_args(cls, rng)
            enc.seq = int(rng.integers(0, 256))
            want = getattr(enc, name)(*args).pack(enc)
            got = framing.frame(getattr(packing, name)(*args), enc.seq, 9, 190)
            assert got == want, cls.msgname
            assert framing.as_message(getattr(packing, name)(*args)).get_type() == cls.msgname
