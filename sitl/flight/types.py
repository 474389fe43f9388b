"""The flight code's named types and constants (paper frame: x North, y West, z Up; m, rad, s).

Modes (reported with PX4's custom_mode by the wire code, sitl.mav.modes):
READY (on the ground, disarmed or idle), TAKEOFF (climb to the takeoff altitude, then HOLD),
HOLD (keep the position where the mode was entered), OFFBOARD (track streamed setpoints),
LAND (descend at MPC_LAND_SPEED, disarm on touchdown), RETURN (climb to RTL_RETURN_ALT, fly
home, land), MISSION (fly the loaded mission, sitl.mission.Executor; it keeps its place when
the mode changes and resumes there), PAPER (the paper's experiment: the fixed reference of
Section 4, no failsafes).
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import numpy as np

CLIMB_SPEED_M_S = 1.0
"""Vertical speed of the reference in TAKEOFF and RETURN (m/s)."""
CRUISE_SPEED_M_S = 2.0
"""Horizontal speed of the reference in RETURN and DO_REPOSITION (m/s)."""
ARRIVED_M = 0.1
"""Distance at which a TAKEOFF or a RETURN leg counts as reached (m)."""
TOUCHDOWN_HOLD_S = 0.5
"""How long the estimate must rest on the ground before LAND disarms (s)."""
LANDED_ALT_M = 0.05
"""Estimated height below which the vehicle may count as landed (m)."""
LANDED_SPEED_M_S = 0.2
"""Estimated vertical speed below which the vehicle may count as landed (m/s)."""
GROUND_REF_M = 0.15
"""A reference at most this high (m) with the estimate near it is "on the ground" while armed."""
MISSION_DECEL_M_S2 = 1.0
"""Horizontal deceleration of the reference as it nears a mission item (m/s^2)."""
MISSION_MIN_SPEED_M_S = 0.1
"""The reference's horizontal speed never brakes below this on the way to a mission item (m/s)."""
NOTICE_INTERVAL_S = 1.0
"""A rate-limited STATUSTEXT (one cause) goes out at most once per this much simulated time."""
MAX_QUEUED_TEXTS = 64
"""STATUSTEXTs waiting for the wire beyond this are dropped (oldest first)."""


class Mode(enum.Enum):
    READY = "READY"
    TAKEOFF = "TAKEOFF"
    HOLD = "HOLD"
    OFFBOARD = "OFFBOARD"
    LAND = "LAND"
    RETURN = "RETURN"
    PAPER = "PAPER"
    MISSION = "MISSION"


class ReturnLeg(enum.Enum):
    """Where RETURN is: climbing to RTL_RETURN_ALT, then flying home at that altitude (then LAND)."""

    CLIMB = "climb"
    HOME = "home"


class FailsafeAction(enum.Enum):
    """What a failsafe does (COM_OBL_RC_ACT, NAV_DLL_ACT, COM_LOW_BAT_ACT, GF_ACTION map onto these)."""

    NONE = "none"
    WARN = "warn"
    HOLD = "hold"
    RETURN = "return"
    LAND = "land"
    TERMINATE = "terminate"


class Target(NamedTuple):
    """Where the current mode wants the vehicle: position (3,) paper frame (m), heading (rad) and
    the horizontal speed of the reference on the way (m/s)."""

    pos_m: np.ndarray
    psi_rad: float
    speed_m_s: float = CRUISE_SPEED_M_S


class Setpoint(NamedTuple):
    """One offboard setpoint in the paper frame, per axis: NaN where an axis is not given.

    pos_m (3,) m, vel_m_s (3,) m/s; psi_rad (heading) or psi_rate_rad_s, None when not given.
    An axis with a position tracks it (with the velocity as feed-forward where given); an axis with
    only a velocity moves at that velocity; an axis with neither holds where it is.
    """

    pos_m: np.ndarray
    vel_m_s: np.ndarray
    psi_rad: float | None = None
    psi_rate_rad_s: float | None = None


class Refused(Exception):
    """A command the vehicle will not carry out now; the message says why."""
