"""Resends, time-outs and answers of the command log."""

from gcs import commandlog
from gcs.commandlog import CommandRecord


def _log():
    return (CommandRecord(key=1, label="ARM", sent_s=0.0, last_sent_s=0.0, command_id=400, params=(1,) + (0,) * 6),)


def test_unanswered_commands_are_resent_then_given_up():
    log = _log()
    assert commandlog.due_for_resend(log, 0.5) == []
    due = commandlog.due_for_resend(log, commandlog.ACK_TIMEOUT_S)
    assert [r.key for r in due] == [1]
    for attempt in range(2, commandlog.MAX_ATTEMPTS + 1):
        log = commandlog.note_resent(log, log[0], attempt * 1.0)
    assert log[0].attempts == commandlog.MAX_ATTEMPTS
    assert commandlog.due_for_resend(log, 10.0) == []
    log = commandlog.expire(log, commandlog.MAX_ATTEMPTS + commandlog.ACK_TIMEOUT_S)
    assert log[0].result == commandlog.NO_ACK


def test_in_progress_keeps_waiting_and_a_later_ack_resolves():
    log = commandlog.resolve_ack(_log(), 400, "IN_PROGRESS", 40, 0.5)
    assert log[0].pending and "40%" in log[0].detail
    log = commandlog.resolve_ack(log, 400, "ACCEPTED", None, 0.7)
    assert log[0].result == "ACCEPTED" and log[0].resolved_s == 0.7


def test_ack_of_another_command_changes_nothing():
    assert commandlog.resolve_ack(_log(), 176, "ACCEPTED", None, 0.5) == _log()


def test_log_is_trimmed_but_pending_records_stay():
    log = _log()
    for key in range(2, commandlog.KEEP_LAST + 10):
        log = commandlog.add(log, CommandRecord(key=key, label="X", sent_s=0, last_sent_s=0, result="ACCEPTED"))
    assert len(log) == commandlog.KEEP_LAST and log[0].key == 1
