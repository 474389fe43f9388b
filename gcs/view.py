"""render(state, ui, now_s, ...) -> a rich renderable of the whole screen. Pure: no terminal, no clock.

Top to bottom: status lines, the battery, the help panel (when asked for), the estimate-against-truth
table, setpoint and link panels, commands, vehicle messages, the footer (notice, command line, keys). The
status lines and the footer always show; a small terminal gets the sections that fit, in that order,
and narrower tables; it never fails. Angles are shown in degrees,
positions in metres (the model keeps radians).
"""

import math

from rich import box
from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from gcs.estimation import ATTITUDE_AXES, AXES, TREND_WINDOW_S
from gcs.keys import KEY_HELP, UiState
from gcs.missionview import mission_lines
from gcs.model import GcsState
from gcs.names import enum_name
from gcs.viewparts import battery_line, commands_lines, fmt, link_lines, setpoint_lines, sparkline, status_lines

WIDE_COLUMNS = 100
"""At least this many columns show the trend and the in-2-sigma share."""
SIDE_BY_SIDE_COLUMNS = 90
TREND_CELLS = 16


def _axis_value(axis: int, value: float) -> float:
    return math.degrees(value) if axis in ATTITUDE_AXES else value


COLUMNS = ("axis", "estimate", "truth", "error", "±2σ", "in 2σ", "RMS", "σ", "in 2σ %", "|error| trend")
"""All columns of the axis table, in order. RMS: the observed RMS error, σ: the RMS the filter
predicts for itself (root of its mean variance), both over the samples that came with a covariance."""
NARROW_COLUMNS = ("axis", "estimate", "truth", "error", "in 2σ")
MEDIUM_COLUMNS = COLUMNS[:8]
MEDIUM_WIDTH = 70


def _columns_for(width: int) -> tuple[str, ...]:
    if width >= WIDE_COLUMNS:
        return COLUMNS
    return MEDIUM_COLUMNS if width >= MEDIUM_WIDTH else NARROW_COLUMNS


def _axis_cells(state: GcsState, axis: int) -> dict:
    """Every column's cell for one axis."""
    angle = axis in ATTITUDE_AXES
    digits = 2 if angle else 3
    errors = state.errors
    error, two_sigma, stats = errors.last_error[axis], errors.last_two_sigma[axis], errors.stats[axis]
    if math.isfinite(error) and math.isfinite(two_sigma):
        verdict = Text("yes", style="green") if abs(error) <= two_sigma else Text("NO", style="bold red")
    else:
        verdict = Text("-", style="dim")
    share = stats.inside_fraction
    return {
        "axis": f"{AXES[axis]} {'°' if angle else 'm'}",
        "estimate": fmt(_axis_value(axis, state.estimate[axis]), digits),
        "truth": fmt(_axis_value(axis, state.truth[axis]), digits),
        "error": fmt(_axis_value(axis, error), digits, signed=True),
        "±2σ": fmt(_axis_value(axis, two_sigma), digits),
        "in 2σ": verdict,
        "RMS": fmt(_axis_value(axis, stats.judged_rms if stats.judged else stats.rms), digits),
        "σ": fmt(_axis_value(axis, stats.predicted_rms), digits),
        "in 2σ %": "-" if not math.isfinite(share) else f"{100 * share:.0f}%",
        "|error| trend": sparkline([_axis_value(axis, e) for _, e in errors.trend[axis]], TREND_CELLS),
    }


LEFT_ALIGNED = ("axis", "|error| trend")
COLUMN_GAP = 2


def axis_table(state: GcsState, width: int) -> Group:
    """Per axis: estimate, truth, error, filter 2-sigma, inside?, running RMS beside the filter's
    predicted sigma, share inside, trend.

    Narrower terminals get fewer columns (see _columns_for). Laid out here as fixed-width lines (a
    blank line, the header, a rule, six rows, a blank line) rather than by rich's Table, whose column
    measuring cost 4 ms a frame, most of the screen's drawing time.
    """
    columns = _columns_for(width)
    rows = [[_as_text(cells[title]) for title in columns]
            for cells in (_axis_cells(state, axis) for axis in range(len(AXES)))]
    header = [Text(title, style="bold") for title in columns]
    natural = [max(cell.cell_len for cell in column) for column in zip(header, *rows)]
    spare = max(0, width - sum(natural) - COLUMN_GAP * (len(columns) - 1))
    widths = [n + spare // len(columns) + int(i < spare % len(columns)) for i, n in enumerate(natural)]

    def line(cells: list[Text]) -> Text:
        parts: list = []
        for title, cell, column_width in zip(columns, cells, widths):
            pad = " " * max(0, column_width - cell.cell_len)
            parts += [cell, pad] if title in LEFT_ALIGNED else [pad, cell]
            parts.append(" " * COLUMN_GAP)
        text = Text.assemble(*parts[:-1])
        text.no_wrap, text.overflow = True, "ellipsis"
        return text

    return Group(Text(""), line(header), _line("─" * width), *map(line, rows), Text(""))


def _as_text(cell) -> Text:
    return cell if isinstance(cell, Text) else Text(cell)


def _estimate_caption(state: GcsState) -> str:
    pairs = state.errors.stats[0].samples
    estimate = state.estimate_source or "none yet"
    truth = state.truth_source or "none yet"
    home = "" if state.home else " · no HOME_POSITION yet (truth position unknown)"
    return f"estimate: {estimate} · truth: {truth} · {pairs} position pairs · trend over {TREND_WINDOW_S:g} s{home}"


def _line(text: str, style: str = "") -> Text:
    """One screen line: never wraps, ends in an ellipsis when too long."""
    return Text(text, style=style, no_wrap=True, overflow="ellipsis")


def _panel(lines: list, title: str) -> Panel:
    return Panel(Group(*lines), title=title, title_align="left", box=box.ROUNDED, padding=(0, 1))


def _footer(ui: UiState, replay: bool) -> list[Text]:
    """The command line while typing, else the last notice (if any) and the keys."""
    if ui.editing:
        line = Text.assemble((": ", "bold cyan"), ui.text, ("█", "blink"), ("   Enter run · Esc cancel", "dim"))
        line.no_wrap, line.overflow = True, "ellipsis"
        return [line]
    keys = "replay: commands are not sent · q quit" if replay else \
        "  ".join(f"{key} {what.split()[0]}" for key, what in KEY_HELP)
    lines = [_line(ui.notice, "yellow")] if ui.notice else []
    return lines + [_line(keys, "dim")]


def _help_panel() -> Panel:
    lines = [Text.assemble((f"{key:>3}  ", "bold"), what) for key, what in KEY_HELP]
    lines.append(_line("  :  then arm | disarm | takeoff [ALT_M] | land | hold | return | goto N E D [YAW_DEG]"
              " | param NAME VALUE | quit", "dim"))
    return _panel(lines, "keys")


def render(state: GcsState, ui: UiState, now_s: float, width: int = 120, height: int = 40,
           title: str = "gcs-monitor", replay: bool = False) -> RenderableType:
    """The whole screen for a terminal of width x height characters."""
    status = status_lines(state, now_s, title)
    footer = _footer(ui, replay)
    if len(status) + len(footer) > height:
        status, footer = status[1:], footer[-1:]
        return Group(*(status + footer)[:max(1, height)])
    budget = height - len(status) - len(footer)
    body: list[RenderableType] = []

    def offer(renderable: RenderableType, lines: int) -> None:
        """Show renderable (lines high) if it still fits."""
        nonlocal budget
        if lines <= budget:
            body.append(renderable)
            budget -= lines

    if ui.help:
        offer(_help_panel(), len(KEY_HELP) + 3)
    offer(Group(axis_table(state, width), _line(_estimate_caption(state), "dim")), len(AXES) + 5)
    setpoint, link = setpoint_lines(state, ui), link_lines(state, now_s)
    if width >= SIDE_BY_SIDE_COLUMNS:
        grid = Table.grid(expand=True, padding=(0, 1))
        grid.add_column(ratio=1)
        grid.add_column(ratio=1)
        grid.add_row(_panel(setpoint, "setpoint"), _panel(link, "link"))
        offer(grid, max(len(setpoint), len(link)) + 2)
    else:
        offer(_panel(setpoint, "setpoint"), len(setpoint) + 2)
        offer(_panel(link, "link"), len(link) + 2)
    mission = mission_lines(state, limit=max(1, min(8, budget - 2)))
    if mission:
        offer(_panel(mission, "mission"), len(mission) + 2)
    commands = commands_lines(state, now_s, limit=max(1, min(6, budget - 2)))
    offer(_panel(commands, "commands"), len(commands) + 2)
    battery = battery_line(state)
    if battery is not None and budget >= 1:  # shown under the vehicle line, when there is room for it
        body.insert(0, battery)
        budget -= 1
    messages = [_line(f"{enum_name('MAV_SEVERITY', m.severity):<9} {m.text}") for m in state.statustext]
    room = min(len(messages), max(0, budget - 2), 8)
    if room:
        offer(_panel(messages[-room:], "vehicle messages"), room + 2)
    return Group(*status, *body, *footer)

