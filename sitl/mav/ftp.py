"""A read-only MAVLink FTP server of files held in memory (the component metadata, sitl.mav.metadata).

The operations QGroundControl's FTPManager downloads a file with, as PX4's mavlink_ftp.cpp answers
them (https://mavlink.io/en/services/ftp.html):

- OpenFileRO: ACK with a session id and the file's size (uint32, size 4). The id is the one the
  request carries when that is free (as ArduPilot: MAVProxy picks its own ids and routes the replies
  by them; QGroundControl asks for 0 and reads the id from the ACK), else the next free one; a
  client opening an id it already holds gets it anew (it lost track of it). NAK FileNotFound for a
  path that is not served, NoSessionsAvailable when MAX_SESSIONS of the link are open.
- ReadFile: ACK with up to `size` bytes (0: as many as fit, 239) from `offset`, the offset echoed;
  NAK EOF from the end of the file on.
- BurstReadFile: no ACK of its own; the chunks follow at once, each an ACK (req_opcode BurstReadFile)
  with its offset and the next sequence number, the last with burst_complete 1: a data chunk once
  BURST_BYTES have gone (PX4's 35 kB), else a NAK EOF at the end of the file.
- TerminateSession (one session) and ResetSessions (every session of the link): ACK, size 0.
- None: ACK (the spec's "ignored, always ACKed").

Every reply has the request's sequence number + 1 and its opcode in req_opcode; a NAK carries the
error in data[0] (size 1), numbered as MAV_FTP_ERR. Any other opcode (writes, ListDirectory, CRC32,
...) is NAK UnknownCommand, so that MAVProxy's `ftp` and its parameter download fall back as before;
a `size` beyond 239 is NAK InvalidDataSize. A session belongs to the (system, component) that opened
it (and to the link); sessions idle for SESSION_IDLE_S of vehicle time are closed (PX4: 30 s). As PX4, a request
repeated with the same sequence number (its reply was lost) gets the last reply again when that
reply was small (at most 4 data bytes: an open, a terminate, a NAK); larger replies are data, re-read.
(PX4 compares the sequence number only; here the whole request must be the same.)

FtpServer is pure: payloads in, payloads out (no pymavlink, no sockets). on_file_transfer_protocol
is the wire handler: one FtpServer per link (ctx.ftp), replies on the link the request came from.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Mapping

if TYPE_CHECKING:
    from sitl.mav.context import Context

HEADER = struct.Struct("<HBBBBBBI")
"""seq_number, session, opcode, size, req_opcode, burst_complete, padding, offset."""
PAYLOAD_BYTES = 251
DATA_BYTES = PAYLOAD_BYTES - HEADER.size
"""239: the most data one FILE_TRANSFER_PROTOCOL carries."""
MAX_SESSIONS = 4
"""Open sessions per link (PX4 1.14 has one; newer PX4 several, each owned by its client)."""
SESSION_IDLE_S = 30.0
BURST_BYTES = 35000
"""A burst ends (burst_complete) once this many bytes have gone, as PX4's."""
SMALL_REPLY_BYTES = 4


class Op(enum.IntEnum):
    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class Err(enum.IntEnum):
    """MAV_FTP_ERR."""

    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


@dataclass
class Request:
    seq: int
    session: int
    opcode: int
    size: int
    offset: int
    data: bytes

    @classmethod
    def parse(cls, payload: bytes) -> "Request":
        """A request from a FILE_TRANSFER_PROTOCOL payload (a short one is zero-extended)."""
        raw = bytes(payload[:PAYLOAD_BYTES]).ljust(PAYLOAD_BYTES, b"\0")
        seq, session, opcode, size, _, _, _, offset = HEADER.unpack_from(raw)
        return cls(seq, session, opcode, size, offset, raw[HEADER.size:])

    def path(self) -> str:
        """The path in data[:size], up to a NUL, without a leading '/' (QGC sends /etc/..., others etc/...)."""
        raw = self.data[:self.size].split(b"\0", 1)[0]
        return raw.decode("latin-1").lstrip("/")


def reply(req: Request, opcode: int, data: bytes = b"", session: int | None = None, offset: int | None = None,
          burst_complete: bool = False, seq: int | None = None) -> bytes:
    """A reply payload: seq + 1 (or seq), the request's opcode as req_opcode, data zero-padded."""
    head = HEADER.pack(((req.seq + 1) if seq is None else seq) & 0xFFFF,
                       req.session if session is None else session, opcode, len(data), req.opcode,
                       int(burst_complete), 0, req.offset if offset is None else offset)
    return (head + data).ljust(PAYLOAD_BYTES, b"\0")


def nak(req: Request, err: Err, **kw) -> bytes:
    return reply(req, Op.NAK, bytes((err,)), **kw)


@dataclass
class Session:
    id: int
    owner: tuple[int, int]
    data: bytes
    used_s: float


@dataclass
class FtpServer:
    """The FTP server of one link: files by path (no leading '/'), its sessions, its last small reply."""

    files: Mapping[str, bytes]
    sessions: dict[int, Session] = field(default_factory=dict)
    next_id: int = 0
    last: tuple[tuple[int, int], bytes, bytes] | None = None
    """(owner, the request, the reply) of the last small reply, for a repeated request."""

    def handle(self, payload: bytes, owner: tuple[int, int], now_s: float) -> list[bytes]:
        """The reply payloads, in order, to one request from `owner` (system, component) at
        vehicle time now_s."""
        req = Request.parse(payload)
        if req.size > DATA_BYTES:
            return [nak(req, Err.INVALID_DATA_SIZE)]
        raw = bytes(payload[:PAYLOAD_BYTES]).ljust(PAYLOAD_BYTES, b"\0")
        if self.last is not None and self.last[:2] == (owner, raw):
            return [self.last[2]]
        self._close_idle(now_s)
        session = self.sessions.get(req.session)
        if session is not None and session.owner != owner:
            session = None
        if session is not None:
            session.used_s = now_s
        handler = OPS.get(req.opcode)
        out = handler(self, req, session, owner, now_s) if handler is not None else [nak(req, Err.UNKNOWN_COMMAND)]
        self.last = None
        if len(out) == 1 and out[0][3] in (Op.ACK, Op.NAK) and out[0][4] <= SMALL_REPLY_BYTES \
                and not (out[0][3] == Op.NAK and out[0][HEADER.size] == Err.NO_SESSIONS_AVAILABLE):
            self.last = (owner, raw, out[0])
        return out

    def _close_idle(self, now_s: float) -> None:
        """Close the sessions idle for longer than SESSION_IDLE_S (the last reply may name one: forgotten)."""
        idle = [s.id for s in self.sessions.values() if now_s - s.used_s > SESSION_IDLE_S]
        for sid in idle:
            del self.sessions[sid]
        if idle:
            self.last = None

    def _none(self, req, session, owner, now_s) -> list[bytes]:
        return [reply(req, Op.ACK)]

    def _open(self, req, session, owner, now_s) -> list[bytes]:
        data = self.files.get(req.path())
        if data is None:
            return [nak(req, Err.FILE_NOT_FOUND)]
        asked = self.sessions.get(req.session)
        if asked is not None and asked.owner == owner:
            del self.sessions[req.session]  # the client opens again what it thinks is free: it lost track
        if len(self.sessions) >= MAX_SESSIONS:
            return [nak(req, Err.NO_SESSIONS_AVAILABLE)]
        sid = req.session
        if sid in self.sessions:
            while self.next_id in self.sessions:
                self.next_id = (self.next_id + 1) % 256
            sid, self.next_id = self.next_id, (self.next_id + 1) % 256
        self.sessions[sid] = Session(sid, owner, data, now_s)
        return [reply(req, Op.ACK, struct.pack("<I", len(data)), session=sid)]

    def _read(self, req, session, owner, now_s) -> list[bytes]:
        if session is None:
            return [nak(req, Err.INVALID_SESSION)]
        if req.offset >= len(session.data):
            return [nak(req, Err.EOF)]
        count = min(req.size or DATA_BYTES, DATA_BYTES)
        return [reply(req, Op.ACK, session.data[req.offset:req.offset + count])]

    def _burst(self, req, session, owner, now_s) -> list[bytes]:
        if session is None:
            return [nak(req, Err.INVALID_SESSION)]
        count = min(req.size or DATA_BYTES, DATA_BYTES)
        out, offset, sent, seq = [], req.offset, 0, req.seq + 1
        while True:
            if offset >= len(session.data):
                out.append(nak(req, Err.EOF, offset=offset, burst_complete=True, seq=seq))
                return out
            chunk = session.data[offset:offset + count]
            sent += len(chunk)
            done = sent > BURST_BYTES
            out.append(reply(req, Op.ACK, chunk, offset=offset, burst_complete=done, seq=seq))
            if done:
                return out
            offset += len(chunk)
            seq += 1

    def _terminate(self, req, session, owner, now_s) -> list[bytes]:
        if session is None:
            return [nak(req, Err.INVALID_SESSION)]
        del self.sessions[session.id]
        return [reply(req, Op.ACK)]

    def _reset(self, req, session, owner, now_s) -> list[bytes]:
        self.sessions.clear()
        return [reply(req, Op.ACK)]


OPS: dict[int, Callable] = {
    Op.NONE: FtpServer._none,
    Op.TERMINATE_SESSION: FtpServer._terminate,
    Op.RESET_SESSIONS: FtpServer._reset,
    Op.OPEN_FILE_RO: FtpServer._open,
    Op.READ_FILE: FtpServer._read,
    Op.BURST_READ_FILE: FtpServer._burst,
}
"""The served opcodes; every other is NAK UnknownCommand."""


class LinkServers:
    """One FtpServer per link (endpoint), all serving the same files: files() gives them, called
    when the first request arrives (the vehicle starts without building them)."""

    def __init__(self, files: Callable[[], Mapping[str, bytes]]):
        self.files = files
        self.servers: dict[int, tuple[object, FtpServer]] = {}

    def for_link(self, endpoint) -> FtpServer:
        entry = self.servers.get(id(endpoint))
        if entry is None or entry[0] is not endpoint:
            entry = self.servers[id(endpoint)] = (endpoint, FtpServer(self.files()))
        return entry[1]


def on_file_transfer_protocol(ctx: "Context", endpoint, msg) -> None:
    """Answer one FTP request on the link it came from, addressed to its sender."""
    sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
    for payload in ctx.ftp.for_link(endpoint).handle(bytes(msg.payload), (sysid, compid), ctx.v.t):
        ctx.reply(endpoint, ctx.mav.file_transfer_protocol_encode(0, sysid, compid, list(payload)))


HANDLERS = {"FILE_TRANSFER_PROTOCOL": on_file_transfer_protocol}
"""Message type -> handler(ctx, endpoint, msg)."""
