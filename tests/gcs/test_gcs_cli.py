"""Command-line checks: a bad flag gets argparse's usage and an error naming the flag and what is allowed,
exit status 2."""

import pytest

from gcs import actions, cli


@pytest.mark.parametrize("argv, words", [
    (["--duration", "0"], "argument --duration: must be a number of seconds > 0 and <= 1e+06, got 0"),
    (["--duration", "x"], "argument --duration: expected a number of seconds > 0 and <= 1e+06, got 'x'"),
    (["--duration", "nan"], "argument --duration: must be a number of seconds > 0"),
    (["--goto", "1", "2"], "argument --goto: goto takes N E D [YAW]"),
    (["--goto", "1", "2", "5"], "argument --goto: down (NED: negative is up) must be between -500 and 0 m"),
    (["--goto", "1", "2", "-1", "720"], "argument --goto: yaw must be between -360 and 360 deg"),
    (["--param", "SMC_ETA1"], "argument --param: expected NAME=VALUE"),
    (["--param", "SMC ETA=1"], "argument --param: parameter name must be"),
    (["--connect", "14550"], "argument --connect: expected a pymavlink URL"),
    (["--connect", "udpin:0.0.0.0:99999"], "argument --connect: expected HOST:PORT with PORT 1-65535"),
    (["--forward", "udpout:host"], "argument --forward: expected HOST:PORT"),
    (["--connect", "udpin:0.0.0.0:14553-14550"], "argument --connect: expected a port range FIRST-LAST"),
    (["--connect", "udpin:0.0.0.0:65535-65536"], "argument --connect: expected a port range FIRST-LAST within 1-65535"),
    (["--connect", "udpin:0.0.0.0:1000-2000"], "argument --connect: at most 64 links, got 1001"),
    (["--connect", "udpin:0.0.0.0:14550-14551", "--connect", "udpin:0.0.0.0:14551"],
     "argument --connect: a URL given twice"),
    (["--connect", "udpin:0.0.0.0:14550-14551", "--forward", "udpout:127.0.0.1:14560"],
     "argument --forward: bridges one link"),
    (["--target-system", "300"], "argument --target-system: must be an integer 0-255, got 300"),
    (["--target-system", "1.5"], "argument --target-system: expected an integer 0-255, got '1.5'"),
    (["--refresh-hz", "100"], "argument --refresh-hz: must be a rate 1-30 Hz, got 100"),
    (["--replay-speed", "0"], "argument --replay-speed: must be a factor 0.01-100, got 0"),
    (["--schedule", "/nonexistent/plan.txt"], "argument --schedule: cannot read"),
    (["--replay", "/nonexistent.tlog"], "argument --replay: no such file"),
])
def test_bad_flags_exit_2_with_usage_and_the_flag_named(argv, words, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.parse_args(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert lines[0].startswith("usage: gcs-monitor ")
    assert lines[-1].startswith("gcs-monitor: error: ") and words in lines[-1]


def test_replay_refuses_flags_that_send(tmp_path, capsys):
    log = tmp_path / "x.tlog"
    log.write_bytes(b"")
    with pytest.raises(SystemExit):
        cli.parse_args(["--replay", str(log), "--goto", "1", "1", "-1"])
    err = capsys.readouterr().err
    assert "argument --replay: plays a log and sends nothing; it cannot be combined with --goto" in err


def test_bad_schedule_line_is_named(tmp_path, capsys):
    plan = tmp_path / "plan.txt"
    plan.write_text("0 0 0 -1\n2 0 0 +1\n")
    with pytest.raises(SystemExit):
        cli.parse_args(["--schedule", str(plan)])
    assert f"argument --schedule: {plan} line 2: down" in capsys.readouterr().err


def test_good_flags_become_actions(tmp_path):
    args = cli.parse_args(["--param", "SMC_ETA1=2", "--goto", "0.8", "0.8", "-0.8", "--duration", "5",
                           "--sitl", "--speed", "2"])
    assert args.start_actions == [actions.SetParam("SMC_ETA1", 2.0), actions.Goto(0.8, 0.8, -0.8, None)]
    assert args.headless and args.sitl == ["--speed", "2"]


def test_several_links_and_port_ranges_in_order(tmp_path):
    args = cli.parse_args(["--connect", "udpin:0.0.0.0:14550-14552", "--connect", "tcp:127.0.0.1:5760"])
    assert args.connect == ["udpin:0.0.0.0:14550", "udpin:0.0.0.0:14551", "udpin:0.0.0.0:14552",
                            "tcp:127.0.0.1:5760"]
    assert cli.parse_args(["--connect", "udpin:0.0.0.0:14550"]).connect == ["udpin:0.0.0.0:14550"]
    goto = tmp_path / "fleet.goto"
    goto.write_text("2:5 1 0 -1\n7 0 1 -1\n")
    args = cli.parse_args(["--connect", "udpin:0.0.0.0:14550-14552", "--fleet-goto", str(goto)])
    assert [key for key, _ in args.fleet_goto_entries] == [(2, 5), (0, 7)]


def test_a_fleet_goto_vehicle_on_a_link_not_given_is_an_error(tmp_path, capsys):
    goto = tmp_path / "fleet.goto"
    goto.write_text("3:5 1 0 -1\n")
    with pytest.raises(SystemExit):
        cli.parse_args(["--connect", "udpin:0.0.0.0:14550-14551", "--fleet-goto", str(goto)])
    assert "argument --fleet-goto: vehicle 3:5 is on link 3, but there are 2 links (0-1)" in capsys.readouterr().err
