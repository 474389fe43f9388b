"""Position control: the controller's reference (sitl.smc.Reference, paper frame) for a period,
from the previous reference and the target the navigator set, as PX4's position controller
moves its setpoint at most at the configured speeds.

`toward` and `offboard` are pure functions. `PositionControl` keeps the reference and hands back
the same object while nothing changes (a fleet copies a reference into its rows only when it is a
new object): one call per vehicle per period, on Python floats (the same IEEE operations as
numpy's, a fraction of the overhead).
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from sitl import smc
from sitl.flight.types import (CLIMB_SPEED_M_S, MISSION_DECEL_M_S2, MISSION_MIN_SPEED_M_S, Setpoint,
                               Target)

_ZEROS6 = [0.0] * 6


def toward(prev_pos: list[float], target: Target, brake: bool, landing: bool,
           p: Mapping[str, float]) -> tuple[list[float], list[float]]:
    """(position (6,), velocity (6,)) of the reference one period T = p["dt"] on from prev_pos
    toward target: horizontally at most target.speed_m_s (braking toward a mission item when
    `brake`: v <= sqrt(2 a d)), vertically at most CLIMB_SPEED_M_S up and the larger of it and
    MPC_LAND_SPEED down (only MPC_LAND_SPEED when `landing`). m, m/s, rad."""
    T = p["dt"]
    px, py, pz = prev_pos[0:3]
    tx, ty, tz = target.pos_m.tolist()
    sx, sy, sz = tx - px, ty - py, tz - pz
    horiz = math.hypot(sx, sy)
    speed = target.speed_m_s
    if brake:
        speed = min(speed, max(MISSION_MIN_SPEED_M_S, math.sqrt(2.0 * MISSION_DECEL_M_S2 * horiz)))
    limit = speed * T
    if horiz > limit:
        sx, sy = sx * (limit / horiz), sy * (limit / horiz)
    sz = min(max(sz, -max(CLIMB_SPEED_M_S, p["land_speed"]) * T), CLIMB_SPEED_M_S * T)
    if landing:
        sz = max(sz, -p["land_speed"] * T)
    return [px + sx, py + sy, pz + sz, 0.0, 0.0, target.psi_rad], [sx / T, sy / T, sz / T, 0.0, 0.0, 0.0]


def offboard(prev: smc.Reference, sp: Setpoint, p: Mapping[str, float]) -> tuple[smc.Reference, Target]:
    """The reference following an offboard setpoint for one period, each axis at most at
    MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP / MPC_Z_VEL_MAX_DN, and the target it implies."""
    T = p["dt"]
    has_pos, has_vel = np.isfinite(sp.pos_m), np.isfinite(sp.vel_m_s)
    vel = np.where(has_vel, sp.vel_m_s, 0.0)
    wanted = np.where(has_pos, sp.pos_m, prev.pos[0:3] + vel * T)
    raw = wanted - prev.pos[0:3]
    step = raw.copy()
    horiz = math.hypot(step[0], step[1])
    limit = p["xy_vel_max"] * T
    if horiz > limit:
        step[0:2] *= limit / horiz
    step[2] = np.clip(step[2], -p["z_vel_max_dn"] * T, p["z_vel_max_up"] * T)
    pos = prev.pos[0:3] + step
    ff = np.where(step != raw, step / T, vel)  # feed-forward: the setpoint's, or the limit's
    psi, psi_rate = prev.pos[5], 0.0
    if sp.psi_rad is not None:
        psi = sp.psi_rad
    elif sp.psi_rate_rad_s is not None:
        psi, psi_rate = prev.pos[5] + sp.psi_rate_rad_s * T, sp.psi_rate_rad_s
    goal = np.array([pos[0], pos[1], pos[2], 0.0, 0.0, psi])
    rates = np.array([ff[0], ff[1], ff[2], 0.0, 0.0, psi_rate])
    return smc.Reference(goal, rates, np.zeros(6)), Target(pos, float(psi))


class PositionControl:
    """The reference of one vehicle (`ref`), moved once per period by `update`."""

    def __init__(self):
        self._ref = smc.hold(np.zeros(6))
        self._rows: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], object] | None = None
        """Set by idle_in_rows: the reference is the one in these rows (pos, vel, acc (6,) views
        of a fleet's reference rows) of that fleet, built as an object only when read (again
        after the fleet's next step)."""
        self._rows_k = -1
        """The fleet's k when _ref was built from the rows."""
        self._built: tuple[list[float], list[float], smc.Reference] | None = None
        """(pos, vel, the reference) that _from built last."""
        self._settled: tuple[Target, smc.Reference, object] | None = None
        """(target, reference, mode) where the reference stopped changing: nothing to compute."""

    @property
    def ref(self) -> smc.Reference:
        """This period's reference (the same object while it does not change)."""
        if self._rows is not None and self._rows[1].k != self._rows_k:
            (pos, vel, acc), fleet = self._rows
            self._rows_k = fleet.k
            self._ref = smc.Reference(pos.copy(), vel.copy(), acc.copy())
            self._built = (pos.tolist(), vel.tolist(), self._ref)  # as idle's _from would have left it
        return self._ref

    @ref.setter
    def ref(self, ref: smc.Reference) -> None:
        self._rows = None
        self._ref = ref

    def idle(self, xh: np.ndarray) -> smc.Reference:
        """Disarmed: the reference sits on the estimate (position and heading), at rest."""
        (x, _), (y, _), (z, _), _, _, (psi, _) = xh.tolist()
        self.ref = self._from([x, y, z, 0.0, 0.0, psi], _ZEROS6)
        return self.ref

    def idle_in_rows(self, rows: tuple[np.ndarray, np.ndarray, np.ndarray], fleet) -> None:
        """idle() for a vehicle of a fleet (a sitl.flight.rows.Fleet): the fleet writes the same
        reference (the estimate's position and heading, at rest) into `rows` for all its idle
        vehicles at once at every step (Fleet._idle) until the reference is set again, and `ref`
        builds the object from them when it is read."""
        self._rows, self._rows_k = (rows, fleet), -1

    def follow(self, sp: Setpoint, p: Mapping[str, float]) -> Target:
        """OFFBOARD: the reference follows the setpoint; returns the target it implies."""
        self.ref, target = offboard(self.ref, sp, p)
        return target

    def update(self, target: Target, mode: object, brake: bool, landing: bool,
               p: Mapping[str, float]) -> smc.Reference:
        """The reference moved toward target (see `toward`); the same object at the target."""
        settled = self._settled
        if settled is not None and settled[0] is target and settled[1] is self.ref and settled[2] is mode:
            return self.ref
        ref = self._from(*toward(self.ref.pos[0:3].tolist(), target, brake, landing, p))
        self._settled = (target, ref, mode) if ref is self.ref else None
        self.ref = ref
        return ref

    def _from(self, pos: list[float], vel: list[float]) -> smc.Reference:
        """smc.Reference(pos, vel, 0), or the current reference when it already is that."""
        built = self._built
        if built is not None and built[2] is self.ref and built[0] == pos and built[1] == vel:
            return self.ref
        ref = smc.Reference(np.array(pos), np.array(vel), np.zeros(6))
        self._built = (pos, vel, ref)
        return ref
