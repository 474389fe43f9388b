"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED, read axis by axis as PX4 reads it.

type_mask: bits 0-2 ignore x, y, z position; 3-5 ignore vx, vy, vz; 6-8 ignore accelerations;
9 force; 10 ignore yaw; 11 ignore yaw rate. Each axis is taken on its own (xy position with a z
velocity, as MAVROS sends, is fine). Frames:

- LOCAL_NED (1): positions about home, velocities in NED;
- LOCAL_OFFSET_NED (7): positions offset from the current estimate, velocities in NED;
- BODY_NED (8): positions as LOCAL_NED, velocities in the heading frame (forward, right, down);
- BODY_OFFSET_NED (9): positions offset from the current estimate in the heading frame,
  velocities in the heading frame.

What is still not supported (other frames, acceleration or force setpoints without a position
or velocity on that axis) and every invalid value is refused with one STATUSTEXT per cause per
second; the last valid setpoint is kept, and only valid setpoints count as proof of life.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from sitl import frames
from sitl.mav.context import BadValue
from sitl.mav.mavlink import mavlink
from sitl.mav.wireframes import SETPOINT_LIMIT_M
from sitl.flight.types import Setpoint

if TYPE_CHECKING:
    from sitl.mav.context import Context

M = mavlink
VELOCITY_LIMIT_M_S = 20.0
"""|vn|, |ve|, |vd| of a velocity setpoint (m/s)."""
POS_BITS = (M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
            M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
VEL_BITS = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE, M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
            M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
ACC_BITS = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE, M.POSITION_TARGET_TYPEMASK_AY_IGNORE,
            M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
OFFSET_FRAMES = (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_OFFSET_NED)
HEADING_VELOCITY_FRAMES = (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)
FRAMES = (M.MAV_FRAME_LOCAL_NED,) + OFFSET_FRAMES + (M.MAV_FRAME_BODY_NED,)


class Unsupported(Exception):
    """A setpoint form this vehicle does not follow; the message says which."""


def _given(mask: int, bits: tuple[int, ...]) -> tuple[bool, ...]:
    return tuple(not mask & b for b in bits)


def _vector(values, given, what: str, limit: float, unit: str) -> np.ndarray:
    """The given components as floats, NaN where not given; BadValue if one is not finite or too large."""
    out = np.full(3, np.nan)
    for i, (value, use) in enumerate(zip(values, given)):
        if not use:
            continue
        if not math.isfinite(value):
            raise BadValue(f"Setpoint rejected: {what} not finite")
        if abs(value) > limit:
            raise BadValue(f"Setpoint rejected: |{what}| > {limit:g} {unit}")
        out[i] = value
    return out


def _heading_pair(v: np.ndarray, what: str) -> None:
    if np.isnan(v[0]) != np.isnan(v[1]):
        raise Unsupported(f"Setpoint rejected: heading-frame {what} needs both forward and right")


def decode(ctx: "Context", msg) -> Setpoint:
    """The setpoint in the paper frame (NaN per axis not given); BadValue / Unsupported why not."""
    mask, frame = msg.type_mask, msg.coordinate_frame
    if frame not in FRAMES:
        raise Unsupported(f"Setpoint rejected: frame {frame} not supported (1, 7, 8, 9 are)")
    if mask & M.POSITION_TARGET_TYPEMASK_FORCE_SET:
        raise Unsupported("Setpoint rejected: force setpoints not supported")
    pos_given, vel_given, acc_given = _given(mask, POS_BITS), _given(mask, VEL_BITS), _given(mask, ACC_BITS)
    if any(a and not (p or v) for a, p, v in zip(acc_given, pos_given, vel_given)):
        raise Unsupported("Setpoint rejected: acceleration-only axes not supported")
    pos = _vector((msg.x, msg.y, msg.z), pos_given, "pos", SETPOINT_LIMIT_M, "m")
    vel = _vector((msg.vx, msg.vy, msg.vz), vel_given, "vel", VELOCITY_LIMIT_M_S, "m/s")
    here = frames.pos_ned_m(ctx.v.estimate)
    yaw_now = float(frames.euler_ned_frd_rad(ctx.v.estimate)[2])
    if frame == M.MAV_FRAME_BODY_OFFSET_NED:
        _heading_pair(pos, "position")
        pos = np.array(frames.ned_from_heading_frame(pos[0], pos[1], pos[2], yaw_now))
    if frame in HEADING_VELOCITY_FRAMES:
        _heading_pair(vel, "velocity")
        vel = np.array(frames.ned_from_heading_frame(vel[0], vel[1], vel[2], yaw_now))
    if frame in OFFSET_FRAMES:
        pos = pos + here
    if np.nanmax(np.abs(pos), initial=0.0) > SETPOINT_LIMIT_M:
        raise BadValue(f"Setpoint rejected: |pos| > {SETPOINT_LIMIT_M:g} m")
    if pos[2] > 0.0:
        raise BadValue("Setpoint rejected: below ground (down > 0)")
    psi = psi_rate = None
    if not mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE:
        if not math.isfinite(msg.yaw):
            raise BadValue("Setpoint rejected: yaw not finite")
        psi = float(frames.unwrap_yaw_near(frames.yaw_paper_from_ned(msg.yaw), ctx.v.estimate[5]))
    elif not mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE:
        if not math.isfinite(msg.yaw_rate):
            raise BadValue("Setpoint rejected: yaw rate not finite")
        psi_rate = frames.yaw_rate_paper_from_ned(float(msg.yaw_rate))
    if np.all(np.isnan(pos)) and np.all(np.isnan(vel)) and psi is None and psi_rate is None:
        raise BadValue("Setpoint rejected: neither position nor velocity")
    pos_paper = frames.dof_pos_from_ned(pos[0], pos[1], pos[2], 0.0)[0:3]
    vel_paper = frames.vel_paper_from_ned(vel[0], vel[1], vel[2])
    return Setpoint(np.asarray(pos_paper, dtype=float), np.asarray(vel_paper, dtype=float), psi, psi_rate)


def on_set_position_target_local_ned(ctx: "Context", endpoint, msg) -> None:
    try:
        sp = decode(ctx, msg)
    except (BadValue, Unsupported) as why:
        ctx.v.notice(f"setpoint: {why}", 4, str(why))
        return
    ctx.v.setpoint(sp)


HANDLERS = {"SET_POSITION_TARGET_LOCAL_NED": on_set_position_target_local_ned}
"""Message type -> handler(ctx, endpoint, msg)."""
