"""Vehicle text is escaped once, on the way in, and shown escaped everywhere: screen, event log, summary."""

import io
import json
import logging

import pytest
from rich.console import Console

from gcs import events, model
from gcs.keys import UiState
from gcs.model import GcsState, apply
from gcs.runner import Monitor, RunOptions
from gcs.sanitize import safe_text, wire_text
from gcs.summary import build_summary
from gcs.view import render
from tests.gcs.gcs_wire import Sender

HOSTILE = b"\xff\xfe[red]boom[/red]\x1b[2J\x1b[31m\x1b]0;pwn\x07\x1b]52;c;aGk=\x07\\x1b"
"""50 bytes, a full STATUSTEXT: two bytes that are not ASCII, rich markup, clear-screen, colour, an OSC
title and an OSC 52 clipboard write, and a literal backslash-x1b."""
ESCAPED = "\\xff\\xfe[red]boom[/red]\\x1b[2J\\x1b[31m\\x1b]0;pwn\\x07\\x1b]52;c;aGk=\\x07\\\\x1b"


def test_the_hostile_text_fills_a_statustext():
    assert len(HOSTILE) == 50


@pytest.mark.parametrize("raw, shown", [
    ("Takeoff detected", "Takeoff detected"),
    ("\x1b[2J", "\\x1b[2J"),
    ("tab\there\nnew\rline\x7f", "tab\\x09here\\x0anew\\x0dline\\x7f"),
    ("caf\u00e9 \u2603 \U0001f680", "caf\\xe9 \\u2603 \\U0001f680"),
    ("back\\slash", "back\\\\slash"),
    (b"binary\x00ignored after NUL", "binary"),
    (b"\x9b31m\xc3\xa9", "\\x9b31m\\xc3\\xa9"),
    (HOSTILE, ESCAPED),
])
def test_safe_text_keeps_printable_ascii_and_escapes_the_rest(raw, shown):
    assert safe_text(raw) == shown
    assert all(" " <= c <= "~" for c in safe_text(raw))


def test_wire_text_uses_the_raw_bytes_pymavlink_kept():
    msg = Sender()("statustext", 4, HOSTILE, 0, 0)
    assert "\ufffd" in msg.text, "pymavlink decodes the bad bytes as U+FFFD"
    assert wire_text(msg, "text") == safe_text(HOSTILE)


def _hostile_state():
    vehicle = Sender()
    state = apply(GcsState(started_s=0.0), vehicle.heartbeat(), 1.0)
    mark = events.mark(state)
    state = apply(state, vehicle("statustext", 2, HOSTILE, 0, 0), 1.1)
    state = apply(state, vehicle("param_value", b"BAD\x1b]0;x\x07", 1.0, 9, 1, 0), 1.2)
    return state, mark


def test_the_model_stores_only_escaped_text():
    state, _ = _hostile_state()
    assert state.statustext[-1].text == safe_text(HOSTILE)
    assert list(state.params) == ["BAD\\x1b]0;x\\x07"]


def test_the_screen_shows_escapes_and_no_markup_or_control_sequence():
    state, _ = _hostile_state()
    plain = Console(record=True, width=200, height=40, color_system=None)
    plain.print(render(state, UiState(), 2.0, 200, 40))
    text = plain.export_text()
    assert safe_text(HOSTILE) in text, "shown literally: markup not interpreted, escapes visible"
    coloured = io.StringIO()
    Console(file=coloured, width=200, height=40, force_terminal=True, color_system="truecolor").print(
        render(state, UiState(), 2.0, 200, 40))
    out = coloured.getvalue()
    assert "\x1b[2J" not in out and "\x1b]" not in out and "\x07" not in out
    sgr_free = out.replace("\x1b[", "")
    assert "\x1b" not in sgr_free, "every ESC on the wire to the terminal is rich's own SGR"


def test_the_event_log_and_the_summary_show_escapes(caplog):
    state, mark = _hostile_state()
    lines = events.events(mark, state)
    assert lines == [f"vehicle says (CRITICAL): {safe_text(HOSTILE)}"]
    summary = json.dumps(build_summary(state, 2.0, 0, "udpin:0.0.0.0:14550"), allow_nan=False)
    assert "\\u001b" not in summary and "\\ufffd" not in summary
    assert json.loads(summary)["statustext"][0]["text"] == safe_text(HOSTILE)


class _ListSource:
    """A replay-like source handing over fixed (time, message) pairs once."""

    can_send, finished = False, False

    def __init__(self, records):
        self.records, self.now_s = records, records[0][0]

    def clock(self):
        return self.now_s

    def receive(self):
        out, self.records = self.records, []
        self.finished = True
        return out

    def fds(self):
        return []


def test_the_running_monitor_logs_escaped_text(caplog):
    vehicle = Sender()
    source = _ListSource([(1.0, vehicle.heartbeat()), (1.1, vehicle("statustext", 2, HOSTILE, 0, 0))])
    monitor = Monitor(source, RunOptions(title="t", connect="test", headless=True, replay=True))
    with caplog.at_level(logging.INFO, logger="gcs.runner"):
        monitor.step()
    logged = "\n".join(r.getMessage() for r in caplog.records)
    assert safe_text(HOSTILE) in logged and "\x1b" not in logged
    assert model.STATUSTEXT_KEEP >= len(monitor.state.statustext) == 1
