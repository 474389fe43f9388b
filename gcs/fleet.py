"""The fleet on one link: a GcsState per vehicle system id, and system ids claimed twice.

Pure, as gcs.model: apply(fleet, msg, now_s, source) hands each valid message to the state of the
system that sent it (created at that system's first vehicle HEARTBEAT, with target_system set so
gcs.model keeps it on that vehicle). `source` is where the datagram came from (a UDP address, or
None when unknown, as in a replay): one system id heard from two sources within CONFLICT_WINDOW_S
is two vehicles with the same id, reported as a conflict instead of being merged into one.
"""

from dataclasses import dataclass, field
import math
from typing import NamedTuple

from gcs import estimation, linkstats, model
from gcs.model import GcsState

CONFLICT_WINDOW_S = 5.0
"""Two sources of one system id within this many seconds are a conflict."""


class Row(NamedTuple):
    """One line of the fleet table. Positions local NED (m) of the vehicle's own home; NaN unknown."""

    system_id: int
    mode: str
    armed: bool
    north_m: float
    east_m: float
    down_m: float
    error_m: float
    """|estimate - truth| of the position (m)."""
    two_sigma_m: float
    """The filter's 2-sigma of that distance (m): sqrt of the sum of the axes' (2 sigma)^2."""
    link_age_s: float | None
    conflict: bool


@dataclass(slots=True)
class FleetView:
    started_s: float
    states: dict[int, GcsState] = field(default_factory=dict)
    """System id -> everything known about that vehicle."""
    sources: dict[int, dict[object, float]] = field(default_factory=dict)
    """System id -> {source: when last heard (s)}."""
    conflicts: set[int] = field(default_factory=set)
    """System ids heard from two sources at once (sticky: shown until the monitor restarts)."""
    history: bool = False
    """Give each new vehicle's state an estimation.PairHistory (gcs-plot, gcs-monitor --plot)."""


def apply(fleet: FleetView, msg, now_s: float, source=None, applied: GcsState | None = None) -> None:
    """`applied`: a GcsState that has already been given msg (the monitor's own view of the
    vehicle it follows). It becomes the state of the system it follows, which is then not given
    the message a second time (a one-vehicle link costs one model.apply per message, not two)."""
    if model.is_bad(msg):
        return
    system = msg.get_srcSystem()
    state = fleet.states.get(system)
    if state is None:
        if not model.is_vehicle_heartbeat(msg):
            return
        if applied is not None and applied.vehicle is not None and applied.vehicle.system_id == system \
                and applied not in fleet.states.values():
            state = applied
        else:
            state = GcsState(started_s=fleet.started_s, target_system=system)
            if fleet.history:
                state.errors.history = estimation.PairHistory()
        fleet.states[system] = state
    if source is not None:
        _heard(fleet, system, source, now_s)
    if state is not applied:
        model.apply(state, msg, now_s)


def _heard(fleet: FleetView, system: int, source, now_s: float) -> None:
    seen = fleet.sources.setdefault(system, {})
    seen[source] = now_s
    if len(seen) > 1:
        for other, last_s in list(seen.items()):
            if now_s - last_s > CONFLICT_WINDOW_S:
                del seen[other]
        if len(seen) > 1:
            fleet.conflicts.add(system)


def tick(fleet: FleetView, now_s: float) -> None:
    for state in fleet.states.values():
        model.tick(state, now_s)


def _norm(values) -> float:
    return math.sqrt(sum(v * v for v in values))


def row(state: GcsState, now_s: float, conflict: bool = False) -> Row:
    vehicle = state.vehicle
    errors = state.errors
    return Row(state.target_system, vehicle.mode if vehicle else "", bool(vehicle and vehicle.armed),
               *state.estimate[:3], _norm(errors.last_error[:3]), _norm(errors.last_two_sigma[:3]),
               linkstats.heartbeat_age_s(state.link, now_s), conflict)


def rows(fleet: FleetView, now_s: float) -> list[Row]:
    """Every vehicle, by system id."""
    return [row(fleet.states[s], now_s, s in fleet.conflicts) for s in sorted(fleet.states)]


def system_ids(fleet: FleetView) -> list[int]:
    return sorted(fleet.states)
