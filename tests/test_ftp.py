"""The read-only MAVLink FTP server (sitl.mav.ftp), payload in, payloads out: the operations
QGroundControl's FTPManager downloads with, the errors as MAV_FTP_ERR numbers them, and a seeded
fuzz of random requests that never raises and always answers seq + 1 with the opcode echoed."""

import struct

import numpy as np
import pytest

from sitl.mav import ftp
from sitl.mav.ftp import Err, Op

QGC = (255, 190)
FILE = bytes((i * 7) % 251 for i in range(1000))
FILES = {"etc/extras/f.bin": FILE, "etc/extras/empty": b""}


def req(seq, opcode, data=b"", session=0, offset=0, size=None):
    size = len(data) if size is None else size
    body = ftp.HEADER.pack(seq, session, opcode, size, 0, 0, 0, offset) + data
    return body.ljust(251, b"\0")


def parse(payload):
    assert len(payload) == 251
    seq, session, opcode, size, req_opcode, burst_complete, _, offset = ftp.HEADER.unpack_from(payload)
    return dict(seq=seq, session=session, opcode=opcode, size=size, req_opcode=req_opcode,
                burst_complete=burst_complete, offset=offset, data=payload[12:12 + size])


def one(server, *a, owner=QGC, now=0.0, **kw):
    out = server.handle(req(*a, **kw), owner, now)
    assert len(out) == 1
    return parse(out[0])


def open_file(server, path=b"/etc/extras/f.bin", seq=1, owner=QGC, session=0):
    r = one(server, seq, Op.OPEN_FILE_RO, path, owner=owner, session=session)
    assert (r["opcode"], r["seq"], r["req_opcode"], r["size"]) == (Op.ACK, seq + 1, Op.OPEN_FILE_RO, 4)
    return r


def test_open_gives_a_session_and_the_size_with_or_without_the_leading_slash():
    s = ftp.FtpServer(FILES)
    a = open_file(s)
    assert struct.unpack("<I", a["data"])[0] == len(FILE) and a["session"] == 0  # QGC asks for 0
    b = open_file(s, b"etc/extras/f.bin", seq=3, session=195)  # MAVProxy picks its own id
    assert b["session"] == 195 and set(s.sessions) == {0, 195}


def test_a_session_id_held_by_another_client_is_not_given_and_one_held_by_the_same_is_renewed():
    s = ftp.FtpServer(FILES)
    open_file(s)
    other = open_file(s, seq=3, owner=(1, 230))
    assert other["session"] not in (0,) and s.sessions[other["session"]].owner == (1, 230)
    again = open_file(s, seq=5)  # QGC lost track of session 0 (a download cut short): it gets it anew
    assert again["session"] == 0 and len(s.sessions) == 2


def test_open_of_a_missing_file_is_file_not_found():
    r = one(ftp.FtpServer(FILES), 5, Op.OPEN_FILE_RO, b"@PARAM/param.pck?withdefaults=1")
    assert (r["opcode"], r["seq"], r["req_opcode"], r["size"], r["data"]) == (Op.NAK, 6, Op.OPEN_FILE_RO, 1,
                                                                             bytes((Err.FILE_NOT_FOUND,)))
    assert Err.FILE_NOT_FOUND == 10 and Err.EOF == 6 and Err.INVALID_SESSION == 4 and Err.UNKNOWN_COMMAND == 7


def test_read_file_in_chunks_to_eof():
    s = ftp.FtpServer(FILES)
    sid = open_file(s)["session"]
    got, seq, offset = b"", 10, 0
    while True:
        r = one(s, seq, Op.READ_FILE, session=sid, offset=offset, size=239)
        assert r["seq"] == seq + 1 and r["req_opcode"] == Op.READ_FILE
        if r["opcode"] == Op.NAK:
            assert r["data"] == bytes((Err.EOF,))
            break
        assert r["offset"] == offset and r["size"] == min(239, len(FILE) - offset)
        got += r["data"]
        offset += r["size"]
        seq += 2
    assert got == FILE
    assert one(s, 99, Op.READ_FILE, session=sid, offset=5, size=10)["data"] == FILE[5:15]
    assert one(s, 101, Op.READ_FILE, session=sid, offset=5, size=0)["size"] == 239


def test_burst_streams_every_chunk_then_eof_with_burst_complete():
    s = ftp.FtpServer(FILES)
    sid = open_file(s)["session"]
    out = [parse(p) for p in s.handle(req(20, Op.BURST_READ_FILE, session=sid, size=239), QGC, 0.0)]
    data = [r for r in out if r["opcode"] == Op.ACK]
    assert [r["seq"] for r in out] == list(range(21, 21 + len(out)))
    assert all(r["req_opcode"] == Op.BURST_READ_FILE and r["session"] == sid for r in out)
    assert [r["offset"] for r in data] == list(range(0, len(FILE), 239))
    assert b"".join(r["data"] for r in data) == FILE
    assert [r["burst_complete"] for r in out] == [0] * len(data) + [1]
    assert out[-1]["opcode"] == Op.NAK and out[-1]["data"] == bytes((Err.EOF,)) and out[-1]["offset"] == len(FILE)
    # a burst from the middle, in smaller chunks
    mid = [parse(p) for p in s.handle(req(40, Op.BURST_READ_FILE, session=sid, offset=500, size=100), QGC, 0.0)]
    assert b"".join(r["data"] for r in mid if r["opcode"] == Op.ACK) == FILE[500:]


def test_a_long_burst_ends_after_35_kB_with_burst_complete():
    big = bytes(100_000)
    s = ftp.FtpServer({"big": big})
    sid = open_file(s, b"big")["session"]
    out = [parse(p) for p in s.handle(req(2, Op.BURST_READ_FILE, session=sid, size=239), QGC, 0.0)]
    assert all(r["opcode"] == Op.ACK for r in out) and out[-1]["burst_complete"] == 1
    assert sum(r["size"] for r in out) == 239 * len(out) and 35000 < 239 * len(out) <= 35000 + 239


def test_sessions_belong_to_their_owner_and_terminate_and_reset_close_them():
    s = ftp.FtpServer(FILES)
    sid = open_file(s)["session"]
    other = (1, 230)
    r = one(s, 50, Op.READ_FILE, session=sid, size=10, owner=other)
    assert r["opcode"] == Op.NAK and r["data"] == bytes((Err.INVALID_SESSION,))
    r = one(s, 52, Op.TERMINATE_SESSION, session=sid)
    assert (r["opcode"], r["req_opcode"], r["size"]) == (Op.ACK, Op.TERMINATE_SESSION, 0)
    r = one(s, 54, Op.READ_FILE, session=sid, size=10)
    assert r["data"] == bytes((Err.INVALID_SESSION,))
    open_file(s, seq=60)
    open_file(s, seq=62, owner=other)
    r = one(s, 64, Op.RESET_SESSIONS)
    assert (r["opcode"], r["req_opcode"]) == (Op.ACK, Op.RESET_SESSIONS) and s.sessions == {}


def test_no_more_than_max_sessions_and_idle_ones_close():
    s = ftp.FtpServer(FILES)
    for i in range(ftp.MAX_SESSIONS):
        open_file(s, seq=2 * i, session=i)
    r = one(s, 100, Op.OPEN_FILE_RO, b"etc/extras/f.bin", session=9)
    assert r["data"] == bytes((Err.NO_SESSIONS_AVAILABLE,))
    r = one(s, 102, Op.OPEN_FILE_RO, b"etc/extras/f.bin", session=9, now=ftp.SESSION_IDLE_S + 1)
    assert r["opcode"] == Op.ACK and len(s.sessions) == 1


def test_a_repeated_request_gets_its_last_small_reply_again():
    s = ftp.FtpServer(FILES)
    a = open_file(s, seq=7)
    again = one(s, 7, Op.OPEN_FILE_RO, b"/etc/extras/f.bin")
    assert again == a and len(s.sessions) == 1  # the ACK was lost: not a second session


@pytest.mark.parametrize("opcode", [3, 6, 7, 8, 9, 10, 11, 12, 13, 14, 16, 42, 128, 129, 255])
def test_other_opcodes_are_unknown_command(opcode):
    r = one(ftp.FtpServer(FILES), 9, opcode, b"/x")
    assert (r["opcode"], r["seq"], r["req_opcode"], r["data"]) == (Op.NAK, 10, opcode, bytes((Err.UNKNOWN_COMMAND,)))


def test_none_is_acked_and_an_oversized_request_is_invalid_data_size():
    s = ftp.FtpServer(FILES)
    assert one(s, 1, Op.NONE)["opcode"] == Op.ACK
    r = one(s, 3, Op.OPEN_FILE_RO, b"etc/extras/f.bin", size=240)
    assert r["opcode"] == Op.NAK and r["data"] == bytes((Err.INVALID_DATA_SIZE,)) and s.sessions == {}


def test_seq_wraps():
    r = one(ftp.FtpServer(FILES), 0xFFFF, Op.NONE)
    assert r["seq"] == 0


def test_fuzz_never_raises_and_always_answers_seq_plus_one():
    rng = np.random.default_rng(22)
    s = ftp.FtpServer(FILES)
    owners = [QGC, (1, 230), (7, 7)]
    opcodes = [0, 1, 2, 3, 4, 5, 15, 6, 7, 14, 128, 129, 200]
    for n in range(5000):
        kind = rng.integers(0, 4)
        if kind == 0:
            payload = rng.integers(0, 256, int(rng.integers(0, 260))).astype(np.uint8).tobytes()
        else:
            path = [b"etc/extras/f.bin", b"/etc/extras/empty", b"nope", rng.bytes(int(rng.integers(0, 50)))][kind]
            payload = req(int(rng.integers(0, 65536)), int(rng.choice(opcodes)), path,
                          session=int(rng.integers(0, 6)), offset=int(rng.integers(0, 2 ** 32)) if rng.random() < 0.3
                          else int(rng.integers(0, 1200)), size=int(rng.integers(0, 256)))
        out = s.handle(payload, owners[int(rng.integers(0, 3))], n * 0.1)
        head = ftp.Request.parse(payload)
        assert out, n
        first = parse(out[0])
        assert first["seq"] == (head.seq + 1) & 0xFFFF and first["req_opcode"] == head.opcode, (n, first)
        assert all(len(p) == 251 for p in out)
        assert len(s.sessions) <= ftp.MAX_SESSIONS


def test_sessions_are_per_link_and_the_files_are_built_on_the_first_request():
    built = []

    def files():
        built.append(1)
        return FILES

    links = ftp.LinkServers(files)
    assert built == []
    a, b = object(), object()
    assert links.for_link(a) is links.for_link(a) and links.for_link(a) is not links.for_link(b)
    sid = open_file(links.for_link(a))["session"]
    r = one(links.for_link(b), 30, Op.READ_FILE, session=sid, size=10)
    assert r["data"] == bytes((Err.INVALID_SESSION,))  # the same client on another link has no session there
    assert one(links.for_link(a), 32, Op.READ_FILE, session=sid, size=10)["data"] == FILE[:10]
