"""The mission protocol and AUTO.MISSION against the real sitl-quad (lock-step, raw pymavlink).

Upload / download / clear, a failed or cancelled upload keeping the old mission, the float
MISSION_ITEM of old clients, an unsupported item refused with a STATUSTEXT naming it, fence and
rally refused, and a 4-waypoint mission flown to the end with each item reached within its radius.
"""

from __future__ import annotations

import math

import pytest

import mission_client as mc
from vehicle_client import MODE_HOLD, dist, mavlink, ned_from_geodetic

M = mavlink
MODE_MISSION = (4 << 24) | (4 << 16)


def square(home, up: float = 3.0, side: float = 4.0, radius: float = 0.5) -> list[mc.Item]:
    return [mc.waypoint_ned(home, n, e, up, radius) for n, e in ((side, 0.0), (side, side), (0.0, side), (0.0, 0.0))]


def test_upload_download_clear_round_trip(vehicle):
    v = vehicle
    v.step(2)
    home = v.home()
    items = square(home)
    items[1] = items[1]._replace(params=(1.5, 0.7, 0.0, 90.0))  # hold 1.5 s, radius 0.7 m, yaw 90 deg
    ack, requests = mc.upload(v, items)
    assert ack.type == M.MAV_MISSION_ACCEPTED, ack
    assert requests == ["MISSION_REQUEST"] + ["MISSION_REQUEST_INT"] * 3, \
        "a new link is asked in float (PX4), then in INT once it answered with MISSION_ITEM_INT"
    got = mc.download(v)
    assert [(g.seq, g.command, g.frame, g.x, g.y, g.z) for g in got] == \
        [(i, it.command, it.frame, it.x, it.y, pytest.approx(it.z)) for i, it in enumerate(items)]
    assert (got[1].param1, got[1].param2, got[1].param4) == (1.5, pytest.approx(0.7), 90.0)
    assert [g.current for g in got] == [1, 0, 0, 0]
    cur = v.until(lambda m: m.get_type() == "MISSION_CURRENT", 1.5, "MISSION_CURRENT").msg
    assert (cur.seq, cur.total, cur.mission_state) == (0, 4, M.MISSION_STATE_NOT_STARTED)

    v.send(v.mav.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_MISSION))
    assert v.until(lambda m: m.get_type() == "MISSION_ACK", 0.5, "MISSION_ACK").msg.type == M.MAV_MISSION_ACCEPTED
    assert mc.download(v) == []
    cur = v.until(lambda m: m.get_type() == "MISSION_CURRENT", 1.5, "MISSION_CURRENT").msg
    assert cur.total == 0xFFFF and cur.mission_state == M.MISSION_STATE_NO_MISSION


def test_float_mission_item_of_old_clients_is_accepted_and_served(vehicle):
    """A client that speaks only the float messages (DroneKit): asked with MISSION_REQUEST throughout,
    served MISSION_ITEM; after an INT upload on the same link its float answers switch it back."""
    v = vehicle
    v.step(2)
    home = v.home()
    items = square(home)
    ack, requests = mc.upload(v, items, float_items=True)
    assert ack.type == M.MAV_MISSION_ACCEPTED, ack
    assert requests == ["MISSION_REQUEST"] * 4, "a new link is in float mode, and MISSION_ITEM keeps it there"
    got = mc.download(v, int_requests=False)
    assert [g.frame for g in got] == [M.MAV_FRAME_GLOBAL_RELATIVE_ALT] * 4
    for g, it in zip(got, items):
        assert g.x == pytest.approx(it.x * 1e-7, abs=5e-6) and g.y == pytest.approx(it.y * 1e-7, abs=5e-6)  # float32
    assert mc.upload(v, items)[1] == ["MISSION_REQUEST"] + ["MISSION_REQUEST_INT"] * 3
    assert mc.upload(v, items)[1] == ["MISSION_REQUEST_INT"] * 4, "the link stays in INT mode"
    assert mc.upload(v, items, float_items=True)[1] == ["MISSION_REQUEST_INT"] + ["MISSION_REQUEST"] * 3


def test_mavsdk_style_unsupported_to_a_float_request_switches_to_int(vehicle):
    """MAVSDK answers MISSION_REQUEST with MISSION_ACK UNSUPPORTED: asked again at once, in INT."""
    v = vehicle
    v.step(2)
    items = square(v.home())
    v.send(v.mav.mission_count_encode(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION))
    r = v.until(lambda m: m.get_type() in mc.REQUESTS, 0.5, "first request")
    assert (r.type, r.msg.seq) == ("MISSION_REQUEST", 0)
    v.send(v.mav.mission_ack_encode(1, 1, M.MAV_MISSION_UNSUPPORTED, M.MAV_MISSION_TYPE_MISSION))
    r = v.until(lambda m: m.get_type() in mc.REQUESTS, 0.3, "request after UNSUPPORTED")
    assert (r.type, r.msg.seq) == ("MISSION_REQUEST_INT", 0)
    for seq in range(len(items)):
        v.send(mc.mission_item(v, seq, items[seq]))
        r = v.until(lambda m: m.get_type() in mc.REQUESTS + ("MISSION_ACK",), 0.5, f"after item {seq}")
        assert r.type == ("MISSION_ACK" if seq == len(items) - 1 else "MISSION_REQUEST_INT"), r.msg
    assert r.msg.type == M.MAV_MISSION_ACCEPTED


def test_mission_mode_is_per_link(start_vehicle):
    """Link 2 still in float mode while link 1 is in INT (PX4: one mode per MAVLink instance)."""
    v = start_vehicle(extra_udp=1)
    v.step(2)
    items = square(v.home())
    assert mc.upload(v, items)[0].type == M.MAV_MISSION_ACCEPTED  # link 1 now in INT mode
    second = v.extra_conns[0]
    addr = next(("127.0.0.1", link[1][1]) for link in v.links if link[0] == "udp" and link[2][1] == v.udp_ports[1])
    second.port.sendto(v.mav.mission_count_encode(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION).pack(second.mav), addr)
    got = []
    for _ in range(20):
        got += [r.msg for r in v.drain(second) if r.type in mc.REQUESTS]
        if got:
            break
        v.step(1)
    assert [g.get_type() for g in got] == ["MISSION_REQUEST"], got
    second.port.sendto(v.mav.mission_ack_encode(1, 1, M.MAV_MISSION_OPERATION_CANCELLED,
                                                M.MAV_MISSION_TYPE_MISSION).pack(second.mav), addr)
    v.step(2)
    assert mc.upload(v, items)[1] == ["MISSION_REQUEST_INT"] * 4


def test_failed_cancelled_and_timed_out_uploads_keep_the_previous_mission(vehicle):
    v = vehicle
    v.step(2)
    home = v.home()
    old = square(home)
    assert mc.upload(v, old)[0].type == M.MAV_MISSION_ACCEPTED
    # 1. an unsupported item in the middle: refused, named in a STATUSTEXT
    bad = square(home, up=5.0)
    bad[2] = mc.Item(M.MAV_CMD_DO_SET_SERVO, M.MAV_FRAME_MISSION, (1.0, 1500.0, 0.0, 0.0))
    mark = v.k
    ack, _ = mc.upload(v, bad)
    assert ack.type == M.MAV_MISSION_UNSUPPORTED
    v.step(2)
    assert any("item 2" in t and "DO_SET_SERVO" in t for t in v.texts(mark)), v.texts(mark)
    # 2. cancelled by the client after two items
    v.send(v.mav.mission_count_encode(1, 1, 4, M.MAV_MISSION_TYPE_MISSION))
    for seq in range(2):
        r = v.until(lambda m: m.get_type() in mc.REQUESTS, 0.5, "request")
        v.send(mc.mission_item(v, r.msg.seq, bad[r.msg.seq]))
    v.until(lambda m: m.get_type() in mc.REQUESTS, 0.5, "request")
    v.send(v.mav.mission_ack_encode(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, M.MAV_MISSION_TYPE_MISSION))
    v.step(2)
    # 3. the client goes silent after one item: re-requested every 0.5 s, then abandoned
    mark = v.k
    v.send(v.mav.mission_count_encode(1, 1, 4, M.MAV_MISSION_TYPE_MISSION))
    r = v.until(lambda m: m.get_type() in mc.REQUESTS, 0.5, "request")
    v.send(mc.mission_item(v, 0, bad[0]))
    v.advance(4.0)
    again = [r.msg.seq for r in v.of_type("MISSION_REQUEST_INT", mark)]
    assert again == [0, 1, 1, 1, 1, 1, 1], f"first request of item 1 and 5 retries, then give up: {again}"
    assert any("timed out" in t for t in v.texts(mark)), v.texts(mark)
    # after all three, the first mission is still there, item for item
    got = mc.download(v)
    assert [(g.x, g.y, g.z) for g in got] == [(it.x, it.y, pytest.approx(it.z)) for it in old]


def test_fence_and_rally_uploads_are_unsupported_and_their_lists_empty(vehicle):
    v = vehicle
    v.step(2)
    for mtype in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        v.send(v.mav.mission_count_encode(1, 1, 3, mtype))
        ack = v.until(lambda m: m.get_type() == "MISSION_ACK", 0.5, "MISSION_ACK").msg
        assert (ack.type, ack.mission_type) == (M.MAV_MISSION_UNSUPPORTED, mtype)
        v.send(v.mav.mission_request_list_encode(1, 1, mtype))
        cnt = v.until(lambda m: m.get_type() == "MISSION_COUNT", 0.5, "MISSION_COUNT").msg
        assert (cnt.count, cnt.mission_type) == (0, mtype)


def test_mission_start_refused_without_a_mission(vehicle):
    v = vehicle
    v.step(2)
    assert mc.start(v) == M.MAV_RESULT_DENIED
    assert v.ack(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_DENIED
    assert mc.upload(v, [mc.Item(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, (0.0, 1.0, 0.0, 0.0))])[0].type \
        == M.MAV_MISSION_INVALID_PARAM1, "a DO_JUMP to itself is refused"


def _reached_ned(v, items, home):
    """(seq, sim time, estimated NED at that time, item NED) of every MISSION_ITEM_REACHED, first of each run."""
    out, last = [], None
    for r in v.of_type("MISSION_ITEM_REACHED"):
        if r.msg.seq == last:
            continue  # PX4 repeats the last one with MISSION_CURRENT
        last = r.msg.seq
        lp = [x for x in v.of_type("LOCAL_POSITION_NED") if x.k <= r.k][-1].msg
        it = items[r.msg.seq]
        out.append((r.msg.seq, r.t, (lp.x, lp.y, lp.z), ned_from_geodetic(it.x * 1e-7, it.y * 1e-7, home[2] + it.z, home)))
    return out


def test_four_waypoints_flown_to_the_end_each_within_its_radius(vehicle):
    """Arm on the ground, AUTO.MISSION: climb, then the square; MISSION_CURRENT walks 0..3, each
    MISSION_ITEM_REACHED comes with the estimate inside that item's radius (horizontal) and
    NAV_MC_ALT_RAD (vertical); the mission ends COMPLETE, hovering at the last waypoint."""
    v = vehicle
    v.step(2)
    home = v.home()
    items = square(home, up=3.0, side=4.0, radius=0.5)
    items[2] = items[2]._replace(params=(1.0, 0.3, 0.0, math.nan))  # hold 1 s, 0.3 m
    assert mc.upload(v, items)[0].type == M.MAV_MISSION_ACCEPTED
    assert v.arm() == M.MAV_RESULT_ACCEPTED
    assert mc.start(v) == M.MAV_RESULT_ACCEPTED
    v.wait_mode(MODE_MISSION, 2.0)
    v.until(lambda m: m.get_type() == "MISSION_CURRENT" and m.mission_state == M.MISSION_STATE_COMPLETE, 60.0,
            "mission COMPLETE")
    reached = _reached_ned(v, items, home)
    assert [r[0] for r in reached] == [0, 1, 2, 3]
    for seq, t, est, target in reached:
        radius = items[seq].params[1]
        assert math.hypot(est[0] - target[0], est[1] - target[1]) <= radius + 1e-6, (seq, est, target)
        assert abs(est[2] - target[2]) <= 0.8 + 1e-6, (seq, est, target)
    currents = []
    for r in v.of_type("MISSION_CURRENT"):
        if not currents or currents[-1] != r.msg.seq:
            currents.append(r.msg.seq)
    assert currents == [0, 1, 2, 3]
    assert reached[2][1] - [x for x in reached if x[0] == 1][0][1] > 1.0, "item 2 held 1 s inside its radius"
    v.until_true(lambda: dist(v.position_ned(), reached[3][3]) < 0.2, 20.0, "settled at the last waypoint")
    assert v.armed() and v.mode() == MODE_MISSION, "a finished mission hovers at its last waypoint"


def test_mission_survives_a_mode_change_and_resumes(vehicle):
    """HOLD in the middle of the mission, then AUTO.MISSION again: it goes on from the item it was
    flying to (not from 0); DO_SET_MISSION_CURRENT moves it; a RETURN item ends it at home."""
    v = vehicle
    v.step(2)
    home = v.home()
    items = square(home, up=3.0, side=6.0, radius=0.5)[:3] + [mc.Item(M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                                                                     M.MAV_FRAME_MISSION)]
    assert mc.upload(v, items)[0].type == M.MAV_MISSION_ACCEPTED
    assert v.arm() == M.MAV_RESULT_ACCEPTED
    assert mc.start(v) == M.MAV_RESULT_ACCEPTED
    v.until(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 0, 30.0, "item 0 reached")
    assert v.set_mode(4, 3) == M.MAV_RESULT_ACCEPTED  # AUTO.LOITER
    v.wait_mode(MODE_HOLD, 2.0)
    cur = v.until(lambda m: m.get_type() == "MISSION_CURRENT", 1.5, "MISSION_CURRENT").msg
    assert (cur.seq, cur.mission_state) == (1, M.MISSION_STATE_PAUSED)
    v.advance(2.0)
    assert mc.start(v) == M.MAV_RESULT_ACCEPTED
    v.until(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 1, 30.0, "item 1 reached after resume")
    assert v.ack(M.MAV_CMD_DO_SET_MISSION_CURRENT, 3) == M.MAV_RESULT_ACCEPTED  # skip item 2: return now
    assert v.ack(M.MAV_CMD_DO_SET_MISSION_CURRENT, 9) == M.MAV_RESULT_DENIED
    v.wait_mode((5 << 24) | (4 << 16), 3.0)  # AUTO.RTL
    v.wait_armed(False, 60.0)
    assert math.hypot(*v.position_ned()[0:2]) < 0.5
    seqs = {r.msg.seq for r in v.of_type("MISSION_ITEM_REACHED")}
    assert 2 not in seqs and 3 in seqs
