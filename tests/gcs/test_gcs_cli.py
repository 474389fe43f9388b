"""Command-line checks: a bad flag is one line naming the flag and what is allowed, exit status 2."""

import pytest

from gcs import actions, cli


@pytest.mark.parametrize("argv, words", [
    (["--duration", "0"], "--duration must be > 0"),
    (["--duration", "x"], "--duration: invalid float value"),
    (["--goto", "1", "2"], "--goto: goto takes N E D [YAW]"),
    (["--goto", "1", "2", "5"], "--goto: down (NED: negative is up) must be between -500 and 0 m"),
    (["--goto", "1", "2", "-1", "720"], "--goto: yaw must be between -360 and 360 deg"),
    (["--param", "SMC_ETA1"], "--param: expected NAME=VALUE"),
    (["--param", "SMC ETA=1"], "--param: parameter name must be"),
    (["--connect", "14550"], "--connect: expected a pymavlink URL"),
    (["--connect", "udpin:0.0.0.0:99999"], "PORT 1-65535"),
    (["--forward", "udpout:host"], "--forward: expected HOST:PORT"),
    (["--target-system", "300"], "--target-system must be 0-255"),
    (["--refresh-hz", "100"], "--refresh-hz must be 1-30"),
    (["--replay-speed", "0"], "--replay-speed must be 0.01-100"),
    (["--schedule", "/nonexistent/plan.txt"], "--schedule: cannot read"),
    (["--replay", "/nonexistent.tlog"], "--replay: no such file"),
])
def test_bad_flags_exit_2_with_one_line(argv, words, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.parse_args(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("gcs-monitor: error: ")
    assert words in err


def test_replay_refuses_flags_that_send(tmp_path, capsys):
    log = tmp_path / "x.tlog"
    log.write_bytes(b"")
    with pytest.raises(SystemExit):
        cli.parse_args(["--replay", str(log), "--goto", "1", "1", "-1"])
    assert "cannot be combined with --goto" in capsys.readouterr().err


def test_bad_schedule_line_is_named(tmp_path, capsys):
    plan = tmp_path / "plan.txt"
    plan.write_text("0 0 0 -1\n2 0 0 +1\n")
    with pytest.raises(SystemExit):
        cli.parse_args(["--schedule", str(plan)])
    assert f"--schedule: {plan} line 2: down" in capsys.readouterr().err


def test_good_flags_become_actions(tmp_path):
    args = cli.parse_args(["--param", "SMC_ETA1=2", "--goto", "0.8", "0.8", "-0.8", "--duration", "5",
                           "--sitl", "--speed", "2"])
    assert args.start_actions == [actions.SetParam("SMC_ETA1", 2.0), actions.Goto(0.8, 0.8, -0.8, None)]
    assert args.headless and args.sitl == ["--speed", "2"]
