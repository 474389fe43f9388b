"""A mission in the paper's frame, and the executor that flies it (no wire code, no clock).

A `Plan` is a checked tuple of `Item`s: positions in the paper frame (x North, y West, z Up about
home; m), headings as the paper's psi (rad, about Up), times in s, speeds in m/s. The wire layer
(sitl/mav/mission.py) builds it from MAVLink mission items through sitl/frames.py.

The `Executor` walks a plan as PX4's navigator does for a multicopter: a NAV item is *reached*
when the estimate is within its horizontal acceptance radius and within the vertical radius
(NAV_MC_ALT_RAD) of it and its hold time has passed; DO_CHANGE_SPEED takes effect and counts as
reached at once; DO_JUMP moves the current item (at most `repeat` times) and is not reported as
reached. Started on the ground with a first NAV item that is not a takeoff, it first climbs
straight up to max(MIS_TAKEOFF_ALT, the item's altitude), as PX4 does. The vehicle asks it every
period for a `Guidance` (where to fly, how fast, or to land / return) and reports touchdown.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np

MAX_DO_ITEMS_PER_PERIOD = 64
"""Items without a position (DO_CHANGE_SPEED, DO_JUMP) handled in one period at most; the rest wait
for the next period, so that a jump loop cannot stall the vehicle."""


class Kind(enum.Enum):
    """What a mission item does (the MAV_CMD it came from)."""

    WAYPOINT = "NAV_WAYPOINT"
    TAKEOFF = "NAV_TAKEOFF"
    LAND = "NAV_LAND"
    RETURN = "NAV_RETURN_TO_LAUNCH"
    LOITER_TIME = "NAV_LOITER_TIME"
    CHANGE_SPEED = "DO_CHANGE_SPEED"
    JUMP = "DO_JUMP"


POSITIONAL = (Kind.WAYPOINT, Kind.TAKEOFF, Kind.LAND, Kind.LOITER_TIME)


class Item(NamedTuple):
    """One mission item in the paper frame.

    pos_m: (3,) target (m, paper frame); for TAKEOFF only z counts, for LAND only x, y; None for
    items without a position (RETURN, CHANGE_SPEED, JUMP) and for a TAKEOFF / LAND "here".
    psi_rad: heading to hold there (paper psi, rad), None to keep the current heading.
    radius_m: horizontal acceptance radius (m), None for NAV_ACC_RAD.
    hold_s: time to stay once inside the radius (s).
    speed_m_s: CHANGE_SPEED's horizontal speed (m/s), None for no change.
    jump_to, repeat: JUMP's target index and how many times it jumps.
    """

    kind: Kind
    pos_m: np.ndarray | None = None
    psi_rad: float | None = None
    radius_m: float | None = None
    hold_s: float = 0.0
    speed_m_s: float | None = None
    jump_to: int = 0
    repeat: int = 0


class PlanError(ValueError):
    """A plan that cannot be flown; index is the offending item."""

    def __init__(self, index: int, text: str):
        super().__init__(text)
        self.index = index


class Plan(NamedTuple):
    items: tuple[Item, ...]
    current: int = 0
    """The item to start from (the one an upload marked current, else 0)."""


def check_plan(items: list[Item] | tuple[Item, ...], current: int = 0) -> Plan:
    """The items as a Plan, or PlanError for a DO_JUMP to nowhere or to itself."""
    items = tuple(items)
    for i, item in enumerate(items):
        if item.kind is Kind.JUMP:
            if not 0 <= item.jump_to < len(items) or item.jump_to == i:
                raise PlanError(i, f"Mission item {i}: DO_JUMP target {item.jump_to} invalid")
            if item.repeat < 0:
                raise PlanError(i, f"Mission item {i}: DO_JUMP repeat {item.repeat} < 0")
    return Plan(items, current if 0 <= current < len(items) else 0)


class State(enum.Enum):
    """MISSION_CURRENT.mission_state as PX4 reports it."""

    NO_MISSION = "no mission"
    NOT_STARTED = "not started"
    ACTIVE = "active"
    COMPLETE = "complete"


class Action(enum.Enum):
    """What the vehicle should do this period."""

    FLY = "fly"
    LAND = "land"
    RETURN = "return"
    HOLD = "hold"


class Guidance(NamedTuple):
    """Where the executor wants the vehicle: target (3,) paper frame (m), heading (rad), the
    horizontal speed of the reference (m/s) and the action."""

    pos_m: np.ndarray
    psi_rad: float
    speed_m_s: float
    action: Action


class Reached(NamedTuple):
    """One item reached: index, simulated time (s), distance from the estimate to the item's
    position (m; None for an item without a position)."""

    seq: int
    t_s: float
    miss_m: float | None


class Limits(NamedTuple):
    """The parameters the executor reads (m, m, m, m/s)."""

    acc_rad_m: float
    alt_rad_m: float
    takeoff_alt_m: float
    cruise_m_s: float


class Executor:
    """Flies a Plan; survives mode changes (resume() picks up at the current item)."""

    def __init__(self, plan: Plan | None = None):
        self.plan = plan if plan is not None else Plan(())
        self.current = self.plan.current
        self.state = State.NOT_STARTED if self.plan.items else State.NO_MISSION
        self.reached: list[Reached] = []
        """Every item reached since the plan was loaded, in order (the wire layer reads the last)."""
        self._jumps = [0] * len(self.plan.items)
        self._speed_m_s: float | None = None
        self._inside_since: float | None = None
        self._climb_to: float | None = None
        self._last = Guidance(np.zeros(3), 0.0, 0.0, Action.HOLD)

    @property
    def count(self) -> int:
        return len(self.plan.items)

    def set_current(self, seq: int) -> None:
        """MAV_CMD_DO_SET_MISSION_CURRENT: continue from item seq (ValueError if out of range)."""
        if not 0 <= seq < self.count:
            raise ValueError(f"Mission item {seq} not in the mission (0..{self.count - 1})")
        self.current = seq
        self._inside_since = None
        self._climb_to = None
        if self.state is State.COMPLETE:
            self.state = State.ACTIVE if self.reached else State.NOT_STARTED

    def resume(self, here_m: np.ndarray, psi_rad: float, on_ground: bool, lim: Limits) -> None:
        """The vehicle (re)enters the mission at here_m (paper frame): a finished mission restarts
        from item 0; on the ground before a NAV item that is not a takeoff, climb first."""
        if self.state is State.COMPLETE:
            self.current = 0
            self._jumps = [0] * self.count
            self.state = State.NOT_STARTED
        self._inside_since = None
        self._climb_to = None
        self._last = Guidance(np.array(here_m, dtype=float), psi_rad, self._cruise(lim), Action.FLY)
        nxt = self._next_nav(self.current)
        if on_ground and nxt is not None and self.plan.items[nxt].kind not in (Kind.TAKEOFF, Kind.LAND):
            target = self.plan.items[nxt].pos_m
            self._climb_to = max(lim.takeoff_alt_m, float(target[2]) if target is not None else 0.0)

    def update(self, t_s: float, est_m: np.ndarray, psi_rad: float, lim: Limits) -> Guidance:
        """One period: est_m (3,) the estimated position (paper frame), psi_rad the estimated
        heading. Advances past reached items and returns where to fly."""
        if self.state in (State.NO_MISSION, State.COMPLETE):
            return self._last._replace(action=Action.HOLD)
        self.state = State.ACTIVE
        if self._climb_to is not None:
            if abs(est_m[2] - self._climb_to) < lim.alt_rad_m:
                self._climb_to = None
            else:
                return self._guide(np.array([self._last.pos_m[0], self._last.pos_m[1], self._climb_to]),
                                   self._last.psi_rad, lim)
        for _ in range(MAX_DO_ITEMS_PER_PERIOD):
            item = self.plan.items[self.current]
            if item.kind is Kind.CHANGE_SPEED:
                if item.speed_m_s is not None:
                    self._speed_m_s = item.speed_m_s
                self._advance(t_s, None)
            elif item.kind is Kind.JUMP:
                if self._jumps[self.current] < item.repeat:
                    self._jumps[self.current] += 1
                    self.current = item.jump_to
                else:
                    self._move_on()
            elif item.kind is Kind.RETURN:
                self._advance(t_s, None)
                self.state = State.COMPLETE
                return self._last._replace(action=Action.RETURN)
            else:
                return self._nav(item, t_s, est_m, psi_rad, lim)
            if self.state is State.COMPLETE:
                return self._last._replace(action=Action.HOLD)
        return self._last

    def touched_down(self, t_s: float, est_m: np.ndarray) -> None:
        """The vehicle landed (and disarmed) on a LAND item: it is reached; the mission goes on
        (usually it is complete)."""
        item = self.plan.items[self.current] if self.count else None
        if item is not None and item.kind is Kind.LAND and self.state is State.ACTIVE:
            self._advance(t_s, self._miss(item, est_m))

    # ----- inside ----------------------------------------------------------------------------------
    def _cruise(self, lim: Limits) -> float:
        return self._speed_m_s if self._speed_m_s is not None else lim.cruise_m_s

    def _guide(self, pos: np.ndarray, psi: float, lim: Limits, action: Action = Action.FLY) -> Guidance:
        self._last = Guidance(pos, psi, self._cruise(lim), action)
        return self._last

    def _target(self, item: Item, est_m: np.ndarray) -> np.ndarray:
        prev = self._last.pos_m
        if item.kind is Kind.TAKEOFF:
            z = item.pos_m[2] if item.pos_m is not None else 0.0
            return np.array([prev[0], prev[1], z])
        if item.kind is Kind.LAND:
            xy = item.pos_m[0:2] if item.pos_m is not None else prev[0:2]
            return np.array([xy[0], xy[1], prev[2]])
        return np.array(item.pos_m, dtype=float)

    def _nav(self, item: Item, t_s: float, est_m: np.ndarray, psi_now: float, lim: Limits) -> Guidance:
        target = self._target(item, est_m)
        psi = self._last.psi_rad  # keep the heading, or turn the short way to the item's
        if item.psi_rad is not None:
            psi = psi_now + math.remainder(item.psi_rad - psi_now, 2.0 * math.pi)
        radius = item.radius_m if item.radius_m is not None else lim.acc_rad_m
        horiz = math.hypot(est_m[0] - target[0], est_m[1] - target[1])
        vert = abs(est_m[2] - target[2])
        if item.kind is Kind.TAKEOFF:
            horiz = 0.0
        if item.kind is Kind.LAND:
            if horiz <= radius:
                return self._guide(np.array([target[0], target[1], -0.2]), psi, lim, Action.LAND)
            return self._guide(target, psi, lim)
        if horiz <= radius and vert <= lim.alt_rad_m:
            if self._inside_since is None:
                self._inside_since = t_s
            if t_s - self._inside_since >= item.hold_s - 1e-9:
                guidance = self._guide(target, psi, lim)
                self._advance(t_s, self._miss(item, est_m))
                return guidance
        return self._guide(target, psi, lim)

    @staticmethod
    def _miss(item: Item, est_m: np.ndarray) -> float | None:
        if item.pos_m is None:
            return None
        if item.kind is Kind.TAKEOFF:
            return float(abs(est_m[2] - item.pos_m[2]))
        if item.kind is Kind.LAND:
            return float(math.hypot(est_m[0] - item.pos_m[0], est_m[1] - item.pos_m[1]))
        return float(np.linalg.norm(est_m - item.pos_m))

    def _advance(self, t_s: float, miss_m: float | None) -> None:
        self.reached.append(Reached(self.current, t_s, miss_m))
        self._move_on()

    def _move_on(self) -> None:
        self._inside_since = None
        if self.current + 1 >= self.count:
            self.state = State.COMPLETE
        else:
            self.current += 1

    def _next_nav(self, start: int) -> int | None:
        for i in range(start, self.count):
            if self.plan.items[i].kind in POSITIONAL:
                return i
        return None
