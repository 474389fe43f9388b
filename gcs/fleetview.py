"""render_fleet(fleet, ui, now_s, ...) -> the fleet table, when several vehicles share the link.

Pure: no terminal, no clock. One line per vehicle, sorted by system id and paged to the
terminal's height (the page that holds the selected row); fixed-width lines, as the axis table of
gcs.view. Positions in metres (local NED of each vehicle's own home).
"""

from rich.console import Group, RenderableType
from rich.text import Text

from gcs.fleet import FleetView, Row, rows
from gcs.keys import FLEET_KEY_HELP, UiState
from gcs.viewparts import fmt

HEADER = f"{'sysid':>5}  {'mode':<10} {'armed':<5} {'N m':>8} {'E m':>8} {'D m':>8} {'|err| m':>8} " \
         f"{'2σ m':>7} {'link s':>7}"
CHROME_LINES = 5
"""Title, header, rule, page line, keys."""


def _line(text: str, style: str = "") -> Text:
    return Text(text, style=style, no_wrap=True, overflow="ellipsis")


def _row_text(row: Row, selected: bool) -> Text:
    age = "-" if row.link_age_s is None else f"{row.link_age_s:.1f}"
    text = (f"{row.system_id:>5}  {row.mode[:10]:<10} {'yes' if row.armed else 'no':<5} {fmt(row.north_m, 2):>8} "
            f"{fmt(row.east_m, 2):>8} {fmt(row.down_m, 2):>8} {fmt(row.error_m, 3):>8} {fmt(row.two_sigma_m, 3):>7} "
            f"{age:>7}")
    if row.conflict:
        text += "  CONFLICT: two vehicles with this system id"
    style = "reverse" if selected else ("bold red" if row.conflict else "")
    return _line(("> " if selected else "  ") + text, style)


def render_fleet(fleet: FleetView, ui: UiState, now_s: float, width: int = 120, height: int = 40,
                 title: str = "gcs-monitor") -> RenderableType:
    table = rows(fleet, now_s)
    per_page = max(1, height - CHROME_LINES)
    selected = min(max(ui.selected, 0), len(table) - 1) if table else 0
    page = selected // per_page
    shown = table[page * per_page:(page + 1) * per_page]
    conflicts = f" · {len(fleet.conflicts)} system id conflict(s)" if fleet.conflicts else ""
    lines = [_line(f"{title} · fleet of {len(table)} vehicles{conflicts}", "bold"),
             _line("  " + HEADER, "bold"), _line("─" * width)]
    lines += [_row_text(row, page * per_page + i == selected) for i, row in enumerate(shown)]
    pages = max(1, (len(table) + per_page - 1) // per_page)
    lines.append(_line(f"page {page + 1}/{pages}" + (f" · {ui.notice}" if ui.notice else ""), "dim"))
    lines.append(_line(" · ".join(f"{key} {what}" for key, what in FLEET_KEY_HELP) + " · q quit", "dim"))
    return Group(*lines[:max(1, height)])
