"""Mission files: QGroundControl's `.plan` JSON and the QGC WPL 110 text format, read and checked.

Pure: text in, a tuple of `PlanItem`s out, or actions.InputError naming the file, the item and what
is wrong. Positions are as the file gives them: latitude, longitude (deg) and altitude (m; above
home in the relative frames, AMSL in the absolute ones) in global frames; north, east, down (m) in
MAV_FRAME_LOCAL_NED. Only simple items (QGC "SimpleItem") are read; a survey or other complex item
is refused by name, as is anything that is not a mission (geofence and rally are ignored: the
vehicle has none).

QGC WPL 110: a first line `QGC WPL 110`, then one item per line, tab (or space) separated:
`seq current frame command p1 p2 p3 p4 x/lat y/lon z/alt autocontinue`.
"""

from dataclasses import dataclass
import json
import math

from gcs.actions import InputError
from gcs.mav import mavlink

WPL_HEADER = "QGC WPL 110"
WPL_FIELDS = 12
MAX_ITEMS = 1000
GLOBAL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_INT,
                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
RELATIVE_FRAMES = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
INT_FRAME = {mavlink.MAV_FRAME_GLOBAL: mavlink.MAV_FRAME_GLOBAL_INT,
             mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
             mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}
"""A float global frame -> the frame MISSION_ITEM_INT carries it in (x, y in degE7)."""
LOCAL_SCALE = 1e4
"""MISSION_ITEM_INT x / y in a local frame: metres * 1e4."""


@dataclass(frozen=True, slots=True)
class PlanItem:
    """One mission item as the file has it. params: p1..p4 (NaN where the file has none)."""

    command: int
    frame: int
    params: tuple[float, float, float, float]
    x: float
    y: float
    z: float
    autocontinue: int = 1

    @property
    def is_global(self) -> bool:
        return self.frame in GLOBAL_FRAMES

    def wire(self) -> tuple[int, int, int, float]:
        """(frame, x, y, z) for MISSION_ITEM_INT: degE7 in a global frame, m * 1e4 in a local one."""
        if self.is_global:
            return INT_FRAME.get(self.frame, self.frame), _int(self.x * 1e7), _int(self.y * 1e7), self.z
        if self.frame == mavlink.MAV_FRAME_LOCAL_NED:
            return self.frame, _int(self.x * LOCAL_SCALE), _int(self.y * LOCAL_SCALE), self.z
        return self.frame, _int(self.x), _int(self.y), self.z


def _int(value: float) -> int:
    return int(round(value)) if math.isfinite(value) and abs(value) < 2 ** 31 else 0


def _number(value, where: str) -> float:
    if value is None:
        return math.nan
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {value!r} is not a number") from None
    if math.isinf(number):
        raise InputError(f"{where}: {value!r} is not finite")
    return number


def _checked(item: PlanItem, where: str) -> PlanItem:
    if item.is_global and item.command in POSITION_COMMANDS:
        if not -90.0 <= item.x <= 90.0:
            raise InputError(f"{where}: latitude {item.x:g} outside [-90, 90]")
        if not -180.0 <= item.y <= 180.0:
            raise InputError(f"{where}: longitude {item.y:g} outside [-180, 180]")
    return item


POSITION_COMMANDS = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LAND,
                     mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LOITER_UNLIM)


def parse_plan_json(text: str, name: str) -> tuple[PlanItem, ...]:
    """QGroundControl's .plan (fileType "Plan"): mission.items, simple items only."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as error:
        raise InputError(f"{name}: not JSON ({error.msg} at line {error.lineno})") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan" or not isinstance(doc.get("mission"), dict):
        raise InputError(f"{name}: not a QGroundControl plan (fileType \"Plan\" with a \"mission\")")
    raw = doc["mission"].get("items")
    if not isinstance(raw, list):
        raise InputError(f"{name}: mission.items is not a list")
    items = []
    for i, entry in enumerate(raw):
        where = f"{name}: item {i}"
        if not isinstance(entry, dict):
            raise InputError(f"{where}: not an object")
        if entry.get("type") != "SimpleItem":
            raise InputError(f"{where}: {entry.get('complexItemType') or entry.get('type')!r} items are not "
                             f"supported (only SimpleItem)")
        params = entry.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise InputError(f"{where}: params must be a list of 7")
        try:
            command, frame = int(entry["command"]), int(entry.get("frame", mavlink.MAV_FRAME_MISSION))
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{where}: command and frame must be integers") from None
        p = [_number(v, f"{where} param{k + 1}") for k, v in enumerate(params)]
        items.append(_checked(PlanItem(command, frame, (p[0], p[1], p[2], p[3]), p[4], p[5], p[6],
                                       int(bool(entry.get("autoContinue", True)))), where))
    return _bounded(items, name)


def parse_wpl(text: str, name: str) -> tuple[PlanItem, ...]:
    """The QGC WPL 110 text format (MAVProxy's `wp save`, Mission Planner's .waypoints)."""
    lines = [line.strip() for line in text.splitlines()]
    lines = [line for line in lines if line and not line.startswith("#")]
    if not lines or not lines[0].startswith(WPL_HEADER):
        raise InputError(f"{name}: the first line must be '{WPL_HEADER}'")
    items = []
    for number, line in enumerate(lines[1:], start=2):
        fields = line.split()
        where = f"{name}: line {number}"
        if len(fields) != WPL_FIELDS:
            raise InputError(f"{where}: {len(fields)} fields, expected {WPL_FIELDS} "
                             "(seq current frame command p1 p2 p3 p4 x y z autocontinue)")
        try:
            seq, _, frame, command = (int(f) for f in fields[0:4])
            autocontinue = int(fields[11])
        except ValueError:
            raise InputError(f"{where}: seq, current, frame, command and autocontinue must be integers") from None
        if seq != len(items):
            raise InputError(f"{where}: item number {seq}, expected {len(items)}")
        p = [_number(v, f"{where} field {k + 5}") for k, v in enumerate(fields[4:11])]
        items.append(_checked(PlanItem(command, frame, (p[0], p[1], p[2], p[3]), p[4], p[5], p[6], autocontinue),
                              where))
    return _bounded(items, name)


def _bounded(items: list[PlanItem], name: str) -> tuple[PlanItem, ...]:
    if not items:
        raise InputError(f"{name}: the mission has no items")
    if len(items) > MAX_ITEMS:
        raise InputError(f"{name}: {len(items)} items, at most {MAX_ITEMS}")
    return tuple(items)


def parse_mission(text: str, name: str) -> tuple[PlanItem, ...]:
    """A .plan (JSON) or QGC WPL 110 file, told apart by its first character."""
    if text.lstrip().startswith("{"):
        return parse_plan_json(text, name)
    return parse_wpl(text, name)
