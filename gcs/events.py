"""What changed during a turn, as lines for a log: the headless monitor's running commentary.

The state changes in place (gcs.model), so the runner takes a Mark before a turn and asks afterwards
what happened since: events(mark, state). Pure. Scripts and tests read these lines (e.g. "link lost",
"link recovered") from stderr or --log. Vehicle text in them is already escaped (gcs.sanitize).
"""

from typing import NamedTuple

from gcs.commandlog import CommandRecord
from gcs.model import GcsState, Vehicle
from gcs.names import enum_name
from sitl.mav.protocol import HEARTBEAT_TIMEOUT_S


class Mark(NamedTuple):
    """The parts of a state that events() compares; all immutable, so a later change cannot reach it."""

    vehicle: Vehicle | None
    lost_events: int
    recoveries: int
    commands: tuple[CommandRecord, ...]
    statustext_total: int


def mark(state: GcsState) -> Mark:
    return Mark(state.vehicle, state.link.lost_events, state.link.recoveries, state.commands,
                state.statustext_total)


def _vehicle_events(before: Mark, after: GcsState) -> list[str]:
    old, new = before.vehicle, after.vehicle
    if new is None or new is old:
        return []
    if old is None:
        return [f"vehicle found: system {new.system_id} component {new.component_id} "
                f"{enum_name('MAV_TYPE', new.mav_type)} {enum_name('MAV_AUTOPILOT', new.autopilot)}"]
    lines = []
    if new.mode != old.mode and new.mode:
        lines.append(f"mode {old.mode or '?'} -> {new.mode}")
    if new.armed != old.armed:
        lines.append("armed" if new.armed else "disarmed")
    if new.landed_state != old.landed_state:
        lines.append(f"landed state {enum_name('MAV_LANDED_STATE', new.landed_state)}")
    return lines


def _link_events(before: Mark, after: GcsState) -> list[str]:
    if after.link.lost_events > before.lost_events:
        return [f"link lost: no heartbeat for {HEARTBEAT_TIMEOUT_S} s"]
    if after.link.recoveries > before.recoveries:
        return ["link recovered: heartbeats are back"]
    return []


def _command_events(before: Mark, after: GcsState) -> list[str]:
    if after.commands is before.commands:
        return []
    was_pending = {r.key for r in before.commands if r.pending}
    known = {r.key for r in before.commands}
    lines = []
    for record in after.commands:
        if record.key not in known:
            lines.append(f"sent {record.label}" if record.pending else f"{record.label}: {record.result} {record.detail}")
        elif record.key in was_pending and not record.pending:
            lines.append(f"{record.label}: {record.result} {record.detail}".rstrip())
    return lines


def _statustext_events(before: Mark, after: GcsState) -> list[str]:
    new = min(after.statustext_total - before.statustext_total, len(after.statustext))
    texts = list(after.statustext)[len(after.statustext) - new:] if new > 0 else []
    return [f"vehicle says ({enum_name('MAV_SEVERITY', t.severity)}): {t.text}" for t in texts]


def events(before: Mark, after: GcsState) -> list[str]:
    """Log lines for what happened between the mark and the state now."""
    return (_vehicle_events(before, after) + _link_events(before, after) + _command_events(before, after)
            + _statustext_events(before, after))
