"""fleet_map(fleet, focused, now_s, width, height) -> the map panel's lines: where every vehicle is.

Pure: no terminal, no clock. Every vehicle of the fleet is placed at its estimated north/east
position (LOCAL_POSITION_NED, or ODOMETRY) shifted by its home's offset from a common origin: the
HOME_POSITION of the first vehicle (by (link, system id)) that has one. A vehicle's local NED
frame has its origin where HOME_POSITION's x, y say home is, so the vehicle is at
origin->home (flat earth, gcs.geo) + (estimate - home's local x, y). A vehicle with no home yet, or
no estimate yet, is counted as not placed.

One pass over the vehicles into a character grid of cells, scaled to fit the panel with the same
metres per cell across as down (a cell is taken as twice as tall as wide), north up, east right.
A cell shows `•` for one vehicle and the count (2-9, `+` for more) for several; the focused vehicle
is `@` in reverse; a cell holding a vehicle whose position error is outside its 2-sigma is red;
a cell whose vehicles are all stale (no HEARTBEAT for STALE_LINK_S) is dim.
"""

import math
from typing import NamedTuple

from rich.text import Text

from gcs.fleet import FleetView, VehicleKey, STALE_LINK_S
from gcs.geo import EARTH_RADIUS_M, Home

CELL_ASPECT = 2.0
"""A terminal cell is about twice as tall as it is wide."""
MARGIN_CELLS = 1
RED, DIM, FOCUS = "bold red", "dim", "bold reverse"


class Placed(NamedTuple):
    """One vehicle on the map: north/east of the common origin (m), and how it is drawn."""

    key: VehicleKey
    north_m: float
    east_m: float
    outside_two_sigma: bool
    stale: bool


def _offset_m(home: Home, origin: Home) -> tuple[float, float]:
    """North, east (m) of home from origin, flat earth about the origin (gcs.geo's formula)."""
    north = math.radians(home.lat_deg - origin.lat_deg) * EARTH_RADIUS_M
    east = math.radians(home.lon_deg - origin.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(origin.lat_deg))
    return north, east


_OFFSETS: dict[tuple[Home, Home], tuple[float, float]] = {}
"""(home, origin) -> the home's offset from the origin (m): homes seldom change, so each is worked out once."""
_OFFSETS_KEEP = 100_000


def placements(fleet: FleetView, now_s: float) -> tuple[list[Placed], int]:
    """(the vehicles placed on the common origin's north/east, how many could not be placed)."""
    states = fleet.states
    first = min((k for k, s in states.items() if s.home is not None), default=None)
    origin = None if first is None else states[first].home
    placed, missing = [], 0
    offsets = _OFFSETS
    if len(offsets) > _OFFSETS_KEEP:
        offsets.clear()
    for key, state in states.items():
        home, estimate = state.home, state.estimate
        north, east = estimate[0], estimate[1]
        if home is None or origin is None or north != north or east != east:
            missing += 1
            continue
        offset = offsets.get((home, origin))
        if offset is None:
            offset = offsets[(home, origin)] = _offset_m(home, origin)
        errors = state.errors
        error = errors.last_error
        sigma = errors.last_two_sigma
        error_sq = error[0] * error[0] + error[1] * error[1] + error[2] * error[2]
        sigma_sq = sigma[0] * sigma[0] + sigma[1] * sigma[1] + sigma[2] * sigma[2]
        last_s = state.link.last_heartbeat_s
        placed.append(Placed(key, offset[0] + north - home.north_m, offset[1] + east - home.east_m,
                             error_sq > sigma_sq, last_s is None or now_s - last_s > STALE_LINK_S))
    return placed, missing


def _scale(placed: list[Placed], columns: int, rows: int) -> tuple[float, float, float]:
    """(metres per column, north of the top row's centre m, east of the left column's centre m)."""
    norths = [p.north_m for p in placed]
    easts = [p.east_m for p in placed]
    low_n, high_n, low_e, high_e = min(norths), max(norths), min(easts), max(easts)
    span_columns = max(1, columns - 1 - 2 * MARGIN_CELLS)
    span_rows = max(1, rows - 1 - 2 * MARGIN_CELLS)
    per_column = max((high_e - low_e) / span_columns, (high_n - low_n) / (span_rows * CELL_ASPECT), 0.1)
    top = (high_n + low_n) / 2 + per_column * CELL_ASPECT * (rows - 1) / 2
    left = (high_e + low_e) / 2 - per_column * (columns - 1) / 2
    return per_column, top, left


def fleet_map(fleet: FleetView, focused: VehicleKey | None, now_s: float, width: int, height: int) -> list[Text]:
    """The map panel as `height` lines of `width` characters: a caption line, then the grid."""
    columns, rows = max(1, width), max(1, height - 1)
    placed, missing = placements(fleet, now_s)
    not_placed = f" · {missing} not placed (no home or estimate yet)" if missing else ""
    if not placed:
        return [Text(f"map: no vehicle placed yet{not_placed}"[:columns], style="dim", no_wrap=True)] + \
            [Text(" " * columns)] * rows
    per_column, top, left = _scale(placed, columns, rows)
    per_row = per_column * CELL_ASPECT
    cells: dict[int, list] = {}
    """Occupied cell (row * columns + column) -> [vehicles, any outside 2-sigma, any fresh, focused]."""
    for p in placed:
        column = min(columns - 1, max(0, round((p.east_m - left) / per_column)))
        row = min(rows - 1, max(0, round((top - p.north_m) / per_row)))
        cell = cells.get(row * columns + column)
        if cell is None:
            cells[row * columns + column] = [1, p.outside_two_sigma, not p.stale, p.key == focused]
        else:
            cell[0] += 1
            cell[1] = cell[1] or p.outside_two_sigma
            cell[2] = cell[2] or not p.stale
            cell[3] = cell[3] or p.key == focused
    outside = sum(p.outside_two_sigma for p in placed)
    caption = (f"map: north ↑ east → · 1 column = {per_column:.3g} m · {len(placed)} placed"
               f" · {outside} outside 2σ (red){not_placed}")
    grid = [[" "] * columns for _ in range(rows)]
    styled: list[list[tuple[int, str]]] = [[] for _ in range(rows)]
    for at, (count, bad, fresh, has_focus) in cells.items():
        row, column = divmod(at, columns)
        if has_focus:
            char, style = "@", FOCUS
        else:
            char = "•" if count == 1 else (str(count) if count < 10 else "+")
            style = RED if bad else ("" if fresh else DIM)
        grid[row][column] = char
        if style:
            styled[row].append((column, style))
    lines = [Text(caption[:columns], style="dim", no_wrap=True)]
    for chars, styles in zip(grid, styled):
        line = Text("".join(chars), no_wrap=True)
        for column, style in styles:
            line.stylize(style, column, column + 1)
        lines.append(line)
    return lines
