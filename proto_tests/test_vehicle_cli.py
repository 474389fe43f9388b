"""The command line: start-up lines, bad flags and busy ports (exit 2, one line on stderr naming the
flag, no traceback), and a real-time flight with --speed."""

from __future__ import annotations

import math
import socket
import time

import pytest

from vehicle_client import (MODE_HOLD, MODE_LAND, Vehicle, free_port, mavlink, run_cli)


def _assert_usage_error(proc, flag: str, or_names: str | None = None):
    err = proc.stderr
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert proc.returncode == 2, f"exit code {proc.returncode}, want 2; stderr:\n{err}"
    assert "Traceback" not in err, f"traceback on stderr:\n{err}"
    assert len(lines) == 1, f"want a one-line error, got {len(lines)} lines:\n{err}"
    assert flag in lines[0] or (or_names is not None and or_names in lines[0]), \
        f"the error line does not name {flag}" + (f" (or {or_names})" if or_names else "") + f": {lines[0]!r}"


BAD_FLAGS = [
    (["--dt", "9"], "--dt"),
    (["--dt", "0"], "--dt"),
    (["--dt", "abc"], "--dt"),
    (["--speed", "-1"], "--speed"),
    (["--speed", "0"], "--speed"),
    (["--speed", "nan"], "--speed"),
    (["--home", "100,0,0"], "--home"),
    (["--home", "0,200,0"], "--home"),
    (["--home", "1,2"], "--home"),
    (["--home", "a,b,c"], "--home"),
    (["--instance", "-1"], "--instance"),
    (["--autopilot", "ardupilot"], "--autopilot"),
    (["--paper", "4.3"], "--paper"),
    (["--param", "NO_SUCH_PARAM=1"], "--param"),
    (["--param", "MIS_TAKEOFF_ALT=1000"], "--param"),
    (["--param", "MIS_TAKEOFF_ALT"], "--param"),
    (["--seed", "x"], "--seed"),
    (["--udp", "notaport"], "--udp"),
    (["--udp", "70000"], "--udp"),
    (["--tcp", "-5"], "--tcp"),
    (["--config", "/nonexistent/dir/vehicle.toml"], "--config"),  # (naming the file is enough)
    (["--target-host", "no-such-host.invalid"], "--target-host"),
    (["--bogus-flag"], "--bogus-flag"),
]


@pytest.mark.parametrize("args,flag", BAD_FLAGS, ids=[" ".join(a) for a, _ in BAD_FLAGS])
def test_bad_flag_is_a_one_line_error_exit_2(args, flag):
    # --lockstep and a real --udp so that, were the flag accepted, the vehicle would exit on 'quit'
    proc = run_cli(["--lockstep", "--udp", str(free_port())] + args)
    _assert_usage_error(proc, flag, or_names=args[1] if flag == "--config" else None)


@pytest.mark.parametrize("content", ["MIS_TAKEOFF_ALT = 1000\n", "NO_SUCH_PARAM = 1\n", "this is [not toml\n"])
def test_bad_config_file_is_a_one_line_error_exit_2(tmp_path, content):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(content)
    proc = run_cli(["--lockstep", "--udp", str(free_port()), "--config", str(cfg)])
    _assert_usage_error(proc, "--config", or_names=cfg.name)


def test_busy_tcp_port_is_a_one_line_error_exit_2():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        proc = run_cli(["--lockstep", "--udp", str(free_port()), "--tcp", str(port)])
    _assert_usage_error(proc, "--tcp")


def test_busy_udp_local_port_is_a_one_line_error_exit_2():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("0.0.0.0", 0))
        local = s.getsockname()[1]
        proc = run_cli(["--lockstep", "--udp", f"{free_port()}:{local}"])
    _assert_usage_error(proc, "--udp")


def test_startup_lines_and_quit(start_vehicle):
    local = free_port()
    tcp = free_port(socket.SOCK_STREAM)
    v: Vehicle = start_vehicle("--tcp", str(tcp))
    before_ready = v.stdout_all[:v.stdout_all.index("ready")]
    assert before_ready and all(line.startswith("link ") for line in before_ready), \
        f"stdout before 'ready' should be one 'link ...' line per link (logs go to stderr): {before_ready}"
    assert any(link[0] == "udp" and link[2] == ("127.0.0.1", v.gcs_port) for link in v.links), v.links
    assert any(link[0] == "tcp" and link[1][1] == tcp for link in v.links), v.links
    assert local  # (a free port for nothing: keeps the two picks apart)
    k, t = v.step_raw(3)
    assert k == 3 and abs(t - 0.06) < 1e-9, f"stepped {k} t={t}"
    k, t = v.step_raw(7)
    assert k == 10 and abs(t - 0.2) < 1e-9
    v.proc.stdin.write("quit\n")
    v.proc.stdin.flush()
    assert v.proc.wait(timeout=5) == 0
    assert not any("Traceback" in line for line in v.stderr_all)


def test_udp_local_port_is_used(start_vehicle):
    local = free_port()
    v = start_vehicle(local_port=local)
    assert v.vehicle_addr is not None and v.vehicle_addr[1] == local, \
        f"--udp PORT:{local}: link line {v.links} does not send from port {local}"
    v.step(60)
    hbs = [r for r in v.log if r.type == "HEARTBEAT"]
    assert hbs, "nothing received from the PORT:LOCAL link"
    assert v.ack(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION) == mavlink.MAV_RESULT_ACCEPTED


def test_realtime_flight_with_speed(start_vehicle):
    """Real time at --speed 5, QGC style: takeoff (AMSL) before arming, hold, land, auto-disarm."""
    v = start_vehicle("--speed", "5", lockstep=False)
    wall0 = time.monotonic()
    v.wait_for(lambda m: m.get_type() == "HOME_POSITION", 3.0, "HOME_POSITION")
    home = v.home()
    v.gcs_heartbeat()
    nan = math.nan
    v.command_long(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, home[2] + 1.0)
    assert v.wait_for(lambda m: m.get_type() == "COMMAND_ACK", 1.0, "takeoff ACK").msg.result == \
        mavlink.MAV_RESULT_ACCEPTED
    v.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert v.wait_for(lambda m: m.get_type() == "COMMAND_ACK", 1.0, "arm ACK").msg.result == \
        mavlink.MAV_RESULT_ACCEPTED
    v.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_HOLD, 8.0, "HOLD after takeoff")
    v.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and abs(m.z + 1.0) < 0.1, 5.0, "at 1 m")
    v.command_long(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)
    assert v.wait_for(lambda m: m.get_type() == "COMMAND_ACK", 1.0, "land ACK").msg.result == \
        mavlink.MAV_RESULT_ACCEPTED
    v.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_LAND, 2.0, "LAND")
    v.wait_for(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
               8.0, "auto-disarm after touchdown")
    wall = time.monotonic() - wall0
    # sim time ran about 5x wall time: the HIL_STATE_QUATERNION clock says how far
    sim_s = v.last["HIL_STATE_QUATERNION"].time_usec / 1e6
    assert sim_s > 2.5 * wall, f"{sim_s:.1f} s simulated in {wall:.1f} s wall at --speed 5"
    assert sim_s < 7.5 * wall + 1.0, f"{sim_s:.1f} s simulated in {wall:.1f} s wall at --speed 5"


def test_realtime_rates_scale_with_speed(start_vehicle):
    """At --speed 4 the streams run at 4x their rate in wall time (loosely: the host is shared)."""
    v = start_vehicle("--speed", "4", lockstep=False)
    v.wait_for(lambda m: m.get_type() == "HEARTBEAT", 3.0)
    v.advance(0.5)
    n0 = len(v.log)
    t0 = time.monotonic()
    v.advance(2.0)
    span = time.monotonic() - t0
    hb = [r for r in v.log[n0:] if r.type == "HEARTBEAT"]
    att = [r for r in v.log[n0:] if r.type == "ATTITUDE"]
    assert 0.5 * 4 * span <= len(hb) <= 1.5 * 4 * span + 1, f"{len(hb)} heartbeats in {span:.2f} s at --speed 4"
    assert 0.5 * 100 * span <= len(att) <= 1.5 * 100 * span, f"{len(att)} ATTITUDE in {span:.2f} s at --speed 4"
