"""The headless summary (--summary-json): error statistics per axis, link statistics, command results.

Pure: a dict of plain JSON types built from the state. Units are in the key names (`_m`, `_rad`,
`_s`, `_hz`) or, for the per-axis statistics, in each axis's "unit". Unknown numbers are null.
"""

import math

from gcs import linkstats
from gcs.estimation import AXES, AXIS_UNITS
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
    }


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


def build_summary(state: GcsState, now_s: float, setpoints_sent: int, connect: str) -> dict:
    """Everything a script wants to know after a headless run."""
    return {
        "connect": connect,
        "duration_s": now_s - state.started_s,
        "vehicle": _vehicle(state),
        "estimate_source": state.estimate_source or None,
        "truth_source": state.truth_source or None,
        "error": {AXES[axis]: _axis(state, axis) for axis in range(len(AXES))},
        "link": _link(state, now_s),
        "final": _final(state),
        "setpoints_sent": setpoints_sent,
        "commands": _commands(state),
        "statustext": [{"severity": enum_name("MAV_SEVERITY", t.severity), "text": t.text,
                        "received_s": t.received_s - state.started_s} for t in state.statustext],
    }
