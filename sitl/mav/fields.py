"""MAVLink field values that always fit their wire type, whatever the vehicle does.

Integers are rounded (half to even, as Python's round) and clamped to their type's range. A value
that is not finite goes out as the spec's "unknown": NaN in a float field, the type's maximum
(INT16_MAX, INT32_MAX, UINT16_MAX: the sentinel common.xml documents for hdg, eph, vel, cog) in an
integer field. Finite floats beyond float32's range are clamped to +-FLT_MAX.

Each rule is one compiled function (`wire_f32`, `clamped`, `heading_cdeg`), called by the
snapshot's compiled telemetry (sitl.mav.snapshot) and, through the small Python wrappers below,
by the streams for their few scalar fields: one implementation of each rule.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

INT16 = (-(2 ** 15), 2 ** 15 - 1)
INT32 = (-(2 ** 31), 2 ** 31 - 1)
UINT16 = (0, 2 ** 16 - 1)
FLT_MAX = 3.4028234663852886e38
_JIT = dict(cache=True, nogil=True)


@njit(**_JIT)
def wire_f32(x):
    """A float32 field: NaN when not finite, clamped to +-FLT_MAX."""
    if not math.isfinite(x):
        return math.nan
    return min(max(x, -FLT_MAX), FLT_MAX)


@njit(**_JIT)
def clamped(value, low, high):
    """An integer field of range [low, high]: rounded half to even and clamped; high when not finite."""
    if not math.isfinite(value):
        return high
    if value <= low:
        return low
    if value >= high:
        return high
    return int(np.rint(value))  # low < value < high: the rounded value is in range (integer bounds)


@njit(**_JIT)
def heading_cdeg(yaw_rad):
    """Heading 0..35999 cdeg of a yaw (rad); UINT16_MAX (unknown) when not finite."""
    if not math.isfinite(yaw_rad):
        return 65535
    return int(np.rint(yaw_rad * (180.0 / math.pi) * 100.0)) % 36000


@njit(**_JIT)
def _wire_safe(v: np.ndarray) -> np.ndarray:
    out = np.empty(v.size)
    for i in range(v.size):
        out[i] = wire_f32(v.flat[i])
    return out


def f32(x) -> float:
    """A float32 field: NaN when not finite, clamped to +-FLT_MAX."""
    return wire_f32(float(x))


def wire_floats(values) -> list[float]:
    """f32 of every element of an array (flattened), as a list of Python floats (the encoders'
    argument type)."""
    return _wire_safe(np.asarray(values, dtype=np.float64)).tolist()


def clamped_int(value: float, kind: tuple[int, int]) -> int:
    """An integer field of range kind = (low, high): rounded and clamped; high when not finite."""
    return clamped(float(value), kind[0], kind[1])


def mm(m: float) -> int:
    """Metres as int32 millimetres."""
    return clamped(float(m) * 1000.0, INT32[0], INT32[1])


def cm_s(m_s: float) -> int:
    """m/s as int16 cm/s."""
    return clamped(float(m_s) * 100.0, INT16[0], INT16[1])


def e7(deg: float) -> int:
    """Degrees as int32 degE7."""
    return clamped(float(deg) * 1e7, INT32[0], INT32[1])


def hdg_cdeg(yaw_rad: float) -> int:
    """Heading 0..35999 cdeg; UINT16_MAX (unknown) when not finite."""
    return heading_cdeg(float(yaw_rad))
