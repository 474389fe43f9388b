"""The command line: start-up lines, bad flags (argparse's usage and one `sitl-quad: error:` line
naming the flag and, for a number, its range; exit 2, no traceback), busy ports (one line naming
the flag and the port) and a real-time flight with --speed."""

from __future__ import annotations

import math
import socket
import time

import pytest

from sitl import params
from sitl.mav import protocol
from vehicle_client import (MODE_HOLD, MODE_LAND, Vehicle, free_port, mavlink, run_cli)

ERROR_PREFIX = "sitl-quad: error: "
DT = params.BY_SYMBOL["dt"]
DT_RANGE = f"[{DT.low:g}, {DT.high:g}]"


def error_line(proc) -> str:
    """The one `sitl-quad: error: ...` line of a run that must have failed with exit code 2."""
    err = proc.stderr
    assert proc.returncode == 2, f"exit code {proc.returncode}, want 2; stderr:\n{err}"
    assert "Traceback" not in err, f"traceback on stderr:\n{err}"
    errors = [ln for ln in err.splitlines() if ln.startswith(ERROR_PREFIX)]
    assert len(errors) == 1, f"want one {ERROR_PREFIX!r} line, got {len(errors)}:\n{err}"
    return errors[0]


def assert_usage_error(proc, flag: str, or_names: str | None = None, allowed: str | None = None) -> str:
    """argparse's usage, then the error line naming `flag` (or `or_names`) and the `allowed` range."""
    line = error_line(proc)
    assert proc.stderr.startswith("usage: sitl-quad"), f"no usage before the error:\n{proc.stderr}"
    assert flag in line or (or_names is not None and or_names in line), \
        f"the error line does not name {flag}" + (f" (or {or_names})" if or_names else "") + f": {line!r}"
    if allowed is not None:
        assert allowed in line, f"the error line does not give the allowed range {allowed}: {line!r}"
    return line


BAD_FLAGS = [
    (["--dt", "9"], "--dt", DT_RANGE),
    (["--dt", "0"], "--dt", DT_RANGE),
    (["--dt", "abc"], "--dt", None),
    (["--speed", "-1"], "--speed", "[0.01, 1000]"),
    (["--speed", "0"], "--speed", "[0.01, 1000]"),
    (["--speed", "nan"], "--speed", "[0.01, 1000]"),
    (["--home", "100,0,0"], "--home", "[-90, 90]"),
    (["--home", "0,200,0"], "--home", "[-180, 180]"),
    (["--home", "1,2"], "--home", None),
    (["--home", "a,b,c"], "--home", None),
    (["--instance", "-1"], "--instance", "[0, 253]"),
    (["--instance", "254"], "--instance", "[0, 253]"),  # system id 255 is the ground station's
    (["--autopilot", "ardupilot"], "--autopilot", "px4"),
    (["--paper", "4.3"], "--paper", "4.1"),
    (["--param", "NO_SUCH_PARAM=1"], "--param", None),
    (["--param", "MIS_TAKEOFF_ALT=1000"], "--param", None),
    (["--param", "MIS_TAKEOFF_ALT"], "--param", None),
    (["--seed", "x"], "--seed", None),
    (["--udp", "notaport"], "--udp", None),
    (["--udp", "70000"], "--udp", "[1, 65535]"),
    (["--tcp", "-5"], "--tcp", "[1, 65535]"),
    (["--config", "/nonexistent/dir/vehicle.toml"], "--config", None),  # (naming the file is enough)
    (["--target-host", "no-such-host.invalid"], "--target-host", None),
    (["--bogus-flag"], "--bogus-flag", None),
]


@pytest.mark.parametrize("args,flag,allowed", BAD_FLAGS, ids=[" ".join(a) for a, _, _ in BAD_FLAGS])
def test_bad_flag_is_a_usage_error_naming_the_flag_exit_2(args, flag, allowed):
    # --lockstep and a real --udp so that, were the flag accepted, the vehicle would exit on 'quit'
    proc = run_cli(["--lockstep", "--udp", str(free_port())] + args)
    assert_usage_error(proc, flag, or_names=args[1] if flag == "--config" else None, allowed=allowed)


@pytest.mark.parametrize("content", ["MIS_TAKEOFF_ALT = 1000\n", "NO_SUCH_PARAM = 1\n", "this is [not toml\n"])
def test_bad_config_file_is_a_usage_error_exit_2(tmp_path, content):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(content)
    proc = run_cli(["--lockstep", "--udp", str(free_port()), "--config", str(cfg)])
    assert_usage_error(proc, "--config", or_names=cfg.name)


def assert_one_line_error(proc, flag: str, port: int) -> None:
    """A run-time failure (not a bad flag): exactly one stderr line, naming the flag and the port."""
    line = error_line(proc)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines == [line], f"want only the error line on stderr, got:\n{proc.stderr}"
    assert flag in line and str(port) in line, f"the error line does not name {flag} and port {port}: {line!r}"


def test_busy_tcp_port_is_a_one_line_error_exit_2():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        proc = run_cli(["--lockstep", "--udp", str(free_port()), "--tcp", str(port)])
    assert_one_line_error(proc, "--tcp", port)


def test_busy_udp_local_port_is_a_one_line_error_exit_2():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("0.0.0.0", 0))
        local = s.getsockname()[1]
        proc = run_cli(["--lockstep", "--udp", f"{free_port()}:{local}"])
    assert_one_line_error(proc, "--udp", local)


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


def test_first_start_on_a_cold_numba_cache_flies_at_once_says_it_compiles_then_switches(
        start_vehicle, tmp_path, monkeypatch):
    """The README's first command on a fresh install (an empty numba cache), the paper's 4.1 live:
    HEARTBEAT and sane telemetry while the kernels compile in the background (stderr and a
    STATUSTEXT say so), then the vehicle says the compiled kernels are in use and flies on, its
    clock unbroken."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba-cache"))
    v = start_vehicle("--paper", "4.1", lockstep=False, start_timeout=120.0)
    v.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.text == protocol.COMPILING_TEXT, 60.0,
               "the vehicle saying it compiles")
    done = v.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.text == protocol.COMPILED_TEXT, 600.0,
                      "the vehicle saying its compiled kernels are in use")
    v.wait_for(lambda m: m.get_type() == "HEARTBEAT", 3.0, "a HEARTBEAT after the switch")
    before = [r for r in v.log if r.wall < done.wall]
    after = [r for r in v.log if r.wall > done.wall]
    assert any(r.type == "HEARTBEAT" for r in before)
    att_before = [r.msg for r in before if r.type == "ATTITUDE"]
    assert len(att_before) > 10, "hardly any ATTITUDE while compiling"
    for m in att_before:  # the paper's hover toward (0.8, 0.8, 0.8) m: level, finite
        assert all(math.isfinite(x) for x in (m.roll, m.pitch, m.yaw)) and abs(m.roll) < 0.5 and abs(m.pitch) < 0.5
    ned = [r.msg for r in before if r.type == "LOCAL_POSITION_NED"]
    assert ned and all(math.isfinite(m.z) and -3.0 < m.z < 0.5 for m in ned)
    boot = [r.msg.time_boot_ms for r in v.log if r.type == "ATTITUDE"]
    assert boot[0] < 1000 and all(b > a for a, b in zip(boot, boot[1:])), "ATTITUDE's clock broke"
    assert any(r.type == "ATTITUDE" for r in after)
    assert abs(v.last["LOCAL_POSITION_NED"].z + 0.8) < 0.3  # flying the experiment, compiled now
    err = "\n".join(v.stderr_all)
    said = [i for i, line in enumerate(v.stderr_all) if "compiling the numba kernels" in line]
    switched = [i for i, line in enumerate(v.stderr_all) if "compiled kernels in use" in line]
    assert said and switched and said[0] < switched[0], err
    assert "Traceback" not in err and "refused a value" not in err, err
