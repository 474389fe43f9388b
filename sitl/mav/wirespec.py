"""The frequent streams framed in one compiled call per period and endpoint.

Eight messages (the 25 Hz and 10 Hz ones of the default profile) carry nothing but the
snapshot's converted numbers, the two time stamps and constants. For them a *spec* says, field
by field in pymavlink's wire order (`ordered_fieldnames`, `native_format`, `array_lengths` of the
generated message class), where the value comes from: the snapshot's wire floats or integers
(sitl.mav.snapshot.Snapshot.wire_arrays, the same numbers the stream functions read), a time
stamp or a constant. `frames_into` then writes the whole MAVLink 2 frames of the due ones into one
buffer: payload (float32 / little-endian integers), trailing zeros cut (keeping one byte), header,
CRC-16/MCRF4XX with CRC_EXTRA. The stream functions in sitl.mav.streams stay the reference:
tests/test_wirespec.py pins these frames, byte for byte, to theirs framed by sitl.mav.framing.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sitl.mav.mavlink import mavlink
from sitl.mav.snapshot import _COV_LAYOUT, _F_COV, _F_TRUTH, _N_FLOATS, _N_INTS, _wire_parts

FLOATS, INTS, BOOT_MS, USEC, CONST = range(5)
"""Where a field's value comes from: the wire floats, the wire integers, time_boot_ms,
time_usec, or the constant in the spec's index column."""

_CODES = {"f": 0, "B": 1, "b": 2, "H": 3, "h": 4, "I": 5, "i": 6, "Q": 7}
"""Wire type of a field (struct format character) -> the code frames_into writes."""
_SIZES = (4, 1, 1, 2, 2, 4, 4, 8)

_E, _T, _C, _EN, _TN = 0, _F_TRUTH, _F_COV, 0, _N_INTS
"""Offsets of the estimate, truth and covariance floats and of the estimate and truth integers."""
_COV_SIZE = _COV_LAYOUT["size"]


def _f(offset: int, *indices: int) -> list[tuple[int, int]]:
    return [(FLOATS, offset + i) for i in indices]


def _n(offset: int, *indices: int) -> list[tuple[int, int]]:
    return [(INTS, offset + i) for i in indices]


def _k(*values: int) -> list[tuple[int, int]]:
    return [(CONST, v) for v in values]


_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
_AUTOPILOT = mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT
SOURCES: dict[str, list[tuple[int, int]]] = {
    # the kinematics layout (snapshot): pos 0-2, vel 3-5, acc 6-8, euler 9-11, rates 12-14, quat 15-18,
    # lat 19, lon 20, alt 21; integers lat_e7 0, lon_e7 1, alt_mm 2, rel_alt_mm 3, vel_cm_s 4-6, hdg 7,
    # groundspeed_cm_s 8, acc_mg 9-11; covariances: pose21 at 15, vel21 at 36, the 45-triangle at 57
    "ATTITUDE": [(BOOT_MS, 0)] + _f(_E, *range(9, 15)),
    "ATTITUDE_QUATERNION": [(BOOT_MS, 0)] + _f(_E, 15, 16, 17, 18, 12, 13, 14) + _k(0, 0, 0, 0),
    "LOCAL_POSITION_NED": [(BOOT_MS, 0)] + _f(_E, *range(0, 6)),
    "GLOBAL_POSITION_INT": [(BOOT_MS, 0)] + _n(_EN, 0, 1, 2, 3, 4, 5, 6, 7),
    "ODOMETRY": [(USEC, 0)] + _f(_E, 0, 1, 2, 15, 16, 17, 18, 3, 4, 5, 12, 13, 14) + _f(_C, *range(15, 57))
    + _k(_LOCAL_NED, _LOCAL_NED, 0, _AUTOPILOT, 100),
    "LOCAL_POSITION_NED_COV": [(USEC, 0)] + _f(_E, *range(0, 9)) + _f(_C, *range(57, 102)) + _k(_AUTOPILOT),
    "SIM_STATE": _f(_T, 15, 16, 17, 18, 9, 10, 11, 6, 7, 8, 12, 13, 14, 19, 20, 21) + _k(0, 0) + _f(_T, 3, 4, 5)
    + _n(_TN, 0, 1),
    "HIL_STATE_QUATERNION": [(USEC, 0)] + _f(_T, 15, 16, 17, 18, 12, 13, 14) + _n(_TN, 0, 1, 2, 4, 5, 6, 8, 8, 9, 10, 11),
}
"""Per message, the source of every wire field in pymavlink's wire order (arrays expanded)."""

_STATUS = 2 * _N_INTS
"""fleet_frames_into's integers after the snapshot's: custom_mode, base_mode, system_status,
autopilot of the vehicle (sitl.mav.server.Server.heartbeat_fields)."""
N_STATUS = 4
FLEET_SOURCES: dict[str, list[tuple[int, int]]] = {
    "HEARTBEAT": _n(_STATUS, 0) + _k(mavlink.MAV_TYPE_QUADROTOR) + _n(_STATUS, 3, 1, 2) + _k(3),
}
"""Messages only a fleet's batch frames here (fleet_frames_into): they need the vehicle's status,
which a single vehicle's Server sends through the stream functions."""


def _tables() -> tuple[dict[str, int], np.ndarray, np.ndarray]:
    """(name -> row of the message table, the message table (msg_id, crc_extra, first spec row,
    end spec row), the spec rows (source, index, wire type code))."""
    index, table, spec = {}, [], []
    for name, sources in (SOURCES | FLEET_SOURCES).items():
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
        codes = [c for c, length in zip(cls.native_format[1:].decode(), cls.array_lengths) for _ in range(max(length, 1))]
        if len(codes) != len(sources):
            raise ValueError(f"wirespec {name}: {len(sources)} sources for {len(codes)} wire fields")
        index[name] = len(table)
        table.append((cls.id, cls.crc_extra, len(spec), len(spec) + len(codes)))
        spec.extend((source, i, _CODES[c]) for (source, i), c in zip(sources, codes))
    return index, np.array(table, dtype=np.int64), np.array(spec, dtype=np.int64)


FLEET_INDEX, TABLE, SPEC = _tables()
"""Every message framed here -> its row of TABLE (a fleet's batch frames all of them)."""
INDEX = {name: FLEET_INDEX[name] for name in SOURCES}
"""The messages a Server frames here (sitl.mav.server.Server.emit) -> their row of TABLE."""
MAX_FRAME_BYTES = 12 + 255
"""A MAVLink 2 frame without signature: 10 header bytes, at most 255 of payload, 2 of checksum."""


@njit(cache=True, nogil=True)
def _x25(buf, start, end, crc_extra):
    """CRC-16/MCRF4XX of buf[start:end] and then crc_extra (MAVLink's x25 checksum)."""
    crc = 0xFFFF
    for i in range(start, end + 1):
        b = buf[i] if i < end else crc_extra
        tmp = (b ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@njit(cache=True, nogil=True)
def frames_into(msgs, table, spec, floats, ints, boot_ms, usec, seq, sysid, compid, out):
    """The unsigned MAVLink 2 frames of messages `msgs` (rows of table), numbered from seq, into
    out (uint8); returns the number of bytes written."""
    f32 = np.empty(1, dtype=np.float32)
    f32_bits = f32.view(np.uint32)
    pos = 0
    for j in range(msgs.shape[0]):
        msg_id, crc_extra, first, end = table[msgs[j], 0], table[msgs[j], 1], table[msgs[j], 2], table[msgs[j], 3]
        q = pos + 10
        for r in range(first, end):
            source, index, code = spec[r, 0], spec[r, 1], spec[r, 2]
            if code == 0:  # float32
                f32[0] = floats[index] if source == 0 else float(index)
                bits = np.int64(f32_bits[0])
                size = 4
            else:
                if source == 1:
                    bits = ints[index]
                elif source == 2:
                    bits = boot_ms
                elif source == 3:
                    bits = usec
                else:
                    bits = index
                size = 1 if code <= 2 else (2 if code <= 4 else (4 if code <= 6 else 8))
            for b in range(size):  # little-endian two's complement
                out[q + b] = (bits >> (8 * b)) & 0xFF
            q += size
        length = q - (pos + 10)
        while length > 1 and out[pos + 10 + length - 1] == 0:  # MAVLink 2 cuts trailing zeros
            length -= 1
        out[pos], out[pos + 1], out[pos + 2], out[pos + 3] = 253, length, 0, 0
        out[pos + 4], out[pos + 5], out[pos + 6] = seq, sysid, compid
        out[pos + 7], out[pos + 8], out[pos + 9] = msg_id & 0xFF, (msg_id >> 8) & 0xFF, (msg_id >> 16) & 0xFF
        crc = _x25(out, pos + 1, pos + 10 + length, crc_extra)
        out[pos + 10 + length], out[pos + 11 + length] = crc & 0xFF, crc >> 8
        pos += 12 + length
        seq = (seq + 1) & 0xFF
    return pos


def frames(names_index: np.ndarray, floats: np.ndarray, ints: np.ndarray, boot_ms: int, usec: int, seq: int,
           sysid: int, compid: int) -> bytes:
    """The frames of the messages names_index (INDEX values), numbered from seq, as one bytes."""
    out = np.empty(MAX_FRAME_BYTES * len(names_index), dtype=np.uint8)
    n = frames_into(names_index, TABLE, SPEC, floats, ints, boot_ms, usec, seq, sysid, compid, out)
    return out[:n].tobytes()


@njit(cache=True, nogil=True)
def fleet_frames_into(rows, first_msg, msgs, parts, status, est, acc_cmd, truth, truth_acc, P, lat0, lon0, alt0, table,
                      spec, boot_ms, usec, slots, seq, packets, sent_bytes, sysid, compid, out, ends):
    """Every due vehicle's frames on one shared endpoint, in one call. Vehicle j of the batch is
    fleet row rows[j] (states est, truth (n, 12), accelerations acc_cmd, truth_acc (n, 6),
    covariances P (n, 6, 2, 2), homes lat0, lon0 (deg), alt0 (m) (n,)) and channel slots[j] of
    the endpoint's table (seq, packets, sent_bytes, sysid, compid, per slot; seq, packets and
    sent_bytes are advanced here); its messages are msgs[first_msg[j]:first_msg[j + 1]] (rows of
    `table`), converted from the snapshot parts parts[j] (snapshot.Part bits), with its status
    status[j] (N_STATUS: see _STATUS), stamped boot_ms / usec. Writes the frames one vehicle
    after the other into out (uint8), vehicle j's end (bytes) into ends[j]; returns the bytes
    written. Each vehicle's frames are the bytes frames_into gives from its snapshot's
    wire_arrays (the per-vehicle path: Server.emit)."""
    f = np.empty(2 * _N_FLOATS + _COV_SIZE)
    n = np.empty(_STATUS + N_STATUS, dtype=np.int64)
    pos = 0
    for j in range(rows.shape[0]):
        i, s = rows[j], slots[j]
        for c in range(N_STATUS):
            n[_STATUS + c] = status[j, c]
        _wire_parts(parts[j], est[i], acc_cmd[i], truth[i], truth_acc[i], P[i], lat0[i], lon0[i], alt0[i], f, n)
        m = msgs[first_msg[j]:first_msg[j + 1]]
        written = frames_into(m, table, spec, f, n, boot_ms, usec, seq[s], sysid[s], compid[s], out[pos:])
        seq[s] = (seq[s] + m.shape[0]) & 0xFF
        packets[s] += m.shape[0]
        sent_bytes[s] += written
        pos += written
        ends[j] = pos
    return pos
