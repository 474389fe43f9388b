"""gcs-monitor end to end: real sitl-quad and real gcs-monitor subprocesses on loopback UDP.

A headless --goto flight is flown once (module fixture) and checked several ways: arrival, the
summary's estimation RMS against an independent computation from the vehicle's own streams, the tlog
read back by pymavlink, and a replay of that tlog giving the same statistics.
"""

from __future__ import annotations

import math
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_helpers import (Processes, free_port, pid_alive, processes, read_summary,  # noqa: F401
                         read_tlog_messages, rms_from_vehicle_streams, truth_ned_track, wait_until)
from sitl.mav import protocol

TARGET_NED_M = (0.8, 0.8, -0.8)
FLIGHT_S = 22.0
ARRIVED_WINDOW_S = 8.0
"""The last seconds of the flight in which the truth must stay within 0.1 m of the target."""


@pytest.fixture(scope="module")
def goto_flight(tmp_path_factory):
    """One headless `--goto 0.8 0.8 -0.8` flight: (summary, tlog path, monitor output, directory)."""
    directory = tmp_path_factory.mktemp("goto")
    procs = Processes(directory)
    try:
        port = free_port()
        procs.sitl(port)
        summary_path, tlog_path = directory / "summary.json", directory / "flight.tlog"
        monitor = procs.monitor("--connect", f"udpin:127.0.0.1:{port}", "--goto", *map(str, TARGET_NED_M),
                                "--duration", str(FLIGHT_S), "--summary-json", str(summary_path),
                                "--tlog", str(tlog_path))
        code = monitor.wait_exit(FLIGHT_S + 30)
        yield code, read_summary(summary_path), tlog_path, monitor.output(), directory
    finally:
        procs.stop_all()


def test_goto_arrives_within_10_cm(goto_flight):
    code, summary, tlog_path, output, _ = goto_flight
    assert code == 0, output
    assert [c["command"] for c in summary["commands"]] == ["SET_MODE OFFBOARD", "ARM"]
    assert all(c["result"] == "ACCEPTED" for c in summary["commands"])
    assert summary["vehicle"]["mode"] == "OFFBOARD" and summary["vehicle"]["armed"]
    assert summary["final"]["truth_distance_to_setpoint_m"] < 0.1
    track = truth_ned_track(read_tlog_messages(tlog_path))
    end_s = track[-1][0]
    window = [math.dist(ned, TARGET_NED_M) for t, ned in track if t >= end_s - ARRIVED_WINDOW_S]
    assert len(window) > 20 * ARRIVED_WINDOW_S
    assert max(window) < 0.1, f"farthest {max(window):.3f} m from the target in the last {ARRIVED_WINDOW_S} s"
    assert summary["setpoints_sent"] >= 10 * (FLIGHT_S - 2)


def test_summary_rms_agrees_with_the_vehicles_own_streams(goto_flight):
    _, summary, tlog_path, _, _ = goto_flight
    independent = rms_from_vehicle_streams(read_tlog_messages(tlog_path))
    for axis, (rms, samples) in independent.items():
        reported = summary["error"][axis]
        assert reported["samples"] == pytest.approx(samples, abs=2), axis
        assert reported["rms"] == pytest.approx(rms, rel=0.02, abs=1e-5), axis
    assert summary["estimate_source"] == "ODOMETRY" and summary["truth_source"] == "HIL_STATE_QUATERNION"
    for axis in ("north", "east", "down"):
        assert 0.0 < summary["error"][axis]["rms"] < 0.1
        assert summary["error"][axis]["inside_two_sigma_fraction"] is not None


def test_tlog_holds_every_heartbeat_and_every_frame(goto_flight):
    _, summary, tlog_path, _, _ = goto_flight
    messages = read_tlog_messages(tlog_path)
    vehicle = [m for m in messages if m.get_srcSystem() == 1]
    beats = [m for m in vehicle if m.get_type() == "HEARTBEAT"]
    assert len(beats) == summary["link"]["heartbeats"] >= FLIGHT_S - 3
    stamps = [m._timestamp for m in beats]
    assert max(b - a for a, b in zip(stamps, stamps[1:])) < 1.5
    seqs = [m.get_seq() for m in vehicle]
    gaps = sum((b - a - 1) % 256 for a, b in zip(seqs, seqs[1:]))
    assert gaps == summary["link"]["seq_lost"] == 0
    ours = [m for m in messages if m.get_srcSystem() == protocol.GCS_SYSID]
    assert sum(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" for m in ours) == summary["setpoints_sent"]


def test_mavlogdump_reads_the_tlog(goto_flight):
    _, summary, tlog_path, _, _ = goto_flight
    tool = Path(sys.executable).with_name("mavlogdump.py")
    assert tool.exists(), "pymavlink installs mavlogdump.py beside python"
    dump = subprocess.run([sys.executable, str(tool), "--types", "HEARTBEAT", "--source-system", "1", str(tlog_path)],
                          capture_output=True, text=True, timeout=60)
    assert dump.returncode == 0, dump.stderr
    lines = [line for line in dump.stdout.splitlines() if "HEARTBEAT" in line]
    assert len(lines) == summary["link"]["heartbeats"]


def test_replaying_the_tlog_gives_the_same_statistics(goto_flight, processes):
    _, live, tlog_path, _, directory = goto_flight
    replay_path = directory / "replay.json"
    monitor = processes.monitor("--replay", str(tlog_path), "--summary-json", str(replay_path))
    assert monitor.wait_exit(60) == 0, monitor.output()
    replay = read_summary(replay_path)
    for axis in live["error"]:
        assert replay["error"][axis]["samples"] == live["error"][axis]["samples"]
        assert replay["error"][axis]["rms"] == pytest.approx(live["error"][axis]["rms"], rel=1e-9)
    assert replay["link"]["heartbeats"] == live["link"]["heartbeats"]


def test_forward_serves_a_second_client(processes):
    from pymavlink import mavutil

    port, forward_port = free_port(), free_port()
    second = mavutil.mavlink_connection(f"udpin:127.0.0.1:{forward_port}", source_system=245, source_component=190)
    try:
        processes.sitl(port)
        monitor = processes.monitor("--connect", f"udpin:127.0.0.1:{port}", "--forward",
                                    f"udpout:127.0.0.1:{forward_port}", "--duration", "30", "--summary-json",
                                    str(processes.directory / "s.json"))
        heartbeat = second.recv_match(type="HEARTBEAT", blocking=True, timeout=15)
        assert heartbeat is not None and heartbeat.get_srcSystem() == 1, "no vehicle heartbeat on the forward port"
        deadline = time.monotonic() + 15
        ack = None
        while ack is None and time.monotonic() < deadline:
            second.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4)
            second.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = second.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0,
                                    condition="COMMAND_ACK.target_system == 245")
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        armed = wait_until(lambda: (m := second.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5))
                           and m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 10, "armed heartbeat")
        assert armed
        monitor.signal(signal.SIGTERM)
        assert monitor.wait_exit(15) == 0, monitor.output()
        summary = read_summary(processes.directory / "s.json")
        assert summary["vehicle"]["armed"], "the monitor saw the arm the second client commanded"
        assert summary["commands"] == [], "the second client's command is not the monitor's"
    finally:
        second.close()


def test_link_lost_then_recovered(processes):
    port = free_port()
    vehicle = processes.sitl(port)
    summary_path = processes.directory / "s.json"
    monitor = processes.monitor("--connect", f"udpin:127.0.0.1:{port}", "--duration", "60", "--summary-json",
                                str(summary_path))
    monitor.wait_for_text("vehicle found", 20)
    vehicle.stop()
    killed_s = time.monotonic()
    monitor.wait_for_text("link lost", protocol.HEARTBEAT_TIMEOUT_S + 5)
    lost_after_s = time.monotonic() - killed_s
    assert lost_after_s <= protocol.HEARTBEAT_TIMEOUT_S + 1.5
    processes.sitl(port)
    monitor.wait_for_text("link recovered", 20)
    monitor.signal(signal.SIGINT)
    assert monitor.wait_exit(15) == 0, monitor.output()
    link = read_summary(summary_path)["link"]
    assert (link["lost_events"], link["recoveries"], link["lost_now"]) == (1, 1, False)
    assert "Traceback" not in monitor.output()


def test_garbage_on_the_port_is_no_vehicle(processes):
    from pymavlink import mavutil

    port = free_port()
    summary_path = processes.directory / "s.json"
    monitor = processes.monitor("--connect", f"udpin:127.0.0.1:{port}", "--duration", "4", "--summary-json",
                                str(summary_path))
    sender = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    heartbeat = bytearray(sender.heartbeat_encode(2, 12, 1, 0, 3).pack(sender))
    corrupt = bytes(heartbeat[:-1]) + bytes([heartbeat[-1] ^ 0xFF])
    unknown = bytes(heartbeat[:7]) + b"\xee\xee\x00" + bytes(heartbeat[10:])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
        end_s = time.monotonic() + 2.5
        while time.monotonic() < end_s and monitor.proc.poll() is None:
            for datagram in (corrupt, unknown, bytes(range(256)), b"\xfd" * 40):
                out.sendto(datagram, ("127.0.0.1", port))
            time.sleep(0.01)
    assert monitor.wait_exit(20) == 1, monitor.output()
    summary = read_summary(summary_path)
    assert summary["vehicle"] is None and summary["link"]["messages"] == 0 and summary["link"]["heartbeats"] == 0
    assert summary["link"]["bad_frames"] > 100
    assert "no vehicle heartbeat" in monitor.output() and "Traceback" not in monitor.output()


def test_no_vehicle_waits_says_so_and_ctrl_c_exits_cleanly(processes):
    port = free_port()
    summary_path = processes.directory / "s.json"
    monitor = processes.monitor("--connect", f"udpin:127.0.0.1:{port}", "--headless", "--summary-json",
                                str(summary_path))
    monitor.wait_for_text(f"waiting for a vehicle HEARTBEAT on udpin:127.0.0.1:{port}", 15)
    monitor.signal(signal.SIGINT)
    assert monitor.wait_exit(10) == 1, monitor.output()
    assert read_summary(summary_path)["vehicle"] is None
    assert "Traceback" not in monitor.output()


def test_sitl_flag_starts_the_vehicle_and_stops_it_on_exit(processes):
    summary_path = processes.directory / "s.json"
    monitor = processes.monitor("--duration", "8", "--summary-json", str(summary_path), "--sitl", "--seed", "2")
    output = monitor.wait_for_text("vehicle found", 30)
    child_pid = int(re.search(r"started .*sitl-quad.* \(pid (\d+)\)", output).group(1))
    assert pid_alive(child_pid)
    assert monitor.wait_exit(30) == 0, monitor.output()
    assert not pid_alive(child_pid), "the simulator outlived the monitor"
    summary = read_summary(summary_path)
    assert summary["vehicle"]["system_id"] == 1 and summary["link"]["heartbeats"] >= 4


def test_a_killed_monitor_takes_its_simulator_along_and_keeps_its_tlog(processes):
    tlog_path = processes.directory / "killed.tlog"
    monitor = processes.monitor("--headless", "--tlog", str(tlog_path), "--sitl", "--seed", "3")
    output = monitor.wait_for_text("vehicle found", 30)
    child_pid = int(re.search(r"\(pid (\d+)\)", output).group(1))
    wait_until(lambda: tlog_path.stat().st_size > 50_000, 20, "a few seconds of tlog")
    monitor.signal(signal.SIGKILL)
    killed_at_s = time.time()
    monitor.wait_exit(5)
    wait_until(lambda: not pid_alive(child_pid), 10, "the orphaned simulator to stop")
    last_record_s = read_tlog_messages(tlog_path)[-1]._timestamp
    assert killed_at_s - last_record_s < 1.0, f"lost {killed_at_s - last_record_s:.2f} s of log"


def test_parameter_writes_typo_accepted_and_out_of_range(processes):
    port = free_port()
    processes.sitl(port)
    summary_path = processes.directory / "s.json"
    monitor = processes.monitor("--connect", f"udpin:127.0.0.1:{port}", "--param", "SMC_ETAX=1",
                                "--param", "SMC_ETA1=3", "--param", "SMC_ETA2=100",
                                "--duration", "10", "--summary-json", str(summary_path))
    assert monitor.wait_exit(30) == 1, "a refused write is a failed command"
    typo, accepted, refused = read_summary(summary_path)["commands"]
    assert typo["result"] == "NOT_SENT" and "no parameter SMC_ETAX" in typo["detail"]
    assert "did you mean" in typo["detail"]
    assert accepted["result"] == "ACCEPTED" and accepted["detail"] == "SMC_ETA1 = 3"
    assert refused["result"] == "REJECTED" and refused["detail"] == "vehicle kept SMC_ETA2 = 2"


def test_schedule_flies_timed_setpoints(processes):
    port = free_port()
    processes.sitl(port)
    plan = processes.directory / "plan.txt"
    plan.write_text("# t  north east down yaw\n0  0 0 -0.6\n5  0.5 0 -0.6 30\n")
    summary_path, tlog_path = processes.directory / "s.json", processes.directory / "s.tlog"
    monitor = processes.monitor("--connect", f"udpin:127.0.0.1:{port}", "--schedule", str(plan), "--duration", "14",
                                "--summary-json", str(summary_path), "--tlog", str(tlog_path))
    assert monitor.wait_exit(40) == 0, monitor.output()
    summary = read_summary(summary_path)
    assert summary["final"]["vehicle_setpoint_ned_m"] == pytest.approx([0.5, 0.0, -0.6], abs=1e-6)
    assert summary["final"]["truth_distance_to_setpoint_m"] < 0.15
    sent = [m for m in read_tlog_messages(tlog_path) if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert {(round(m.x, 3), round(m.z, 3), m.type_mask) for m in sent} == {(0.0, -0.6, 3576), (0.5, -0.6, 2552)}
    assert math.degrees(sent[-1].yaw) == pytest.approx(30.0)


FLEET_GOTO = {1: (1.0, 0.0, -1.0), 3: (0.0, 1.5, -1.5)}
"""--fleet-goto: system id -> its own NED point (m); system 2 is only watched."""
FLEET_FLIGHT_S = 20.0


def test_headless_monitor_follows_a_fleet_of_three_and_flies_two_of_them(processes, tmp_path):
    port = free_port()
    processes.sitl(port, "--count", "3", "--api-port-base", str(free_port()))
    goto_file = tmp_path / "fleet.goto"
    goto_file.write_text("# sysid N E D\n" + "".join(f"{s} {n} {e} {d}\n" for s, (n, e, d) in FLEET_GOTO.items()))
    summary_path = tmp_path / "summary.json"
    monitor = processes.monitor("--connect", f"udpin:127.0.0.1:{port}", "--fleet-goto", str(goto_file),
                                "--duration", str(FLEET_FLIGHT_S), "--summary-json", str(summary_path))
    code = monitor.wait_exit(FLEET_FLIGHT_S + 30)
    summary = read_summary(summary_path)
    assert code == 0, monitor.output()[-2000:]
    sections = {s["system_id"]: s for s in summary["fleet"]}
    assert sorted(sections) == [1, 2, 3] and summary["fleet_conflicts"] == []
    for sysid, section in sections.items():
        assert section["link"]["heartbeats"] >= FLEET_FLIGHT_S - 4
        assert section["error"]["north"]["samples"] > 100  # estimate and truth paired per vehicle
        truth = section["final"]["truth_ned_m"]
        if sysid in FLEET_GOTO:
            assert section["vehicle"]["mode"] == "OFFBOARD" and section["vehicle"]["armed"]
            assert math.dist(truth, FLEET_GOTO[sysid]) < 0.15, (sysid, truth)
            assert [c["result"] for c in section["commands"]] == ["ACCEPTED", "ACCEPTED"]
        else:
            assert not section["vehicle"]["armed"] and section["commands"] == []
            assert math.hypot(*truth[0:2]) < 0.3 and abs(truth[2]) < 0.05


TWO_LINK_FLIGHT_S = 16.0
TWO_LINK_COUNT = 3
TWO_LINK_GOTO = (1, 2, (0.8, 0.0, -1.0))
"""(link, system id, NED point m): the one vehicle of the two fleets that is flown."""


def test_headless_monitor_over_two_links_reports_every_vehicle_and_flies_one_by_link_and_id(processes, tmp_path):
    """Two sitl-quad fleets with the same system ids (1-3), each on its own ground-station port: one
    gcs-monitor on both links has six vehicles, no conflict, and `1:2` flies link 1's system 2 only."""
    ports = [free_port(), free_port()]
    for port in ports:
        processes.sitl(port, "--count", str(TWO_LINK_COUNT), "--streams", "fleet", "--api-port-base", str(free_port()))
    link, sysid, target = TWO_LINK_GOTO
    goto_file = tmp_path / "fleet.goto"
    goto_file.write_text(f"{link}:{sysid} {target[0]} {target[1]} {target[2]}\n")
    summary_path = tmp_path / "summary.json"
    monitor = processes.monitor(*[a for port in ports for a in ("--connect", f"udpin:127.0.0.1:{port}")],
                                "--fleet-goto", str(goto_file), "--duration", str(TWO_LINK_FLIGHT_S),
                                "--summary-json", str(summary_path))
    code = monitor.wait_exit(TWO_LINK_FLIGHT_S + 30)
    summary = read_summary(summary_path)
    assert code == 0, monitor.output()[-2000:]
    assert summary["links"] == [f"udpin:127.0.0.1:{port}" for port in ports]
    sections = {(s["link_index"], s["system_id"]): s for s in summary["fleet"]}
    assert sorted(sections) == [(k, s) for k in (0, 1) for s in range(1, TWO_LINK_COUNT + 1)]
    assert summary["fleet_conflicts"] == []
    for key, section in sections.items():
        assert section["connect"] == f"udpin:127.0.0.1:{ports[key[0]]}"
        assert section["link"]["heartbeats"] >= TWO_LINK_FLIGHT_S - 5, key
        assert section["link"]["messages_per_type"].get("LOCAL_POSITION_NED", 0) > 50, key
        assert section["error"]["north"]["samples"] > 5, f"{key}: its home was asked for and the truth paired"
        truth = section["final"]["truth_ned_m"]
        if key == (link, sysid):
            assert section["vehicle"]["mode"] == "OFFBOARD" and section["vehicle"]["armed"]
            assert math.dist(truth, target) < 0.2, truth
        else:
            assert not section["vehicle"]["armed"] and section["setpoints_sent"] == 0, key
            assert math.hypot(*truth[0:2]) < 0.3 and abs(truth[2]) < 0.05, (key, truth)
