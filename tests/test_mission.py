"""The mission executor (paper frame, no wire) and the wire items' conversion through sitl.frames."""

import math

import numpy as np
import pytest

from sitl import frames, mission
from sitl.mav import mission as wire
from sitl.mav.mavlink import mavlink as M

LIM = mission.Limits(acc_rad_m=2.0, alt_rad_m=0.8, takeoff_alt_m=2.5, cruise_m_s=2.0)
W = mission.Kind.WAYPOINT
HOME = frames.Home(47.397742, 8.545594, 488.0)


def _fly(ex: mission.Executor, path, t0=0.0, dt=0.1):
    """Feed the estimate positions in path (paper frame) one period each; the guidance of each."""
    return [ex.update(t0 + i * dt, np.array(p, dtype=float), 0.0, LIM) for i, p in enumerate(path)]


def test_waypoints_reached_inside_radius_after_hold_then_complete():
    plan = mission.check_plan([mission.Item(W, np.array([4.0, 0.0, 3.0]), radius_m=0.5, hold_s=0.3),
                               mission.Item(W, np.array([4.0, 4.0, 3.0]), radius_m=0.5)])
    ex = mission.Executor(plan)
    ex.resume(np.zeros(3), 0.0, on_ground=False, lim=LIM)
    g = _fly(ex, [[3.0, 0.0, 3.0]])[0]
    assert ex.current == 0 and np.allclose(g.pos_m, [4, 0, 3]) and not ex.reached
    _fly(ex, [[3.6, 0.0, 3.0]] * 3, t0=1.0)  # inside 0.5 m for 0.2 s < hold 0.3 s
    assert ex.current == 0
    _fly(ex, [[3.6, 0.0, 3.0]], t0=1.3)
    assert ex.current == 1 and ex.reached[0].seq == 0 and ex.reached[0].miss_m == pytest.approx(0.4)
    _fly(ex, [[4.0, 3.9, 3.5]], t0=2.0)
    assert ex.state is mission.State.COMPLETE and [r.seq for r in ex.reached] == [0, 1]
    assert _fly(ex, [[0, 0, 0]], t0=3.0)[0].action is mission.Action.HOLD


def test_vertical_radius_counts():
    ex = mission.Executor(mission.check_plan([mission.Item(W, np.array([0.0, 0.0, 3.0]), radius_m=1.0)]))
    ex.resume(np.zeros(3), 0.0, on_ground=False, lim=LIM)
    _fly(ex, [[0.0, 0.0, 2.0]])
    assert not ex.reached, "1 m below is outside NAV_MC_ALT_RAD 0.8 m"
    _fly(ex, [[0.0, 0.0, 2.3]])
    assert ex.reached


def test_on_the_ground_climbs_first_to_the_higher_of_takeoff_alt_and_the_item():
    ex = mission.Executor(mission.check_plan([mission.Item(W, np.array([5.0, 0.0, 4.0]))]))
    ex.resume(np.array([1.0, 1.0, 0.0]), 0.0, on_ground=True, lim=LIM)
    g = _fly(ex, [[1.0, 1.0, 0.0]])[0]
    assert np.allclose(g.pos_m, [1.0, 1.0, 4.0]), "straight up first"
    g = _fly(ex, [[1.0, 1.0, 3.9]])[0]
    assert np.allclose(g.pos_m, [5.0, 0.0, 4.0])


def test_change_speed_jump_and_return():
    items = [mission.Item(W, np.array([1.0, 0.0, 3.0])),
             mission.Item(mission.Kind.CHANGE_SPEED, speed_m_s=5.0),
             mission.Item(mission.Kind.JUMP, jump_to=0, repeat=2),
             mission.Item(mission.Kind.RETURN)]
    ex = mission.Executor(mission.check_plan(items))
    ex.resume(np.zeros(3), 0.0, on_ground=False, lim=LIM)
    at_wp = [[1.0, 0.0, 3.0]]
    actions = [g.action for g in _fly(ex, at_wp * 4)]
    assert [r.seq for r in ex.reached] == [0, 1, 0, 1, 0, 1, 3], "two jumps back, then on to the return"
    assert actions[-1] is mission.Action.RETURN and ex.state is mission.State.COMPLETE
    assert ex._cruise(LIM) == 5.0


def test_land_item_descends_inside_radius_and_is_reached_at_touchdown():
    ex = mission.Executor(mission.check_plan([mission.Item(mission.Kind.LAND, np.array([2.0, 0.0, 0.0]))]))
    ex.resume(np.array([0.0, 0.0, 3.0]), 0.0, on_ground=False, lim=LIM)
    g = _fly(ex, [[-1.0, 0.0, 3.0]])[0]
    assert g.action is mission.Action.FLY and g.pos_m[2] == 3.0
    g = _fly(ex, [[1.5, 0.0, 3.0]])[0]
    assert g.action is mission.Action.LAND and g.pos_m[2] < 0
    ex.touched_down(5.0, np.array([2.0, 0.1, 0.0]))
    assert ex.state is mission.State.COMPLETE and ex.reached[-1].miss_m == pytest.approx(0.1)


def test_resume_keeps_the_place_and_a_finished_mission_restarts():
    plan = mission.check_plan([mission.Item(W, np.array([1.0, 0.0, 3.0])), mission.Item(W, np.array([2.0, 0.0, 3.0]))])
    ex = mission.Executor(plan)
    ex.resume(np.zeros(3), 0.0, False, LIM)
    _fly(ex, [[1.0, 0.0, 3.0]])
    ex.resume(np.array([1.0, 0.0, 3.0]), 0.0, False, LIM)
    assert ex.current == 1
    _fly(ex, [[2.0, 0.0, 3.0]])
    assert ex.state is mission.State.COMPLETE
    ex.resume(np.array([2.0, 0.0, 3.0]), 0.0, False, LIM)
    assert ex.current == 0 and ex.state is mission.State.NOT_STARTED
    with pytest.raises(ValueError):
        ex.set_current(2)


@pytest.mark.parametrize("items", [[mission.Item(mission.Kind.JUMP, jump_to=0)],
                                   [mission.Item(W, np.zeros(3)), mission.Item(mission.Kind.JUMP, jump_to=5)]])
def test_bad_jumps_are_refused(items):
    with pytest.raises(mission.PlanError):
        mission.check_plan(items)


def _w(command, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, params=(0.0, 0.0, 0.0, math.nan), x=0, y=0, z=0.0):
    return wire.WireItem(frame, command, 0, 1, params, x, y, z)


def test_global_relative_local_and_amsl_frames_land_in_the_paper_frame():
    lat, lon, _ = frames.geodetic_from_ned(10.0, -5.0, 0.0, HOME)
    x, y = int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7))
    rel = wire.to_item(_w(M.MAV_CMD_NAV_WAYPOINT, x=x, y=y, z=3.0, params=(0, 0, 0, 90.0)), 0, HOME)
    assert rel.pos_m == pytest.approx([10.0, 5.0, 3.0], abs=0.01)  # NED (10, -5, -3) -> paper (10, 5, 3)
    assert rel.psi_rad == pytest.approx(-math.pi / 2)  # yaw 90 deg east -> psi -pi/2
    amsl = wire.to_item(_w(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_INT, x=x, y=y, z=491.0), 0, HOME)
    assert amsl.pos_m == pytest.approx(rel.pos_m, abs=0.01)
    local = wire.to_item(_w(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_LOCAL_NED, x=100000, y=-50000, z=-3.0), 0, HOME)
    assert local.pos_m == pytest.approx([10.0, 5.0, 3.0])


@pytest.mark.parametrize("item, code", [
    (_w(M.MAV_CMD_DO_SET_SERVO, M.MAV_FRAME_MISSION), M.MAV_MISSION_UNSUPPORTED),
    (_w(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_BODY_FRD), M.MAV_MISSION_UNSUPPORTED_FRAME),
    (_w(M.MAV_CMD_NAV_WAYPOINT, x=int(47.5e7), y=int(8.5e7), z=3.0), M.MAV_MISSION_INVALID_PARAM5_X),
    (_w(M.MAV_CMD_NAV_WAYPOINT, x=int(47.397742e7), y=int(8.545594e7), z=-1.0), M.MAV_MISSION_INVALID_PARAM7),
    (_w(M.MAV_CMD_NAV_WAYPOINT, x=int(47.397742e7), y=int(8.545594e7), z=3.0, params=(-1.0, 0, 0, 0)),
     M.MAV_MISSION_INVALID_PARAM1),
    (_w(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, params=(1.5, 1.0, 0, 0)), M.MAV_MISSION_INVALID_PARAM1),
])
def test_bad_items_get_the_specific_result(item, code):
    with pytest.raises(wire.ItemError) as why:
        wire.to_item(item, 3, HOME)
    assert why.value.code == code and "item 3" in str(why.value)
