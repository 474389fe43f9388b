"""Flying: the paper's experiment, takeoff/hold, offboard, land, return, reposition (lock-step)."""

from __future__ import annotations

import math

import pytest

from vehicle_client import (MASK_POS_VEL, MASK_VELOCITY, MODE_HOLD, MODE_LAND, MODE_OFFBOARD,
                            MODE_RTL, MODE_TAKEOFF, dist, geodetic_from_ned, mavlink, ned_from_geodetic,
                            protocol)

TARGET = (0.8, 0.8, -0.8)


def _paired_errors(v, since_k: int):
    """|estimate - truth| per LOCAL_POSITION_NED, against the SIM_STATE received nearest in steps."""
    lps = [r for r in v.log if r.k > since_k and r.type == "LOCAL_POSITION_NED"]
    sims = [r for r in v.log if r.k > since_k - 2 and r.type == "SIM_STATE"]
    home = v.home()
    out = []
    for lp in lps:
        near = [s for s in sims if abs(s.k - lp.k) <= 1]
        if not near:
            continue
        ss = min(near, key=lambda s: abs(s.k - lp.k)).msg
        lat = ss.lat_int / 1e7 if ss.lat_int else ss.lat
        lon = ss.lon_int / 1e7 if ss.lon_int else ss.lon
        truth = ned_from_geodetic(lat, lon, ss.alt, home)
        out.append((lp.t, dist((lp.msg.x, lp.msg.y, lp.msg.z), truth)))
    return out


@pytest.mark.parametrize("scenario", ["4.1", "4.2"])
def test_paper_experiment_hovers_at_the_reference(start_vehicle, scenario):
    """--paper: armed, offboard-like, reference (0.8, 0.8, 0.8) paper frame = NED (0.8, -0.8, -0.8)."""
    v = start_vehicle("--paper", scenario, "--seed", "1")
    v.step(5)
    hb = v.heartbeat(1.5)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "paper experiment not armed"
    assert hb.custom_mode == MODE_OFFBOARD, f"paper experiment in {hb.custom_mode:#x}, want OFFBOARD"
    v.advance(9.0 - v.t)
    k_before = v.k
    v.advance(0.9, chunk=1)  # t in (9, 9.9]: converged, no noise yet
    lps = [r.msg for r in v.log if r.k > k_before and r.type == "LOCAL_POSITION_NED"]
    for lp in lps:
        assert dist((lp.x, lp.y, lp.z), (0.8, -0.8, -0.8)) < 0.05, f"estimate {lp} not at NED (0.8, -0.8, -0.8)"
    assert abs(lps[-1].z + 0.8) < 0.02, f"hovering at 0.8 m reads z = {lps[-1].z}"
    assert dist(v.truth_sim_state_ned(), (0.8, -0.8, -0.8)) < 0.05
    assert dist(v.truth_hil_ned(), (0.8, -0.8, -0.8)) < 0.05
    gp = v.last["GLOBAL_POSITION_INT"]
    assert abs(gp.relative_alt - 800) < 50, f"GLOBAL_POSITION_INT.relative_alt {gp.relative_alt} mm"
    quiet = [e for t, e in _paired_errors(v, k_before)]
    assert quiet and max(quiet) < 0.02, f"estimate off truth by {max(quiet):.4f} m before the noise starts"
    k_noise = v.k + int(round((10.5 - v.t) / v.dt))
    v.advance(14.0 - v.t, chunk=1)
    noisy = [e for t, e in _paired_errors(v, k_noise)]
    assert noisy and max(noisy) > max(0.005, 2 * max(quiet)), \
        f"no measurement noise visible after t = 10 s (max |est - truth| {max(noisy):.4f} m)"
    assert max(noisy) < 0.3
    hb = v.last["HEARTBEAT"]
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == MODE_OFFBOARD, \
        "paper experiment left offboard (no setpoints are needed in --paper mode)"
    assert dist(v.truth_sim_state_ned(), (0.8, -0.8, -0.8)) < 0.2


def test_takeoff_qgc_style_then_hover_reads_z_minus_0_8(vehicle):
    """QGC: NAV_TAKEOFF (param7 = AMSL) while disarmed -> ACCEPTED; arm; TAKEOFF, then HOLD at 0.8 m."""
    v = vehicle
    v.step(5)
    home = v.home()
    nan = math.nan
    r = v.ack(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, home[2] + 0.8)
    assert r == mavlink.MAV_RESULT_ACCEPTED, f"NAV_TAKEOFF while disarmed: result {r}"
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED
    v.wait_mode(MODE_TAKEOFF, 1.5)
    assert v.armed()
    v.wait_mode(MODE_HOLD, 15.0)
    k0 = v.k
    v.advance(3.0)
    lps = [r.msg for r in v.log if r.k > k0 and r.type == "LOCAL_POSITION_NED"]
    z_mean = sum(m.z for m in lps) / len(lps)  # the estimate carries the measurement noise
    assert abs(z_mean + 0.8) < 0.03, f"hovering at 0.8 m reads z = {z_mean:.3f} (mean over 3 s)"
    assert all(abs(m.z + 0.8) < 0.1 for m in lps), f"z samples {min(m.z for m in lps)}..{max(m.z for m in lps)}"
    lp = lps[-1]
    assert math.hypot(lp.x, lp.y) < 0.1, f"drifted to {lp.x}, {lp.y} during takeoff"
    assert abs(v.truth_sim_state_ned()[2] + 0.8) < 0.05
    assert abs(v.truth_hil_ned()[2] + 0.8) < 0.05
    assert v.last["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    gp = v.last["GLOBAL_POSITION_INT"]
    assert abs(gp.relative_alt - 800) < 50 and abs(gp.alt / 1e3 - (home[2] + 0.8)) < 0.05, gp


def test_takeoff_nan_altitude_uses_mis_takeoff_alt(vehicle):
    v = vehicle
    v.step(5)
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED
    nan = math.nan
    assert v.ack(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan) == mavlink.MAV_RESULT_ACCEPTED
    v.wait_mode(MODE_HOLD, 20.0)
    v.advance(3.0)
    assert abs(v.position_ned()[2] + 2.5) < 0.1, f"z {v.position_ned()[2]}, want -2.5 (MIS_TAKEOFF_ALT default)"


def test_arm_takeoff_offboard_converges_estimate_and_truth(vehicle):
    v = vehicle
    v.step(5)
    v.takeoff_to(1.5)
    v.enter_offboard(*TARGET)
    v.until_true(lambda: dist(v.position_ned(), TARGET) < 0.1, 15.0, "estimate within 0.1 m of the setpoint")
    k0 = v.k
    v.advance(3.0)
    for r in v.log:
        if r.k > k0 and r.type == "LOCAL_POSITION_NED":
            assert dist((r.msg.x, r.msg.y, r.msg.z), TARGET) < 0.1, f"estimate left the setpoint: {r.msg}"
    sim = v.truth_sim_state_ned()
    hil = v.truth_hil_ned()
    assert dist(sim, TARGET) < 0.1, f"SIM_STATE truth {sim}"
    assert dist(hil, TARGET) < 0.1, f"HIL_STATE_QUATERNION truth {hil}"
    assert v.mode() == MODE_OFFBOARD and v.armed()
    pt = v.last["POSITION_TARGET_LOCAL_NED"]
    assert dist((pt.x, pt.y, pt.z), TARGET) < 1e-3, f"POSITION_TARGET_LOCAL_NED {pt} does not echo the setpoint"
    assert pt.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    od = v.last["ODOMETRY"]
    assert dist((od.x, od.y, od.z), TARGET) < 0.1


def test_offboard_needs_a_setpoint_within_com_of_loss_t(vehicle):
    """PX4: OFFBOARD is available while a setpoint arrived within COM_OF_LOSS_T (1 s); one setpoint
    followed at once by the mode change is enough (MAVSDK's offboard example)."""
    v = vehicle
    v.step(5)
    v.takeoff_to(1.0)
    refused = (mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
    r = v.set_mode(protocol.PX4_MAIN_MODE_OFFBOARD)
    assert r in refused, f"OFFBOARD without any setpoint: result {r}"
    v.send_setpoint(0, 0, -1.5)
    v.advance(1.5)
    r = v.set_mode(protocol.PX4_MAIN_MODE_OFFBOARD)
    assert r in refused, f"OFFBOARD 1.5 s after the only setpoint: result {r}"
    assert v.mode() == MODE_HOLD, f"mode {v.mode():#x} after refused OFFBOARD"
    v.send_setpoint(0, 0, -1.5)
    r = v.set_mode(protocol.PX4_MAIN_MODE_OFFBOARD)
    assert r == mavlink.MAV_RESULT_ACCEPTED, f"OFFBOARD right after a setpoint: result {r}"
    v.stream_setpoints(0, 0, -1.5, hz=10.0)
    v.until_true(lambda: abs(v.position_ned()[2] + 1.5) < 0.1, 10.0, "the first setpoint flown")
    assert v.mode() == MODE_OFFBOARD


def test_setpoints_count_only_in_offboard(vehicle):
    v = vehicle
    v.step(5)
    v.takeoff_to(1.0)
    here = v.position_ned()
    v.stream_setpoints(3.0, 3.0, -3.0, hz=10.0)
    v.advance(4.0)
    assert dist(v.position_ned(), here) < 0.1, f"HOLD followed an offboard setpoint: {here} -> {v.position_ned()}"
    assert v.mode() == MODE_HOLD
    assert v.set_mode(protocol.PX4_MAIN_MODE_OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED
    v.advance(4.0)
    assert dist(v.position_ned(), here) > 1.0, "OFFBOARD did not follow the streamed setpoint"


def test_velocity_setpoint_then_hold(vehicle):
    v = vehicle
    v.step(5)
    v.takeoff_to(1.0)
    pos = v.enter_offboard(0.0, 0.0, -1.0)
    v.advance(1.0)
    pos.active = False
    v.stop_periodic()
    v.stream_setpoints(vx=0.5, vy=0.0, vz=0.0, mask=MASK_VELOCITY)
    x0 = v.position_ned()[0]
    v.advance(5.0)
    lp = v.last["LOCAL_POSITION_NED"]
    assert abs(lp.vx - 0.5) < 0.1 and abs(lp.vy) < 0.1, f"velocity setpoint (0.5, 0, 0): vx {lp.vx}, vy {lp.vy}"
    assert lp.x - x0 > 1.5, f"moved only {lp.x - x0:.2f} m north in 5 s at 0.5 m/s"
    assert abs(lp.z + 1.0) < 0.25, f"altitude not held with vz = 0: z {lp.z}"
    assert v.mode() == MODE_OFFBOARD
    v.stop_periodic()
    assert v.set_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_LOITER) == mavlink.MAV_RESULT_ACCEPTED
    v.wait_mode(MODE_HOLD, 1.5)
    v.advance(4.0)
    here = v.position_ned()
    v.advance(2.0)
    assert dist(here, v.position_ned()) < 0.05, "HOLD does not hold"
    assert math.hypot(v.last["LOCAL_POSITION_NED"].vx, v.last["LOCAL_POSITION_NED"].vy) < 0.05


def test_position_velocity_setpoint_converges(vehicle):
    v = vehicle
    v.step(5)
    v.takeoff_to(1.0)
    pos = v.enter_offboard(0.0, 0.0, -1.0)
    pos.active = False
    v.stop_periodic()
    v.stream_setpoints(1.0, -0.5, -1.2, 0.0, 0.0, 0.0, mask=MASK_POS_VEL)
    v.until_true(lambda: dist(v.position_ned(), (1.0, -0.5, -1.2)) < 0.1, 15.0, "pos+vel setpoint reached")
    assert v.mode() == MODE_OFFBOARD


def test_position_mask_without_yaw_ignore_bit_is_accepted(vehicle):
    """0x09F8 (position, yaw used, yaw = 0) is how older MAVSDK / MAVROS send a position."""
    v = vehicle
    v.step(5)
    v.takeoff_to(1.0)
    pos = v.enter_offboard(0.0, 0.0, -1.0)
    pos.active = False
    v.stop_periodic()
    v.stream_setpoints(0.5, 0.5, -1.0, mask=0x09F8)
    v.until_true(lambda: dist(v.position_ned(), (0.5, 0.5, -1.0)) < 0.1, 12.0, "0x09F8 setpoint reached")


@pytest.mark.parametrize("how", ["nav_land", "set_mode_land"])
def test_land_and_auto_disarm(vehicle, how):
    v = vehicle
    v.step(5)
    v.takeoff_to(1.0)
    if how == "nav_land":
        nan = math.nan
        r = v.ack(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)
    else:
        r = v.set_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_LAND)
    assert r == mavlink.MAV_RESULT_ACCEPTED, f"land: result {r}"
    v.wait_mode(MODE_LAND, 1.5)
    v.until_true(lambda: v.position_ned()[2] > -0.05, 10.0, "touchdown")
    v.wait_armed(False, 10.0)
    v.advance(2.0)
    assert v.last["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert abs(v.truth_sim_state_ned()[2]) < 0.05
    assert not v.armed()
    texts = " | ".join(v.texts())
    assert texts, "no STATUSTEXT at all during takeoff/land"


def test_return_to_launch_comes_home_and_lands(vehicle):
    v = vehicle
    v.step(5)
    v.takeoff_to(1.0)
    v.enter_offboard(2.0, 1.0, -1.5)
    v.until_true(lambda: dist(v.position_ned(), (2.0, 1.0, -1.5)) < 0.15, 15.0, "away from home")
    v.stop_periodic()
    assert v.ack(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mavlink.MAV_RESULT_ACCEPTED
    v.wait_mode(MODE_RTL, 1.5)
    v.until_true(lambda: math.hypot(*v.position_ned()[:2]) < 0.2, 30.0, "back above home")
    v.wait_armed(False, 30.0)
    assert math.hypot(*v.truth_sim_state_ned()[:2]) < 0.3
    assert abs(v.truth_sim_state_ned()[2]) < 0.05


def test_do_reposition_goes_there_in_hold(vehicle):
    v = vehicle
    v.step(5)
    v.takeoff_to(1.0)
    home = v.home()
    goal = (1.5, -1.0, -1.5)
    lat, lon, alt = geodetic_from_ned(*goal, home)
    r = None
    v.command_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL, -1,
                  mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan,
                  x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=alt)
    r = v.wait_ack(mavlink.MAV_CMD_DO_REPOSITION).result
    assert r == mavlink.MAV_RESULT_ACCEPTED, f"DO_REPOSITION result {r}"
    v.until_true(lambda: dist(v.position_ned(), goal) < 0.15, 20.0, "repositioned")
    assert v.mode() == MODE_HOLD
    assert dist(v.truth_sim_state_ned(), goal) < 0.2
