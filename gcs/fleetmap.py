"""fleet_map(fleet, focused, now_s, width, height) -> the map panel's lines: where every vehicle is.

Pure: no terminal, no clock. Every vehicle of the fleet is placed at its estimated north/east
position (LOCAL_POSITION_NED, or ODOMETRY) shifted by its home's offset from a common origin: the
first HOME_POSITION heard (gcs.fleet's first vehicle, by key, with a home). A vehicle's local NED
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


def placements(fleet: FleetView, now_s: float) -> tuple[list[Placed], int]:
    """(the vehicles placed on the common origin's north/east, how many could not be placed)."""
    states = fleet.states
    origin = next((states[k].home for k in sorted(states) if states[k].home is not None), None)
    placed, missing = [], 0
    for key, state in states.items():
        home, estimate = state.home, state.estimate
        north, east = estimate[0], estimate[1]
        if home is None or origin is None or north != north or east != east:
            missing += 1
            continue
        home_north, home_east = _offset_m(home, origin)
        errors = state.errors
        error = errors.last_error
        sigma = errors.last_two_sigma
        error_sq = error[0] * error[0] + error[1] * error[1] + error[2] * error[2]
        sigma_sq = sigma[0] * sigma[0] + sigma[1] * sigma[1] + sigma[2] * sigma[2]
        last_s = state.link.last_heartbeat_s
        placed.append(Placed(key, home_north + north - home.north_m, home_east + east - home.east_m,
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
    count = [0] * (columns * rows)
    bad = [False] * (columns * rows)
    fresh = [False] * (columns * rows)
    focus_cell = -1
    for p in placed:
        column = min(columns - 1, max(0, round((p.east_m - left) / per_column)))
        row = min(rows - 1, max(0, round((top - p.north_m) / per_row)))
        cell = row * columns + column
        count[cell] += 1
        bad[cell] = bad[cell] or p.outside_two_sigma
        fresh[cell] = fresh[cell] or not p.stale
        if p.key == focused:
            focus_cell = cell
    outside = sum(p.outside_two_sigma for p in placed)
    caption = (f"map: north ↑ east → · 1 column = {per_column:.3g} m · {len(placed)} placed"
               f" · {outside} outside 2σ (red){not_placed}")
    lines = [Text(caption[:columns], style="dim", no_wrap=True)]
    for row in range(rows):
        line = Text(no_wrap=True)
        run, run_style = [], ""
        for cell in range(row * columns, (row + 1) * columns):
            n = count[cell]
            if not n:
                char, style = " ", ""
            elif cell == focus_cell:
                char, style = "@", FOCUS
            else:
                char = "•" if n == 1 else (str(n) if n < 10 else "+")
                style = RED if bad[cell] else ("" if fresh[cell] else DIM)
            if style != run_style and run:
                line.append("".join(run), run_style)
                run = []
            run_style = style
            run.append(char)
        line.append("".join(run), run_style)
        lines.append(line)
    return lines
