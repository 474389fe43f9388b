"""The fleet on one or several links: a GcsState per vehicle (link, system id), and ids claimed twice.

Pure, as gcs.model: apply(fleet, msg, now_s, source, link=0) hands each valid message to the state of
the vehicle that sent it: the pair (index of the link it came in on, its system id), created at that
vehicle's first vehicle HEARTBEAT, with target_system set so gcs.model keeps it on that vehicle. The
same system id on two links is two vehicles (each link, a MAVLink network, has its own id space).
`source` is where the datagram came from (a UDP address, or None when unknown, as in a replay): one
system id whose HEARTBEATs come on one link from two sources within CONFLICT_WINDOW_S is two vehicles
with the same id, reported as a conflict instead of being merged into one (only HEARTBEATs are
looked at: every vehicle sends one a second, and the other 34 messages a second of a fleet
vehicle then cost nothing here).

table(fleet, now_s, sort, filter, mode) is the fleet table's rows in the order the screen shows them:
sorted (SORTS) and filtered (FILTERS, and a mode); the screen and the monitor's Enter (focus) both
read it, so row i of the screen is the vehicle focused.
"""

from dataclasses import dataclass, field
import math
from typing import NamedTuple

from gcs import estimation, model
from gcs.model import GcsState
from sitl.mav.protocol import HEARTBEAT_TIMEOUT_S

CONFLICT_WINDOW_S = 5.0
"""Two sources of one system id within this many seconds are a conflict."""
STALE_LINK_S = HEARTBEAT_TIMEOUT_S
"""A vehicle whose last HEARTBEAT is older than this (s) is stale (dim on the map, the 'stale' filter)."""

VehicleKey = tuple[int, int]
"""(link index, system id): one vehicle of the fleet."""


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
    link: int = 0
    """Index of the link (the --connect URL, in order) the vehicle is on."""

    @property
    def key(self) -> VehicleKey:
        return (self.link, self.system_id)

    @property
    def outside_two_sigma(self) -> bool:
        """|error| > 2-sigma, both known."""
        return self.error_m > self.two_sigma_m

    @property
    def stale(self) -> bool:
        """No HEARTBEAT yet, or none for longer than STALE_LINK_S."""
        return self.link_age_s is None or self.link_age_s > STALE_LINK_S


@dataclass(slots=True)
class FleetView:
    started_s: float
    states: dict[VehicleKey, GcsState] = field(default_factory=dict)
    """(link, system id) -> everything known about that vehicle."""
    sources: dict[VehicleKey, dict[object, float]] = field(default_factory=dict)
    """(link, system id) -> {source: when last heard (s)}."""
    conflicts: set[VehicleKey] = field(default_factory=set)
    """Vehicles heard from two sources at once on their link (sticky: shown until the monitor restarts)."""
    next_tick_s: float = -math.inf
    """When tick() next ticks the states."""
    history: bool = False
    """Give each new vehicle's state an estimation.PairHistory (gcs-plot, gcs-monitor --plot)."""


def apply(fleet: FleetView, msg, now_s: float, source=None, applied: GcsState | None = None,
          link: int = 0) -> None:
    """`applied`: a GcsState that has already been given msg (the monitor's own view of the
    vehicle it follows, on this link). It becomes the state of the vehicle it follows, which is
    then not given the message a second time (a one-vehicle link costs one model.apply per message,
    not two)."""
    if model.is_bad(msg):
        return
    system = msg.get_srcSystem()
    key = (link, system)
    state = fleet.states.get(key)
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
        fleet.states[key] = state
    msg_type = msg.get_type()
    if source is not None and msg_type == "HEARTBEAT":
        _heard(fleet, key, source, now_s)
    if state is not applied:
        model.apply_valid(state, msg, now_s, msg_type, system)


def _heard(fleet: FleetView, key: VehicleKey, source, now_s: float) -> None:
    seen = fleet.sources.setdefault(key, {})
    seen[source] = now_s
    if len(seen) > 1:
        for other, last_s in list(seen.items()):
            if now_s - last_s > CONFLICT_WINDOW_S:
                del seen[other]
        if len(seen) > 1:
            fleet.conflicts.add(key)


TICK_PERIOD_S = 0.1
"""The fleet's states are ticked (rates, link loss, command time-outs) at most this often (s): ticking
1000 states every 10 ms turn cost more than the screen."""


def tick(fleet: FleetView, now_s: float) -> None:
    """Advance every vehicle's time, at most once per TICK_PERIOD_S."""
    if now_s < fleet.next_tick_s:
        return
    fleet.next_tick_s = now_s + TICK_PERIOD_S
    for state in fleet.states.values():
        model.tick(state, now_s)


def row(state: GcsState, now_s: float, conflict: bool = False, link: int = 0, system_id: int | None = None) -> Row:
    """The table's line of one vehicle. `system_id`: its key's (the monitor's own state of the vehicle it
    follows has target_system 0 when it locked onto the first vehicle heard)."""
    vehicle = state.vehicle
    errors = state.errors
    error, sigma, estimate = errors.last_error, errors.last_two_sigma, state.estimate
    last_s = state.link.last_heartbeat_s
    return Row(state.target_system if system_id is None else system_id, vehicle.mode if vehicle else "",
               bool(vehicle and vehicle.armed),
               estimate[0], estimate[1], estimate[2], math.hypot(error[0], error[1], error[2]),
               math.hypot(sigma[0], sigma[1], sigma[2]), None if last_s is None else max(0.0, now_s - last_s),
               conflict, link)


def rows(fleet: FleetView, now_s: float) -> list[Row]:
    """Every vehicle, by (link, system id)."""
    return [row(fleet.states[k], now_s, k in fleet.conflicts, k[0], k[1]) for k in sorted(fleet.states)]


def _error_order(r: Row) -> tuple:
    """Largest |error| / 2-sigma first, rows where it is unknown last."""
    ratio = r.error_m / r.two_sigma_m if r.two_sigma_m > 0.0 else math.nan
    return (False, -ratio, r.key) if math.isfinite(ratio) else (True, 0.0, r.key)


SORTS = {
    "id": lambda r: r.key,
    "mode": lambda r: (r.mode, r.key),
    "armed": lambda r: (not r.armed, r.key),
    "link age": lambda r: (-math.inf if r.link_age_s is None else -r.link_age_s, r.key),
    "error/2σ": _error_order,
}
"""Sort name -> row key: by (link, id); mode name; armed first; oldest heartbeat first (never heard
first of all); largest |error| / 2-sigma first (unknown last)."""
FILTERS = {
    "all": lambda r: True,
    "armed": lambda r: r.armed,
    "disarmed": lambda r: not r.armed,
    "stale link": lambda r: r.stale,
    "outside 2σ": lambda r: r.outside_two_sigma,
}
"""Filter name -> which rows it keeps."""


def table(fleet: FleetView, now_s: float, sort: str = "id", keep: str = "all", mode: str = "") -> list[Row]:
    """The fleet table's rows: every vehicle passing the filter `keep` (and in flight mode `mode`,
    when given), ordered by `sort`."""
    kept = FILTERS[keep]
    out = [r for r in rows(fleet, now_s) if kept(r) and (not mode or r.mode == mode)]
    if sort != "id":
        out.sort(key=SORTS[sort])
    return out


def modes(fleet: FleetView) -> list[str]:
    """The flight modes the fleet's vehicles are in now, sorted."""
    return sorted({s.vehicle.mode for s in fleet.states.values() if s.vehicle is not None})


def keys(fleet: FleetView) -> list[VehicleKey]:
    return sorted(fleet.states)
