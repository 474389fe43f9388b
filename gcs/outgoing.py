"""Messages the ground station sends, as plain descriptions (no encoder, no socket).

The pilot decides what to send and returns these; gcs.link encodes them for the vehicle it talks to.
Keeping them as data lets the tests check what would be sent without a socket.
"""

from dataclasses import dataclass

from gcs.mav import mavlink
from gcs.missionfile import PlanItem
from gcs.model import Setpoint


POSITION_MASK_WITH_YAW = (
    mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
"""SET_POSITION_TARGET_LOCAL_NED type_mask for position + yaw: 2552, MAVSDK's set_position_ned."""
POSITION_MASK_NO_YAW = POSITION_MASK_WITH_YAW | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
"""type_mask for position only, yaw left to the vehicle: 3576."""


@dataclass(frozen=True, slots=True)
class GcsHeartbeat:
    """HEARTBEAT as a ground station (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID)."""


@dataclass(frozen=True, slots=True)
class CommandLong:
    command: int
    params: tuple[float, float, float, float, float, float, float]
    confirmation: int = 0


@dataclass(frozen=True, slots=True)
class PositionTarget:
    """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED carrying target (yaw NaN: ignored)."""

    time_boot_ms: int
    target: Setpoint


@dataclass(frozen=True, slots=True)
class ParamSet:
    name: str
    wire_value: float
    param_type: int


@dataclass(frozen=True, slots=True)
class ParamRequestList:
    pass


@dataclass(frozen=True, slots=True)
class MissionCount:
    """MISSION_COUNT for mission_type MISSION: starts an upload."""

    count: int


@dataclass(frozen=True, slots=True)
class MissionItem:
    """Item seq of the mission, as MISSION_ITEM_INT."""

    seq: int
    item: PlanItem


Outgoing = GcsHeartbeat | CommandLong | PositionTarget | ParamSet | ParamRequestList | MissionCount | MissionItem
