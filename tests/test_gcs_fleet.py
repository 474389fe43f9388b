"""gcs.fleet, the fleet table and its keys: in memory, with frames built by pymavlink."""

import math

import pytest

from gcs import actions, fleet, keys
from gcs.fleetview import render_fleet
from gcs.keys import UiState
from gcs.mav import mavlink


def _decode(sysid: int, build) -> object:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return mavlink.MAVLink(None).parse_buffer(build(mav).pack(mav))[0]


def _heartbeat(sysid: int, armed: bool = False):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return _decode(sysid, lambda m: m.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                                       (4 << 16) | (3 << 24), mavlink.MAV_STATE_STANDBY))


def _position(sysid: int, north: float):
    return _decode(sysid, lambda m: m.local_position_ned_encode(1000, north, 0.0, -1.0, 0.0, 0.0, 0.0))


def test_each_system_gets_its_own_state_and_row():
    view = fleet.FleetView(0.0)
    fleet.apply(view, _position(2, 5.0), 0.1)  # before its heartbeat: not a vehicle yet
    for sysid in (3, 1, 2):
        fleet.apply(view, _heartbeat(sysid, armed=sysid == 2), 0.2, ("127.0.0.1", 40000))
    fleet.apply(view, _position(2, 7.5), 0.3, ("127.0.0.1", 40000))
    rows = fleet.rows(view, 1.2)
    assert [r.system_id for r in rows] == [1, 2, 3]
    assert [r.armed for r in rows] == [False, True, False]
    assert rows[1].north_m == pytest.approx(7.5) and math.isnan(rows[0].north_m)
    assert rows[0].link_age_s == pytest.approx(1.0)
    assert view.conflicts == set()


def test_one_system_id_from_two_sources_is_a_conflict_and_an_old_source_is_not():
    view = fleet.FleetView(0.0)
    fleet.apply(view, _heartbeat(4), 0.0, ("127.0.0.1", 40000))
    fleet.apply(view, _heartbeat(5), 0.0, ("127.0.0.1", 40000))
    fleet.apply(view, _heartbeat(5), fleet.CONFLICT_WINDOW_S + 1.0, ("127.0.0.1", 40001))  # moved, not two
    assert view.conflicts == set()
    fleet.apply(view, _heartbeat(4), 1.0, ("127.0.0.1", 40002))
    assert view.conflicts == {4}
    screen = render_fleet(view, UiState(), 2.0, 120, 20)
    text = "\n".join(str(line) for line in screen.renderables)
    assert "CONFLICT" in text and "fleet of 2 vehicles" in text


def test_fleet_table_pages_to_the_selected_row():
    view = fleet.FleetView(0.0)
    for sysid in range(1, 31):
        fleet.apply(view, _heartbeat(sysid), 0.0)
    screen = render_fleet(view, UiState(selected=25), 0.0, 100, 15)
    text = "\n".join(str(line) for line in screen.renderables)
    assert "page 3/3" in text and ">    26" in text and "    1  " not in text


def test_fleet_keys_select_and_focus():
    ui = UiState()
    ui, action = keys.on_key(ui, "j")
    ui, action = keys.on_key(ui, keys.DOWN[1])
    assert ui.selected == 2 and action is None
    ui, action = keys.on_key(ui, "\r")
    assert action == actions.Focus(2) and not ui.fleet_table
    ui, _ = keys.on_key(ui, keys.TAB)
    assert ui.fleet_table


def test_fleet_goto_file():
    entries = actions.parse_fleet_goto("# sysid N E D\n1 1 0 -1\n3 0 2 -2 90\n", "f")
    assert entries == [(1, actions.Goto(1.0, 0.0, -1.0)), (3, actions.Goto(0.0, 2.0, -2.0, 90.0))]
    for text, what in (("0 1 0 -1", "within 1-254"), ("1 1 0 -1\n1 2 0 -1", "twice"), ("x 1 2 3", "integer"),
                       ("", "no 'SYSID"), ("2 1 2", "line 1")):
        with pytest.raises(actions.InputError, match=what):
            actions.parse_fleet_goto(text, "f")
