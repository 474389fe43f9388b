"""The flight log's per-period topics (sitl.ulog.topics.COMPILED) as ULog 'D' messages, packed in
compiled code straight into the writer's buffer (sitl.ulog.writer.Writer.buf) from a float64
vector of their values (sitl.mav.logvalues.period_values), so logging costs the live vehicle
little. The reference (`typed`, then Writer.data with struct) writes the same bytes:
tests/test_ulog.py pins the compiled packing to it byte for byte. Never interpreted (sitl.jit.COMPILED_ONLY: byte arithmetic); while the
vehicle runs interpreted, sitl.mav.flightlog takes the reference path. Pure: no clock, no file.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from sitl.ulog import topics as T

U64, F32, F64, BOOL, U32, U8 = range(6)
"""Value codes: how one value of the float64 vector is packed (little endian)."""
_CODE = {"uint64_t": U64, "float": F32, "double": F64, "bool": BOOL, "uint32_t": U32, "uint8_t": U8}
_SIZE = {U64: 8, F32: 4, F64: 8, BOOL: 1, U32: 4, U8: 1}


def _codes(topic) -> list[int]:
    out = []
    for ctype, _ in topic.fields:
        base, _, count = ctype.partition("[")
        out += [_CODE[base]] * (int(count[:-1]) if count else 1)
    return out


class Plan(NamedTuple):
    """The compiled topics: rows (msg_id, interval us, first value, value count, payload bytes),
    the value codes, and the most bytes one period can add."""

    rows: np.ndarray
    codes: np.ndarray
    n_values: int
    max_bytes: int


def _plan() -> Plan:
    rows, codes = [], []
    for name in T.COMPILED:
        topic = T.TOPICS[T.MSG_ID[name]]
        c = _codes(topic)
        rows.append((T.MSG_ID[name], T.INTERVAL_US[name], len(codes), len(c), sum(_SIZE[k] for k in c)))
        codes += c
    table = np.array(rows, dtype=np.int64)
    return Plan(table, np.array(codes, dtype=np.int64), len(codes),
                int(np.sum(table[:, 4] + 5)))


PLAN = _plan()


@njit(cache=True, nogil=True)
def pack_due(out, n, due, rows, codes, vals):
    """The 'D' message of every compiled topic whose bit is set in `due` into out[n:]: each value
    of vals packed by its code (little endian); returns the new end."""
    bits32 = vals.astype(np.float32).view(np.uint32)
    bits64 = vals.view(np.uint64)
    for j in range(rows.shape[0]):
        if not (due >> j) & 1:
            continue
        size = rows[j, 4] + 2
        out[n], out[n + 1], out[n + 2] = size & 0xFF, (size >> 8) & 0xFF, 68  # msg_size, 'D'
        out[n + 3], out[n + 4] = rows[j, 0] & 0xFF, (rows[j, 0] >> 8) & 0xFF  # msg_id
        n += 5
        for k in range(rows[j, 2], rows[j, 2] + rows[j, 3]):
            code = codes[k]
            if code == 1:  # F32
                u = bits32[k]
                out[n], out[n + 1], out[n + 2], out[n + 3] = u & 0xFF, (u >> 8) & 0xFF, (u >> 16) & 0xFF, u >> 24
                n += 4
            elif code == 3:  # BOOL
                out[n] = 1 if vals[k] != 0.0 else 0
                n += 1
            elif code == 5:  # U8
                out[n] = np.int64(vals[k]) & 0xFF
                n += 1
            else:
                u64 = bits64[k] if code == 2 else np.uint64(np.int64(vals[k]))
                width = 4 if code == 4 else 8
                for b in range(width):
                    out[n + b] = (u64 >> np.uint64(8 * b)) & np.uint64(0xFF)
                n += width
    return n


def typed(vals: np.ndarray, first: int, count: int) -> list:
    """vals[first:first + count] as Writer.data takes them: int for integers, bool for bools."""
    out: list = []
    for code, v in zip(PLAN.codes[first:first + count].tolist(), vals[first:first + count].tolist()):
        out.append(int(v) if code in (U64, U32, U8) else bool(v) if code == BOOL else v)
    return out
