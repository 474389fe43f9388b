"""Where clients rely on PX4's behaviour, sitl-quad behaves as PX4 does (lock-step, raw pymavlink)."""

from __future__ import annotations

import math
import struct

from sitl import params as sp
from vehicle_client import (MASK_POSITION, MODE_HOLD, MODE_OFFBOARD, dist, f32, geodetic_from_ned, mavlink,
                            param_number, protocol)

INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
IGNORE_YAW_RATE = 0x0800
IGNORE_YAW = 0x0400


def _landed_state(v):
    return v.until(lambda m: m.get_type() == "EXTENDED_SYS_STATE", 1.5).msg.landed_state


# ----- modes and landed state ---------------------------------------------------------------------
def test_armed_on_the_ground_is_on_ground_until_takeoff(vehicle):
    """MAVSDK's in_air() is false before takeoff: PX4's land detector keeps ON_GROUND while armed."""
    v = vehicle
    v.step(5)
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED
    v.advance(2.0)
    assert v.armed() and _landed_state(v) == mavlink.MAV_LANDED_STATE_ON_GROUND
    v.takeoff_to(1.5)
    assert _landed_state(v) == mavlink.MAV_LANDED_STATE_IN_AIR


def test_hold_is_accepted_on_the_ground_while_disarmed(vehicle):
    """The mode a disarmed PX4 reports (Hold) is a mode one can ask for; so are POSCTL and ALTCTL."""
    v = vehicle
    v.step(5)
    assert v.mode() == MODE_HOLD
    for main, sub in ((protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_LOITER),
                      (protocol.PX4_MAIN_MODE_POSCTL, 0), (protocol.PX4_MAIN_MODE_ALTCTL, 0)):
        assert v.set_mode(main, sub) == mavlink.MAV_RESULT_ACCEPTED, (main, sub)
    v.advance(1.0)
    assert v.mode() == MODE_HOLD and not v.armed()


# ----- parameters -------------------------------------------------------------------------------
def test_integer_parameters_are_int32_bytewise_and_writable_as_mavsdk_writes_them(vehicle):
    v = vehicle
    v.step(2)
    v.param_read("COM_RC_IN_MODE")
    pv = v.wait_param("COM_RC_IN_MODE")
    assert pv.param_type == INT32, pv
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 4
    wire = struct.unpack("<f", struct.pack("<i", 3))[0]  # 4.2e-45: what set_param_int(3) sends
    v.send(v.mav.param_set_encode(1, 1, b"COM_RC_IN_MODE", wire, INT32))
    pv = v.wait_param("COM_RC_IN_MODE")
    assert pv.param_type == INT32 and param_number(pv) == 3, pv
    assert not any("rejected" in t.lower() for t in v.texts())


def test_writing_back_every_value_read_is_never_refused(vehicle):
    """QGroundControl's and MAVProxy's "load parameters": every PARAM_VALUE sent back as it came."""
    v = vehicle
    v.step(2)
    k0 = v.k
    v.send(v.mav.param_request_list_encode(1, 1))
    v.until_true(lambda: len({r.msg.param_id for r in v.of_type("PARAM_VALUE", k0)}) >= len(sp.PARAMS), 5.0)
    read = {r.msg.param_id: r.msg for r in v.of_type("PARAM_VALUE", k0)}
    assert read["SIM_DT"].param_value == f32(0.02) != 0.02
    k1 = v.k
    for name, pv in read.items():
        v.send(v.mav.param_set_encode(1, 1, name.encode(), pv.param_value, pv.param_type))
        v.step(1)
    v.step(5)
    echoed = {r.msg.param_id: r.msg for r in v.of_type("PARAM_VALUE", k1)}
    assert set(echoed) == set(read)
    changed = [n for n in read if echoed[n].param_value != read[n].param_value]
    assert not changed, changed
    refusals = [t for t in v.texts(k1) if "rejected" in t.lower()]
    assert not refusals, refusals


def test_param_value_after_param_set_goes_to_every_link(start_vehicle):
    v = start_vehicle(extra_udp=1)
    v.step(2)
    other = v.extra_conns[0]
    v.param_set("MIS_TAKEOFF_ALT", 3.5)
    v.step(2)
    seen = [m for m in v.drain(other) if m.type == "PARAM_VALUE" and m.msg.param_id == "MIS_TAKEOFF_ALT"]
    assert seen and seen[-1].msg.param_value == f32(3.5), "the second ground station did not hear the change"
    k0 = v.k
    v.param_read("MIS_TAKEOFF_ALT")
    v.step(2)
    assert [r for r in v.of_type("PARAM_VALUE", k0)], "a read is answered to the reader"
    assert not [m for m in v.drain(other) if m.type == "PARAM_VALUE"], "a read is not broadcast"


# ----- COMMAND_INT frames -------------------------------------------------------------------------
def _reposition_int(v, frame: int, x: int, y: int, z: float) -> int:
    v.command_int(mavlink.MAV_CMD_DO_REPOSITION, frame, -1, 1, 0, math.nan, x=x, y=y, z=z)
    return v.wait_ack(mavlink.MAV_CMD_DO_REPOSITION).result


def test_command_int_reposition_honours_its_frame(vehicle):
    v = vehicle
    v.step(5)
    v.takeoff_to(1.0)
    home = v.home()
    lat, lon, _ = geodetic_from_ned(4.0, -3.0, 0.0, home)
    r = _reposition_int(v, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, int(round(lat * 1e7)), int(round(lon * 1e7)), 2.0)
    assert r == mavlink.MAV_RESULT_ACCEPTED
    v.until_true(lambda: dist(v.position_ned(), (4.0, -3.0, -2.0)) < 0.15, 20.0, "relative-altitude reposition")
    r = _reposition_int(v, mavlink.MAV_FRAME_GLOBAL_INT, int(round(lat * 1e7)), int(round(lon * 1e7)), home[2] + 3.0)
    assert r == mavlink.MAV_RESULT_ACCEPTED
    v.until_true(lambda: dist(v.position_ned(), (4.0, -3.0, -3.0)) < 0.15, 20.0, "AMSL reposition")
    r = _reposition_int(v, mavlink.MAV_FRAME_LOCAL_NED, 10000, 20000, -1.5)  # x, y in m * 1e4
    assert r == mavlink.MAV_RESULT_ACCEPTED
    v.until_true(lambda: dist(v.position_ned(), (1.0, 2.0, -1.5)) < 0.15, 20.0, "local reposition")
    r = _reposition_int(v, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, -10000, 0, 0.0)
    assert r == mavlink.MAV_RESULT_ACCEPTED
    v.until_true(lambda: dist(v.position_ned(), (0.0, 2.0, -1.5)) < 0.1, 20.0, "offset reposition")
    v.advance(3.0)
    here = v.position_ned()
    r = _reposition_int(v, mavlink.MAV_FRAME_BODY_FRD, 0, 0, 0.0)
    assert r == mavlink.MAV_RESULT_UNSUPPORTED
    v.advance(2.0)
    assert dist(v.position_ned(), here) < 0.1


def test_command_int_takeoff_in_the_relative_altitude_frame(vehicle):
    v = vehicle
    v.step(5)
    v.command_int(mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0, 0, 0, math.nan,
                  x=0x7FFFFFFF, y=0x7FFFFFFF, z=1.8)
    assert v.wait_ack(mavlink.MAV_CMD_NAV_TAKEOFF).result == mavlink.MAV_RESULT_ACCEPTED
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED
    v.until_true(lambda: abs(v.position_ned()[2] + 1.8) < 0.1, 15.0, "takeoff to 1.8 m above home")


# ----- setpoints, axis by axis and in every frame MAVSDK and MAVROS use ------------------------------
def _offboard(v, x=0.0, y=0.0, z=-2.0):
    v.step(5)
    v.takeoff_to(2.0)
    stream = v.enter_offboard(x, y, z)
    v.until_true(lambda: dist(v.position_ned(), (x, y, z)) < 0.1, 10.0, "at the first setpoint")
    stream.active = False
    v.stop_periodic()


def test_xy_position_with_z_velocity_as_mavros_sends_it(vehicle):
    v = vehicle
    _offboard(v)
    mask = 0x0DFF & ~(mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
                     | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
    v.every(5, lambda: v.send_setpoint(1.5, -1.0, 0.0, 0.0, 0.0, -0.5, mask=mask))
    z0 = v.position_ned()[2]
    v.advance(4.0)
    n, e, d = v.position_ned()
    assert math.hypot(n - 1.5, e + 1.0) < 0.15, (n, e)
    assert -2.6 < d - z0 < -1.4, f"climbed {z0 - d:.2f} m in 4 s at 0.5 m/s"
    assert v.mode() == MODE_OFFBOARD


def test_body_ned_velocity_moves_along_the_heading(vehicle):
    """MAVSDK's set_velocity_body: forward/right/down in the heading frame (BODY_NED)."""
    v = vehicle
    _offboard(v)
    yaw_east = math.pi / 2
    v.every(5, lambda: v.send_setpoint(0, 0, -2.0, yaw=yaw_east, mask=MASK_POSITION & ~IGNORE_YAW))
    v.until_true(lambda: abs(v.last["ATTITUDE"].yaw - yaw_east) < 0.05, 10.0, "yawed to east")
    v.stop_periodic()
    n0, e0, d0 = v.position_ned()
    mask = 0x0DC7 | IGNORE_YAW  # velocity only, yaw rate 0
    v.every(5, lambda: v.send_setpoint(vx=1.0, vy=0.0, vz=0.0, mask=mask & ~IGNORE_YAW_RATE,
                                       frame=mavlink.MAV_FRAME_BODY_NED))
    v.advance(3.0)
    n, e, d = v.position_ned()
    assert e - e0 > 2.0 and abs(n - n0) < 0.5 and abs(d - d0) < 0.3, f"moved {(n - n0, e - e0, d - d0)}"


def test_local_offset_ned_position_is_relative_to_where_the_vehicle_is(vehicle):
    v = vehicle
    _offboard(v, 1.0, 1.0, -2.0)
    start = v.position_ned()
    v.send_setpoint(1.0, 0.0, 0.0, frame=mavlink.MAV_FRAME_LOCAL_OFFSET_NED)
    v.advance(0.5)
    pt = v.last["POSITION_TARGET_LOCAL_NED"]
    assert dist((pt.x, pt.y, pt.z), (start[0] + 1.0, start[1], start[2])) < 1e-3, pt
    goal = (pt.x, pt.y, pt.z)
    v.stream_setpoints(*goal, hz=10.0)
    v.until_true(lambda: dist(v.position_ned(), goal) < 0.1, 10.0, "at the offset")
