"""The headless summary (--summary-json): error statistics per axis, link statistics, command results.

Pure: a dict of plain JSON types built from the state. Units are in the key names (`_m`, `_rad`,
`_s`, `_hz`) or, for the per-axis statistics, in each axis's "unit". Unknown numbers are null.
"""

import math

from gcs import linkstats
from gcs.estimation import AXES, AXIS_UNITS
from gcs.fleet import FleetView
from gcs.missionstate import has_mission
from gcs.model import GcsState
from gcs.names import enum_name
from gcs.viewparts import distance_m


def _number(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def _axis(state: GcsState, axis: int) -> dict:
    stats = state.errors.stats[axis]
    return {
        "unit": AXIS_UNITS[axis],
        "samples": stats.samples,
        "rms": _number(stats.rms),
        "mean": _number(stats.mean),
        "max_abs": _number(stats.max_abs_error) if stats.samples else None,
        "samples_with_sigma": stats.judged,
        "inside_two_sigma_fraction": _number(stats.inside_fraction),
        "predicted_rms": _number(stats.predicted_rms),
        "last_error": _number(state.errors.last_error[axis]),
        "last_two_sigma": _number(state.errors.last_two_sigma[axis]),
    }


def _vehicle(state: GcsState) -> dict | None:
    vehicle = state.vehicle
    if vehicle is None:
        return None
    return {
        "system_id": vehicle.system_id, "component_id": vehicle.component_id,
        "type": enum_name("MAV_TYPE", vehicle.mav_type), "autopilot": enum_name("MAV_AUTOPILOT", vehicle.autopilot),
        "mode": vehicle.mode, "armed": vehicle.armed,
        "landed_state": enum_name("MAV_LANDED_STATE", vehicle.landed_state),
    }


def _link(state: GcsState, now_s: float) -> dict:
    link = state.link
    return {
        "heartbeats": link.heartbeats, "messages": link.messages, "bytes": link.bytes,
        "seq_lost": link.seq_lost, "loss_percent": linkstats.loss_percent(link),
        "bad_frames": link.bad_frames, "other_messages": link.other_messages,
        "lost_now": link.lost, "lost_events": link.lost_events, "recoveries": link.recoveries,
        "heartbeat_age_s": _number(linkstats.heartbeat_age_s(link, now_s)),
        "connected_for_s": None if link.first_heartbeat_s is None else now_s - link.first_heartbeat_s,
        "messages_per_type": dict(sorted(link.counts.items())),
        "rates_hz": {name: round(rate, 2) for name, rate in sorted(link.rates_hz.items())},
        "bytes_per_s": link.bytes_per_s,
        "signing": state.signing, "signed": link.signed, "unsigned_dropped": link.unsigned_dropped,
        "bad_signature_dropped": link.bad_signature_dropped, "vehicle_dropped_frames": link.vehicle_dropped,
    }


def _battery(state: GcsState) -> dict | None:
    b = state.battery
    if b is None:
        return None
    return {"voltage_v": _number(b.voltage_v), "current_a": _number(b.current_a),
            "remaining_percent": _number(b.remaining_pct), "consumed_mah": _number(b.consumed_mah),
            "time_left_s": _number(b.time_left_s),
            "charge_state": enum_name("MAV_BATTERY_CHARGE_STATE", b.charge_state) if b.charge_state else None}


def _final(state: GcsState) -> dict:
    setpoint = state.setpoint
    target = None if setpoint is None else (setpoint.north_m, setpoint.east_m, setpoint.down_m)
    return {
        "estimate_ned_m": [_number(v) for v in state.estimate[:3]],
        "truth_ned_m": [_number(v) for v in state.truth[:3]],
        "estimate_rpy_rad": [_number(v) for v in state.estimate[3:]],
        "truth_rpy_rad": [_number(v) for v in state.truth[3:]],
        "vehicle_setpoint_ned_m": None if target is None else [_number(v) for v in target],
        "truth_distance_to_setpoint_m": None if target is None else _number(distance_m(state.truth, target)),
        "estimate_distance_to_setpoint_m": None if target is None else _number(distance_m(state.estimate, target)),
    }


def _commands(state: GcsState) -> list[dict]:
    return [{"command": r.label, "sent_s": r.sent_s - state.started_s, "attempts": r.attempts,
             "result": r.result or "PENDING", "detail": r.detail,
             "answered_after_s": None if r.resolved_s is None else r.resolved_s - r.sent_s}
            for r in state.commands]


def _mission(state: GcsState) -> dict | None:
    """The mission of --mission: its upload, where it is, and each item reached (time after start,
    miss distance of the estimate in m)."""
    mission = state.mission
    if not has_mission(mission):
        return None
    return {
        "items": len(mission.items),
        "upload": mission.upload,
        "current": mission.current,
        "total": mission.total,
        "state": None if mission.mission_state is None else enum_name("MISSION_STATE", mission.mission_state),
        "reached": [{"seq": r.seq,
                     "command": enum_name("MAV_CMD", mission.items[r.seq].command) if r.seq < len(mission.items) else None,
                     "time_s": r.time_s - state.started_s, "miss_m": _number(r.miss_m)} for r in mission.reached],
    }


def _section(state: GcsState, now_s: float, setpoints_sent: int) -> dict:
    """What is known of one vehicle: identity, sources, error per axis, link, final, commands."""
    return {
        "vehicle": _vehicle(state),
        "estimate_source": state.estimate_source or None,
        "truth_source": state.truth_source or None,
        "error": {AXES[axis]: _axis(state, axis) for axis in range(len(AXES))},
        "link": _link(state, now_s),
        "battery": _battery(state),
        "final": _final(state),
        "setpoints_sent": setpoints_sent,
        "commands": _commands(state),
    }


def build_summary(state: GcsState, now_s: float, setpoints_sent: int, connect: str) -> dict:
    """Everything a script wants to know after a headless run."""
    return {
        "connect": connect,
        "duration_s": now_s - state.started_s,
        **_section(state, now_s, setpoints_sent),
        "mission": _mission(state),
        "statustext": [{"severity": enum_name("MAV_SEVERITY", t.severity), "text": t.text,
                        "received_s": t.received_s - state.started_s} for t in state.statustext],
    }


def fleet_summary(fleet: FleetView, now_s: float, setpoints_sent: dict[tuple[int, int], int],
                  links: list[str] = ()) -> list[dict]:
    """A section per vehicle, by (link, system id): link_index and its URL (connect), identity, error
    statistics, link statistics, final values."""
    out = []
    for key in sorted(fleet.states):
        link, system_id = key
        state = fleet.states[key]
        out.append({"system_id": system_id, "link_index": link, "connect": links[link] if link < len(links) else None,
                    "conflict": key in fleet.conflicts, **_section(state, now_s, setpoints_sent.get(key, 0))})
    return out
