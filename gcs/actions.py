"""What a user can ask for, parsed and checked from text, before anything is sent.

Pure. The command line typed after ':' and the command-line flags (--goto, --param) go through the
same checks, so a typo or an out-of-range value is explained the same way and nothing is sent.
Goto coordinates are local NED metres; yaw is in degrees (as MAVSDK's PositionNedYaw.yaw_deg).
"""

from dataclasses import dataclass
import math
import re


class InputError(ValueError):
    """Input that cannot become an action; the message says why and what is allowed."""


HORIZONTAL_LIMIT_M = 1000.0
"""|north|, |east| of a goto (m from the local origin)."""
DOWN_MIN_M = -500.0
"""Highest goto (down is negative up, m)."""
DOWN_MAX_M = 0.0
"""Lowest goto: the local origin's level (m)."""
YAW_LIMIT_DEG = 360.0
TAKEOFF_MIN_M = 0.1
TAKEOFF_MAX_M = 500.0
PARAM_NAME_RE = re.compile(r"^[A-Za-z0-9_]{1,16}$")


@dataclass(frozen=True, slots=True)
class Arm:
    label = "ARM"


@dataclass(frozen=True, slots=True)
class Disarm:
    label = "DISARM"


@dataclass(frozen=True, slots=True)
class Takeoff:
    """Take off to altitude_m above home, or to the vehicle's default altitude when None."""

    altitude_m: float | None = None
    label = "TAKEOFF"


@dataclass(frozen=True, slots=True)
class Land:
    label = "LAND"


@dataclass(frozen=True, slots=True)
class Hold:
    label = "HOLD"


@dataclass(frozen=True, slots=True)
class Return:
    label = "RETURN"


@dataclass(frozen=True, slots=True)
class FlyMission:
    """Upload items (gcs.missionfile.PlanItem), then arm and switch to AUTO.MISSION."""

    items: tuple
    label = "MISSION"


@dataclass(frozen=True, slots=True)
class Goto:
    """Fly in offboard to a local NED point (m); yaw_deg None keeps the yaw free."""

    north_m: float
    east_m: float
    down_m: float
    yaw_deg: float | None = None
    label = "GOTO"


@dataclass(frozen=True, slots=True)
class SetParam:
    name: str
    value: float
    label = "PARAM"


@dataclass(frozen=True, slots=True)
class Quit:
    label = "QUIT"


@dataclass(frozen=True, slots=True)
class Focus:
    """Show (and command) the fleet table's row `index` (0 = the first row as the table is sorted and
    filtered)."""

    index: int
    label = "FOCUS"


@dataclass(frozen=True, slots=True)
class NextModeFilter:
    """The fleet table: show only the vehicles in the next flight mode the fleet is in (then all)."""

    label = "MODE FILTER"


Action = Arm | Disarm | Takeoff | Land | Hold | Return | Goto | SetParam | Quit | Focus | NextModeFilter


def _number(word: str, what: str) -> float:
    try:
        value = float(word)
    except ValueError:
        raise InputError(f"{what} must be a number, got {word!r}") from None
    if not math.isfinite(value):
        raise InputError(f"{what} must be a finite number, got {word!r}")
    return value


def _in_range(value: float, low: float, high: float, what: str, unit: str) -> float:
    if not low <= value <= high:
        raise InputError(f"{what} must be between {low:g} and {high:g} {unit}, got {value:g}")
    return value


def goto_from_words(words: list[str]) -> Goto:
    """A Goto from ["N", "E", "D"] or ["N", "E", "D", "YAW_DEG"] (m, m, m, deg)."""
    if len(words) not in (3, 4):
        raise InputError(f"goto takes N E D [YAW] (m, m, m, deg), got {len(words)} values")
    north_m = _in_range(_number(words[0], "north"), -HORIZONTAL_LIMIT_M, HORIZONTAL_LIMIT_M, "north", "m")
    east_m = _in_range(_number(words[1], "east"), -HORIZONTAL_LIMIT_M, HORIZONTAL_LIMIT_M, "east", "m")
    down_m = _in_range(_number(words[2], "down"), DOWN_MIN_M, DOWN_MAX_M, "down (NED: negative is up)", "m")
    yaw_deg = None
    if len(words) == 4:
        yaw_deg = _in_range(_number(words[3], "yaw"), -YAW_LIMIT_DEG, YAW_LIMIT_DEG, "yaw", "deg")
    return Goto(north_m, east_m, down_m, yaw_deg)


def param_from_words(name: str, value_word: str) -> SetParam:
    """A SetParam from a name (1-16 of A-Z a-z 0-9 _) and a number."""
    if not PARAM_NAME_RE.match(name):
        raise InputError(f"parameter name must be 1 to 16 letters, digits or '_', got {name!r}")
    return SetParam(name, _number(value_word, f"value of {name}"))


def param_from_assignment(text: str) -> SetParam:
    """A SetParam from "NAME=VALUE" (the --param flag)."""
    name, sep, value_word = text.partition("=")
    if not sep:
        raise InputError(f"expected NAME=VALUE, got {text!r}")
    return param_from_words(name.strip(), value_word.strip())


def _no_arguments(action_type):
    def build(words: list[str]):
        if words:
            raise InputError(f"{action_type.label.lower()} takes no values, got {' '.join(words)!r}")
        return action_type()
    return build


def _takeoff(words: list[str]) -> Takeoff:
    if len(words) > 1:
        raise InputError("takeoff takes at most one value, the altitude above home (m)")
    if not words:
        return Takeoff()
    return Takeoff(_in_range(_number(words[0], "takeoff altitude"), TAKEOFF_MIN_M, TAKEOFF_MAX_M,
                             "takeoff altitude", "m"))


def _param(words: list[str]) -> SetParam:
    if len(words) == 1 and "=" in words[0]:
        return param_from_assignment(words[0])
    if len(words) != 2:
        raise InputError("param takes NAME VALUE (or NAME=VALUE)")
    return param_from_words(words[0], words[1])


VERBS = {
    "arm": _no_arguments(Arm),
    "disarm": _no_arguments(Disarm),
    "takeoff": _takeoff,
    "land": _no_arguments(Land),
    "hold": _no_arguments(Hold),
    "return": _no_arguments(Return),
    "rtl": _no_arguments(Return),
    "goto": goto_from_words,
    "param": _param,
    "quit": _no_arguments(Quit),
}
"""Words of the ':' command line and how each becomes an action."""

HELP = ("arm | disarm | takeoff [ALT_M] | land | hold | return | goto N E D [YAW_DEG] | "
        "param NAME VALUE | quit")


def parse_command(text: str) -> Action:
    """The action a typed command line asks for; raises InputError with the reason otherwise."""
    words = text.replace(",", " ").split()
    if not words:
        raise InputError("empty command; " + HELP)
    verb = words[0].lower()
    build = VERBS.get(verb)
    if build is None:
        raise InputError(f"unknown command {words[0]!r}; commands: {HELP}")
    return build(words[1:])


SINGLE_KEYS = {"a": Arm, "d": Disarm, "t": Takeoff, "l": Land, "h": Hold, "r": Return, "q": Quit}
"""Keys that act at once, without the ':' command line."""


def _vehicle_key(word: str, where: str) -> tuple[int, int]:
    """(link, system id) of 'SYSID' (link 0) or 'LINK:SYSID' (a network-qualified id)."""
    link_text, colon, sysid_text = word.rpartition(":")
    try:
        link, sysid = (int(link_text) if colon else 0), int(sysid_text)
    except ValueError:
        raise InputError(f"{where}: expected an integer system id 1-254 or LINK:SYSID, got {word!r}") from None
    if link < 0:
        raise InputError(f"{where}: link index must be 0 or more, got {link}")
    if not 1 <= sysid <= 254:
        raise InputError(f"{where}: system id must be within 1-254, got {sysid}")
    return (link, sysid)


def parse_fleet_goto(text: str, source: str) -> list[tuple[tuple[int, int], Goto]]:
    """--fleet-goto FILE: one 'SYSID N E D [YAW_DEG]' or 'LINK:SYSID N E D [YAW_DEG]' per line ('#'
    starts a comment): ((link, system id), goto) pairs, a plain SYSID on link 0; InputError naming
    the line."""
    out: list[tuple[tuple[int, int], Goto]] = []
    seen: set[tuple[int, int]] = set()
    for number, line in enumerate(text.splitlines(), 1):
        words = line.split("#", 1)[0].split()
        if not words:
            continue
        where = f"{source} line {number}"
        key = _vehicle_key(words[0], where)
        if key in seen:
            raise InputError(f"{where}: vehicle {key[0]}:{key[1]} given twice")
        seen.add(key)
        try:
            out.append((key, goto_from_words(words[1:])))
        except InputError as error:
            raise InputError(f"{where}: {error}") from None
    if not out:
        raise InputError(f"{source}: no 'SYSID N E D [YAW_DEG]' line")
    return out
