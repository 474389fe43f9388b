"""What changed between two states, as lines for a log: the headless monitor's running commentary.

Pure. Scripts and tests read these lines (e.g. "link lost", "link recovered") from stderr or --log.
"""

from gcs.model import GcsState
from gcs.names import enum_name
from sitl.mav.protocol import HEARTBEAT_TIMEOUT_S


def _vehicle_events(before: GcsState, after: GcsState) -> list[str]:
    old, new = before.vehicle, after.vehicle
    if new is None:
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


def _link_events(before: GcsState, after: GcsState) -> list[str]:
    if after.link.lost_events > before.link.lost_events:
        return [f"link lost: no heartbeat for {HEARTBEAT_TIMEOUT_S} s"]
    if after.link.recoveries > before.link.recoveries:
        return ["link recovered: heartbeats are back"]
    return []


def _command_events(before: GcsState, after: GcsState) -> list[str]:
    was_pending = {r.key for r in before.commands if r.pending}
    known = {r.key for r in before.commands}
    lines = []
    for record in after.commands:
        if record.key not in known:
            lines.append(f"sent {record.label}" if record.pending else f"{record.label}: {record.result} {record.detail}")
        elif record.key in was_pending and not record.pending:
            lines.append(f"{record.label}: {record.result} {record.detail}".rstrip())
    return lines


def _statustext_events(before: GcsState, after: GcsState) -> list[str]:
    seen = set(before.statustext)
    return [f"vehicle says ({enum_name('MAV_SEVERITY', t.severity)}): {t.text}" for t in after.statustext
            if t not in seen]


def events(before: GcsState, after: GcsState) -> list[str]:
    """Log lines for what happened between before and after."""
    return (_vehicle_events(before, after) + _link_events(before, after) + _command_events(before, after)
            + _statustext_events(before, after))
