"""The vehicle's wire code without sockets: streams, scheduler, parameter protocol, handlers."""

import math

import numpy as np
import pytest

from sitl import frames, params
from sitl.mav import protocol
from sitl.mav.link import Link
from sitl.mav.mavlink import mavlink
from sitl.mav.scheduler import StreamScheduler
from sitl.mav.server import Identity, Server
from sitl.flight.vehicle import Vehicle
from sitl.flight.types import Mode
from tests.test_realtime import RecordingEndpoint

M = mavlink


class Wire:
    """A server on an in-memory endpoint, with a GCS-side encoder and decoder."""

    def __init__(self):
        p = params.with_overrides(params.defaults(), {"ground": 1})
        self.ep = RecordingEndpoint()
        self.v = Vehicle(p, np.random.default_rng(0))
        self.server = Server(self.v, Link([self.ep]), Identity(1, 1, M.MAV_AUTOPILOT_PX4, frames.Home(47, 8, 500)))
        self.gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.decoder = M.MAVLink(None)

    def deliver(self, msg):
        """Hand a GCS message to the handlers as if it had arrived, after a pack/parse round trip."""
        parsed = M.MAVLink(None).parse_buffer(msg.pack(self.gcs))[0]
        self.server.handlers.handle(self.ep, parsed)
        self.server.flush_statustext()

    def sent(self, kind=None):
        out = []
        for frame in self.ep.frames:
            out.extend(self.decoder.parse_buffer(frame) or [])
        self.ep.frames.clear()
        return [m for m in out if kind is None or m.get_type() == kind]

    def command(self, cmd, *p):
        p = list(p) + [0.0] * (7 - len(p))
        self.deliver(self.gcs.command_long_encode(1, 1, cmd, 0, *p))
        self.last = self.sent()
        acks = [m for m in self.last if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == cmd
        return acks[0].result


def test_hover_at_0_8_m_reads_down_minus_0_8():
    w = Wire()
    w.v.p.update(noise_pos=0.0, noise_ang=0.0)
    w.v.state = w.v.state._replace(x=np.array([0.3, 0.2, 0.8] + [0] * 9, float))
    w.v.state.xh[0:3, 0] = [0.3, 0.2, 0.8]
    w.server.period()
    out = w.sent()
    lpn = [m for m in out if m.get_type() == "LOCAL_POSITION_NED"][0]
    sim = [m for m in out if m.get_type() == "SIM_STATE"][0]
    assert (lpn.x, lpn.y, lpn.z) == pytest.approx((0.3, -0.2, -0.8), abs=1e-6)  # paper y is west
    assert sim.alt == pytest.approx(500.8, abs=1e-4)
    assert sim.lat_int > 47e7 and sim.lon_int < 8e7  # north of home and west of it


def test_first_period_streams_everything_heartbeat_first():
    w = Wire()
    w.server.period()
    names = [m.get_type() for m in w.sent()]
    assert names[0] == "HEARTBEAT"
    assert set(protocol.DEFAULT_STREAM_RATES_HZ) <= set(names)


def test_scheduler_rates_in_simulated_time():
    s = StreamScheduler({"A": 25.0, "B": 1.0, "C": 0.0})
    counts = {"A": 0, "B": 0, "C": 0}
    for k in range(500):
        for name in s.due(k * 0.02):
            counts[name] += 1
    assert counts == {"A": 250, "B": 10, "C": 0}


def test_request_data_stream_changes_no_rate():
    """Ignored, as PX4 ignores it (DroneKit sends ALL at 4 Hz on connect): no link slows down."""
    w = Wire()
    before = dict(w.server.schedule.rates_hz)
    w.deliver(w.gcs.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 4, 1))
    w.deliver(w.gcs.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_POSITION, 0, 0))
    assert w.server.schedule.rates_hz == before
    assert w.sent("STATUSTEXT") == []


def test_unknown_command_is_unsupported_and_every_command_gets_one_ack():
    w = Wire()
    assert w.command(31337) == M.MAV_RESULT_UNSUPPORTED
    assert w.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED


def test_offboard_needs_a_setpoint_stream_first():
    w = Wire()
    custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert w.command(M.MAV_CMD_DO_SET_MODE, custom, protocol.PX4_MAIN_MODE_OFFBOARD) == M.MAV_RESULT_DENIED
    assert any("Offboard denied" in m.text for m in w.last if m.get_type() == "STATUSTEXT")
    for _ in range(3):
        w.deliver(w.gcs.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x0DF8,
                                                              0, 0, -1, 0, 0, 0, 0, 0, 0, 0, 0))
        for _ in range(10):
            w.server.period()
    assert w.command(M.MAV_CMD_DO_SET_MODE, custom, protocol.PX4_MAIN_MODE_OFFBOARD) == M.MAV_RESULT_ACCEPTED
    assert w.v.mode == Mode.OFFBOARD


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e30])
def test_non_finite_or_huge_setpoint_is_rejected_and_the_target_kept(bad):
    w = Wire()
    w.v.commander.enter(Mode.OFFBOARD)
    w.deliver(w.gcs.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x0DF8,
                                                          1, 2, -3, 0, 0, 0, 0, 0, 0, 0, 0))
    before = w.v.last_setpoint
    np.testing.assert_array_equal(before.pos_m, [1, -2, 3])
    w.sent()
    w.deliver(w.gcs.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x0DF8,
                                                          bad, 2, -3, 0, 0, 0, 0, 0, 0, 0, 0))
    assert w.v.last_setpoint is before
    assert any("Setpoint rejected" in m.text for m in w.sent("STATUSTEXT"))


def test_param_set_out_of_range_echoes_the_old_value_and_says_why():
    w = Wire()
    w.deliver(w.gcs.param_set_encode(1, 1, b"SMC_ETA3", 1e6, M.MAV_PARAM_TYPE_REAL32))
    out = w.sent()
    value = [m for m in out if m.get_type() == "PARAM_VALUE"][0]
    assert value.param_id == "SMC_ETA3" and value.param_value == 5.0
    assert value.param_count == len(params.PARAMS)
    assert any("SMC_ETA3" in m.text for m in out if m.get_type() == "STATUSTEXT")
    w.deliver(w.gcs.param_set_encode(1, 1, b"SMC_ETA3", 4.0, M.MAV_PARAM_TYPE_REAL32))
    assert w.sent("PARAM_VALUE")[0].param_value == 4.0 and w.v.p["eta3"] == 4.0


def test_sixteen_character_param_id_without_terminator():
    w = Wire()
    w.deliver(w.gcs.param_request_read_encode(1, 1, b"COMRC_IN_MODE_XY", -1))
    assert not w.sent("PARAM_VALUE")
    w.deliver(w.gcs.param_request_read_encode(1, 1, b"MIS_TAKEOFF_ALT", -1))
    assert w.sent("PARAM_VALUE")[0].param_value == pytest.approx(2.5)


def test_message_for_another_system_is_not_acknowledged():
    w = Wire()
    w.deliver(w.gcs.command_long_encode(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert not w.sent("COMMAND_ACK") and not w.v.armed


def _text(n):
    """n printable ASCII bytes, no two neighbouring 50-byte blocks alike."""
    return "".join(chr(33 + (7 * i) % 90) for i in range(n))


@pytest.mark.parametrize("n", [1, 49, 50, 51, 99, 100, 101, 150])
def test_statustext_chunking_at_the_50_byte_boundaries(n):
    """Up to 50 bytes: one message, id 0. Longer: chunks of 50 bytes with one nonzero id and
    chunk_seq 0, 1, ...; a last chunk shorter than 50 bytes ends the text, else an empty one does."""
    w = Wire()
    text = _text(n)
    w.v.say(4, text)
    w.server.flush_statustext()
    got = w.sent("STATUSTEXT")
    assert {c.severity for c in got} == {4}
    if n <= 50:
        assert [(c.id, c.chunk_seq, c.text) for c in got] == [(0, 0, text)]
        return
    data = [text[i:i + 50] for i in range(0, n, 50)]
    want = data + ([""] if n % 50 == 0 else [])
    assert [c.text for c in got] == want
    assert [c.chunk_seq for c in got] == list(range(len(want)))
    assert len({c.id for c in got}) == 1 and got[0].id != 0
    assert all(len(c.text) == 50 for c in got[:-1]) and len(got[-1].text) < 50
    assert "".join(c.text for c in got) == text


def test_each_chunked_statustext_gets_its_own_id():
    w = Wire()
    for _ in range(3):
        w.v.say(6, _text(120))
    w.server.flush_statustext()
    got = w.sent("STATUSTEXT")
    ids = [c.id for c in got]
    assert len(got) == 9 and len(set(ids)) == 3 and 0 not in ids
    assert ids == [ids[0]] * 3 + [ids[3]] * 3 + [ids[6]] * 3  # one text's chunks together
    assert [c.chunk_seq for c in got] == [0, 1, 2] * 3
