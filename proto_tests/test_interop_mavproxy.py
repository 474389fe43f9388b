"""MAVProxy (the real `mavproxy.py`, headless) against a real sitl-quad on loopback.

What a new user does: start `sitl-quad --udp PORT`, then `mavproxy.py --master udpin:127.0.0.1:PORT`
and type commands. MAVProxy runs interactive on a pipe here (in `--daemon`/`--non-interactive`
mode it reads no commands at all, and `--cmd` runs before the first packet, when a `udpin:`
master cannot send yet). Each test starts its own vehicle and MAVProxy and stops both by PID.

Needs the 'interop' extra (MAVProxy); skipped when MAVProxy is not installed.
"""

from __future__ import annotations

import json
import lzma
import re
import socket
import time

import pytest

import interop_helpers as ih
from sitl import params as sitl_params

pytestmark = pytest.mark.interop

pytest.importorskip("MAVProxy", exc_type=ImportError,
                    reason="MAVProxy is not installed/importable: pip install -e '.[interop]'")
if ih.script("mavproxy.py") is None:
    pytest.skip("the MAVProxy package is there but its mavproxy.py script is not", allow_module_level=True)

PX4_MODE_NAMES = {"MANUAL", "STABILIZED", "ACRO", "RATTITUDE", "ALTCTL", "POSCTL", "LOITER", "MISSION", "RTL",
                  "LAND", "RTGS", "FOLLOWME", "OFFBOARD", "TAKEOFF"}
MODE_HOLD = 0x03040000  # PX4 AUTO.LOITER: (sub_mode << 24) | (main_mode << 16)
MODE_TAKEOFF = 0x02040000
MODE_LAND = 0x06040000
CONNECT_TIMEOUT_S = 15.0
STEP_TIMEOUT_S = 10.0


@pytest.fixture
def session(tmp_path):
    """(sitl, mavproxy): a real-time sitl-quad sending to a free port, MAVProxy listening there."""
    port = ih.free_port()
    started: list[ih.Proc] = []
    try:
        sitl = ih.Sitl(udp=[port])
        started.append(sitl)
        mp = ih.MavProxy(f"udpin:127.0.0.1:{port}", tmp_path / "mavproxy")
        started.append(mp)
        yield sitl, mp
    finally:
        for p in reversed(started):
            p.stop()


def wait_connected(mp: ih.MavProxy) -> float:
    t, _ = mp.wait_for(r"Detected vehicle 1:1 on link 0", CONNECT_TIMEOUT_S)
    mp.wait_for(r"online system 1", STEP_TIMEOUT_S)
    return t


def watch_heartbeats(mp: ih.MavProxy) -> None:
    """`watch HEARTBEAT`: MAVProxy prints every heartbeat, the vehicle's as `< HEARTBEAT {...}`.
    (Its own "Mode X" announcements come at most every 2 s and skip short modes.)"""
    mp.command("watch HEARTBEAT", r"Watching \['HEARTBEAT'\]")


def wait_mode(mp: ih.MavProxy, name: str, custom_mode: int, since: int, timeout: float = STEP_TIMEOUT_S) -> None:
    """Wait for a vehicle heartbeat with custom_mode (after `since`), then check the name MAVProxy
    gives it: its prompt, which it re-prints as "NAME> " in front of the first line after a change."""
    mp.wait_for(rf"< HEARTBEAT \{{type : 2, autopilot : 12, .*custom_mode : {custom_mode},", timeout, since=since)
    assert mp.prompt_at(mp.last_index) == name, mp.tail(8)


def test_mavproxy_ftp_gets_the_component_metadata_and_is_refused_the_rest(session, tmp_path):
    """MAVProxy's own FTP client (its session ids, its burst reads) downloads the parameter
    metadata QGroundControl reads; a listing is refused (UnknownCommand) and MAVProxy says so."""
    sitl, mp = session
    wait_connected(mp)
    mp.wait_for(r"Received (\d+) parameters", 20.0)  # after its @PARAM/param.pck try was refused
    dest = tmp_path / "parameters.json.xz"
    _, m = mp.command(f"ftp get /etc/extras/parameters.json.xz {dest}", r"Wrote (\d+) bytes to", 20.0)
    size = int(m.group(1))
    deadline = time.monotonic() + STEP_TIMEOUT_S  # MAVProxy prints "Wrote" before it closes the file
    while not (dest.exists() and dest.stat().st_size == size) and time.monotonic() < deadline:
        time.sleep(0.05)
    doc = json.loads(lzma.decompress(dest.read_bytes()))
    assert [e["name"] for e in doc["parameters"]] == [p.mav_name for p in sitl_params.PARAMS]
    mp.command("ftp list /", r"LIST: OP .*opcode:129 req_opcode:3 size:1 .*\[7\]", STEP_TIMEOUT_S)
    assert sitl.proc.poll() is None


def test_mavproxy_sees_vehicle_and_fetches_every_parameter(session):
    sitl, mp = session
    t_detect = wait_connected(mp)
    n = len(sitl_params.PARAMS)
    t_params, m = mp.wait_for(r"Received (\d+) parameters", 20.0)
    assert int(m.group(1)) == n
    # the full table is saved: same names as the vehicle declares, nothing missing or extra
    _, m = mp.wait_for(r"Saved (\d+) parameters to (\S+)", STEP_TIMEOUT_S)
    assert int(m.group(1)) == n
    saved = {}
    for line in open(m.group(2)).read().splitlines():
        if line.strip() and not line.startswith("#"):
            name, value = line.split()[:2]
            saved[name] = float(value)
    assert set(saved) == {p.mav_name for p in sitl_params.PARAMS}
    assert saved["MIS_TAKEOFF_ALT"] == pytest.approx(2.5)
    assert mp.matching(r"No heartbeat|link 1 down|Failed to load module") == []
    print(f"\nMAVProxy: vehicle detected {t_detect:.2f} s after start, {n} parameters at {t_params:.2f} s")

    # read one back and write one: the vehicle's PARAM_VALUE echo is what `param watch` prints
    mp.command("param show MIS_TAKEOFF_ALT", r"MIS_TAKEOFF_ALT\s+2\.5\b")
    mp.send("param watch MIS_TAKEOFF_ALT")
    mp.command("param set MIS_TAKEOFF_ALT 3.5", r"> MIS_TAKEOFF_ALT=3\.500000")
    mp.command("param show MIS_TAKEOFF_ALT", r"MIS_TAKEOFF_ALT\s+3\.5\b")
    # a value outside the declared range is refused, and MAVProxy says so
    mark = mp.send("param set QUAD_G 1000")
    mp.wait_for(r"Param rejected: QUAD_G", STEP_TIMEOUT_S, since=mark)
    mp.wait_for(r"Failed to set QUAD_G to 1000", STEP_TIMEOUT_S, since=mark)


def test_mavproxy_arms_and_disarms(session):
    sitl, mp = session
    wait_connected(mp)
    mp.command("status HEARTBEAT", r"HEARTBEAT \{type : 2, autopilot : 12, base_mode : 1,")
    watch_heartbeats(mp)
    mark = mp.send("arm throttle")
    mp.wait_for(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", STEP_TIMEOUT_S, since=mark)
    mp.wait_for(r"^(?:\S+> )*ARMED$", STEP_TIMEOUT_S, since=mark)
    # PX4 mode names (pymavlink's interpret_px4_mode): an armed sitl-quad holds, AUTO.LOITER
    wait_mode(mp, "LOITER", MODE_HOLD, mark)
    mp.command("status HEARTBEAT", r"base_mode : 129, custom_mode : 50593792")
    mark = mp.send("disarm")
    mp.wait_for(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", STEP_TIMEOUT_S, since=mark)
    mp.wait_for(r"^(?:\S+> )*DISARMED$", STEP_TIMEOUT_S, since=mark)
    _, m = mp.command("mode", r"Available modes:\s+(.*)")
    assert set(re.split(r",\s*", m.group(1).strip())) == PX4_MODE_NAMES


def test_mavproxy_takeoff_and_land_by_px4_mode(session):
    """MAVProxy's `mode TAKEOFF` fails for any PX4 vehicle (test_mavproxy_mode_command), so the
    user sends DO_SET_MODE by hand: `long DO_SET_MODE 1 4 2` (AUTO.TAKEOFF), `long NAV_LAND`."""
    sitl, mp = session
    wait_connected(mp)
    mp.wait_for(r"Received \d+ parameters", 20.0)
    watch_heartbeats(mp)
    mark = mp.send("arm throttle")
    wait_mode(mp, "LOITER", MODE_HOLD, mark)
    mark = mp.send("long DO_SET_MODE 1 4 2")
    mp.wait_for(r"COMMAND_ACK: DO_SET_MODE: ACCEPTED", STEP_TIMEOUT_S, since=mark)
    mp.wait_for(r"Takeoff to 2\.50 m", STEP_TIMEOUT_S, since=mark)
    wait_mode(mp, "TAKEOFF", MODE_TAKEOFF, mark)
    mark = mp.wait_for(r"Takeoff complete", 30.0, since=mark) and mp.mark()
    wait_mode(mp, "LOITER", MODE_HOLD, mark)
    _, m = mp.command("status GLOBAL_POSITION_INT", r"GLOBAL_POSITION_INT \{.*relative_alt : (-?\d+)")
    assert int(m.group(1)) == pytest.approx(2500, abs=300)  # mm above home
    mark = mp.send("long NAV_LAND")
    mp.wait_for(r"COMMAND_ACK: NAV_LAND: ACCEPTED", STEP_TIMEOUT_S, since=mark)
    wait_mode(mp, "LAND", MODE_LAND, mark)
    mp.wait_for(r"^(?:\S+> )*DISARMED$", 30.0, since=mark)  # PX4-style auto-disarm on touchdown


def test_mavproxy_mode_command(session):
    """`mode TAKEOFF`. MAVProxy 1.8.75 cannot do it for any PX4 vehicle: cmd_mode
    (MAVProxy/modules/mavproxy_mode.py) looks the name up in pymavlink's px4_map and hands the
    (base_mode, main_mode, sub_mode) tuple to set_mode(), which packs it as one float param ->
    "ERROR in command ['TAKEOFF']: required argument is not a float". Reported as xfail while that
    is so (the workaround, `long DO_SET_MODE 1 4 2`, is in docs/connect.md); passes once fixed."""
    sitl, mp = session
    wait_connected(mp)
    watch_heartbeats(mp)
    mark = mp.send("arm throttle")
    wait_mode(mp, "LOITER", MODE_HOLD, mark)
    mark = mp.send("mode TAKEOFF")
    _, m = mp.wait_for(r"COMMAND_ACK: DO_SET_MODE: (\w+)|ERROR in command \['TAKEOFF'\]: (.*)", STEP_TIMEOUT_S,
                       since=mark)
    if m.group(2) is not None:
        pytest.xfail(f"MAVProxy's `mode` command is broken for PX4 vehicles: {m.group(2)}")
    assert m.group(1) == "ACCEPTED"
    wait_mode(mp, "TAKEOFF", MODE_TAKEOFF, mark)


def test_mavproxy_names_the_idle_mode(session):
    """A disarmed sitl-quad reports Hold (AUTO.LOITER) as a disarmed PX4 does. (It used to send
    AUTO.READY, which PX4 never reports and pymavlink names UNKNOWN: 'Mode UNKNOWN', 'UNKNOWN>'.)"""
    sitl, mp = session
    wait_connected(mp)
    _, m = mp.wait_for(r"Mode (\S+)", STEP_TIMEOUT_S)
    assert m.group(1) == "LOITER"
    assert mp.prompt_at(mp.last_index) == "LOITER"


def test_mavproxy_takeoff_command_like_px4(session):
    """MAVProxy's `takeoff 5` sends NAV_TAKEOFF param7 = 5, meant as metres above home (ArduPilot).
    For PX4 param7 is AMSL, and PX4 raises a value below home + MIS_TAKEOFF_ALT to that, says
    "Using minimum takeoff altitude" and accepts; sitl-quad does the same."""
    sitl, mp = session
    wait_connected(mp)
    mp.command("arm throttle", r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED")
    mark = mp.send("takeoff 5")
    mp.wait_for(r"COMMAND_ACK: NAV_TAKEOFF: ACCEPTED", STEP_TIMEOUT_S, since=mark)
    mp.wait_for(r"Using minimum takeoff altitude: 2\.50 m", STEP_TIMEOUT_S, since=mark)
    mp.wait_for(r"Takeoff complete", 30.0, since=mark)
    _, m = mp.command("status GLOBAL_POSITION_INT", r"GLOBAL_POSITION_INT \{.*relative_alt : (-?\d+)")
    assert int(m.group(1)) == pytest.approx(2500, abs=300)


def test_mavproxy_shows_a_long_statustext_whole(session):
    """A reason longer than STATUSTEXT's 50 bytes goes out in MAVLink 2 chunks (id, chunk_seq);
    MAVProxy reassembles them into one line."""
    sitl, mp = session
    wait_connected(mp)
    mark = mp.send("long NAV_TAKEOFF 0 0 0 0 0 0 638")  # 150 m above the 488 m home: refused
    mp.wait_for(r"COMMAND_ACK: NAV_TAKEOFF: DENIED", STEP_TIMEOUT_S, since=mark)
    mp.wait_for(r"AP: Takeoff denied: altitude 150\.00 m outside \[0\.1, 100\] m$", STEP_TIMEOUT_S, since=mark)


def test_mavproxy_over_tcp(tmp_path):
    """ArduPilot-SITL style: `sitl-quad --tcp PORT`, `mavproxy.py --master tcp:127.0.0.1:PORT`."""
    port = ih.free_port(socket.SOCK_STREAM)
    started: list[ih.Proc] = []
    try:
        started.append(ih.Sitl(tcp=[port]))
        mp = ih.MavProxy(f"tcp:127.0.0.1:{port}", tmp_path / "mavproxy")
        started.append(mp)
        wait_connected(mp)
        _, m = mp.wait_for(r"Received (\d+) parameters", 20.0)
        assert int(m.group(1)) == len(sitl_params.PARAMS)
        mark = mp.send("arm throttle")
        mp.wait_for(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", STEP_TIMEOUT_S, since=mark)
        mp.wait_for(r"^(?:\S+> )*ARMED$", STEP_TIMEOUT_S, since=mark)  # on the next heartbeat
        mark = mp.send("disarm")
        mp.wait_for(r"^(?:\S+> )*DISARMED$", STEP_TIMEOUT_S, since=mark)
    finally:
        for p in reversed(started):
            p.stop()


MODE_MISSION = 0x04040000
MODE_RTL = 0x05040000


def test_mavproxy_wp_load_list_and_fly(tmp_path):
    """`wp load` of a QGC WPL 110 file (takeoff, three waypoints, return), `wp list` back, then
    `arm throttle` and AUTO.MISSION: the vehicle flies it and ends in RTL."""
    home = (47.397742, 8.545594)
    lines = ["QGC WPL 110", "0\t1\t3\t22\t0\t0\t0\t0\t0\t0\t5\t1"]
    for seq, (dn, de) in enumerate(((4.0, 0.0), (4.0, 4.0), (0.0, 4.0)), start=1):
        lat = home[0] + dn / 111319.49
        lon = home[1] + de / (111319.49 * 0.676933)
        lines.append(f"{seq}\t0\t3\t16\t0\t1\t0\t0\t{lat:.8f}\t{lon:.8f}\t5\t1")
    lines.append("4\t0\t2\t20\t0\t0\t0\t0\t0\t0\t0\t1")
    plan = tmp_path / "square.txt"
    plan.write_text("\n".join(lines) + "\n")
    port = ih.free_port()
    started: list[ih.Proc] = []
    try:
        started.append(ih.Sitl("--speed", "4", udp=[port]))
        mp = ih.MavProxy(f"udpin:127.0.0.1:{port}", tmp_path / "mavproxy")
        started.append(mp)
        wait_connected(mp)
        mark = mp.send(f"wp load {plan}")
        mp.wait_for(r"Loaded 5 waypoints from", STEP_TIMEOUT_S, since=mark)
        mp.wait_for(r"Sent all 5 waypoints", STEP_TIMEOUT_S, since=mark)
        mp.wait_for(r"Mission of 5 items accepted", STEP_TIMEOUT_S, since=mark)
        mark = mp.send("wp list")
        mp.wait_for(r"Saved 5 waypoints to", STEP_TIMEOUT_S, since=mark)
        watch_heartbeats(mp)
        mark = mp.send("arm throttle")
        mp.wait_for(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", STEP_TIMEOUT_S, since=mark)
        # `mode MISSION` hits MAVProxy 1.8.75's PX4 mode bug (test_mavproxy_mode_command): the
        # documented workaround, DO_SET_MODE with PX4's AUTO (4) / MISSION (4)
        mark = mp.send("long DO_SET_MODE 1 4 4")
        mp.wait_for(r"COMMAND_ACK: DO_SET_MODE: ACCEPTED", STEP_TIMEOUT_S, since=mark)
        wait_mode(mp, "MISSION", MODE_MISSION, mark)
        mp.wait_for(rf"< HEARTBEAT \{{type : 2, autopilot : 12, .*custom_mode : {MODE_RTL},", 60.0, since=mark)
    finally:
        for p in reversed(started):
            p.stop()


# --- MAVLink 2 signing ------------------------------------------------------------------------------
SIGNING_PASSPHRASE = "interop-signing-passphrase"
"""One word: MAVProxy takes the first word after `signing setup` as the passphrase."""


@pytest.fixture
def signing_session(tmp_path):
    """Factory: (sitl, mavproxy over UDP, or over the TCP link when secure) with the given sitl-quad
    arguments; both stopped by PID afterwards."""
    started: list[ih.Proc] = []

    def start(*sitl_args: str, secure: bool = False):
        if secure:  # the key is set over the secure link (TCP) only
            port = ih.free_port(socket.SOCK_STREAM)
            sitl, master = ih.Sitl(*sitl_args, tcp=[port]), f"tcp:127.0.0.1:{port}"
        else:
            port = ih.free_port()
            sitl, master = ih.Sitl(*sitl_args, udp=[port]), f"udpin:127.0.0.1:{port}"
        started.append(sitl)
        mp = ih.MavProxy(master, tmp_path / f"mavproxy{len(started)}")
        started.append(mp)
        return sitl, mp

    yield start
    for p in reversed(started):
        p.stop()


def test_mavproxy_signing_setup_keys_and_flies_the_vehicle(signing_session, tmp_path):
    """`signing setup PASSPHRASE` sends SETUP_SIGNING (SHA-256 of the passphrase) and signs from then
    on; the vehicle stores the key, drops unsigned frames and flies for the signed MAVProxy."""
    import hashlib
    import json

    store = tmp_path / "signing.json"
    sitl, mp = signing_session("--signing-store", str(store), secure=True)
    wait_connected(mp)
    mark = mp.send(f"signing setup {SIGNING_PASSPHRASE}")
    mp.wait_for(r"Setup signing key", STEP_TIMEOUT_S, since=mark)
    mp.wait_for(r"Signing enabled", STEP_TIMEOUT_S, since=mark)
    assert json.loads(store.read_text())["key"] == hashlib.sha256(SIGNING_PASSPHRASE.encode()).hexdigest()
    watch_heartbeats(mp)
    mark = mp.send("arm throttle")
    mp.wait_for(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", STEP_TIMEOUT_S, since=mark)
    mark = mp.send("long DO_SET_MODE 1 4 2")
    mp.wait_for(r"COMMAND_ACK: DO_SET_MODE: ACCEPTED", STEP_TIMEOUT_S, since=mark)
    mp.wait_for(r"Takeoff complete", 30.0, since=mark)
    mark = mp.send("long NAV_LAND")
    mp.wait_for(r"COMMAND_ACK: NAV_LAND: ACCEPTED", STEP_TIMEOUT_S, since=mark)
    mp.wait_for(r"^(?:\S+> )*DISARMED$", 30.0, since=mark)
    assert not mp.matching(r"Dropped unsigned"), "MAVProxy sent unsigned frames after signing setup"


def test_mavproxy_signing_setup_over_udp_is_refused(signing_session):
    """Over UDP (anyone on the network) the unsigned SETUP_SIGNING is refused and said so; the
    vehicle stays unsigned and obeys the unsigned MAVProxy."""
    sitl, mp = signing_session()
    wait_connected(mp)
    mark = mp.send(f"signing setup {SIGNING_PASSPHRASE}")
    mp.wait_for(r"AP: Signing setup refused: unsigned, not on a secure link \(TCP\)", STEP_TIMEOUT_S, since=mark)
    mp.command("signing remove", r"Removed signing")
    mark = mp.send("arm throttle")
    mp.wait_for(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", STEP_TIMEOUT_S, since=mark)
    assert not mp.matching(r"Signing enabled", since=mark)


def test_unsigned_mavproxy_cannot_arm_a_signing_vehicle(signing_session):
    sitl, mp = signing_session("--signing-key", SIGNING_PASSPHRASE)
    wait_connected(mp)  # MAVProxy reads signed telemetry without the key (it does not check it)
    first = mp.mark()
    for _ in range(5):  # the vehicle reports one dropped frame per cause per second: MAVProxy's
        mark = mp.send("arm throttle")  # unsigned heartbeats may take the second, so ask again
        try:
            mp.wait_for(r"Dropped unsigned msg 76", 2.0, since=mark)
            break
        except TimeoutError:
            continue
    else:
        raise AssertionError("the vehicle never reported dropping the unsigned COMMAND_LONG (76)")
    assert not mp.matching(r"COMMAND_ACK: COMPONENT_ARM_DISARM", since=first)
    mp.command("status HEARTBEAT", r"HEARTBEAT \{type : 2, autopilot : 12, base_mode : 1,")
    # with the key (locally only: `signing key`), the same command is carried out
    mp.command(f"signing key {SIGNING_PASSPHRASE}", r"Setup signing key")
    mark = mp.send("arm throttle")
    mp.wait_for(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", STEP_TIMEOUT_S, since=mark)
