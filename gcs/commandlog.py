"""The log of commands sent to the vehicle and what became of each.

Pure functions on frozen dataclasses. A command is a COMMAND_LONG (resolved by the vehicle's
COMMAND_ACK with the same command id) or a PARAM_SET (resolved by the PARAM_VALUE the vehicle echoes
for that name). A command without an answer is sent again after ACK_TIMEOUT_S, at most MAX_ATTEMPTS
times, and then resolved as "NO_ACK".
"""

from dataclasses import dataclass, replace

import numpy as np

ACK_TIMEOUT_S = 1.0
"""How long to wait for an answer before sending a command again (s)."""
MAX_ATTEMPTS = 3
"""Sends of one command before giving up (MAVSDK uses 1 + 3 retries of 0.5 s; QGC similar)."""
ACCEPTED = "ACCEPTED"
NO_ACK = "NO_ACK"
KEEP_LAST = 50
"""Records kept; older resolved ones are dropped."""


@dataclass(frozen=True, slots=True)
class CommandRecord:
    """One command sent to the vehicle.

    key: unique number in this session. label: what the user asked for ("ARM", "SET_MODE OFFBOARD").
    command_id: MAV_CMD for COMMAND_LONG, None for PARAM_SET. params: the seven COMMAND_LONG params.
    param_name, param_value, param_type: for PARAM_SET. Times in seconds of the monitor's clock.
    result: None while waiting; a MAV_RESULT name, "NO_ACK", or for PARAM_SET "ACCEPTED"/"REJECTED".
    detail: human words on the result (the value the vehicle kept, ...).
    """

    key: int
    label: str
    sent_s: float
    last_sent_s: float
    command_id: int | None = None
    params: tuple[float, ...] = ()
    param_name: str | None = None
    param_value: float | None = None
    param_type: int | None = None
    attempts: int = 1
    result: str | None = None
    detail: str = ""
    resolved_s: float | None = None

    @property
    def pending(self) -> bool:
        return self.result is None


def add(log: tuple[CommandRecord, ...], record: CommandRecord) -> tuple[CommandRecord, ...]:
    """The log with record appended, trimmed to KEEP_LAST (pending records are never dropped)."""
    log = log + (record,)
    excess = len(log) - KEEP_LAST
    if excess <= 0:
        return log
    resolved_keys = [r.key for r in log if not r.pending]
    dropped = set(resolved_keys[:excess])
    return tuple(r for r in log if r.key not in dropped)


def _replace_record(log, record: CommandRecord) -> tuple[CommandRecord, ...]:
    return tuple(record if r.key == record.key else r for r in log)


def resolve_ack(log: tuple[CommandRecord, ...], command_id: int, result_name: str, progress: int | None,
                now_s: float) -> tuple[CommandRecord, ...]:
    """Apply a COMMAND_ACK to the oldest pending record of that command id.

    IN_PROGRESS keeps the record pending (and stops its resends); any other result resolves it.
    """
    for record in log:
        if record.pending and record.command_id == command_id:
            if result_name == "IN_PROGRESS":
                detail = f"in progress {progress}%" if progress is not None else "in progress"
                return _replace_record(log, replace(record, detail=detail, last_sent_s=now_s))
            return _replace_record(log, replace(record, result=result_name, resolved_s=now_s))
    return log


def resolve_param(log: tuple[CommandRecord, ...], name: str, value: float,
                  now_s: float) -> tuple[CommandRecord, ...]:
    """Apply a PARAM_VALUE to the oldest pending PARAM_SET of that name.

    The write took when the echoed value equals the requested one in float32 (the wire type).
    """
    for record in log:
        if record.pending and record.command_id is None and record.param_name == name:
            took = np.float32(value) == np.float32(record.param_value)
            result = ACCEPTED if took else "REJECTED"
            detail = f"{name} = {value:g}" if took else f"vehicle kept {name} = {value:g}"
            return _replace_record(log, replace(record, result=result, detail=detail, resolved_s=now_s))
    return log


def due_for_resend(log: tuple[CommandRecord, ...], now_s: float) -> list[CommandRecord]:
    """Pending records whose answer is overdue and that may be sent again."""
    return [r for r in log if r.pending and now_s - r.last_sent_s >= ACK_TIMEOUT_S and r.attempts < MAX_ATTEMPTS]


def note_resent(log: tuple[CommandRecord, ...], record: CommandRecord, now_s: float) -> tuple[CommandRecord, ...]:
    return _replace_record(log, replace(record, attempts=record.attempts + 1, last_sent_s=now_s))


def expire(log: tuple[CommandRecord, ...], now_s: float) -> tuple[CommandRecord, ...]:
    """Resolve as NO_ACK the pending records that used all their attempts and waited out the last."""
    for record in log:
        if record.pending and record.attempts >= MAX_ATTEMPTS and now_s - record.last_sent_s >= ACK_TIMEOUT_S:
            log = _replace_record(log, replace(record, result=NO_ACK, detail="no answer from the vehicle",
                                               resolved_s=now_s))
    return log


def find(log: tuple[CommandRecord, ...], key: int) -> CommandRecord | None:
    return next((r for r in log if r.key == key), None)
