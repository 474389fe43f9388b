"""Keyboard input as data: the screen's small command line and what each key does.

Pure: on_key(ui, key) -> (ui, action or None). Keys are strings; an escape sequence (arrow keys,
function keys) arrives as one string starting with ESC and is ignored. Single keys act at once
(actions.SINGLE_KEYS); ':' opens the command line (Enter runs it, Esc cancels, Backspace edits),
'g' and 'p' open it with "goto " or "param " typed, '?' shows the help.
"""

from dataclasses import dataclass, replace

from gcs import actions

ESC = "\x1b"
ENTER = ("\r", "\n")
BACKSPACE = ("\x7f", "\b")
CTRL_U = "\x15"
MAX_LINE = 120

KEY_HELP = (
    ("a", "arm"), ("d", "disarm"), ("t", "takeoff"), ("l", "land"), ("h", "hold"), ("r", "return"),
    ("g", "goto N E D [YAW_DEG]"), ("p", "param NAME VALUE"), (":", "command line"), ("?", "help"), ("q", "quit"),
)
FLEET_KEY_HELP = (("Tab", "fleet table / focused vehicle"), ("j k ↑ ↓", "select"), ("n b PgDn PgUp", "page"),
                  ("Enter", "focus"), ("s", "sort"), ("f", "filter"), ("o", "mode filter"), ("m", "map"))
"""The fleet table's keys (when several vehicles are watched)."""
TAB = "\t"
UP = ("k", ESC + "[A")
DOWN = ("j", ESC + "[B")
PAGE_DOWN = ("n", ESC + "[6~")
PAGE_UP = ("b", ESC + "[5~")
SORT_ORDER = ("id", "mode", "armed", "link age", "error/2σ")
"""What 's' cycles through (gcs.fleet.SORTS)."""
FILTER_ORDER = ("all", "armed", "disarmed", "stale link", "outside 2σ")
"""What 'f' cycles through (gcs.fleet.FILTERS)."""
"""(key, what it does), in the order the footer shows them."""
PREFILL = {"g": "goto ", "p": "param ", ":": ""}


@dataclass(frozen=True, slots=True)
class UiState:
    """What the screen shows besides telemetry.

    editing: the command line is open; text: what is typed; notice: the last explanation or result;
    help: the help panel is shown; streaming: the offboard setpoint being streamed (n, e, d m, yaw deg
    or None), or None.
    """

    editing: bool = False
    text: str = ""
    notice: str = ""
    help: bool = False
    streaming: tuple | None = None
    fleet_table: bool = True
    """Several vehicles on the link: show the fleet table (else the focused vehicle's view)."""
    selected: int = 0
    """The fleet table's selected row (clamped to the rows by the view and the monitor)."""
    sort: str = "id"
    """The fleet table's order (SORT_ORDER)."""
    filter: str = "all"
    """The fleet table's filter (FILTER_ORDER)."""
    mode_filter: str = ""
    """Only vehicles in this flight mode ("": any)."""
    map: bool = False
    """The map panel instead of the table (wide terminals show both)."""
    page_rows: int = 20
    """Rows on one page of the table (the screen sets it from the terminal's height): n / b move by it."""


def on_key(ui: UiState, key: str) -> tuple[UiState, actions.Action | None]:
    """The UI after a key, and the action it asks for (None if none). Errors land in ui.notice."""
    if ui.editing:
        return _edit(ui, key)
    if key == TAB:
        return replace(ui, fleet_table=not ui.fleet_table), None
    if ui.fleet_table and key in UP:
        return replace(ui, selected=max(0, ui.selected - 1)), None
    if ui.fleet_table and key in DOWN:
        return replace(ui, selected=ui.selected + 1), None
    if ui.fleet_table and key in PAGE_DOWN:
        return replace(ui, selected=ui.selected + ui.page_rows), None
    if ui.fleet_table and key in PAGE_UP:
        return replace(ui, selected=max(0, ui.selected - ui.page_rows)), None
    if ui.fleet_table and key == "s":
        sort = _next(SORT_ORDER, ui.sort)
        return replace(ui, sort=sort, selected=0, notice=f"sorted by {sort}"), None
    if ui.fleet_table and key == "f":
        keep = _next(FILTER_ORDER, ui.filter)
        return replace(ui, filter=keep, selected=0, notice=f"filter: {keep}"), None
    if ui.fleet_table and key == "o":
        return ui, actions.NextModeFilter()
    if ui.fleet_table and key == "m":
        return replace(ui, map=not ui.map), None
    if ui.fleet_table and key in ENTER:
        return replace(ui, fleet_table=False), actions.Focus(ui.selected)
    if key in PREFILL:
        return replace(ui, editing=True, text=PREFILL[key]), None
    if key == "?":
        return replace(ui, help=not ui.help), None
    action_type = actions.SINGLE_KEYS.get(key)
    if action_type is not None:
        return replace(ui, notice=""), action_type()
    if key.startswith(ESC) or key in ENTER or key == " ":
        return ui, None
    return replace(ui, notice=f"key {key!r} does nothing; press ? for the keys"), None


def _next(order: tuple[str, ...], now: str) -> str:
    return order[(order.index(now) + 1) % len(order)] if now in order else order[0]


def _edit(ui: UiState, key: str) -> tuple[UiState, actions.Action | None]:
    if key == ESC:
        return replace(ui, editing=False, text=""), None
    if key.startswith(ESC):
        return ui, None
    if key in BACKSPACE:
        return replace(ui, text=ui.text[:-1]), None
    if key == CTRL_U:
        return replace(ui, text=""), None
    if key in ENTER:
        closed = replace(ui, editing=False, text="")
        try:
            return replace(closed, notice=""), actions.parse_command(ui.text)
        except actions.InputError as error:
            return replace(closed, notice=f"not sent: {error}"), None
    if key.isprintable() and len(ui.text) + len(key) <= MAX_LINE:
        return replace(ui, text=ui.text + key), None
    return ui, None
