"""The flight log's per-period topics (sitl.ulog.topics.COMPILED) in one compiled call: their
values from the arrays the vehicle's fleet already holds (sitl.ulog.values.period_values), packed
as ULog 'D' messages straight into the writer's buffer (sitl.ulog.writer.Writer.buf), so logging
costs the live vehicle little.

Each period sitl.mav.flightlog copies the vehicle's numbers into a raw row (values.capture, a
copy); `pack_rows` converts and packs the rows gathered (period_values, then `pack_due`: the
topics due) before anything else is written to the file and at every flush, so the file's order
is the periods' order. The reference (`values` below, then Writer.data with struct) writes the
same bytes: tests/test_ulog.py pins the compiled packing
to it byte for byte. Never interpreted (sitl.jit.COMPILED_ONLY: byte arithmetic); while the
vehicle runs interpreted, sitl.mav.flightlog takes the reference path. Pure: no clock, no file.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from sitl.ulog import topics as T
from sitl.ulog.values import period_values

U64, F32, F64, BOOL, U32 = range(5)
"""Value codes: how one value of the float64 vector is packed (little endian)."""
_CODE = {"uint64_t": U64, "float": F32, "double": F64, "bool": BOOL, "uint32_t": U32}
_SIZE = {U64: 8, F32: 4, F64: 8, BOOL: 1, U32: 4}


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
    intervals: np.ndarray
    """rows[:, 1]: each topic's interval (us), contiguous (what values.capture takes)."""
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
    return Plan(table, np.array(codes, dtype=np.int64), np.ascontiguousarray(table[:, 1]), len(codes),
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
            else:
                u64 = bits64[k] if code == 2 else np.uint64(np.int64(vals[k]))
                width = 4 if code == 4 else 8
                for b in range(width):
                    out[n + b] = (u64 >> np.uint64(8 * b)) & np.uint64(0xFF)
                n += width
    return n


@njit(cache=True, nogil=True)
def pack_rows(out, n, raw, times, count, rows, codes, lat0, lon0, alt0):
    """The first `count` raw rows (sitl.ulog.values.capture; times[k] their time in us), in order:
    period_values, then pack_due (the row's topics due), into out[n:]; returns the buffer's new end."""
    vals = np.empty(codes.shape[0])
    for k in range(count):
        period_values(raw[k], lat0, lon0, alt0, float(times[k]), vals)
        n = pack_due(out, n, np.int64(raw[k, 150]), rows, codes, vals)
    return n


def fleet_arrays(fleet, parity: int) -> tuple[np.ndarray, ...]:
    """The arrays values.capture reads of a fleet (sitl.flight.rows.Fleet) whose current buffer is
    `parity`: (x0, xh0, P0, acc0, ad0) of the buffer before the step, (P1, acc1, omega1) of the
    current one, the record's est, nu, S, truth_acc, the reference rows and the packed
    parameters. The same array objects every period of that parity (made once, kept)."""
    before, after = fleet._buffers[1 - parity], fleet._buffers[parity]
    rec = fleet.record
    return (before.x, before.xh, before.P, before.acc_cmd, before.ad, after.P, after.acc_cmd, after.omega,
            rec["est"], rec["nu"], rec["S"], rec["truth_acc"], fleet.ref_pos, fleet.ref_vel, fleet.ref_acc, fleet.c)


def values(row: np.ndarray, home, t_us: int) -> np.ndarray:
    """period_values of one raw row as a float64 vector (the reference path and the tests)."""
    vals = np.empty(PLAN.n_values)
    period_values(row, float(home[0]), float(home[1]), float(home[2]), float(t_us), vals)
    return vals


def typed(vals: np.ndarray, first: int, count: int) -> list:
    """vals[first:first + count] as Writer.data takes them: int for integers, bool for bools."""
    out: list = []
    for code, v in zip(PLAN.codes[first:first + count].tolist(), vals[first:first + count].tolist()):
        out.append(int(v) if code in (U64, U32) else bool(v) if code == BOOL else v)
    return out
