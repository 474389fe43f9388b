"""The values of the flight log's per-period topics (sitl.ulog.topics.COMPILED, in that order)
for one row of a fleet, compiled, and their packing (sitl.ulog.packer.pack_due) in one call.

Each period in which a topic is due, sitl.mav.flightlog makes one call (`capture`): the vehicle's
numbers copied into a raw row (and the schedule), converted (`period_values`) and packed into the
file's buffer there and then, so the file's order is the periods' order with nothing held back;
the reference path takes the raw row only and converts it with `values`. The snapshot's own conversions
(sitl.mav.snapshot._wire_parts: the wire's NED/FRD numbers, sitl.frames), the reference in NED
(frames.setpoint_ned_into), and the filter's update of the period recomputed from its own kernels
(the noise it used, sitl.kernels.filter_noise; its prediction, sitl.kernels.okf_predict: the gain
K = P(k|k-1) C' / S). Pure numerics.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sitl import battery, frames, kernels
from sitl.mav import fields
from sitl.mav.snapshot import _COV_LAYOUT, _F_COV, _F_TRUTH, _N_FLOATS, _N_INTS, _wire_parts
from sitl.ulog import topics as T
from sitl.ulog.packer import PLAN, pack_due

_N_WIRE = 2 * _N_FLOATS + _COV_LAYOUT["size"]
_ESTIMATE_AND_TRUTH = 3
"""snapshot.Part bits: the covariances' triangles are not needed (their variances are)."""


def _offsets() -> list[int]:
    out, k = [], 0
    for name in T.COMPILED:
        out.append(k)
        for ctype, _ in T.TOPICS[T.MSG_ID[name]].fields:
            base, _, count = ctype.partition("[")
            k += int(count[:-1]) if count else 1
    return out


_V_LP, _V_GT, _V_ATT, _V_ATT_GT, _V_SP, _V_ACT, _V_OKF, _V_BAT = _offsets()
"""Where each compiled topic's values start in the vector."""


@njit(cache=True, nogil=True)
def _sqrt0(x):
    return math.sqrt(x) if x > 0.0 else 0.0


@njit(cache=True, nogil=True)
def _local_position(vals, o, t_us, f, fo, lat0, lon0, alt0, sig):
    """VehicleLocalPosition from the wire floats f of one state at fo (topics._LOCAL_POSITION)."""
    vals[o], vals[o + 1] = t_us, t_us
    for j in range(4):
        vals[o + 2 + j] = 1.0
    for j in range(9):
        vals[o + 6 + j] = f[fo + j]
    vals[o + 15] = f[fo + 11]
    vals[o + 16], vals[o + 17] = 1.0, 1.0
    vals[o + 18], vals[o + 19], vals[o + 20] = lat0, lon0, alt0
    for j in range(4):
        vals[o + 21 + j] = sig[j]


RAW = {"x0": (0, 12), "xh0": (12, 12), "P0": (24, 24), "acc0": (48, 6), "q": (54, 6), "r": (60, 6),
       "P1": (66, 24), "acc1": (90, 6), "omega1": (96, 4), "est": (100, 12), "nu": (112, 6), "S": (118, 6),
       "truth_acc": (124, 6), "ref_pos": (130, 6), "ref_vel": (136, 6), "ref_acc": (142, 6), "period": (148, 1),
       "b_pos": (149, 1), "due": (150, 1), "battery": (151, 8)}
"""One period's raw row (capture): what period_values needs, copied from the fleet's arrays, the
bits of the compiled topics due at that period (bit j: topics.COMPILED[j]), and battery_status's
fields after its timestamp (battery.status_row_into, when it is due: BATTERY_AT)."""
RAW_WIDTH = 159
DUE_AT = 150
BATTERY_AT = 151
BATTERY_BIT = 1 << T.COMPILED.index("battery_status")


@njit(cache=True, nogil=True)
def _copy(row, at, a):
    k = at
    for v in a.flat:
        row[k] = v
        k += 1


@njit(cache=True, nogil=True)
def capture(out, n, row, t_us, next_us, i, x0, xh0, P0, acc0, ad0, P1, acc1, omega1, est, nu, S, truth_acc, ref_pos,
            ref_vel, ref_acc, c, bat_charge_c, bat_warning, bat_load, bat_loaded, bat_params, lat0, lon0, alt0, rows,
            codes, pack):
    """The compiled topics due at t_us (next_us[j] <= t_us; then next_us[j] = t_us + their interval,
    rows[j, 1]: packer.PLAN)
    as bits in row[DUE_AT], and row i's numbers of this period into the raw row `row` (RAW); with
    `pack`, their values (period_values about lat0, lon0, alt0) packed (packer.pack_due) into
    out[n:] (room for PLAN.max_bytes). Returns (the buffer's new end, the next time (us) a topic
    is due: the caller captures again only then). The numbers: buffer 0 of the fleet (before the step:
    the truth x0 of the sample, the filter's x(k-1|k-1) xh0, P0, its input acc0, its noise state
    ad0: the Q and R this update used, kernels.filter_noise), buffer 1 (after it: P(k|k) P1, the
    command's accelerations acc1 and rotor speeds omega1), the record (est, nu, S, truth_acc),
    the reference and the period and input gain of the packed parameters c; when battery_status
    is due, the battery's reading of row i (battery.status_row_into of the fleet's battery rows,
    its warning level)."""
    _copy(row, 0, x0[i])
    _copy(row, 12, xh0[i])
    _copy(row, 24, P0[i])
    _copy(row, 48, acc0[i])
    kernels.filter_noise(ad0[i], c[i], row[54:60], row[60:66])
    _copy(row, 66, P1[i])
    _copy(row, 90, acc1[i])
    _copy(row, 96, omega1[i])
    _copy(row, 100, est[i])
    _copy(row, 112, nu[i])
    _copy(row, 118, S[i])
    _copy(row, 124, truth_acc[i])
    _copy(row, 130, ref_pos[i])
    _copy(row, 136, ref_vel[i])
    _copy(row, 142, ref_acc[i])
    row[148], row[149] = c[i, kernels.PERIOD], c[i, kernels.B_POS]
    due, soonest = 0, np.int64(9223372036854775807)
    for j in range(next_us.shape[0]):
        if t_us >= next_us[j]:
            due |= 1 << j
            next_us[j] = t_us + rows[j, 1]
        soonest = min(soonest, next_us[j])
    row[DUE_AT] = due
    if due & BATTERY_BIT:
        row[BATTERY_AT] = 1.0
        battery.status_row_into(row[BATTERY_AT + 1:BATTERY_AT + 7], i, bat_charge_c, bat_load, bat_loaded, bat_params)
        row[BATTERY_AT + 7] = bat_warning[i]
    if pack:
        vals = np.empty(codes.shape[0])
        period_values(row, lat0, lon0, alt0, float(t_us), vals)
        n = pack_due(out, n, np.int64(due), rows, codes, vals)
    return n, soonest


@njit(cache=True, nogil=True)
def period_values(row, lat0, lon0, alt0, t_us, vals):
    """Every value of the compiled topics (PLAN's order) of one raw row (capture) at t_us into vals."""
    work = np.empty(_N_WIRE + 33)
    f = work[0:_N_WIRE]
    n = np.empty(2 * _N_INTS, dtype=np.int64)
    P1 = row[66:90].copy().reshape((6, 2, 2))
    _wire_parts(_ESTIMATE_AND_TRUTH, row[100:112], row[90:96], row[0:12], row[124:130], P1, lat0, lon0, alt0, f, n)
    c0 = _F_COV  # the snapshot's covariance part: its pose and velocity variances only
    frames.dof_covariances_ned_into(P1, f[c0:c0 + 6], f[c0 + 6:c0 + 12], f[c0 + 12:c0 + 15])
    w = _N_WIRE
    sig = work[w:w + 4]
    sig[0], sig[1] = _sqrt0(f[_F_COV] + f[_F_COV + 1]), _sqrt0(f[_F_COV + 2])
    sig[2], sig[3] = _sqrt0(f[_F_COV + 6] + f[_F_COV + 7]), _sqrt0(f[_F_COV + 8])
    _local_position(vals, _V_LP, t_us, f, 0, lat0, lon0, alt0, sig)
    sig[:] = 0.0
    _local_position(vals, _V_GT, t_us, f, _F_TRUTH, lat0, lon0, alt0, sig)
    for o, fo in ((_V_ATT, 15), (_V_ATT_GT, _F_TRUTH + 15)):
        vals[o], vals[o + 1] = t_us, t_us
        for j in range(4):
            vals[o + 2 + j] = f[fo + j]
    sp = work[w + 4:w + 15]
    frames.setpoint_ned_into(row[130:136], row[136:142], row[142:148], sp)
    o = _V_SP
    vals[o] = t_us
    for j in range(9):
        vals[o + 1 + j] = fields.wire_f32(sp[j])
    for j in range(3):
        vals[o + 10 + j] = math.nan
    vals[o + 13], vals[o + 14] = fields.wire_f32(sp[9]), fields.wire_f32(sp[10])
    o = _V_ACT
    vals[o], vals[o + 1] = t_us, 4.0
    for j in range(16):
        vals[o + 2 + j] = fields.wire_f32(row[96 + j]) if j < 4 else 0.0
    c = np.zeros(kernels.N_PACKED)
    c[kernels.PERIOD], c[kernels.B_POS] = row[148], row[149]
    xp, Pp = np.empty((6, 2)), np.empty((6, 2, 2))
    kernels.okf_predict(row[12:24].copy().reshape((6, 2)), row[24:48].copy().reshape((6, 2, 2)), row[48:54], c,
                        row[54:60], xp, Pp)
    inn = work[w + 27:w + 33]
    frames.dof_ned_into(row[112:118], inn)
    o = _V_OKF
    vals[o], vals[o + 1] = t_us, t_us
    for j in range(6):
        s = row[118 + j]
        vals[o + 2 + j] = fields.wire_f32(inn[j])
        vals[o + 8 + j] = fields.wire_f32(s)
        vals[o + 14 + j] = fields.wire_f32(inn[j] * inn[j] / s)
        vals[o + 20 + j] = fields.wire_f32(Pp[j, 0, 0] / s)
        vals[o + 26 + j] = fields.wire_f32(Pp[j, 0, 1] / s)
        vals[o + 32 + j] = fields.wire_f32(row[54 + j])
        vals[o + 38 + j] = fields.wire_f32(row[60 + j])
    o = _V_BAT
    vals[o] = t_us
    for j in range(8):
        vals[o + 1 + j] = row[BATTERY_AT + j]


def fleet_arrays(fleet, parity: int) -> tuple[np.ndarray, ...]:
    """The arrays capture reads of a fleet (sitl.flight.rows.Fleet) whose current buffer is
    `parity`: (x0, xh0, P0, acc0, ad0) of the buffer before the step, (P1, acc1, omega1) of the
    current one, the record's est, nu, S, truth_acc, the reference rows and the packed
    parameters. The same array objects every period of that parity (made once, kept); the
    battery's rows (battery_arrays) are not: a fleet of several replaces them every period."""
    before, after = fleet._buffers[1 - parity], fleet._buffers[parity]
    rec = fleet.record
    return (before.x, before.xh, before.P, before.acc_cmd, before.ad, after.P, after.acc_cmd, after.omega,
            rec["est"], rec["nu"], rec["S"], rec["truth_acc"], fleet.ref_pos, fleet.ref_vel, fleet.ref_acc, fleet.c)


def battery_arrays(fleet) -> tuple[np.ndarray, ...]:
    """The battery rows capture reads of a fleet, as they are this period: charge drawn (C),
    warning levels, load (terminal voltage V, current A), loaded, the parameter columns."""
    return fleet.bat_charge_c, fleet.bat_warning, fleet.bat_load, fleet.bat_loaded, fleet.bat_params


def values(row: np.ndarray, home, t_us: int) -> np.ndarray:
    """period_values of one raw row as a float64 vector (the reference path and the tests)."""
    vals = np.empty(PLAN.n_values)
    period_values(row, float(home[0]), float(home[1]), float(home[2]), float(t_us), vals)
    return vals
