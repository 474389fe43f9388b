"""MAVLink field values that always fit their wire type, whatever the vehicle does.

Integers are rounded and clamped to their type's range. A value that is not finite goes out as
the spec's "unknown": NaN in a float field, the type's maximum (INT16_MAX, INT32_MAX, UINT16_MAX:
the sentinel common.xml documents for hdg, eph, vel, cog) in an integer field. Finite floats
beyond float32's range are clamped to +-FLT_MAX. `wire_floats` does the float rule for a whole
array in three numpy operations (the snapshot's vectors); `f32` for one value.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

INT16 = (-(2 ** 15), 2 ** 15 - 1)
INT32 = (-(2 ** 31), 2 ** 31 - 1)
UINT16 = (0, 2 ** 16 - 1)
FLT_MAX = 3.4028234663852886e38


def f32(x) -> float:
    """A float32 field: NaN when not finite, clamped to +-FLT_MAX."""
    x = float(x)
    if not math.isfinite(x):
        return math.nan
    return min(max(x, -FLT_MAX), FLT_MAX)


@njit(cache=True)
def _wire_safe(v: np.ndarray) -> np.ndarray:
    out = np.empty(v.size)
    for i in range(v.size):
        x = v.flat[i]
        out[i] = math.nan if not math.isfinite(x) else min(max(x, -FLT_MAX), FLT_MAX)
    return out


def wire_floats(values) -> list[float]:
    """f32 of every element of an array (flattened), as a list of Python floats (the encoders'
    argument type); compiled, as it runs for every vector of every period's telemetry."""
    return _wire_safe(np.asarray(values, dtype=np.float64)).tolist()


def clamped_int(value: float, kind: tuple[int, int]) -> int:
    """An integer field of range kind = (low, high): rounded and clamped; high when not finite."""
    value = float(value)
    low, high = kind
    if not -math.inf < value < math.inf:  # NaN or infinite
        return high
    r = round(value)
    return low if r < low else (high if r > high else r)


def mm(m: float) -> int:
    """Metres as int32 millimetres."""
    return clamped_int(m * 1000.0, INT32)


def cm_s(m_s: float) -> int:
    """m/s as int16 cm/s."""
    return clamped_int(m_s * 100.0, INT16)


def e7(deg: float) -> int:
    """Degrees as int32 degE7."""
    return clamped_int(deg * 1e7, INT32)


def hdg_cdeg(yaw_rad: float) -> int:
    """Heading 0..35999 cdeg; UINT16_MAX (unknown) when not finite."""
    if not math.isfinite(yaw_rad):
        return UINT16[1]
    return int(round(math.degrees(yaw_rad) * 100.0)) % 36000
