"""What the ground station knows about the mission, and the model handlers that keep it.

The vehicle's side of the protocol arrives here (MISSION_REQUEST(_INT), MISSION_ACK for our upload;
MISSION_CURRENT and MISSION_ITEM_REACHED as it flies). Each item reached is recorded with the
monitor's time and the miss distance: the estimate's distance (m, local NED) from the item's
position when the vehicle said so. Positions of the file's items become local NED through
gcs.geo and the vehicle's HOME_POSITION. Pure: no sockets, no clock.
"""

from dataclasses import dataclass, field
import math

from gcs.geo import geodetic_to_local_ned
from gcs.mav import mavlink
from gcs.missionfile import RELATIVE_FRAMES, PlanItem
from sitl.mav.protocol import GCS_SYSID

NAN = math.nan


@dataclass(frozen=True, slots=True)
class ItemReached:
    """seq reached at time_s (monitor clock), miss_m from the estimate (None: no position known)."""

    seq: int
    time_s: float
    miss_m: float | None


@dataclass(slots=True)
class MissionState:
    items: tuple[PlanItem, ...] = ()
    """The mission this ground station uploads (from --mission), empty without one."""
    upload: str = "none"
    """none, uploading, accepted, or why it failed."""
    requests: list[int] = field(default_factory=list)
    """Items (seq) asked for by the vehicle (MISSION_REQUEST or _INT) and not answered yet."""
    ack: int | None = None
    """The vehicle's MISSION_ACK to our upload (MAV_MISSION_RESULT), None before it."""
    current: int | None = None
    total: int | None = None
    mission_state: int | None = None
    reached: list[ItemReached] = field(default_factory=list)


def has_mission(mission: MissionState) -> bool:
    """We fly a mission of our own, or the vehicle reports one (MISSION_CURRENT.total, UINT16_MAX: none)."""
    return bool(mission.items) or mission.total not in (None, 0, 0xFFFF)


def item_ned(item: PlanItem, home) -> tuple[float, float, float] | None:
    """Local NED (m) of an item's position; None without one (or without home for a global item)."""
    if item.command not in POSITIONAL:
        return None
    if item.is_global:
        if home is None or not all(math.isfinite(v) for v in (item.x, item.y, item.z)):
            return None
        alt_m = home.alt_m + item.z if item.frame in RELATIVE_FRAMES else item.z
        return geodetic_to_local_ned(item.x, item.y, alt_m, home)
    if item.frame == mavlink.MAV_FRAME_LOCAL_NED:
        return (item.x, item.y, item.z)
    return None


POSITIONAL = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_TAKEOFF,
              mavlink.MAV_CMD_NAV_LAND)


def distance_to(state, seq: int | None) -> float | None:
    """The estimate's distance (m) from item seq of our mission (horizontal for a takeoff's altitude
    only, vertical ignored for a landing), None when unknown."""
    mission = state.mission
    if seq is None or not 0 <= seq < len(mission.items):
        return None
    item = mission.items[seq]
    target = item_ned(item, state.home)
    here = state.estimate[0:3]
    if target is None or not all(math.isfinite(v) for v in here):
        return None
    if item.command == mavlink.MAV_CMD_NAV_TAKEOFF:
        return abs(here[2] - target[2])
    if item.command == mavlink.MAV_CMD_NAV_LAND:
        return math.hypot(here[0] - target[0], here[1] - target[1])
    return math.dist(here, target)


def _ours(msg) -> bool:
    return msg.target_system in (0, GCS_SYSID) and getattr(msg, "mission_type", 0) == mavlink.MAV_MISSION_TYPE_MISSION


def mission_request(state, msg, now_s) -> None:
    if _ours(msg):
        state.mission.requests.append(msg.seq)


def mission_ack(state, msg, now_s) -> None:
    if _ours(msg) and state.mission.upload == "uploading":
        state.mission.ack = msg.type


def mission_current(state, msg, now_s) -> None:
    mission = state.mission
    mission.current, mission.total = msg.seq, msg.total
    mission.mission_state = getattr(msg, "mission_state", None)


def mission_item_reached(state, msg, now_s) -> None:
    reached = state.mission.reached
    if reached and reached[-1].seq == msg.seq:
        return  # PX4 repeats the last one with every MISSION_CURRENT
    reached.append(ItemReached(msg.seq, now_s, distance_to(state, msg.seq)))


HANDLERS = {
    "MISSION_REQUEST_INT": mission_request,
    "MISSION_REQUEST": mission_request,
    "MISSION_ACK": mission_ack,
    "MISSION_CURRENT": mission_current,
    "MISSION_ITEM_REACHED": mission_item_reached,
}
"""Message type -> handler(state, msg, now_s), merged into gcs.model.HANDLERS."""
