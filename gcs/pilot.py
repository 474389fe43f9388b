"""The pilot: turns the user's actions into the messages a PX4-style vehicle expects, over time.

Deterministic and socket-free: submit() takes an action, step() is called often with the current time
and returns the messages to send now (gcs.outgoing). It keeps the GCS heartbeat at 1 Hz, streams the
offboard setpoint at SETPOINT_RATE_HZ, runs multi-command plans (a goto streams first, then switches to
OFFBOARD after OFFBOARD_LEAD_S, then arms), resends unanswered commands, and holds parameter writes
until the vehicle's parameter list has arrived so that a misspelt name can be caught.
"""

from dataclasses import dataclass
import difflib
import logging
import math
from typing import Callable

from gcs import actions, commandlog, paramcodec
from gcs.missionupload import MissionUploader
from gcs.mav import mavlink
from gcs.model import GcsState, Setpoint, add_command
from gcs.outgoing import (CommandLong, GcsHeartbeat, Outgoing, ParamRequestList, ParamSet, PositionTarget,
                          POSITION_MASK_NO_YAW, POSITION_MASK_WITH_YAW)
from sitl.mav.protocol import (OFFBOARD_SETPOINT_MIN_RATE_HZ, PX4_AUTO_SUB_LOITER, PX4_AUTO_SUB_MISSION,
                               PX4_MAIN_MODE_AUTO, PX4_MAIN_MODE_OFFBOARD)

log = logging.getLogger(__name__)

HEARTBEAT_PERIOD_S = 1.0
SETPOINT_RATE_HZ = 20.0
"""Offboard setpoint stream rate (PX4 needs >= 2 Hz; MAVSDK sends 20 Hz)."""
OFFBOARD_LEAD_S = 1.0
"""Setpoints streamed before asking for OFFBOARD (PX4 wants proof of life first)."""
HOME_REQUEST_PERIOD_S = 2.0
"""How often to ask for HOME_POSITION until it arrives (as MAVSDK does)."""
PARAM_LIST_WAIT_S = 5.0
"""How long parameter writes wait for the parameter list before being sent unchecked (s)."""
NAN = math.nan
ARDUCOPTER_GUIDED, ARDUCOPTER_LOITER = 4, 5

assert SETPOINT_RATE_HZ >= 5 * OFFBOARD_SETPOINT_MIN_RATE_HZ


@dataclass
class PlanStep:
    """One command of a plan; sent when due unless skip_if(state) holds, then awaited."""

    label: str
    command: int
    params: tuple
    after_stream_lead: bool = False
    """Wait until setpoints have been streamed to the vehicle for OFFBOARD_LEAD_S."""
    skip_if: Callable[[GcsState], bool] = lambda state: False
    key: int | None = None


def _mode_params(state: GcsState, mode: str) -> tuple:
    """DO_SET_MODE params for "OFFBOARD" or "HOLD" (PX4 encoding; ArduPilot Copter numbers for ArduPilot)."""
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if state.vehicle is not None and state.vehicle.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        number = ARDUCOPTER_GUIDED if mode == "OFFBOARD" else ARDUCOPTER_LOITER
        return (flags, number, 0, 0, 0, 0, 0)
    if mode == "OFFBOARD":
        return (flags, PX4_MAIN_MODE_OFFBOARD, 0, 0, 0, 0, 0)
    return (flags, PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_LOITER, 0, 0, 0, 0)


def _in_offboard(state: GcsState) -> bool:
    """The vehicle flies setpoints from outside: PX4 OFFBOARD, ArduPilot GUIDED."""
    return state.vehicle is not None and state.vehicle.mode in ("OFFBOARD", "GUIDED")


def _armed(state: GcsState) -> bool:
    return state.vehicle is not None and state.vehicle.armed


def _arm_step(arm: bool) -> PlanStep:
    return PlanStep("ARM" if arm else "DISARM", mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                    (1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0), skip_if=_armed if arm else lambda s: False)


class Pilot:
    """What to send, and when. Holds the setpoint stream, the running plan and queued writes."""

    def __init__(self, started_s: float):
        self.started_s = started_s
        self.stream: Setpoint | None = None
        self.setpoints_sent = 0
        self.plan: list[PlanStep] = []
        self.params_waiting: list[tuple[actions.SetParam, float]] = []
        self.schedule: list[tuple[float, actions.Goto]] = []
        self.schedule_start_s: float | None = None
        self.notices: list[str] = []
        self._next_heartbeat_s = started_s
        self._next_setpoint_s = started_s
        self._next_home_request_s = started_s
        self._param_list_requested_s: float | None = None
        self._streaming_since_s: float | None = None
        """When the current stream's first setpoint went out (None: not yet, or no stream)."""
        self.mission: MissionUploader | None = None
        """The mission upload of --mission; once accepted, the plan arms and starts it."""

    def notice(self, text: str) -> None:
        log.info("%s", text)
        self.notices.append(text)

    def load_schedule(self, entries: list[tuple[float, actions.Goto]]) -> None:
        """Timed gotos: (seconds after the vehicle is first seen, goto), in time order."""
        self.schedule = sorted(entries, key=lambda entry: entry[0])

    def submit(self, state: GcsState, action: actions.Action, now_s: float) -> None:
        """Start doing what action asks, replacing the running plan (InputError: nothing changes)."""
        if isinstance(action, actions.SetParam):
            self.params_waiting.append((action, now_s))
        elif isinstance(action, actions.Goto):
            self._start_goto(state, action, now_s)
        elif isinstance(action, actions.Arm):
            self.plan = [_arm_step(True)]
        elif isinstance(action, actions.FlyMission):
            self.mission = MissionUploader(action.items)
            state.mission.items, state.mission.upload, state.mission.ack = action.items, "uploading", None
            self.stream = None
        else:
            self.plan = self._stopping_plan(state, action)
            self.stream = None
            self._streaming_since_s = None

    def _stopping_plan(self, state: GcsState, action: actions.Action) -> list[PlanStep]:
        """The plan of an action that ends the offboard stream."""
        if isinstance(action, actions.Disarm):
            return [_arm_step(False)]
        if isinstance(action, actions.Takeoff):
            return [_arm_step(True), self._takeoff_step(state, action)]
        if isinstance(action, actions.Land):
            return [PlanStep("LAND", mavlink.MAV_CMD_NAV_LAND, (0, 0, 0, NAN, NAN, NAN, NAN))]
        if isinstance(action, actions.Hold):
            return [PlanStep("SET_MODE HOLD", mavlink.MAV_CMD_DO_SET_MODE, _mode_params(state, "HOLD"))]
        if isinstance(action, actions.Return):
            return [PlanStep("RETURN", mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, (0,) * 7)]
        raise TypeError(f"not a pilot action: {action!r}")

    @staticmethod
    def _takeoff_step(state: GcsState, action: actions.Takeoff) -> PlanStep:
        altitude_amsl_m = NAN
        if action.altitude_m is not None:
            if state.home is None:
                raise actions.InputError("takeoff to an altitude needs the vehicle's home, not received yet")
            altitude_amsl_m = state.home.alt_m + action.altitude_m
        label = "TAKEOFF" if action.altitude_m is None else f"TAKEOFF {action.altitude_m:g} m"
        return PlanStep(label, mavlink.MAV_CMD_NAV_TAKEOFF, (NAN, 0, 0, NAN, NAN, NAN, altitude_amsl_m))

    def _start_goto(self, state: GcsState, goto: actions.Goto, now_s: float) -> None:
        yaw_rad = NAN if goto.yaw_deg is None else math.radians(goto.yaw_deg)
        mask = POSITION_MASK_NO_YAW if goto.yaw_deg is None else POSITION_MASK_WITH_YAW
        if self.stream is None:
            self._streaming_since_s = None
        self.stream = Setpoint(goto.north_m, goto.east_m, goto.down_m, yaw_rad, mask)
        self._next_setpoint_s = now_s
        self.plan = [PlanStep("SET_MODE OFFBOARD", mavlink.MAV_CMD_DO_SET_MODE, _mode_params(state, "OFFBOARD"),
                              after_stream_lead=True, skip_if=_in_offboard),
                     _arm_step(True)]

    def step(self, state: GcsState, now_s: float) -> tuple[GcsState, list[Outgoing]]:
        """The state after recording what was sent, and the messages to send now."""
        out: list[Outgoing] = []
        if now_s >= self._next_heartbeat_s:
            out.append(GcsHeartbeat())
            self._next_heartbeat_s = max(self._next_heartbeat_s + HEARTBEAT_PERIOD_S, now_s)
        connected = state.vehicle is not None and not state.link.lost
        if not connected:
            return state, out
        self._run_schedule(state, now_s)
        out += self._housekeeping(state, now_s)
        out += self._stream_setpoint(now_s)
        out += self._run_mission(state, now_s)
        state = self._resend(state, now_s, out)
        state = self._run_plan(state, now_s, out)
        state = self._send_params(state, now_s, out)
        return state, out

    def _run_mission(self, state: GcsState, now_s: float) -> list[Outgoing]:
        """The upload's messages; when the vehicle accepts it: arm, then AUTO.MISSION (MAVSDK's order)."""
        if self.mission is None:
            return []
        out = self.mission.step(state, now_s)
        if self.mission.finished:
            self.mission = None
            self.notice(f"mission upload: {state.mission.upload}")
            if state.mission.upload == "accepted":
                flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                self.plan = [_arm_step(True), PlanStep("SET_MODE MISSION", mavlink.MAV_CMD_DO_SET_MODE,
                                                       (flags, PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_MISSION, 0, 0, 0, 0))]
        return out

    def _run_schedule(self, state: GcsState, now_s: float) -> None:
        if self.schedule_start_s is None:
            self.schedule_start_s = now_s
        while self.schedule and now_s >= self.schedule_start_s + self.schedule[0][0]:
            _, goto = self.schedule.pop(0)
            self.notice(f"schedule: goto {goto.north_m:g} {goto.east_m:g} {goto.down_m:g}")
            self._start_goto(state, goto, now_s)

    def _housekeeping(self, state: GcsState, now_s: float) -> list[Outgoing]:
        out: list[Outgoing] = []
        if self._param_list_requested_s is None:
            self._param_list_requested_s = now_s
            out.append(ParamRequestList())
        if state.home is None and now_s >= self._next_home_request_s:
            self._next_home_request_s = now_s + HOME_REQUEST_PERIOD_S
            out.append(CommandLong(mavlink.MAV_CMD_REQUEST_MESSAGE,
                                   (mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)))
        return out

    def _stream_setpoint(self, now_s: float) -> list[Outgoing]:
        if self.stream is None or now_s < self._next_setpoint_s:
            return []
        self._next_setpoint_s = max(self._next_setpoint_s + 1.0 / SETPOINT_RATE_HZ, now_s)
        if self._streaming_since_s is None:
            self._streaming_since_s = now_s
        self.setpoints_sent += 1
        return [PositionTarget(int((now_s - self.started_s) * 1000), self.stream)]

    def _resend(self, state: GcsState, now_s: float, out: list[Outgoing]) -> GcsState:
        commands = state.commands
        for record in commandlog.due_for_resend(commands, now_s):
            if record.command_id is None:
                out.append(ParamSet(record.param_name, record.params[0], record.param_type))
            else:
                out.append(CommandLong(record.command_id, record.params, confirmation=record.attempts))
            commands = commandlog.note_resent(commands, record, now_s)
        state.commands = commands
        return state

    def _run_plan(self, state: GcsState, now_s: float, out: list[Outgoing]) -> GcsState:
        while self.plan:
            head = self.plan[0]
            if head.key is None:
                if head.after_stream_lead and not self._stream_lead_done(now_s):
                    return state
                if head.skip_if(state):
                    self.plan.pop(0)
                    continue
                state, record = add_command(state, label=head.label, sent_s=now_s, last_sent_s=now_s,
                                            command_id=head.command, params=tuple(head.params))
                head.key = record.key
                out.append(CommandLong(head.command, tuple(head.params)))
                return state
            record = commandlog.find(state.commands, head.key)
            if record is None or record.pending:
                return state
            if record.result != commandlog.ACCEPTED:
                self.notice(f"{head.label} -> {record.result}; the rest of the plan is dropped")
                self.plan = []
                return state
            self.plan.pop(0)
        return state

    def _stream_lead_done(self, now_s: float) -> bool:
        return self._streaming_since_s is not None and now_s - self._streaming_since_s >= OFFBOARD_LEAD_S

    def _send_params(self, state: GcsState, now_s: float, out: list[Outgoing]) -> GcsState:
        still_waiting = []
        for action, asked_s in self.params_waiting:
            if not state.params_complete and now_s - max(asked_s, self._param_list_requested_s) < PARAM_LIST_WAIT_S:
                still_waiting.append((action, asked_s))
                continue
            state = self._send_param(state, action, now_s, out)
        self.params_waiting = still_waiting
        return state

    def _send_param(self, state: GcsState, action: actions.SetParam, now_s: float, out: list[Outgoing]) -> GcsState:
        label = f"PARAM {action.name}={action.value:g}"
        known = state.params.get(action.name)
        reason = None
        if known is None and state.params_complete:
            close = difflib.get_close_matches(action.name, list(state.params), n=3)
            reason = f"the vehicle has no parameter {action.name}" + (f" (did you mean {', '.join(close)}?)" if close else "")
        param_type = known.param_type if known else mavlink.MAV_PARAM_TYPE_REAL32
        reason = reason or paramcodec.check(action.value, param_type)
        if reason:
            self.notice(f"{label} not sent: {reason}")
            state, _ = add_command(state, label=label, sent_s=now_s, last_sent_s=now_s, param_name=action.name,
                                   param_value=action.value, result="NOT_SENT", detail=reason, resolved_s=now_s)
            return state
        bytewise = state.vehicle.autopilot == mavlink.MAV_AUTOPILOT_PX4
        wire_value = paramcodec.encode(action.value, param_type, bytewise)
        state, _ = add_command(state, label=label, sent_s=now_s, last_sent_s=now_s, params=(wire_value,),
                               param_name=action.name, param_value=action.value, param_type=param_type)
        out.append(ParamSet(action.name, wire_value, param_type))
        return state
