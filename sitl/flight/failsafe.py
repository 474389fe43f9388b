"""The failsafes (PX4's failsafe framework, reduced): detectors and the action table.

A detector is one function of the vehicle (sitl.flight.vehicle.Vehicle), its mode and its arming
state (read from the commander just before the call) that returns a `Trigger`
when its condition begins (keeping what it needs to fire once in the vehicle's `FailsafeState`);
`DETECTORS` is the table the vehicle runs every period, in order. A new failsafe is one
function and one row. The action a trigger names is carried out by the vehicle
(`Commander.act`) whatever its arming state; the STATUSTEXT is the trigger's text and what was done.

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
    inside: tuple[float, float] | None = None
    """(largest distance from home, highest altitude) in m that the action's target is kept
    within (0: no limit), or None."""


class Watched(Protocol):
    """What the detectors read of a vehicle (sitl.flight.vehicle.Vehicle)."""

    p: Mapping[str, float]
    failsafe: "FailsafeState"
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


def offboard_loss(v: Watched, mode: Mode, armed: bool) -> Trigger | None:
    """OFFBOARD without a setpoint within COM_OF_LOSS_T: COM_OBL_RC_ACT."""
    fs = v.failsafe
    if not fs.offboard_lost and mode is Mode.OFFBOARD and not v.setpoint_fresh():
        fs.offboard_lost = True
        return Trigger(4, "Failsafe: offboard setpoints lost", OFFBOARD_LOSS_ACTIONS.get(int(v.p["obl_act"]), A.HOLD))
    return None


def link_loss(v: Watched, mode: Mode, armed: bool) -> Trigger | None:
    """Armed, and no ground-station HEARTBEAT for COM_DL_LOSS_T after the first: NAV_DLL_ACT."""
    fs = v.failsafe
    if fs.gcs_heartbeat_t is None or fs.gcs_lost or not armed or v.t - fs.gcs_heartbeat_t <= v.p["dl_loss_t"]:
        return None
    action = LINK_LOSS_ACTIONS.get(int(v.p["dll_act"]), A.NONE)
    if action is A.NONE:
        return None
    fs.gcs_lost = True
    return Trigger(4, "Failsafe: data link lost", action)


def battery_level(v: Watched, mode: Mode, armed: bool) -> Trigger | None:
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
    if action is A.NONE or not armed:
        return Trigger(2, f"{what}, {'land now' if armed else 'disarmed'}", None)
    if mode is Mode.LAND or (action is A.RETURN and mode is Mode.RETURN):
        return Trigger(2, f"{what}, already {'landing' if mode is Mode.LAND else 'returning'}", None)
    return Trigger(2, what, action)


FENCE_MARGIN_M = 1.0
"""How far inside a limit (m; at most a quarter of the limit) the geofence holds the vehicle, caps
a return's altitude and re-arms: without it the estimate's noise at the boundary would fire the
action again and again."""


def fence_margin_m(limit_m: float) -> float:
    return min(FENCE_MARGIN_M, 0.25 * limit_m)


def fence_ceiling_m(p: Mapping[str, float]) -> float | None:
    """The highest altitude (m above home) a return may climb to under GF_MAX_VER_DIST (None: no limit),
    as PX4 caps RTL_RETURN_ALT at the fence."""
    ver_m = p["gf_max_ver"]
    return None if ver_m <= 0.0 else ver_m - fence_margin_m(ver_m)


def outside_fence(p: Mapping[str, float], est: np.ndarray) -> str | None:
    """Why the estimate (12,) is outside the geofence around home, or None (limits of 0 are off)."""
    hor_m, ver_m = p["gf_max_hor"], p["gf_max_ver"]
    dist_m = math.hypot(est[0], est[1])
    if hor_m > 0.0 and dist_m > hor_m:
        return f"Geofence: {dist_m:.1f} m from home, max {hor_m:g} m"
    if ver_m > 0.0 and est[2] > ver_m:
        return f"Geofence: {est[2]:.1f} m high, max {ver_m:g} m"
    return None


def geofence(v: Watched, mode: Mode, armed: bool) -> Trigger | None:
    """PX4's geofence around home: the estimate farther than GF_MAX_HOR_DIST horizontally or
    higher than GF_MAX_VER_DIST above home (0: that limit off), armed: GF_ACTION once per breach.
    The action's hold point and return altitude are kept inside the fence (Trigger.inside); it
    re-arms once the estimate is back inside by fence_margin_m."""
    fs, p = v.failsafe, v.p
    hor_m, ver_m = p["gf_max_hor"], p["gf_max_ver"]
    if (hor_m <= 0.0 and ver_m <= 0.0) or not armed:
        fs.fence_breached = False
        return None
    est = v.estimate
    what = outside_fence(p, est)
    if what is None:
        if fs.fence_breached and (hor_m <= 0.0 or math.hypot(est[0], est[1]) < hor_m - fence_margin_m(hor_m)) \
                and (ver_m <= 0.0 or est[2] < ver_m - fence_margin_m(ver_m)):
            fs.fence_breached = False
        return None
    if fs.fence_breached:
        return None
    fs.fence_breached = True
    action = GEOFENCE_ACTIONS.get(int(p["gf_action"]), A.NONE)
    if action is A.NONE:
        return None
    inside = (hor_m - fence_margin_m(hor_m) if hor_m > 0.0 else 0.0, fence_ceiling_m(p) or 0.0)
    return Trigger(4 if action is A.WARN else 2, what, None if action is A.WARN else action, inside)


DETECTORS: tuple[Callable[[Watched, Mode, bool], Trigger | None], ...] = (offboard_loss, link_loss, battery_level, geofence)
"""Every failsafe, in the order they are checked each period (not in PAPER)."""


def quiet(v: Watched, mode: Mode, armed: bool) -> bool:
    """True when every detector of DETECTORS would return None and change nothing this period
    (each one's first test, as written above, fails): Vehicle.prepare then calls none of them,
    which is most periods of most vehicles of a fleet. False does not mean one fires.
    tests/test_failsafe_quiet.py checks it against the detectors over random states."""
    fs = v.failsafe
    if mode is Mode.OFFBOARD and not fs.offboard_lost:
        return False  # offboard_loss
    if armed and fs.gcs_heartbeat_t is not None and not fs.gcs_lost:
        return False  # link_loss
    if v.battery_warning > fs.battery_announced:
        return False  # battery_level
    if fs.fence_breached or (armed and (v.p["gf_max_hor"] > 0.0 or v.p["gf_max_ver"] > 0.0)):
        return False  # geofence
    return True
