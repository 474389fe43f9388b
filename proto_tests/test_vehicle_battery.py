"""The battery on the wire and its failsafe (PX4's BAT_*_THR, COM_LOW_BAT_ACT), in lock-step.

SIM_BAT_MULT speeds the drain so that a hover of some seconds of sim time empties the pack.
"""

from __future__ import annotations

import math

from vehicle_client import MODE_HOLD, MODE_LAND, MODE_RTL, mavlink

FAST_DRAIN = ("--param", "SIM_BAT_MULT=60")
"""About 18 s of sim-time hover from full to empty (a 5000 mAh 4S pack drains in ~18 min)."""
WIDE_LEVELS = ("--param", "BAT_LOW_THR=0.4", "--param", "BAT_CRIT_THR=0.25", "--param", "BAT_EMERGEN_THR=0.05")
"""Critical 3.6 s of sim time before emergency at that drain (PX4's 7 % / 5 % would be 0.4 s)."""


def _battery(v):
    return v.last["BATTERY_STATUS"], v.last["SYS_STATUS"]


def test_battery_status_and_sys_status_report_the_model(start_vehicle):
    v = start_vehicle(*FAST_DRAIN)
    v.until(lambda m: m.get_type() == "BATTERY_STATUS", 2.0, "BATTERY_STATUS")
    v.until(lambda m: m.get_type() == "SYS_STATUS", 2.0, "SYS_STATUS")
    bs, ss = _battery(v)
    cells = [c for c in bs.voltages if c != 65535]
    assert len(cells) == 4 and cells[0] == 4050, bs.voltages  # 4S at BAT1_V_CHARGED, no load
    assert bs.battery_remaining == 100 and bs.current_battery == 0 and bs.time_remaining == 0
    assert bs.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK
    assert ss.voltage_battery == 16200 and ss.battery_remaining == 100
    assert ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    v.takeoff_to(1.0)
    v.advance(2.0)
    bs, ss = _battery(v)
    flying = sum(c for c in bs.voltages if c != 65535)
    assert flying < 16200 and abs(ss.voltage_battery - flying) <= 4, (bs.voltages, ss.voltage_battery)
    assert 500 < bs.current_battery < 4000, bs.current_battery  # 5-40 A in cA
    assert bs.battery_remaining < 100 and bs.current_consumed > 0 and bs.energy_consumed > 0
    assert 0 < bs.time_remaining < 25, bs.time_remaining  # s, at 60 times the drain


def test_a_drained_battery_returns_at_critical_and_lands_at_emergency(start_vehicle):
    v = start_vehicle(*FAST_DRAIN, *WIDE_LEVELS, "--param", "COM_LOW_BAT_ACT=3")
    v.step(5)
    v.takeoff_to(1.5)
    home = v.home()
    lat, lon = home[0] + 3.0 / 6378137.0 * 180.0 / math.pi, home[1]  # 3 m north
    r = v.ack(mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, lon, home[2] + 1.5)
    assert r == mavlink.MAV_RESULT_ACCEPTED
    low = v.until(lambda m: m.get_type() == "STATUSTEXT" and "Low battery" in m.text, 30.0, "low battery text")
    assert v.mode() == MODE_HOLD and v.armed()
    assert v.last["BATTERY_STATUS"].charge_state in (mavlink.MAV_BATTERY_CHARGE_STATE_OK,
                                                       mavlink.MAV_BATTERY_CHARGE_STATE_LOW)
    crit = v.until(lambda m: m.get_type() == "STATUSTEXT" and "Battery critical" in m.text, 10.0,
                   "battery critical failsafe")
    assert crit.k > low.k and "returning" in crit.msg.text, crit.msg.text
    v.wait_mode(MODE_RTL, 1.5)
    v.until(lambda m: m.get_type() == "BATTERY_STATUS"
            and m.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL, 1.5, "charge state CRITICAL")
    assert not v.last["SYS_STATUS"].onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    emerg = v.until(lambda m: m.get_type() == "STATUSTEXT" and "Battery emergency" in m.text, 10.0,
                    "battery emergency failsafe")
    assert "landing" in emerg.msg.text, emerg.msg.text
    v.wait_mode(MODE_LAND, 1.5)
    v.wait_armed(False, 20.0)
    r = v.arm()
    assert r == mavlink.MAV_RESULT_DENIED, "armed with an empty battery"
    assert any("Arming denied: battery emergency" in t for t in v.texts()), v.texts()[-5:]


def test_return_action_flies_home_and_lands(start_vehicle):
    v = start_vehicle(*FAST_DRAIN, *WIDE_LEVELS, "--param", "COM_LOW_BAT_ACT=1")
    v.step(5)
    v.takeoff_to(1.5)
    home = v.home()
    lat = home[0] + 2.0 / 6378137.0 * 180.0 / math.pi
    assert v.ack(mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, home[1], home[2] + 1.5) \
        == mavlink.MAV_RESULT_ACCEPTED
    v.until(lambda m: m.get_type() == "STATUSTEXT" and "Battery critical" in m.text, 40.0, "critical")
    v.wait_mode(MODE_RTL, 1.5)
    emerg = v.until(lambda m: m.get_type() == "STATUSTEXT" and "Battery emergency" in m.text, 10.0, "emergency")
    assert "already returning" in emerg.msg.text, emerg.msg.text
    v.wait_mode(MODE_LAND, 20.0)
    v.wait_armed(False, 20.0)
    north, east, down = v.position_ned()
    assert math.hypot(north, east) < 0.3 and abs(down) < 0.1, f"landed at {north:.2f}, {east:.2f}, not at home"


def test_warning_action_only_warns(start_vehicle):
    v = start_vehicle(*FAST_DRAIN)  # COM_LOW_BAT_ACT 0 by default, as PX4
    v.step(5)
    v.takeoff_to(1.0)
    crit = v.until(lambda m: m.get_type() == "STATUSTEXT" and "Battery critical" in m.text, 40.0, "critical")
    assert "land now" in crit.msg.text
    v.advance(1.0)
    assert v.mode() == MODE_HOLD and v.armed()
