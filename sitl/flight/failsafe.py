"""The failsafes (PX4's failsafe framework, reduced): detectors and the action table.

A detector is one function of the vehicle (sitl.flight.vehicle.Vehicle) that returns a `Trigger`
when its condition begins (keeping what it needs to fire once in the vehicle's `FailsafeState`);
`DETECTORS` is the table the vehicle runs every period, in order. A new failsafe is one
function and one row. The action a trigger names is carried out by the vehicle
(`Vehicle.act`) whatever its arming state; the STATUSTEXT is the trigger's text and what was done.

Paper frame, simulated time (s); parameters by their symbols (sitl.params).
"""

from __future__ import annotations

import math
from typing import Callable, Mapping, NamedTuple, Protocol

import numpy as np

from sitl import battery
from sitl.flight.types import FailsafeAction, Mode

A = FailsafeAction
OFFBOARD_LOSS_ACTIONS = {0: A.HOLD, 1: A.HOLD, 2: A.HOLD, 3: A.RETURN, 4: A.LAND, 5: A.HOLD}
"""COM_OBL_RC_ACT (PX4: 0 position, 1 altitude, 2 manual, 3 return, 4 land, 5 hold): with no RC
here, the RC-piloted modes hold."""
LINK_LOSS_ACTIONS = {0: A.NONE, 1: A.HOLD, 2: A.RETURN, 3: A.LAND}
"""NAV_DLL_ACT (PX4: 0 disabled, 1 hold, 2 return, 3 land)."""
_W = battery.BatteryWarning
BATTERY_ACTIONS = {
    (0, _W.CRITICAL): A.NONE, (0, _W.EMERGENCY): A.NONE,
    (1, _W.CRITICAL): A.RETURN, (1, _W.EMERGENCY): A.RETURN,
    (2, _W.CRITICAL): A.LAND, (2, _W.EMERGENCY): A.LAND,
    (3, _W.CRITICAL): A.RETURN, (3, _W.EMERGENCY): A.LAND,
}
"""(COM_LOW_BAT_ACT, warning level) -> action, as PX4's Failsafe::fromBatteryWarningActParam
(0 warning, 1 return, 2 land, 3 return at critical and land at emergency); LOW only warns."""
GEOFENCE_ACTIONS = {0: A.NONE, 1: A.WARN, 2: A.HOLD, 3: A.RETURN, 4: A.TERMINATE, 5: A.LAND}
"""GF_ACTION (PX4: 0 none, 1 warning, 2 hold mode, 3 return mode, 4 terminate, 5 land mode)."""


class Trigger(NamedTuple):
    """A failsafe that fired: STATUSTEXT severity, what happened, and the action (None: the text
    is whole and nothing is done)."""

    severity: int
    text: str
    action: FailsafeAction | None


class Watched(Protocol):
    """What the detectors read of a vehicle (sitl.flight.vehicle.Vehicle)."""

    p: Mapping[str, float]
    failsafe: "FailsafeState"
    armed: bool
    mode: Mode
    t: float
    estimate: np.ndarray
    battery_warning: battery.BatteryWarning
    battery_reading: battery.Reading

    def setpoint_fresh(self) -> bool: ...


class FailsafeState:
    """What the detectors keep between periods, so that each fires once per occurrence."""

    def __init__(self):
        self.offboard_lost = False
        self.gcs_heartbeat_t: float | None = None
        """Simulated time (s) of the last ground-station HEARTBEAT, None before the first."""
        self.gcs_lost = False
        self.battery_announced = battery.BatteryWarning.NONE
        """The worst battery level already announced (and acted on)."""
        self.fence_breached = False
        """The estimate is outside the geofence (the action fired when it went out)."""


def offboard_loss(v: Watched) -> Trigger | None:
    """OFFBOARD without a setpoint within COM_OF_LOSS_T: COM_OBL_RC_ACT."""
    fs = v.failsafe
    if v.mode == Mode.OFFBOARD and not fs.offboard_lost and not v.setpoint_fresh():
        fs.offboard_lost = True
        return Trigger(4, "Failsafe: offboard setpoints lost", OFFBOARD_LOSS_ACTIONS.get(int(v.p["obl_act"]), A.HOLD))
    return None


def link_loss(v: Watched) -> Trigger | None:
    """Armed, and no ground-station HEARTBEAT for COM_DL_LOSS_T after the first: NAV_DLL_ACT."""
    fs = v.failsafe
    if v.armed and not fs.gcs_lost and fs.gcs_heartbeat_t is not None and v.t - fs.gcs_heartbeat_t > v.p["dl_loss_t"]:
        action = LINK_LOSS_ACTIONS.get(int(v.p["dll_act"]), A.NONE)
        if action is not A.NONE:
            fs.gcs_lost = True
            return Trigger(4, "Failsafe: data link lost", action)
    return None


def battery_level(v: Watched) -> Trigger | None:
    """PX4's battery failsafe: LOW warns; CRITICAL and EMERGENCY act on COM_LOW_BAT_ACT (never
    turning a landing back into a return, nor repeating the mode the vehicle is already in)."""
    fs, level = v.failsafe, v.battery_warning
    if level <= fs.battery_announced:
        return None
    fs.battery_announced = level
    pct = 100.0 * v.battery_reading.remaining
    if level is battery.BatteryWarning.LOW:
        return Trigger(4, f"Low battery: {pct:.0f}% left, return advised", None)
    action = BATTERY_ACTIONS.get((int(v.p["bat_act"]), level), A.NONE)
    what = f"Battery {level.name.lower()}: {pct:.0f}% left"  # + the action: <= 50 chars
    if action is A.NONE or not v.armed:
        return Trigger(2, f"{what}, {'land now' if v.armed else 'disarmed'}", None)
    if v.mode == Mode.LAND or (action is A.RETURN and v.mode == Mode.RETURN):
        return Trigger(2, f"{what}, already {'landing' if v.mode == Mode.LAND else 'returning'}", None)
    return Trigger(2, what, action)


def geofence(v: Watched) -> Trigger | None:
    """PX4's geofence around home: the estimate farther than GF_MAX_HOR_DIST horizontally or
    higher than GF_MAX_VER_DIST above home (0: that limit off), armed: GF_ACTION once per breach;
    back inside re-arms it."""
    fs, p = v.failsafe, v.p
    hor_m, ver_m = p["gf_max_hor"], p["gf_max_ver"]
    if not (v.armed and (hor_m > 0.0 or ver_m > 0.0)):
        fs.fence_breached = False
        return None
    est = v.estimate
    dist_m = math.hypot(est[0], est[1])
    if hor_m > 0.0 and dist_m > hor_m:
        what = f"Geofence: {dist_m:.1f} m from home, max {hor_m:g} m"
    elif ver_m > 0.0 and est[2] > ver_m:
        what = f"Geofence: {est[2]:.1f} m high, max {ver_m:g} m"
    else:
        fs.fence_breached = False
        return None
    if fs.fence_breached:
        return None
    fs.fence_breached = True
    action = GEOFENCE_ACTIONS.get(int(p["gf_action"]), A.NONE)
    if action is A.NONE:
        return None
    return Trigger(4 if action is A.WARN else 2, what, None if action is A.WARN else action)


DETECTORS: tuple[Callable[[Watched], Trigger | None], ...] = (offboard_loss, link_loss, battery_level, geofence)
"""Every failsafe, in the order they are checked each period (not in PAPER)."""
