"""The flight envelope: where a plant state (paper frame, 12,) counts as a crash. One compiled
check (breach_code) for a vehicle and, over rows, for a fleet."""

from __future__ import annotations

import enum
import math

import numpy as np
from numba import njit

ENVELOPE_POS_M = 10_000.0
"""|x|, |y| or z beyond this (m) leaves the flight envelope (a crash)."""
ENVELOPE_SPEED_M_S = 150.0
"""Any velocity component beyond this (m/s) is a crash."""
ENVELOPE_TILT_RAD = 0.5 * math.pi
"""|phi| or |theta| at or beyond 90 deg (inverted; the Euler angles are singular there) is a crash."""
ENVELOPE_RATE_RAD_S = 60.0
"""Any Euler-angle rate beyond this (rad/s) is a crash."""


class Breach(enum.IntEnum):
    """How a plant state left the flight envelope (NONE: it has not)."""

    NONE = 0
    NOT_FINITE = 1
    POSITION = 2
    SPEED = 3
    ATTITUDE = 4
    RATE = 5


BREACH_TEXT = {Breach.NOT_FINITE: "state not finite", Breach.POSITION: f"position beyond {ENVELOPE_POS_M:g} m",
               Breach.SPEED: f"speed beyond {ENVELOPE_SPEED_M_S:g} m/s",
               Breach.ATTITUDE: "attitude beyond 90 deg (inverted)",
               Breach.RATE: f"angular rate beyond {ENVELOPE_RATE_RAD_S:g} rad/s"}


@njit(cache=True, nogil=True)
def breach_code(x):
    """The Breach (as its int) of one plant state x (12,) (paper frame), checked in that order."""
    for i in range(12):
        if not math.isfinite(x[i]):
            return 1
    if max(abs(x[0]), abs(x[1]), abs(x[2])) > ENVELOPE_POS_M:
        return 2
    if max(abs(x[6]), abs(x[7]), abs(x[8])) > ENVELOPE_SPEED_M_S:
        return 3
    if max(abs(x[3]), abs(x[4])) >= ENVELOPE_TILT_RAD:
        return 4
    if max(abs(x[9]), abs(x[10]), abs(x[11])) > ENVELOPE_RATE_RAD_S:
        return 5
    return 0


@njit(cache=True, nogil=True)
def breach_rows(x, out):
    """breach_code of every row of x (n, 12) into out (n,)."""
    for i in range(x.shape[0]):
        out[i] = breach_code(x[i])


def envelope_breach(x: np.ndarray) -> str | None:
    """Why the plant state x (12,) (paper frame) is outside the flight envelope, or None."""
    code = breach_code(np.ascontiguousarray(x, dtype=np.float64))
    return None if code == 0 else BREACH_TEXT[Breach(code)]


def outside_envelope(x: np.ndarray) -> np.ndarray:
    """(n,) bool: the rows of x (n, 12) that envelope_breach would report (breach_rows)."""
    codes = np.empty(x.shape[0], dtype=np.int64)
    breach_rows(np.ascontiguousarray(x, dtype=np.float64), codes)
    return codes != 0
