"""QGroundControl's initial-connect sequence, replayed with raw pymavlink against a real sitl-quad.

QGroundControl cannot run here (no display, no binary), so this test sends what its
`InitialConnectStateMachine` sends after the first heartbeat of a PX4 vehicle, in the same order
and with QGC's ids (255/190), and checks that every step completes, by an ACK or by the reply,
well within QGC's timeouts:

1. REQUEST_MESSAGE(AUTOPILOT_VERSION 148) -> COMMAND_ACK ACCEPTED and AUTOPILOT_VERSION
2. REQUEST_MESSAGE(PROTOCOL_VERSION 300)  -> COMMAND_ACK (older QGC; UNSUPPORTED is fine)
3. REQUEST_MESSAGE(AVAILABLE_MODES 435)   -> COMMAND_ACK (standard modes; UNSUPPORTED is fine)
4. REQUEST_MESSAGE(COMPONENT_METADATA 397 / COMPONENT_INFORMATION 395) -> COMMAND_ACK ACCEPTED and the
   message (the FTP download of the files it names: proto_tests/test_vehicle_metadata.py)
5. PARAM_REQUEST_LIST to (1, MAV_COMP_ID_ALL) -> PARAM_VALUE for every index 0..N-1,
   param_count constant and equal to len(sitl.params.PARAMS)
6. MISSION_REQUEST_LIST for mission_type 0, 1, 2 -> MISSION_COUNT 0, then MISSION_ACK

QGC's budgets (see docs/connect.md): a command is retried after 3 s without an ACK (3 tries);
the parameter download restarts after 5 s without a first PARAM_VALUE and re-requests missing
indices after 3 s without one; the plan manager retries after 1.5 s without MISSION_COUNT.
Each step here must finish within STEP_BUDGET_S = 1 s, wall clock, on a real-time vehicle.

Raw pymavlink only: runs in the normal suite.
"""

from __future__ import annotations

import math


import interop_helpers as ih
from interop_helpers import mavlink2 as M
from sitl import params as sitl_params

STEP_BUDGET_S = 1.0
"""Every reply must come this soon (QGC: 3 s command ACK timeout, 1.5 s mission timeout)."""
PARAM_GAP_BUDGET_S = 1.0
"""Longest allowed silence between two PARAM_VALUEs of the download (QGC: 3 s)."""
PARAM_TOTAL_BUDGET_S = 10.0
VEHICLE = (1, 1)

MSG_PROTOCOL_VERSION = 300
MSG_COMPONENT_INFORMATION = 395
MSG_COMPONENT_METADATA = 397
MSG_AVAILABLE_MODES = 435


def first_heartbeat(gcs: ih.RawGcs):
    _, hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT", 5.0, what="vehicle HEARTBEAT")
    return hb


def request_message(gcs: ih.RawGcs, msg_id: int, *more: float, reply_type: str | None = None):
    """Send REQUEST_MESSAGE(msg_id) to the autopilot; returns (ack, ack latency, reply or None,
    reply latency). The reply is awaited only when the ACK is ACCEPTED."""
    mark = gcs.mark()
    sent = gcs.command_long(VEHICLE, M.MAV_CMD_REQUEST_MESSAGE, float(msg_id), *more)
    t_ack, ack = gcs.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE,
                          STEP_BUDGET_S, since=mark, what=f"COMMAND_ACK for REQUEST_MESSAGE({msg_id})")
    assert (ack.target_system, ack.target_component) == (ih.QGC_SYSID, ih.QGC_COMPID), ack
    reply, t_reply = None, None
    if ack.result == M.MAV_RESULT_ACCEPTED and reply_type is not None:
        t_reply, reply = gcs.wait(lambda m: m.get_type() == reply_type, STEP_BUDGET_S, since=mark,
                                  what=reply_type)
        t_reply -= sent
    return ack, t_ack - sent, reply, t_reply


def download_params(gcs: ih.RawGcs):
    """PARAM_REQUEST_LIST as QGC sends it; returns (the PARAM_VALUEs in arrival order, t_first, max gap)."""
    n = len(sitl_params.PARAMS)
    mark = gcs.mark()
    sent = gcs.send(gcs.mav.param_request_list_encode(VEHICLE[0], M.MAV_COMP_ID_ALL))
    got = gcs.collect(lambda m: m.get_type() == "PARAM_VALUE",
                      lambda g: len({m.param_index for _, m in g}) >= n,
                      PARAM_TOTAL_BUDGET_S, since=mark, what="PARAM_VALUE of the full download")
    times = [sent] + [t for t, _ in got]
    gaps = [b - a for a, b in zip(times, times[1:])]
    return [m for _, m in got], times[1] - sent, max(gaps[1:], default=0.0)


def test_qgc_initial_connect_sequence(link, record_property):
    sitl, gcs = link
    timings: dict[str, float] = {}

    # 0. discovery: QGC makes a vehicle only of a heartbeat from sysid != 0, compid 1, a vehicle type
    hb = first_heartbeat(gcs)
    src = (hb.get_srcSystem(), hb.get_srcComponent())
    assert src == VEHICLE, f"heartbeat from {src}: QGC only creates vehicles for component 1"
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert gcs.bad == [], f"frames pymavlink could not parse: {gcs.bad[:3]}"
    gcs.heartbeat()  # QGC answers the first vehicle heartbeat with its own at once

    # 1. AUTOPILOT_VERSION
    ack, t_ack, av, t_av = request_message(gcs, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, reply_type="AUTOPILOT_VERSION")
    assert ack.result == M.MAV_RESULT_ACCEPTED, ack
    assert av is not None
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.flight_sw_version != 0 and av.uid != 0
    timings["AUTOPILOT_VERSION ack"] = t_ack
    timings["AUTOPILOT_VERSION msg"] = t_av
    fence_and_rally = bool(av.capabilities & (M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                                              | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY))

    # 2.-4. PROTOCOL_VERSION, AVAILABLE_MODES (all modes: param2 = 0), COMPONENT_METADATA, COMPONENT_INFORMATION
    for name, msg_id, more in (("PROTOCOL_VERSION", MSG_PROTOCOL_VERSION, ()),
                               ("AVAILABLE_MODES", MSG_AVAILABLE_MODES, (0.0,)),
                               ("COMPONENT_METADATA", MSG_COMPONENT_METADATA, ()),
                               ("COMPONENT_INFORMATION", MSG_COMPONENT_INFORMATION, ())):
        ack, t_ack, _, _ = request_message(gcs, msg_id, *more)
        assert ack.result in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_DENIED), ack
        if msg_id in (MSG_COMPONENT_METADATA, MSG_COMPONENT_INFORMATION):
            assert ack.result == M.MAV_RESULT_ACCEPTED, f"{name}: QGC would fall back to its bundled PX4 metadata"
        if ack.result == M.MAV_RESULT_ACCEPTED:
            # an accepted request must be followed by the message itself (one pymavlink's dialect
            # lacks, 395 / 397, arrives as UNKNOWN_<id>: proto_tests/test_vehicle_metadata.py decodes it)
            gcs.wait(lambda m, i=msg_id: m.get_msgId() == i or m.get_type() == f"UNKNOWN_{i}", STEP_BUDGET_S,
                     what=name)
        timings[f"{name} ack"] = t_ack

    # 5. parameters: everything, by index 0..N-1, constant count
    values, t_first, max_gap = download_params(gcs)
    n = len(sitl_params.PARAMS)
    counts = {m.param_count for m in values}
    assert counts == {n}, f"param_count must be constant and {n} during the download: saw {sorted(counts)}"
    by_index = {}
    for m in values:
        by_index.setdefault(m.param_index, m)
    assert sorted(by_index) == list(range(n))
    names = [by_index[i].param_id for i in range(n)]
    assert names == [p.mav_name for p in sitl_params.PARAMS]
    assert "_HASH_CHECK" not in names, "PX4 identity without PX4's parameter hash: QGC would misread it"
    assert all(math.isfinite(m.param_value) for m in values)
    assert t_first < STEP_BUDGET_S, f"first PARAM_VALUE after {t_first:.3f} s"
    assert max_gap < PARAM_GAP_BUDGET_S, f"{max_gap:.3f} s between two PARAM_VALUEs"
    timings["first PARAM_VALUE"] = t_first
    timings["longest PARAM_VALUE gap"] = max_gap

    # 6. mission, geofence, rally: MISSION_COUNT 0 each, then the GCS closes with MISSION_ACK
    for mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        mark = gcs.mark()
        sent = gcs.send(gcs.mav.mission_request_list_encode(VEHICLE[0], VEHICLE[1], mission_type))
        t, cnt = gcs.wait(lambda m: m.get_type() == "MISSION_COUNT", STEP_BUDGET_S, since=mark,
                          what=f"MISSION_COUNT for mission_type {mission_type}")
        assert cnt.count == 0, cnt
        assert cnt.mission_type == mission_type, cnt
        assert (cnt.target_system, cnt.target_component) == (ih.QGC_SYSID, ih.QGC_COMPID), cnt
        timings[f"MISSION_COUNT type {mission_type}"] = t - sent
        gcs.send(gcs.mav.mission_ack_encode(VEHICLE[0], VEHICLE[1], M.MAV_MISSION_ACCEPTED, mission_type))

    # the vehicle absorbs the final MISSION_ACKs: nothing mission-related comes back, and it lives on
    mark = gcs.mark()
    gcs.wait(lambda m: m.get_type() == "HEARTBEAT", 3.0, since=mark, what="HEARTBEAT after the sequence")
    gcs.wait(lambda m: m.get_type() == "HEARTBEAT", 3.0, since=gcs.mark(), what="a second HEARTBEAT")
    stray = [m.get_type() for _, m in gcs.log[mark:]
             if m.get_type().startswith("MISSION") and m.get_type() != "MISSION_CURRENT"]  # streamed at 1 Hz
    assert stray == [], f"the vehicle answered a closing MISSION_ACK with {stray}"
    assert sitl.proc.poll() is None
    assert gcs.bad == []

    for k, v in timings.items():
        assert v < STEP_BUDGET_S, f"{k}: {v:.3f} s"
        record_property(k, round(v, 4))
    print("\nQGC initial-connect sequence, reply latency (s):")
    for k, v in timings.items():
        print(f"  {k:28s} {v*1000:.3f} ms")
    print(f"  (AUTOPILOT_VERSION announces fence/rally: {fence_and_rally})")


def test_qgc_param_refetch_by_index(link):
    """QGC re-requests missing parameters one index at a time (PARAM_REQUEST_READ, param_id empty):
    every index 0..N-1 must come back as itself, with the same name and count as in the list."""
    sitl, gcs = link
    first_heartbeat(gcs)
    n = len(sitl_params.PARAMS)
    for i in range(n):
        mark = gcs.mark()
        sent = gcs.send(gcs.mav.param_request_read_encode(VEHICLE[0], VEHICLE[1], b"", i))
        t, pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == i, STEP_BUDGET_S,
                         since=mark, what=f"PARAM_VALUE index {i}")
        assert pv.param_count == n
        assert pv.param_id == sitl_params.PARAMS[i].mav_name
        assert t - sent < STEP_BUDGET_S
    # and by name (QGC's refresh of one parameter)
    mark = gcs.mark()
    gcs.send(gcs.mav.param_request_read_encode(VEHICLE[0], VEHICLE[1], b"MIS_TAKEOFF_ALT", -1))
    _, pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT",
                     STEP_BUDGET_S, since=mark, what="PARAM_VALUE MIS_TAKEOFF_ALT")
    assert pv.param_count == n


def test_qgc_legacy_protocol_version_command(link):
    """QGC before the REQUEST_MESSAGE era sent MAV_CMD_REQUEST_PROTOCOL_VERSION (519, now
    deprecated) and MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520): both need a prompt ACK."""
    sitl, gcs = link
    first_heartbeat(gcs)
    start = gcs.mark()
    for cmd in (M.MAV_CMD_REQUEST_PROTOCOL_VERSION, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
        mark = gcs.mark()
        gcs.command_long(VEHICLE, cmd, 1.0)
        _, ack = gcs.wait(lambda m, c=cmd: m.get_type() == "COMMAND_ACK" and m.command == c, STEP_BUDGET_S,
                          since=mark, what=f"COMMAND_ACK for command {cmd}")
        assert ack.result in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_UNSUPPORTED), ack
    gcs.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", STEP_BUDGET_S, since=start,
             what="AUTOPILOT_VERSION for 520")
