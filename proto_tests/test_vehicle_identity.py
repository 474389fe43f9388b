"""Identity and start-up: MAVLink 2 from the first frame, sysid/compid, type, autopilot, modes."""

from __future__ import annotations

import math

from vehicle_client import (MODE_HOLD, Vehicle, free_port, mavlink, mode_name, ned_from_geodetic,
                            protocol)


def _assert_identity_heartbeat(hb, sysid: int = 1, autopilot: int = mavlink.MAV_AUTOPILOT_PX4):
    assert hb.get_srcSystem() == sysid, f"HEARTBEAT from system {hb.get_srcSystem()}, want {sysid}"
    assert hb.get_srcComponent() == 1, f"HEARTBEAT from component {hb.get_srcComponent()}, want 1"
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR, f"type {hb.type}"
    assert hb.autopilot == autopilot, f"autopilot {hb.autopilot}, want {autopilot}"
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, f"base_mode {hb.base_mode}"


def test_first_frame_is_mavlink2_with_the_identity_without_being_asked(start_vehicle):
    """Real time, nobody talks to the vehicle: it streams at once, MAVLink 2 from the first byte."""
    v: Vehicle = start_vehicle(lockstep=False, record_raw=True)
    v.wait_for(lambda m: m.get_type() == "HEARTBEAT", 3.0, "a HEARTBEAT without sending anything")
    v.advance(0.3)
    assert v.raw, "no datagram received"
    first = v.raw[0][1]
    assert first[0] == 0xFD, f"first datagram starts with 0x{first[0]:02x}, not the MAVLink 2 magic 0xFD"
    for r in v.log:
        buf = r.msg.get_msgbuf()
        assert buf[0] == 0xFD, f"{r.type} sent as MAVLink 1"
        assert r.msg.get_srcSystem() == 1 and r.msg.get_srcComponent() == 1, \
            f"{r.type} from {r.msg.get_srcSystem()}/{r.msg.get_srcComponent()}"
    first_hb = next(r.msg for r in v.log if r.type == "HEARTBEAT")
    _assert_identity_heartbeat(first_hb)
    assert not first_hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "armed at start"
    assert first_hb.custom_mode in protocol.PX4_MODE_NAMES, f"custom_mode {first_hb.custom_mode:#x} not a PX4 mode"
    types = {r.type for r in v.log}
    for needed in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
        assert needed in types, f"{needed} not streamed unprompted (got {sorted(types)})"


def test_first_frame_in_lockstep_is_mavlink2(start_vehicle):
    v = start_vehicle(record_raw=True)
    v.step(1)
    v.step(5)
    assert v.raw, "nothing sent in the first 6 periods"
    assert v.raw[0][1][0] == 0xFD
    hb = v.heartbeat(2.0)
    _assert_identity_heartbeat(hb)


def test_starts_disarmed_on_the_ground_and_stays_there(vehicle):
    v = vehicle
    v.advance(3.0)
    hb = v.last["HEARTBEAT"]
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    lps = [r for r in v.of_type("LOCAL_POSITION_NED") if r.t >= 1.0]
    assert lps, "no LOCAL_POSITION_NED"
    for r in lps:  # the estimate is noisy (SIM_NOISE_POS), the truth is not
        assert abs(r.msg.z) < 0.1 and abs(r.msg.x) < 0.1 and abs(r.msg.y) < 0.1, \
            f"disarmed vehicle's estimate not resting at home: {r.msg}"
    for r in v.of_type("SIM_STATE"):
        assert abs(r.msg.alt - v.home()[2]) < 0.01, f"SIM_STATE alt {r.msg.alt} while disarmed on the ground"
    ess = v.last["EXTENDED_SYS_STATE"]
    assert ess.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND, f"landed_state {ess.landed_state}"
    home = v.home()
    truth = v.truth_sim_state_ned()
    assert max(abs(c) for c in truth) < 0.05, f"SIM_STATE truth {truth} is not at home"
    gp = v.last["GLOBAL_POSITION_INT"]
    assert abs(gp.relative_alt) < 50, f"relative_alt {gp.relative_alt} mm on the ground"
    assert abs(gp.alt / 1e3 - home[2]) < 0.05


def test_instance_sets_system_id(start_vehicle):
    """--instance 2 -> system 3, every port + 2."""
    v = start_vehicle("--instance", "2", port_shift=2)
    v.sysid = 3
    hb = v.heartbeat(3.0)
    _assert_identity_heartbeat(hb, sysid=3)
    # and it answers a command addressed to system 3
    assert v.ack(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == \
        mavlink.MAV_RESULT_ACCEPTED


def test_generic_autopilot_identity(start_vehicle):
    v = start_vehicle("--autopilot", "generic")
    hb = v.heartbeat(3.0)
    _assert_identity_heartbeat(hb, autopilot=mavlink.MAV_AUTOPILOT_GENERIC)


def test_home_flag_sets_home_and_global_position(start_vehicle):
    lat, lon, alt = 47.397742, 8.545594, 488.0
    v = start_vehicle("--home", f"{lat},{lon},{alt}")
    v.advance(2.5)
    hp = v.last.get("HOME_POSITION")
    assert hp is not None, "no HOME_POSITION streamed in 2.5 s (0.5 Hz)"
    assert abs(hp.latitude - round(lat * 1e7)) <= 1 and abs(hp.longitude - round(lon * 1e7)) <= 1, hp
    assert abs(hp.altitude - alt * 1e3) <= 1, hp
    gp = v.last["GLOBAL_POSITION_INT"]
    n, e, d = ned_from_geodetic(gp.lat / 1e7, gp.lon / 1e7, gp.alt / 1e3, (lat, lon, alt))
    assert math.hypot(n, e) < 0.05 and abs(d) < 0.05, f"GLOBAL_POSITION_INT {gp} is not at home"
    hs = v.last["HIL_STATE_QUATERNION"]
    assert abs(hs.lat - round(lat * 1e7)) <= 2 and abs(hs.lon - round(lon * 1e7)) <= 2


def test_heartbeat_reports_modes_and_armed_flag(vehicle):
    v = vehicle
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED
    hb = v.wait_armed(True, 2.0)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert v.set_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_LOITER) == mavlink.MAV_RESULT_ACCEPTED
    hb = v.wait_mode(MODE_HOLD, 2.0)
    assert mode_name(hb.custom_mode) == "HOLD"
    assert v.arm(False) == mavlink.MAV_RESULT_ACCEPTED
    hb = v.wait_armed(False, 2.0)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def test_two_udp_links_both_stream(start_vehicle):
    v = start_vehicle(lockstep=True, extra_udp=1)
    v.step(60)
    assert v.of_type("HEARTBEAT"), "no heartbeat on the first link"
    other = v.drain(v.extra_conns[0])
    types = {r.type for r in other}
    assert "HEARTBEAT" in types and "ATTITUDE" in types, f"second link got {sorted(types)}"


def test_tcp_link_streams_mavlink2(start_vehicle):
    port = free_port(kind=__import__("socket").SOCK_STREAM)
    v = start_vehicle("--tcp", str(port), lockstep=False)
    assert any(link[0] == "tcp" and link[1][1] == port for link in v.links), \
        f"no 'link tcp listening 127.0.0.1:{port}' line: {v.stdout_all}"
    from pymavlink import mavutil
    c = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        hb = c.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert hb is not None, "no HEARTBEAT over TCP"
        assert hb.get_msgbuf()[0] == 0xFD
        _assert_identity_heartbeat(hb)
        c.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        ack = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.command == mavlink.MAV_CMD_REQUEST_MESSAGE, "no COMMAND_ACK over TCP"
    finally:
        c.close()


def test_target_host_by_name(start_vehicle):
    v = start_vehicle("--target-host", "localhost")
    assert any(link[0] == "udp" and link[2][1] == v.gcs_port for link in v.links), v.links
    hb = v.heartbeat(2.0)
    _assert_identity_heartbeat(hb)
