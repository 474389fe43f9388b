"""Typed commands, flags and keys: parsed and checked before anything is sent."""

import math

import pytest

from gcs import actions, keys
from gcs.actions import InputError, parse_command
from gcs.keys import UiState, on_key
from gcs.schedule import parse_schedule
from gcs.terminal import split_keys


def test_goto_with_and_without_yaw():
    assert parse_command("goto 0.8 0.8 -0.8") == actions.Goto(0.8, 0.8, -0.8, None)
    assert parse_command("GOTO 1, -2, -3, 90") == actions.Goto(1.0, -2.0, -3.0, 90.0)


@pytest.mark.parametrize("text, words", [
    ("goto 1 2", "N E D"),
    ("goto 1 2 0.5", "between -500 and 0 m"),
    ("goto 1 x -1", "east must be a number"),
    ("goto 2000 0 -1", "north must be between -1000 and 1000"),
    ("goto 1 1 -1 400", "yaw must be between"),
    ("goto nan 0 -1", "finite"),
    ("got 1 2 3", "unknown command 'got'"),
    ("takeoff -3", "takeoff altitude must be between"),
    ("param SMC-ETA 2", "letters, digits or '_'"),
    ("param SMC_ETA1", "NAME VALUE"),
    ("param SMC_ETA1 fast", "must be a number"),
    ("param A_VERY_LONG_PARAM_NAME 1", "1 to 16"),
    ("arm now", "takes no values"),
    ("", "empty command"),
])
def test_bad_input_is_explained(text, words):
    with pytest.raises(InputError, match=words.replace("(", r"\(")):
        parse_command(text)


def test_param_forms():
    assert parse_command("param SMC_ETA1 2.5") == actions.SetParam("SMC_ETA1", 2.5)
    assert parse_command("param SMC_ETA1=2.5") == actions.SetParam("SMC_ETA1", 2.5)
    assert actions.param_from_assignment(" MPC_XY = -1e-3 ") == actions.SetParam("MPC_XY", -0.001)


def test_single_keys_act_at_once():
    ui, action = on_key(UiState(), "a")
    assert action == actions.Arm()
    for key, expected in (("d", actions.Disarm()), ("t", actions.Takeoff()), ("l", actions.Land()),
                          ("h", actions.Hold()), ("r", actions.Return()), ("q", actions.Quit())):
        assert on_key(UiState(), key)[1] == expected


def _type(ui, text):
    action = None
    for key in text:
        ui, action = on_key(ui, key)
    return ui, action


def test_command_line_runs_on_enter():
    ui, action = _type(UiState(), ":goto 1 2 -3\r")
    assert action == actions.Goto(1.0, 2.0, -3.0, None) and not ui.editing


def test_g_opens_the_line_with_goto_typed_and_backspace_edits():
    ui, _ = _type(UiState(), "g1 2 -33")
    assert ui.editing and ui.text == "goto 1 2 -33"
    ui, action = _type(ui, "\x7f\r")
    assert action == actions.Goto(1.0, 2.0, -3.0, None)


def test_a_typo_on_the_line_sends_nothing_and_says_why():
    ui, action = _type(UiState(), ":goto 1 2 3\n")
    assert action is None and "not sent" in ui.notice and "down" in ui.notice


def test_escape_cancels_and_keys_inside_the_line_do_not_act():
    ui, action = _type(UiState(), ":a")
    assert action is None and ui.text == "a"
    ui, action = on_key(ui, keys.ESC)
    assert not ui.editing and action is None


def test_unknown_key_is_explained_and_arrow_keys_ignored():
    assert "press ?" in on_key(UiState(), "z")[0].notice
    assert on_key(UiState(), "\x1b[A") == (UiState(), None)


def test_terminal_chunks_split_into_keys():
    assert split_keys("ab\x1b[A:\x1b") == ["a", "b", "\x1b[A", ":", "\x1b"]
    assert split_keys("\x1b[15~x") == ["\x1b[15~", "x"]


def test_schedule_file():
    entries = parse_schedule("# t n e d yaw\n0 0 0 -1\n\n5.5, 1, 0, -1, 90  # turn\n")
    assert entries == [(0.0, actions.Goto(0, 0, -1, None)), (5.5, actions.Goto(1, 0, -1, 90))]


@pytest.mark.parametrize("text, words", [
    ("0 0 0 -1\n3 0 0\n", "line 2: goto takes"),
    ("5 0 0 -1\n3 0 0 -1\n", "line 2: times must not decrease"),
    ("soon 0 0 -1\n", "line 1: time must be a number"),
    ("# nothing\n", "no setpoints"),
])
def test_bad_schedule_names_the_line(text, words):
    with pytest.raises(InputError, match=words):
        parse_schedule(text)


def test_takeoff_altitude_is_optional():
    assert parse_command("takeoff") == actions.Takeoff(None)
    assert parse_command("takeoff 2.5").altitude_m == pytest.approx(2.5)
    assert not math.isnan(parse_command("takeoff 1").altitude_m)
