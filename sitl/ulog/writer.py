"""A ULog writer (PX4's flight log format, docs.px4.io "ULog File Format"), written incrementally.

The file: the 16-byte header (magic "ULog" 0x01 0x12 0x35, version 1, start timestamp in us),
the flag bits message ('B', right after the header), the definitions (formats 'F', information
'I', parameters 'P'), then the data section: subscriptions ('A'), data ('D'), logged strings
('L'), parameter changes ('P') and sync markers ('S'). Little endian, packed (no padding fields).

Pure bytes: the writer appends to an in-memory buffer (a numpy uint8 array that compiled code
can also pack into: sitl.ulog.packer) and hands what it holds to `sink.write` and `sink.flush` at
most once per `flush_interval_us` of the log's own time (simulated time), so a kill loses at most
that much; nothing here reads a clock or opens a file.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import BinaryIO, Iterable, Sequence

import numpy as np

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
SYNC_MAGIC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))
FLUSH_INTERVAL_US = 1_000_000
"""The buffer goes to the sink at least once per this much log time (us)."""
INITIAL_BUFFER_BYTES = 1 << 16
"""The buffer's first size; it doubles when a flush interval's records need more."""

_TYPES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
          "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?", "char": "c"}
"""ULog's C types and their struct codes (little endian, no alignment)."""


def _struct_code(ctype: str) -> str:
    """The struct code of a field type: "float" -> "f", "float[4]" -> "4f"."""
    base, _, count = ctype.partition("[")
    code = _TYPES[base]
    return f"{count[:-1]}{code}" if count else code


@dataclass(frozen=True)
class Topic:
    """One logged message type: its name and fields as (C type, name), the first being
    ("uint64_t", "timestamp") as ULog requires; arrays as "float[4]"."""

    name: str
    fields: tuple[tuple[str, str], ...]

    def __post_init__(self):
        if not self.fields or self.fields[0] != ("uint64_t", "timestamp"):
            raise ValueError(f"{self.name}: the first field must be 'uint64_t timestamp'")

    @property
    def format_text(self) -> str:
        """The 'F' message's text: "name:type field;type field;..."."""
        return self.name + ":" + "".join(f"{t} {n};" for t, n in self.fields)

    @property
    def packer(self) -> struct.Struct:
        return struct.Struct("<" + "".join(_struct_code(t) for t, _ in self.fields))


def _message(kind: bytes, payload: bytes) -> bytes:
    """One ULog message: uint16 msg_size (of the payload), uint8 msg_type, payload."""
    if len(payload) > 0xFFFF:
        raise ValueError(f"a ULog message holds at most 65535 bytes, got {len(payload)}")
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _key_value(ctype: str, name: str, value) -> bytes:
    """The key and value of an 'I' or 'P' message: key_len, "type name", value bytes."""
    if ctype == "char[]":
        raw = str(value).encode("utf-8")
        key = f"char[{len(raw)}] {name}".encode("ascii")
    else:
        key = f"{ctype} {name}".encode("ascii")
        raw = struct.pack("<" + _TYPES[ctype], value)
    if len(key) > 255:
        raise ValueError(f"ULog key too long: {name!r}")
    return bytes((len(key),)) + key + raw


def parameter_entry(name: str, integer: bool, value: float) -> tuple[str, str, float | int]:
    """A parameter as ULog types it: int32_t for integer parameters, float for the rest (as on
    the MAVLink wire)."""
    return ("int32_t", name, int(value)) if integer else ("float", name, float(value))


class Writer:
    """One ULog file being written: the header and definitions at construction, then data.

    sink: a binary stream (write, flush). start_us: the header's timestamp (us, the log's time
    base). topics: the message types; topic i has msg_id i and multi_id 0, subscribed at start.
    info: (C type or "char[]", key, value) triples. parameters: (C type, name, value) triples
    (parameter_entry)."""

    def __init__(self, sink: BinaryIO, start_us: int, topics: Sequence[Topic],
                 info: Iterable[tuple[str, str, object]] = (), parameters: Iterable[tuple[str, str, object]] = (),
                 flush_interval_us: int = FLUSH_INTERVAL_US):
        self.sink = sink
        self.topics = tuple(topics)
        self._packers = [t.packer for t in self.topics]
        self._ids = [struct.pack("<H", i) for i in range(len(self.topics))]
        self._sizes = [struct.pack("<HB", 2 + p.size, ord("D")) for p in self._packers]
        self.flush_interval_us = flush_interval_us
        self.last_flush_us = start_us
        """The log time (us) of the last flush."""
        self.closed = False
        self.buf = np.zeros(INITIAL_BUFFER_BYTES, dtype=np.uint8)
        """The bytes not yet handed to the sink are buf[:n]."""
        self.n = 0
        self._view = memoryview(self.buf)
        self._append(MAGIC + bytes((VERSION,)) + struct.pack("<Q", start_us))
        self._append(_message(b"B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0)))
        for t in self.topics:
            self._append(_message(b"F", t.format_text.encode("ascii")))
        for ctype, key, value in info:
            self._append(_message(b"I", _key_value(ctype, key, value)))
        for ctype, name, value in parameters:
            self._append(_message(b"P", _key_value(ctype, name, value)))
        for i, t in enumerate(self.topics):
            self._append(_message(b"A", struct.pack("<BH", 0, i) + t.name.encode("ascii")))
        self.flush()

    def reserve(self, nbytes: int) -> None:
        """Room for nbytes more in buf (compiled packing writes into buf[n:] directly)."""
        need = self.n + nbytes
        if need > len(self.buf):
            size = len(self.buf)
            while size < need:
                size *= 2
            grown = np.zeros(size, dtype=np.uint8)
            grown[:self.n] = self.buf[:self.n]
            self.buf, self._view = grown, memoryview(grown)

    def _append(self, raw: bytes) -> None:
        k = len(raw)
        if self.n + k > len(self.buf):
            self.reserve(k)
        self._view[self.n:self.n + k] = raw
        self.n += k

    def data(self, msg_id: int, *values) -> None:
        """One sample of topic msg_id: its field values in order (timestamp first, us; an array
        field's elements one by one)."""
        self._append(self._sizes[msg_id] + self._ids[msg_id] + self._packers[msg_id].pack(*values))

    def log_string(self, severity: int, timestamp_us: int, text: str) -> None:
        """A logged string ('L'): log_level is the MAVLink severity as the ASCII digit '0'..'7',
        as PX4 writes it."""
        raw = text.encode("utf-8", "replace")
        self._append(_message(b"L", struct.pack("<BQ", ord("0") + max(0, min(7, int(severity))), timestamp_us) + raw))

    def parameter(self, ctype: str, name: str, value) -> None:
        """A parameter's new value in the data section (a change in flight)."""
        self._append(_message(b"P", _key_value(ctype, name, value)))

    def tick(self, now_us: int) -> bool:
        """Flush when flush_interval_us has passed since the last flush (log time); True if it did."""
        if now_us - self.last_flush_us < self.flush_interval_us:
            return False
        self.last_flush_us = now_us
        self._append(_message(b"S", SYNC_MAGIC))
        self.flush()
        return True

    def flush(self) -> None:
        """Hand what is buffered to the sink and flush it."""
        if self.n:
            n, self.n = self.n, 0
            self.sink.write(self._view[:n])
        self.sink.flush()

    def close(self) -> None:
        """Flush and close the sink (once)."""
        if self.closed:
            return
        self.closed = True
        self.flush()
        self.sink.close()
