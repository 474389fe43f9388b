"""The navigator (PX4's navigator module): where the vehicle should go in TAKEOFF, HOLD, LAND,
RETURN and MISSION, as a Target, and what it reached on the way (`Event`), which the vehicle
turns into mode changes through its commander (the navigator owns no mode, no arming state).

Paper frame (x North, y West, z Up; m, rad), simulated time (s). The estimate it reads is the
filter's (12,) in the plant-state layout.
"""

from __future__ import annotations

import enum
import math
from typing import Mapping

import numpy as np

from sitl import mission
from sitl.flight.types import (ARRIVED_M, LANDED_ALT_M, LANDED_SPEED_M_S, TOUCHDOWN_HOLD_S, Mode, ReturnLeg,
                               Target)


class Event(enum.Enum):
    """What navigation reached in a period."""

    NONE = "none"
    TAKEOFF_DONE = "takeoff done"
    """TAKEOFF reached its altitude: hold."""
    TOUCHDOWN = "touchdown"
    """LAND (or a mission's landing) rested on the ground for TOUCHDOWN_HOLD_S: disarm."""
    LAND = "land"
    """RETURN is over home: land."""
    RETURN = "return"
    """The mission asks to return to launch."""


class Navigator:
    """The target of one vehicle and the progress of its modes; `mission` is the loaded mission
    (kept across mode changes and reboots, as PX4 keeps it in storage)."""

    def __init__(self):
        self.mission = mission.Executor()
        self.reset()

    def reset(self) -> None:
        """At rest at home (a start or a reboot); the mission is kept."""
        self.target = Target(np.zeros(3), 0.0)
        self.return_leg = ReturnLeg.CLIMB
        self.touchdown_s = 0.0
        """How long the estimate has rested on the ground while landing (s)."""
        self.target_action = mission.Action.FLY
        """What the mission executor asked for last (MISSION only)."""

    def mission_landing(self, mode: Mode) -> bool:
        return mode == Mode.MISSION and self.target_action is mission.Action.LAND

    # ----- targets ----------------------------------------------------------------------------------
    def hold_here(self, est: np.ndarray) -> None:
        """Hold where the estimate is (never below the ground), at its heading."""
        self.target = Target(np.array([est[0], est[1], max(est[2], 0.0)]), float(est[5]))

    def takeoff(self, est: np.ndarray, alt_m: float) -> None:
        pos = est[0:3]
        self.target = Target(np.array([pos[0], pos[1], alt_m]), float(est[5]))

    def land(self, est: np.ndarray) -> None:
        self.target = Target(np.array([est[0], est[1], -0.2]), float(est[5]))
        self.touchdown_s = 0.0

    def return_home(self, est: np.ndarray, rtl_alt_m: float, ceiling_m: float | None = None) -> None:
        """Climb to RTL_RETURN_ALT (or stay higher, but never above ceiling_m) where the vehicle
        is, then home."""
        self.return_leg = ReturnLeg.CLIMB
        alt = max(rtl_alt_m, est[2])
        if ceiling_m is not None:
            alt = min(alt, ceiling_m)
        self.target = Target(np.array([est[0], est[1], alt]), self.target.psi_rad)

    def keep_inside(self, max_dist_m: float, max_alt_m: float) -> None:
        """Pull the target within max_dist_m of home horizontally and below max_alt_m (0: no limit)."""
        pos = np.array(self.target.pos_m, dtype=float)
        dist_m = math.hypot(pos[0], pos[1])
        if max_dist_m > 0.0 and dist_m > max_dist_m:
            pos[0:2] *= max_dist_m / dist_m
        if max_alt_m > 0.0:
            pos[2] = min(pos[2], max_alt_m)
        self.target = self.target._replace(pos_m=pos)

    def reposition(self, pos_m: np.ndarray, psi_rad: float | None) -> None:
        self.target = Target(np.array(pos_m[0:3], dtype=float), self.target.psi_rad if psi_rad is None else psi_rad)

    def resume_mission(self, est: np.ndarray, on_ground: bool, limits: mission.Limits) -> None:
        self.mission.resume(est[0:3], float(est[5]), on_ground, limits)
        self.target_action = mission.Action.FLY
        self.touchdown_s = 0.0

    # ----- one period -------------------------------------------------------------------------------
    def progress(self, mode: Mode, armed: bool, est: np.ndarray, t: float, limits: mission.Limits,
                 p: Mapping[str, float]) -> Event:
        """One period of navigation in `mode` at time t (s) with the estimate est (12,)."""
        if mode == Mode.TAKEOFF and armed and abs(est[2] - self.target.pos_m[2]) < ARRIVED_M:
            return Event.TAKEOFF_DONE
        if mode == Mode.LAND:
            return Event.TOUCHDOWN if self._touchdown(est, p["dt"]) else Event.NONE
        if mode == Mode.MISSION and armed:
            return self._mission(est, t, limits, p)
        if mode == Mode.RETURN:
            if self.return_leg is ReturnLeg.CLIMB and abs(est[2] - self.target.pos_m[2]) < ARRIVED_M:
                self.target = Target(np.array([0.0, 0.0, self.target.pos_m[2]]), self.target.psi_rad)
                self.return_leg = ReturnLeg.HOME
            elif self.return_leg is ReturnLeg.HOME and math.hypot(est[0], est[1]) < ARRIVED_M:
                return Event.LAND
        return Event.NONE

    def _touchdown(self, est: np.ndarray, dt_s: float) -> bool:
        """Count time resting on the ground while landing: True once it reaches TOUCHDOWN_HOLD_S."""
        resting = est[2] < LANDED_ALT_M and abs(est[8]) < LANDED_SPEED_M_S
        self.touchdown_s = self.touchdown_s + dt_s if resting else 0.0
        return self.touchdown_s >= TOUCHDOWN_HOLD_S

    def _mission(self, est: np.ndarray, t: float, limits: mission.Limits, p: Mapping[str, float]) -> Event:
        """One period of AUTO.MISSION: the executor's guidance becomes the target; its landing is
        LAND's touchdown rule; its return is RETURN."""
        g = self.mission.update(t, est[0:3], float(est[5]), limits)
        self.target_action = g.action
        if g.action is mission.Action.RETURN:
            return Event.RETURN
        self.target = Target(np.array(g.pos_m, dtype=float), g.psi_rad, min(g.speed_m_s, p["xy_vel_max"]))
        if g.action is mission.Action.LAND and self._touchdown(est, p["dt"]):
            return Event.TOUCHDOWN
        return Event.NONE
