"""QGroundControl's side of MAVLink FTP and component metadata, with raw pymavlink, for the proto tests.

Written from the spec (https://mavlink.io/en/services/ftp.html) and QGroundControl's FTPManager
download state machine, not from the vehicle's code: OpenFileRO, BurstReadFile until the burst
ends, ReadFile for every hole the burst left (the chunks a lossy link "lost": `drop`), then
ResetSessions. Sequence numbers as FTPManager keeps them: a request is sent with
expected + 1 and expects its reply at expected + 2; inside a burst each chunk is one more.

The messages pymavlink's dialect lacks (COMPONENT_METADATA 397, COMPONENT_INFORMATION 395) arrive
as UNKNOWN_<id>: `decode_unknown` checks the frame's checksum with the message's CRC_EXTRA from
common.xml and unpacks the payload in the XML's wire order.
"""

from __future__ import annotations

import struct
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

HEADER = struct.Struct("<HBBBBBBI")
PAYLOAD_BYTES = 251
OPEN_FILE_RO, READ_FILE, BURST_READ_FILE, TERMINATE_SESSION, RESET_SESSIONS = 4, 5, 15, 1, 2
ACK, NAK = 128, 129
ERR_EOF, ERR_FILE_NOT_FOUND, ERR_INVALID_SESSION, ERR_UNKNOWN_COMMAND = 6, 10, 4, 7

COMPONENT_METADATA = (397, 182, struct.Struct("<II100s"))
"""(id, CRC_EXTRA, wire layout: time_boot_ms, file_crc, uri) from common.xml."""
COMPONENT_INFORMATION = (395, 0, struct.Struct("<III100s100s"))
"""time_boot_ms, general_metadata_file_crc, peripherals_metadata_file_crc, general_metadata_uri,
peripherals_metadata_uri."""


def decode_unknown(msg, layout) -> tuple[int, int, tuple]:
    """(source system, source component, fields) of an UNKNOWN_<id> message, checksum checked."""
    msg_id, crc_extra, fmt = layout
    assert msg.get_type() == f"UNKNOWN_{msg_id}", msg.get_type()
    frame = bytes(msg.data)
    n = frame[1]
    crc = mavlink.x25crc(frame[1:10 + n])
    crc.accumulate(bytes((crc_extra,)))
    assert struct.unpack_from("<H", frame, 10 + n)[0] == crc.crc, f"bad checksum of message {msg_id}"
    assert frame[7] | frame[8] << 8 | frame[9] << 16 == msg_id
    return frame[5], frame[6], fmt.unpack(frame[10:10 + n].ljust(fmt.size, b"\0"))


def request(seq: int, opcode: int, session: int = 0, offset: int = 0, size: int | None = None,
            data: bytes = b"") -> bytes:
    body = HEADER.pack(seq & 0xFFFF, session, opcode, len(data) if size is None else size, 0, 0, 0, offset) + data
    return body.ljust(PAYLOAD_BYTES, b"\0")


def parse(payload) -> dict:
    raw = bytes(payload)
    seq, session, opcode, size, req_opcode, burst_complete, _, offset = HEADER.unpack_from(raw)
    return dict(seq=seq, session=session, opcode=opcode, size=size, req_opcode=req_opcode,
                burst_complete=burst_complete, offset=offset, data=raw[12:12 + size])


Exchange = Callable[[bytes, Callable[[list], bool]], list]
"""exchange(request payload, done(replies so far)) -> the parsed FTP replies after the request."""


class QgcFtp:
    """FTPManager's download, over `exchange`."""

    def __init__(self, exchange: Exchange):
        self.exchange = exchange
        self.expected = 0
        """FTPManager's _expectedIncomingSeqNumber."""
        self.requests = 0
        self.dropped: list[int] = []
        self.read_file_offsets: list[int] = []

    def _send(self, opcode: int, done: Callable[[list], bool], **kw) -> tuple[int, list]:
        seq = (self.expected + 1) & 0xFFFF
        self.expected = (self.expected + 2) & 0xFFFF
        self.requests += 1
        return seq, self.exchange(request(seq, opcode, **kw), done)

    def _one(self, opcode: int, **kw) -> dict:
        seq, replies = self._send(opcode, lambda got: len(got) >= 1, **kw)
        r = replies[0]
        assert r["seq"] == (seq + 1) & 0xFFFF, f"reply seq {r['seq']} to request {seq}"
        assert r["req_opcode"] == opcode, f"reply req_opcode {r['req_opcode']}, request opcode {opcode}"
        return r

    def download(self, path: str, drop: frozenset[int] = frozenset()) -> bytes:
        """The file at path (as QGC sends it: /etc/...); the burst chunks at the offsets in drop
        are discarded once, as a lossy link would lose them, and re-read with ReadFile."""
        r = self._one(OPEN_FILE_RO, data=path.encode())
        assert r["opcode"] == ACK and r["size"] == 4, f"OpenFileRO {path}: {r}"
        session, size = r["session"], struct.unpack("<I", r["data"])[0]
        buf, missing, offset = bytearray(size), [], 0
        to_drop = set(drop)
        eof = False
        while not eof:
            _, replies = self._send(BURST_READ_FILE, lambda got: bool(got) and (
                got[-1]["burst_complete"] or got[-1]["opcode"] == NAK), session=session, offset=offset, size=239)
            for r in replies:
                assert r["req_opcode"] == BURST_READ_FILE and r["session"] == session, r
                if r["opcode"] == NAK:
                    assert r["data"] == bytes((ERR_EOF,)), f"burst NAK {r}"
                    assert r["seq"] == self.expected, f"EOF NAK seq {r['seq']}, expected {self.expected}"
                    eof = True
                    break
                assert r["seq"] >= self.expected, f"burst chunk seq {r['seq']} before {self.expected}"
                if r["offset"] in to_drop:
                    to_drop.discard(r["offset"])
                    self.dropped.append(r["offset"])
                    continue
                if r["offset"] > offset:
                    missing.append((offset, r["offset"] - offset))
                buf[r["offset"]:r["offset"] + r["size"]] = r["data"]
                offset = r["offset"] + r["size"]
                if r["burst_complete"]:
                    self.expected = r["seq"]
                else:
                    self.expected = (r["seq"] + 1) & 0xFFFF
        for start, count in missing:
            while count:
                r = self._one(READ_FILE, session=session, offset=start, size=min(239, count))
                assert r["opcode"] == ACK and r["offset"] == start and 0 < r["size"] <= count, r
                self.read_file_offsets.append(start)
                buf[start:start + r["size"]] = r["data"]
                start, count = start + r["size"], count - r["size"]
        r = self._one(RESET_SESSIONS)
        assert r["opcode"] == ACK, r
        return bytes(buf)
