"""The mission protocol from the ground station's side, in raw pymavlink, for the proto tests.

`upload` answers every MISSION_REQUEST(_INT) the vehicle sends with the item it asks for (as
MISSION_ITEM_INT, or MISSION_ITEM with `float_items`), until the MISSION_ACK; `download` is
MISSION_REQUEST_LIST, then one request per item. Both work in lock-step and real time
(`Vehicle.until`), and return what the vehicle said so that tests can check every step.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from vehicle_client import Vehicle, geodetic_from_ned, mavlink

M = mavlink
REQUESTS = ("MISSION_REQUEST_INT", "MISSION_REQUEST")


class Item(NamedTuple):
    """A MISSION_ITEM_INT's fields (x, y degE7 in a global frame, m * 1e4 in a local one)."""

    command: int
    frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, math.nan)
    x: int = 0
    y: int = 0
    z: float = 0.0


def waypoint_ned(home, north: float, east: float, up: float, radius: float = 0.5, hold: float = 0.0,
                 yaw_deg: float = math.nan, command: int = M.MAV_CMD_NAV_WAYPOINT) -> Item:
    """A NAV item at local (north, east) m about home, up m above home (GLOBAL_RELATIVE_ALT_INT)."""
    lat, lon, _ = geodetic_from_ned(north, east, 0.0, home)
    return Item(command, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, (hold, radius, 0.0, yaw_deg),
                int(round(lat * 1e7)), int(round(lon * 1e7)), up)


def mission_item(v: Vehicle, seq: int, item: Item, float_items: bool = False):
    if float_items:
        frame = {M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 M.MAV_FRAME_GLOBAL_INT: M.MAV_FRAME_GLOBAL}.get(item.frame, item.frame)
        scale = 1e-7 if frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT) else 1e-4
        return v.mav.mission_item_encode(v.sysid, 1, seq, frame, item.command, int(seq == 0), 1, *item.params,
                                         item.x * scale, item.y * scale, item.z, M.MAV_MISSION_TYPE_MISSION)
    return v.mav.mission_item_int_encode(v.sysid, 1, seq, item.frame, item.command, int(seq == 0), 1, *item.params,
                                         item.x, item.y, item.z, M.MAV_MISSION_TYPE_MISSION)


def upload(v: Vehicle, items: list[Item], float_items: bool = False, timeout: float = 2.0,
           answer: int | None = None) -> tuple[object, list[str]]:
    """Upload items; returns (the MISSION_ACK, the request types the vehicle sent). With answer=k,
    only the first k requests are answered (the rest are left to time out)."""
    v.send(v.mav.mission_count_encode(v.sysid, 1, len(items), M.MAV_MISSION_TYPE_MISSION))
    requests: list[str] = []
    while True:
        r = v.until(lambda m: m.get_type() in REQUESTS + ("MISSION_ACK",), timeout, "MISSION_REQUEST or MISSION_ACK")
        if r.type == "MISSION_ACK":
            return r.msg, requests
        requests.append(r.type)
        if answer is not None and len(requests) > answer:
            continue
        v.send(mission_item(v, r.msg.seq, items[r.msg.seq], float_items))


def download(v: Vehicle, int_requests: bool = True, timeout: float = 2.0) -> list:
    """The vehicle's mission as it sends it: MISSION_ITEM_INT (or MISSION_ITEM) per item; closes with an ACK."""
    v.send(v.mav.mission_request_list_encode(v.sysid, 1, M.MAV_MISSION_TYPE_MISSION))
    count = v.until(lambda m: m.get_type() == "MISSION_COUNT", timeout, "MISSION_COUNT").msg.count
    kind = "MISSION_ITEM_INT" if int_requests else "MISSION_ITEM"
    got = []
    for seq in range(count):
        encode = v.mav.mission_request_int_encode if int_requests else v.mav.mission_request_encode
        v.send(encode(v.sysid, 1, seq, M.MAV_MISSION_TYPE_MISSION))
        got.append(v.until(lambda m, s=seq: m.get_type() == kind and m.seq == s, timeout, f"{kind} {seq}").msg)
    v.send(v.mav.mission_ack_encode(v.sysid, 1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION))
    return got


def start(v: Vehicle) -> int:
    """DO_SET_MODE AUTO.MISSION (as MAVSDK's start_mission and QGC's Start Mission); the ACK result."""
    from sitl.mav import protocol
    return v.set_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_MISSION)
