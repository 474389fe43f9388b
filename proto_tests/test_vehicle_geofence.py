"""PX4's geofence over the wire: GF_MAX_HOR_DIST and GF_MAX_VER_DIST around home, GF_ACTION as PX4
numbers it; each limit breached by a real sitl-quad, the action seen in HEARTBEAT and STATUSTEXT."""

from __future__ import annotations

import math

from vehicle_client import MODE_HOLD, MODE_LAND, MODE_RTL, mavlink


def _geofence_texts(v, since_k: int) -> list:
    return [r.msg for r in v.of_type("STATUSTEXT", since_k) if r.msg.text.startswith("Geofence:")]


def test_horizontal_limit_set_over_mavlink_returns_the_vehicle(vehicle):
    v = vehicle
    v.step(2)
    v.set_param_checked("GF_MAX_HOR_DIST", 3.0)
    v.set_param_checked("GF_ACTION", 3)  # return mode
    v.takeoff_to(1.0)
    k0 = v.k
    v.enter_offboard(6.0, 0.0, -1.0)
    v.wait_mode(MODE_RTL, 15.0)
    texts = _geofence_texts(v, k0)
    assert len(texts) == 1 and "max 3 m" in texts[0].text, [t.text for t in texts]
    assert texts[0].severity == mavlink.MAV_SEVERITY_CRITICAL
    north, east, _ = v.position_ned()
    assert math.hypot(north, east) < 4.0, "the vehicle flew on past the fence"


def test_vertical_limit_from_the_command_line_holds_the_climb(start_vehicle):
    v = start_vehicle("--param", "GF_MAX_VER_DIST=2", "--param", "GF_ACTION=2")
    v.step(2)
    k0 = v.k
    nan = math.nan
    assert v.ack(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan) == mavlink.MAV_RESULT_ACCEPTED
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED  # MIS_TAKEOFF_ALT 2.5 m: above the 2 m fence
    v.until_true(lambda: bool(_geofence_texts(v, k0)), 15.0, "a geofence STATUSTEXT")
    assert "high, max 2 m" in _geofence_texts(v, k0)[0].text
    v.wait_mode(MODE_HOLD, 1.0)
    v.advance(3.0)
    assert -v.position_ned()[2] < 2.4, f"still climbing to MIS_TAKEOFF_ALT: {v.position_ned()}"


def test_land_action_lands_and_disarms(start_vehicle):
    v = start_vehicle("--param", "GF_MAX_HOR_DIST=2", "--param", "GF_ACTION=5")
    v.step(2)
    v.takeoff_to(1.0)
    v.enter_offboard(4.0, 0.0, -1.0)
    v.wait_mode(MODE_LAND, 15.0)
    v.stop_periodic()
    v.wait_armed(False, 20.0)
