"""The commander (PX4's commander module): the vehicle's commands (arm, disarm, takeoff, hold,
land, return, offboard, mission, reposition), the failsafes' actions and what navigation reached,
as changes of the arming state and the flight mode; crash and flight termination. It alone owns
`armed`, `mode`, `crashed` and `terminated`. Commands raise `Refused` with the reason PX4 would
give; failsafe actions never raise (an action that makes no sense in the arming state is a no-op).

It reads the vehicle (sitl.flight.vehicle.Vehicle, through `Commanded`) and sets targets through
its navigator. Paper frame (m, rad), simulated time (s).
"""

from __future__ import annotations

from typing import Mapping, Protocol

import numpy as np

from sitl import battery, mission
from sitl.flight.failsafe import FailsafeState, fence_ceiling_m, outside_fence
from sitl.flight.navigator import Event, Navigator
from sitl.flight.types import GROUND_REF_M, LANDED_ALT_M, FailsafeAction, Mode, Refused

ARMABLE_MODES = (Mode.READY, Mode.TAKEOFF, Mode.OFFBOARD, Mode.HOLD, Mode.MISSION)
"""Modes from which the vehicle can arm (PX4: not LAND, RETURN)."""


class Commanded(Protocol):
    """What the commander reads of its vehicle."""

    p: Mapping[str, float]
    nav: Navigator
    failsafe: FailsafeState
    t: float
    estimate: np.ndarray
    landed: bool
    controller_fault: bool
    battery: battery.BatteryState
    battery_reading: battery.Reading
    mission: mission.Executor

    def setpoint_fresh(self) -> bool: ...

    def say(self, severity: int, text: str) -> None: ...


class Commander:
    """Arming state and flight mode of one vehicle `v`."""

    def __init__(self, v: Commanded):
        self.v = v
        self.reset()

    def reset(self) -> None:
        """Disarmed and READY, nothing crashed or terminated (a start or a reboot)."""
        self.armed = False
        self.mode = Mode.READY
        self.crashed: str | None = None
        """Why the vehicle crashed (left the envelope), None while it has not."""
        self.terminated: str | None = None
        """Why the flight was terminated (motors off in the air), None while it was not."""

    # ----- checks -----------------------------------------------------------------------------------
    def check_arm(self, controller_fault: bool, level: battery.BatteryWarning, remaining: float,
                  setpoint_fresh: bool) -> None:
        """PX4's pre-arm checks, as they apply here (Refused with the reason)."""
        if self.crashed:
            raise Refused(f"Arming denied: crashed ({self.crashed}), reboot required")
        if self.terminated:
            raise Refused("Arming denied: flight terminated, reboot required")
        if controller_fault:
            raise Refused("Arming denied: controller fault, reboot required")
        if level >= battery.BatteryWarning.CRITICAL:
            raise Refused(f"Arming denied: battery {level.name.lower()} ({100 * remaining:.0f}% left)")
        if self.mode not in ARMABLE_MODES:
            raise Refused(f"Arming denied: not in a mode that can arm ({self.mode.value})")
        if self.mode == Mode.OFFBOARD and not setpoint_fresh:
            raise Refused("Arming denied: no offboard setpoint within COM_OF_LOSS_T")

    def need_not_paper(self, what: str) -> None:
        if self.mode == Mode.PAPER:
            raise Refused(f"{what} denied: paper experiment running")

    def need_armed(self, what: str) -> None:
        if not self.armed:
            raise Refused(f"{what} denied: disarmed")
        self.need_not_paper(what)

    def need_no_crash(self, what: str) -> None:
        if self.crashed:
            raise Refused(f"{what} denied: crashed ({self.crashed}), reboot required")

    # ----- commands ---------------------------------------------------------------------------------
    def arm(self) -> None:
        if self.armed:
            return
        self.check_arm(self.v.controller_fault, self.v.battery.warning, self.v.battery_reading.remaining,
                       self.v.setpoint_fresh())
        outside = outside_fence(self.v.p, self.v.estimate)
        if outside is not None:
            raise Refused(f"Arming denied: outside the geofence ({outside.removeprefix('Geofence: ')})")
        self.armed = True
        if self.mode == Mode.READY:
            self.v.nav.hold_here(self.v.estimate)
            self.enter(Mode.HOLD)
        elif self.mode == Mode.MISSION:
            self._resume_mission()
        self.v.say(6, "Armed")

    def disarm(self, force: bool = False) -> None:
        if not self.armed:
            return
        if not (force or self.v.landed or self.v.estimate[2] < LANDED_ALT_M):
            raise Refused("Disarming denied: not landed")
        self._disarm_now("Disarmed")

    def takeoff(self, altitude_m: float | None) -> None:
        """Climb to altitude_m above home (None: MIS_TAKEOFF_ALT). Accepted while disarmed."""
        alt = self.v.p["takeoff_alt"] if altitude_m is None else float(altitude_m)
        if not 0.1 <= alt <= 100.0:
            raise Refused(f"Takeoff denied: altitude {alt:.2f} m outside [0.1, 100] m")
        self.need_not_paper("Takeoff")
        self.v.nav.takeoff(self.v.estimate, alt)
        self.enter(Mode.TAKEOFF)
        self.v.say(6, f"Takeoff to {alt:.2f} m")

    def hold(self) -> None:
        """HOLD; accepted on the ground while disarmed (the vehicle then stays READY, which
        reports as HOLD, as a disarmed PX4 does)."""
        self.need_not_paper("Hold")
        if not self.armed:
            self.enter(Mode.READY)
            return
        self._hold_now()

    def land(self) -> None:
        self.need_armed("Land")
        self._land()

    def return_home(self) -> None:
        self.need_armed("Return")
        self._return()

    def offboard(self) -> None:
        """OFFBOARD, accepted when a setpoint arrived within COM_OF_LOSS_T (PX4); the last
        setpoint takes effect at once."""
        self.need_not_paper("Offboard")
        if not self.v.setpoint_fresh():
            raise Refused("Offboard denied: no setpoint within COM_OF_LOSS_T")
        self.enter(Mode.OFFBOARD)
        self.v.failsafe.offboard_lost = False
        self.v.say(6, "Offboard")

    def start_mission(self) -> None:
        """AUTO.MISSION: fly the loaded mission from its current item (accepted disarmed too: it
        starts when armed, as PX4)."""
        self.need_not_paper("Mission")
        if self.v.mission.count == 0:
            raise Refused("Mission denied: no mission loaded")
        self.need_no_crash("Mission")
        self.enter(Mode.MISSION)
        if self.armed:
            self._resume_mission()
        self.v.say(6, "Mission started" if self.v.mission.state is not mission.State.ACTIVE else "Mission resumed")

    def load_mission(self, plan: mission.Plan) -> None:
        """A new mission (paper frame, checked); in MISSION it is flown from its current item at once.
        An empty plan clears the mission (in MISSION the vehicle then holds)."""
        self.v.nav.mission = mission.Executor(plan)
        if self.mode == Mode.MISSION:
            if not plan.items:
                self.v.nav.hold_here(self.v.estimate)
                self.enter(Mode.HOLD if self.armed else Mode.READY)
            elif self.armed:
                self._resume_mission()

    def set_mission_current(self, seq: int) -> None:
        """DO_SET_MISSION_CURRENT: continue from item seq (flown at once in MISSION)."""
        try:
            self.v.mission.set_current(seq)
        except ValueError as why:
            raise Refused(str(why)) from None
        if self.mode == Mode.MISSION and self.armed:
            self._resume_mission()

    def reposition(self, pos: np.ndarray, psi: float | None) -> None:
        """DO_REPOSITION: fly to paper [x, y, z] and hold there."""
        self.need_armed("Reposition")
        self.v.nav.reposition(pos, psi)
        self.enter(Mode.HOLD)

    def act(self, action: FailsafeAction) -> str:
        """Carry out a failsafe action whatever the arming state; returns what was done."""
        if not self.armed:
            if self.mode == Mode.OFFBOARD:
                self.enter(Mode.READY)
            return "disarmed: nothing to do"
        if action is FailsafeAction.LAND:
            self._land()
            return "landing"
        if action is FailsafeAction.RETURN:
            self._return()
            return "returning"
        if action is FailsafeAction.HOLD:
            self._hold_now()
            return "holding"
        if action is FailsafeAction.TERMINATE:
            self.terminate("geofence")
            return "flight terminated"
        return "no action"

    def navigate(self) -> None:
        """One period of navigation in a flying mode; what it reached becomes a mode change."""
        mode, est = self.mode, self.v.estimate
        event = self.v.nav.progress(mode, self.armed, est, self.v.t, self._mission_limits, self.v.p)
        if event is Event.TAKEOFF_DONE:
            self.enter(Mode.HOLD)
            self.v.say(6, "Takeoff complete, holding")
        elif event is Event.TOUCHDOWN:
            self._disarm_now("Landed, disarmed")
            if mode == Mode.MISSION:
                self.v.mission.touched_down(self.v.t, est[0:3])
        elif event is Event.LAND:
            self._land()
        elif event is Event.RETURN:
            self._return()


    @property
    def _mission_limits(self) -> mission.Limits:
        return mission.Limits(self.v.p["acc_rad"], self.v.p["alt_rad"], self.v.p["takeoff_alt"],
                              min(self.v.p["xy_cruise"], self.v.p["xy_vel_max"]))

    def _resume_mission(self) -> None:
        est = self.v.estimate
        self.v.nav.resume_mission(est, self.v.landed or est[2] < GROUND_REF_M, self._mission_limits)

    def _hold_now(self) -> None:
        self.v.nav.hold_here(self.v.estimate)
        self.enter(Mode.HOLD)

    def _land(self) -> None:
        self.v.nav.land(self.v.estimate)
        self.enter(Mode.LAND)
        self.v.say(6, "Landing")

    def _return(self) -> None:
        self.v.nav.return_home(self.v.estimate, self.v.p["rtl_alt"], fence_ceiling_m(self.v.p))
        self.enter(Mode.RETURN)
        self.v.say(6, "Returning to launch")

    def _disarm_now(self, text: str) -> None:
        self._motors_off()
        self.v.say(6, text)

    # ----- transitions ------------------------------------------------------------------------------
    def _motors_off(self) -> None:
        """Disarmed, READY."""
        self.armed = False
        self.mode = Mode.READY

    def enter(self, mode: Mode) -> None:
        self.mode = mode

    def start_paper(self) -> None:
        """The paper's experiment: armed, PAPER."""
        self.armed = True
        self.mode = Mode.PAPER

    def crash(self, cause: str) -> None:
        """Left the envelope: motors off, READY, crashed until a reboot."""
        self.crashed = cause
        self._motors_off()

    def terminate(self, cause: str) -> None:
        """Flight termination (GF_ACTION 4): motors off where the vehicle is; no arming until a reboot."""
        self.terminated = cause
        self._motors_off()
