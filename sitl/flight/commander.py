"""The commander (PX4's commander module): arming, the flight mode, crash and flight termination.
It alone owns `armed`, `mode`, `crashed` and `terminated`; the vehicle asks it for every change,
and its checks raise `Refused` with the reason PX4 would give.
"""

from __future__ import annotations

from sitl import battery
from sitl.flight.types import Mode, Refused

ARMABLE_MODES = (Mode.READY, Mode.TAKEOFF, Mode.OFFBOARD, Mode.HOLD, Mode.MISSION)
"""Modes from which the vehicle can arm (PX4: not LAND, RETURN)."""


class Commander:
    """Arming state and flight mode of one vehicle."""

    def __init__(self):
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

    # ----- transitions ------------------------------------------------------------------------------
    def arm(self) -> None:
        self.armed = True

    def disarm(self) -> None:
        """Motors off, READY."""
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
        self.disarm()

    def terminate(self, cause: str) -> None:
        """Flight termination (GF_ACTION 4): motors off where the vehicle is; no arming until a reboot."""
        self.terminated = cause
        self.disarm()
