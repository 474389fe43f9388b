"""render_fleet(fleet, ui, now_s, ...) -> the fleet table (and the map panel), when several vehicles are watched.

Pure: no terminal, no clock. One line per vehicle, sorted and filtered as the keys chose (gcs.fleet.table)
and paged to the terminal's height (the page that holds the selected row; the page number shown);
fixed-width lines, as the axis table of gcs.view. Positions in metres (local NED of each vehicle's own
home). With several links a first column gives each vehicle's link index. The map panel
(gcs.fleetmap, key m) sits beside the table on a terminal of at least SIDE_BY_SIDE_COLUMNS, and
takes the table's place on a narrower one.
"""

from rich.console import Group, RenderableType
from rich.text import Text

from gcs.fleet import FleetView, Row, VehicleKey, table
from gcs.fleetmap import fleet_map
from gcs.keys import FLEET_KEY_HELP, UiState
from gcs.viewparts import fmt

HEADER = f"{'sysid':>5}  {'mode':<10} {'armed':<5} {'N m':>8} {'E m':>8} {'D m':>8} {'|err| m':>8} " \
         f"{'2σ m':>7} {'link s':>7}"
LINK_HEADER = f"{'link':>4} "
CHROME_LINES = 5
"""Title, header, rule, page line, keys."""
TABLE_COLUMNS = 2 + len(LINK_HEADER) + len(HEADER) + 2
"""Width of the table beside the map."""
SIDE_BY_SIDE_COLUMNS = TABLE_COLUMNS + 3 + 40
"""At least this many columns show the map beside the table (else in its place)."""
GAP = " │ "


def _line(text: str, style: str = "") -> Text:
    return Text(text, style=style, no_wrap=True, overflow="ellipsis")


def _row_text(row: Row, selected: bool, links: bool) -> Text:
    age = "-" if row.link_age_s is None else f"{row.link_age_s:.1f}"
    text = (f"{row.system_id:>5}  {row.mode[:10]:<10} {'yes' if row.armed else 'no':<5} {fmt(row.north_m, 2):>8} "
            f"{fmt(row.east_m, 2):>8} {fmt(row.down_m, 2):>8} {fmt(row.error_m, 3):>8} {fmt(row.two_sigma_m, 3):>7} "
            f"{age:>7}")
    if links:
        text = f"{row.link:>4} " + text
    if row.conflict:
        text += "  CONFLICT: two vehicles with this system id"
    style = "reverse" if selected else ("bold red" if row.conflict else ("red" if row.outside_two_sigma else ""))
    return _line(("> " if selected else "  ") + text, style)


def per_page(height: int) -> int:
    """Table rows on one page of a terminal `height` lines high."""
    return max(1, height - CHROME_LINES)


def _shown_as(ui: UiState, total: int, shown: int) -> str:
    parts = [f"sorted by {ui.sort}"]
    if ui.filter != "all":
        parts.append(f"filter {ui.filter}")
    if ui.mode_filter:
        parts.append(f"mode {ui.mode_filter}")
    count = f"{shown} of {total} shown" if shown != total else f"{total} shown"
    return f"{count} · " + ", ".join(parts)


def render_fleet(fleet: FleetView, ui: UiState, now_s: float, width: int = 120, height: int = 40,
                 title: str = "gcs-monitor", focused: VehicleKey | None = None) -> RenderableType:
    """The fleet screen: the table (or the map, or both side by side) for width x height characters.
    `focused`: the vehicle the monitor follows (marked on the map)."""
    rows = table(fleet, now_s, ui.sort, ui.filter, ui.mode_filter)
    link_count = len({key[0] for key in fleet.states})
    links = link_count > 1
    beside = ui.map and width >= SIDE_BY_SIDE_COLUMNS
    page_size = per_page(height)
    selected = min(max(ui.selected, 0), len(rows) - 1) if rows else 0
    page = selected // page_size
    pages = max(1, (len(rows) + page_size - 1) // page_size)
    conflicts = f" · {len(fleet.conflicts)} system id conflict(s)" if fleet.conflicts else ""
    networks = f" on {link_count} links" if links else ""
    title_line = _line(f"{title} · fleet of {len(fleet.states)} vehicles{networks}{conflicts} · "
                       f"{_shown_as(ui, len(fleet.states), len(rows))}", "bold")
    keys_line = _line(" · ".join(f"{key} {what}" for key, what in FLEET_KEY_HELP) + " · q quit", "dim")
    first = page * page_size
    page_line = _line(f"page {page + 1}/{pages} · rows {first + 1 if rows else 0}-{min(len(rows), first + page_size)}"
                      f" of {len(rows)}" + (f" · {ui.notice}" if ui.notice else ""), "dim")
    if ui.map and not beside:
        body = fleet_map(fleet, focused, now_s, width, max(1, height - 3))
        return Group(*([title_line] + body + [page_line, keys_line])[:max(1, height)])
    table_width = TABLE_COLUMNS if beside else width
    body = [_line(("  " + LINK_HEADER if links else "  ") + HEADER, "bold"), _line("─" * table_width)]
    body += [_row_text(row, first + i == selected, links) for i, row in enumerate(rows[first:first + page_size])]
    if beside:
        body += [_line("")] * (page_size + 2 - len(body))
        map_lines = fleet_map(fleet, focused, now_s, width - table_width - len(GAP), len(body))
        body = [_beside(left, right, table_width) for left, right in zip(body, map_lines)]
    return Group(*([title_line] + body + [page_line, keys_line])[:max(1, height)])


def _beside(left: Text, right: Text, left_width: int) -> Text:
    """One screen line: left cut or padded to left_width, the gap, then right."""
    left = left.copy()
    left.truncate(left_width, overflow="ellipsis", pad=True)
    line = Text.assemble(left, (GAP, "dim"), right)
    line.no_wrap = True
    return line
