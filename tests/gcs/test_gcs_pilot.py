"""The pilot: what it sends, and when, for each action (no sockets: it returns message descriptions)."""

import math
import struct

import pytest

from gcs import actions, commandlog, pilot
from gcs.mav import mavlink
from gcs.model import GcsState, apply, tick
from gcs.outgoing import (CommandLong, GcsHeartbeat, ParamRequestList, ParamSet, PositionTarget,
                          POSITION_MASK_NO_YAW, POSITION_MASK_WITH_YAW)
from gcs.pilot import Pilot
from sitl.mav import protocol
from tests.gcs.gcs_wire import Sender

OFFBOARD = protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_OFFBOARD)
DT_S = 0.01


class Flight:
    """A pilot, a state and a fake vehicle; run() advances time in DT_S steps and collects what is sent."""

    def __init__(self, armed=False, custom_mode=protocol.px4_custom_mode(4, 1)):
        self.vehicle = Sender()
        self.now_s = 0.0
        self.pilot = Pilot(0.0)
        self.state = GcsState(started_s=0.0)
        self.sent: list[tuple[float, object]] = []
        self.heartbeat(armed, custom_mode)
        self.receive(self.vehicle.home())

    def heartbeat(self, armed=False, custom_mode=protocol.px4_custom_mode(4, 1)):
        self.receive(self.vehicle.heartbeat(armed=armed, custom_mode=custom_mode))

    def receive(self, msg):
        self.state = apply(self.state, msg, self.now_s)

    def submit(self, action):
        self.pilot.submit(self.state, action, self.now_s)

    def run(self, seconds, answer=None):
        """Advance; answer(message) may return a reply message for each CommandLong sent."""
        for _ in range(int(round(seconds / DT_S))):
            self.now_s += DT_S
            self.state = tick(self.state, self.now_s)
            self.state, out = self.pilot.step(self.state, self.now_s)
            for message in out:
                self.sent.append((self.now_s, message))
                reply = answer(message) if answer and isinstance(message, CommandLong) else None
                if reply is not None:
                    self.receive(reply)
            self.heartbeat_if_due()

    def heartbeat_if_due(self):
        if int(self.now_s / 1.0) != int((self.now_s - DT_S) / 1.0):
            self.receive(self.vehicle.heartbeat(armed=self.state.vehicle.armed,
                                                custom_mode=self.state.vehicle.custom_mode))

    def commands(self, command=None):
        return [(t, m) for t, m in self.sent if isinstance(m, CommandLong)
                and m.command != mavlink.MAV_CMD_REQUEST_MESSAGE and (command is None or m.command == command)]

    def of_type(self, kind):
        return [(t, m) for t, m in self.sent if isinstance(m, kind)]


def accept(flight, result=mavlink.MAV_RESULT_ACCEPTED):
    def answer(message):
        return flight.vehicle.command_ack(message.command, result)
    return answer


def test_heartbeat_at_1_hz_even_without_a_vehicle():
    p, state = Pilot(0.0), GcsState(started_s=0.0)
    beats = []
    for i in range(301):
        state, out = p.step(state, i * 0.01)
        beats += [i * 0.01 for m in out if isinstance(m, GcsHeartbeat)]
    assert beats == pytest.approx([0.0, 1.0, 2.0, 3.0])


def test_connect_asks_for_the_parameter_list_once():
    flight = Flight()
    flight.run(3.0)
    assert len(flight.of_type(ParamRequestList)) == 1


def test_goto_streams_first_then_offboard_then_arm():
    flight = Flight()
    flight.submit(actions.Goto(0.8, 0.8, -0.8))
    flight.run(3.0, answer=accept(flight))
    setpoints = flight.of_type(PositionTarget)
    first_setpoint_s = setpoints[0][0]
    rate_hz = (len(setpoints) - 1) / (setpoints[-1][0] - first_setpoint_s)
    assert rate_hz == pytest.approx(pilot.SETPOINT_RATE_HZ, rel=0.05) and rate_hz >= 10
    target = setpoints[-1][1].target
    assert (target.north_m, target.east_m, target.down_m) == (0.8, 0.8, -0.8)
    assert target.type_mask == POSITION_MASK_NO_YAW == 3576
    (mode_s, mode), (arm_s, arm) = flight.commands()
    assert mode.command == mavlink.MAV_CMD_DO_SET_MODE and mode.params[:3] == (1, protocol.PX4_MAIN_MODE_OFFBOARD, 0)
    assert mode_s - first_setpoint_s >= pilot.OFFBOARD_LEAD_S
    assert arm.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and arm.params[0] == 1.0 and arm_s >= mode_s
    assert [r.result for r in flight.state.commands] == ["ACCEPTED", "ACCEPTED"]


def test_goto_with_yaw_uses_the_yaw_mask():
    flight = Flight()
    flight.submit(actions.Goto(1, 0, -1, 90.0))
    flight.run(0.2)
    target = flight.of_type(PositionTarget)[-1][1].target
    assert target.type_mask == POSITION_MASK_WITH_YAW == 2552 and target.yaw_rad == pytest.approx(math.pi / 2)


def test_goto_when_already_offboard_and_armed_sends_no_command():
    flight = Flight(armed=True, custom_mode=OFFBOARD)
    flight.submit(actions.Goto(1, 1, -1))
    flight.run(2.0, answer=accept(flight))
    assert flight.commands() == [] and flight.of_type(PositionTarget)


def test_a_rejected_mode_stops_the_plan_and_says_so():
    flight = Flight()
    flight.submit(actions.Goto(1, 1, -1))
    flight.run(3.0, answer=accept(flight, mavlink.MAV_RESULT_DENIED))
    assert [m.command for _, m in flight.commands()] == [mavlink.MAV_CMD_DO_SET_MODE]
    assert flight.state.commands[-1].result == "DENIED"
    assert any("DENIED" in n for n in flight.pilot.notices)


def test_unanswered_commands_are_resent_then_no_ack():
    flight = Flight()
    flight.submit(actions.Land())
    flight.run(commandlog.MAX_ATTEMPTS * commandlog.ACK_TIMEOUT_S + 1.5)
    sends = flight.commands(mavlink.MAV_CMD_NAV_LAND)
    assert len(sends) == commandlog.MAX_ATTEMPTS
    assert [m.confirmation for _, m in sends] == list(range(commandlog.MAX_ATTEMPTS))
    assert flight.state.commands[-1].result == commandlog.NO_ACK


def test_land_hold_return_stop_the_stream():
    for action, command in ((actions.Land(), mavlink.MAV_CMD_NAV_LAND),
                            (actions.Hold(), mavlink.MAV_CMD_DO_SET_MODE),
                            (actions.Return(), mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)):
        flight = Flight(armed=True, custom_mode=OFFBOARD)
        flight.submit(actions.Goto(1, 1, -1))
        flight.run(0.5)
        flight.submit(action)
        streamed = len(flight.of_type(PositionTarget))
        flight.run(1.0, answer=accept(flight))
        assert len(flight.of_type(PositionTarget)) == streamed
        assert [m.command for _, m in flight.commands()] == [command]


def test_hold_is_px4_auto_loiter():
    flight = Flight(armed=True)
    flight.submit(actions.Hold())
    flight.run(0.1)
    assert flight.commands()[0][1].params[:3] == (1, protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_LOITER)


def test_takeoff_arms_first_and_sends_amsl_altitude():
    flight = Flight()
    flight.submit(actions.Takeoff(2.0))
    flight.run(0.5, answer=accept(flight))
    (_, arm), (_, takeoff) = flight.commands()
    assert arm.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    assert takeoff.command == mavlink.MAV_CMD_NAV_TAKEOFF and takeoff.params[6] == pytest.approx(488.0 + 2.0)


def test_takeoff_to_an_altitude_without_home_is_refused_and_changes_nothing():
    p = Pilot(0.0)
    p.submit(GcsState(started_s=0.0), actions.Goto(1, 1, -1), 0.0)
    with pytest.raises(actions.InputError, match="home"):
        p.submit(GcsState(started_s=0.0), actions.Takeoff(2.0), 0.0)
    assert p.stream is not None and p.plan[0].label == "SET_MODE OFFBOARD"


def test_param_write_waits_for_the_list_and_catches_a_typo():
    flight = Flight()
    flight.submit(actions.SetParam("SMC_ETA", 2.0))
    flight.run(0.5)
    assert flight.of_type(ParamSet) == []
    flight.receive(flight.vehicle.param_value("SMC_ETA1", 1.0, index=0, count=2))
    flight.receive(flight.vehicle.param_value("SMC_ETA2", 1.0, index=1, count=2))
    flight.run(0.1)
    assert flight.of_type(ParamSet) == []
    record = flight.state.commands[-1]
    assert record.result == "NOT_SENT" and "did you mean" in record.detail and "SMC_ETA1" in record.detail


def test_param_write_is_sent_and_echo_resolves_it():
    flight = Flight()
    flight.receive(flight.vehicle.param_value("SMC_ETA1", 1.0, index=0, count=1))
    flight.submit(actions.SetParam("SMC_ETA1", 2.5))
    flight.run(0.1)
    (_, sent), = flight.of_type(ParamSet)
    assert (sent.name, sent.wire_value, sent.param_type) == ("SMC_ETA1", 2.5, mavlink.MAV_PARAM_TYPE_REAL32)
    flight.receive(flight.vehicle.param_value("SMC_ETA1", 2.5, index=0, count=1))
    assert flight.state.commands[-1].result == "ACCEPTED"


def test_integer_param_of_px4_is_sent_bytewise_and_checked():
    flight = Flight()
    wire_one = struct.unpack("<f", struct.pack("<i", 1))[0]
    flight.receive(flight.vehicle.param_value("COM_RC_IN_MODE", wire_one, count=1,
                                              param_type=mavlink.MAV_PARAM_TYPE_INT32))
    flight.submit(actions.SetParam("COM_RC_IN_MODE", 4))
    flight.submit(actions.SetParam("COM_RC_IN_MODE", 4.5))
    flight.run(0.1)
    (_, sent), = flight.of_type(ParamSet)
    assert struct.unpack("<i", struct.pack("<f", sent.wire_value))[0] == 4
    assert flight.state.commands[-1].result == "NOT_SENT" and "integer" in flight.state.commands[-1].detail


def test_schedule_starts_when_the_vehicle_appears():
    flight = Flight(armed=True, custom_mode=OFFBOARD)
    flight.pilot.load_schedule([(0.0, actions.Goto(0, 0, -1)), (1.0, actions.Goto(1, 0, -1))])
    flight.run(0.5)
    assert flight.of_type(PositionTarget)[-1][1].target.north_m == 0
    flight.run(1.0)
    assert flight.of_type(PositionTarget)[-1][1].target.north_m == 1


def test_nothing_but_heartbeats_while_the_link_is_lost():
    flight = Flight(armed=True, custom_mode=OFFBOARD)
    flight.submit(actions.Goto(1, 1, -1))
    flight.state = apply(flight.state, flight.vehicle.heartbeat(), 0.0)
    flight.now_s = 10.0
    flight.state = tick(flight.state, 10.0)
    assert flight.state.link.lost
    flight.state, out = flight.pilot.step(flight.state, 10.01)
    assert all(isinstance(m, GcsHeartbeat) for m in out)
