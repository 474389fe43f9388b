"""The wire code never lets the vehicle die: clamped fields, contained stream failures, health bits."""

import logging
import math

import numpy as np

from sitl import frames, params
from sitl.mav import fields, streams, wirespec
from sitl.mav.link import Link
from sitl.mav.mavlink import mavlink
from sitl.mav.server import Identity, Server
from sitl.flight.vehicle import Vehicle
from tests.test_realtime import RecordingEndpoint

M = mavlink


def _server():
    p = params.with_overrides(params.defaults(), {"ground": 1})
    ep = RecordingEndpoint()
    v = Vehicle(p, np.random.default_rng(0))
    return Server(v, Link([ep]), Identity(1, 1, M.MAV_AUTOPILOT_PX4, frames.Home(47, 8, 500))), ep


def _decoded(ep):
    dec = M.MAVLink(None)
    out = []
    for frame in ep.frames:
        out.extend(dec.parse_buffer(frame) or [])
    ep.frames.clear()
    return out


def test_integer_fields_are_clamped_to_their_type_and_non_finite_is_the_unknown_sentinel():
    assert fields.mm(1e12) == 2 ** 31 - 1 and fields.mm(-1e12) == -(2 ** 31)
    assert fields.cm_s(1e6) == 32767 and fields.cm_s(-1e6) == -32768
    assert fields.mm(math.nan) == 2 ** 31 - 1 and fields.cm_s(math.inf) == 32767
    assert fields.hdg_cdeg(math.nan) == 65535 and fields.hdg_cdeg(-0.01) == 35943
    assert math.isnan(fields.f32(math.inf)) and fields.f32(1e300) == fields.FLT_MAX
    assert fields.e7(47.5) == 475000000
    wire = fields.wire_floats(np.array([math.inf, -math.inf, math.nan, 1e300, -1e300, 1.5]))
    assert all(math.isnan(w) for w in wire[0:3]) and wire[3:] == [fields.FLT_MAX, -fields.FLT_MAX, 1.5]
    assert wire[3:] == [fields.f32(x) for x in (1e300, -1e300, 1.5)]


def test_a_state_beyond_every_field_is_streamed_in_range_and_crashes_the_vehicle():
    """The truth 1e9 m away at 1e5 m/s: every due stream still goes out, decodable, with clamped
    integers; the vehicle crashes (disarmed, at rest) and the next periods stream normally."""
    server, ep = _server()
    v = server.v
    x = np.zeros(12)
    x[0:3] = [1e9, -1e9, 1e9]
    x[6:9] = [1e5, 1e5, -1e5]
    v.state = v.state._replace(x=x)
    server.period()  # this period's sample (and so its telemetry) is the extreme truth; then the crash
    server.period()
    msgs = _decoded(ep)
    by_type = {m.get_type(): m for m in msgs}
    for name in ("HIL_STATE_QUATERNION", "SIM_STATE", "GLOBAL_POSITION_INT", "HEARTBEAT", "SYS_STATUS"):
        assert name in by_type, f"{name} was not sent"
    hil = by_type["HIL_STATE_QUATERNION"]
    assert (hil.alt, hil.vx, hil.vy, hil.vz) == (2 ** 31 - 1, 32767, -32768, 32767), hil  # west is -east
    assert by_type["GLOBAL_POSITION_INT"].lat == 2 ** 31 - 1
    assert any(m.get_type() == "STATUSTEXT" and m.text.startswith("Crash") for m in msgs)
    assert v.crashed and not v.armed
    assert np.all(np.isfinite(v.state.x)) and v.state.x[2] == 0.0
    for _ in range(60):
        server.period()
    later = _decoded(ep)
    hb = [m for m in later if m.get_type() == "HEARTBEAT"][-1]
    assert hb.system_status == M.MAV_STATE_EMERGENCY
    gpi = [m for m in later if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    assert abs(gpi.relative_alt) < 100  # at rest on the ground: mm


def test_a_failing_stream_is_logged_once_and_the_others_go_on(monkeypatch, caplog):
    server, ep = _server()

    def broken(s, st, mav):
        raise ZeroDivisionError("boom")

    monkeypatch.setitem(streams.STREAMS, "VFR_HUD", broken)  # a stream encoded by its function (not wirespec)
    with caplog.at_level(logging.ERROR, logger="sitl.mav.server"):
        for _ in range(50):
            server.period()
    msgs = _decoded(ep)
    kinds = {m.get_type() for m in msgs}
    assert "VFR_HUD" not in kinds and {"LOCAL_POSITION_NED", "HEARTBEAT", "ODOMETRY", "SYS_STATUS"} <= kinds
    assert len([r for r in caplog.records if "VFR_HUD" in r.getMessage()]) == 1


def test_a_failing_compiled_framing_falls_back_to_the_stream_functions(monkeypatch, caplog):
    server, ep = _server()

    def broken(*args):
        raise ValueError("boom")

    monkeypatch.setattr(wirespec, "frames", broken)
    with caplog.at_level(logging.ERROR, logger="sitl.mav.server"):
        for _ in range(50):
            server.period()
    kinds = [m.get_type() for m in _decoded(ep)]
    assert kinds.count("ATTITUDE") >= 20 and {"ODOMETRY", "SIM_STATE", "HIL_STATE_QUATERNION"} <= set(kinds)
    assert len([r for r in caplog.records if "compiled framing failed" in r.getMessage()]) == 1


def test_a_controller_fault_clears_the_control_health_bits_and_blocks_arming():
    server, ep = _server()
    server.period()
    before = [m for m in _decoded(ep) if m.get_type() == "SYS_STATUS"][-1]
    assert before.onboard_control_sensors_health & streams.CONTROL_HEALTH == streams.CONTROL_HEALTH
    server.v.state = server.v.state._replace(fault=np.ones((), dtype=bool))
    for _ in range(60):
        server.period()
    msgs = _decoded(ep)
    after = [m for m in msgs if m.get_type() == "SYS_STATUS"][-1]
    assert after.onboard_control_sensors_health & streams.CONTROL_HEALTH == 0
    assert [m for m in msgs if m.get_type() == "HEARTBEAT"][-1].system_status == M.MAV_STATE_CRITICAL
    gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
    arm = M.MAVLink(None).parse_buffer(gcs.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                               1, 0, 0, 0, 0, 0, 0).pack(gcs))[0]
    server.handlers.handle(ep, arm)
    ack = [m for m in _decoded(ep) if m.get_type() == "COMMAND_ACK"][0]
    assert ack.result == M.MAV_RESULT_DENIED and not server.v.armed


def test_a_handler_that_raises_is_contained_and_said_once(monkeypatch, caplog):
    from sitl.mav import handlers

    server, ep = _server()

    def broken(ctx, endpoint, msg):
        raise KeyError("boom")

    monkeypatch.setitem(handlers.HANDLERS, "PING", broken)
    gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
    ping = M.MAVLink(None).parse_buffer(gcs.ping_encode(1, 2, 0, 0).pack(gcs))[0]
    with caplog.at_level(logging.ERROR, logger="sitl.mav.handlers"):
        for _ in range(5):
            server.handlers.handle(ep, ping)
            server.period()
    texts = [m.text for m in _decoded(ep) if m.get_type() == "STATUSTEXT"]
    assert len([t for t in texts if "PING" in t]) == 1
    assert len([r for r in caplog.records if "PING" in r.getMessage()]) == 1
