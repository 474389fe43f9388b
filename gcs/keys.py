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
FLEET_KEY_HELP = (("Tab", "fleet table / focused vehicle"), ("j k ↑ ↓", "select"), ("Enter", "focus"))
"""The fleet table's keys (when several vehicles share the link)."""
TAB = "\t"
UP = ("k", ESC + "[A")
DOWN = ("j", ESC + "[B")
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
