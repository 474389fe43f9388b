"""GcsState, everything the monitor knows, and apply(state, msg, now_s), which updates it.

No sockets, no clock, no printing; the caller passes each received pymavlink message and the time it
arrived (seconds, monotonic when live, the log's clock when replaying), so the same messages always
give the same state. Frames and units: positions in local NED metres, attitudes as ZYX Euler angles of
the FRD body in NED (rad), vehicle times in seconds since vehicle boot.

The state is mutable: apply() and tick() change it in place (and return it, for chaining). An
immutable state rebuilt per message (dataclasses.replace of the state, the link counters and the error
track, copies of the per-type counters and of the 10 s error trend) cost about 140 us a message, which
held a headless replay to 7k messages per CPU second; in place it is a few microseconds (docs/gcs.md,
"Speed"). What must not change under a reader's feet is still immutable and replaced whole: Vehicle,
Setpoint, Home, the command log (a tuple of frozen records) and each StatusText. The runner compares a
Mark (gcs.events) taken before a turn with the state after it to write the event log.

The vehicle is the first system whose HEARTBEAT looks like an autopilot (not a GCS, not INVALID), or
the system given as target. Only valid messages from it count as link activity. Every string from the
wire is stored escaped (gcs.sanitize), so nothing downstream ever sees a raw control character.
"""

from collections import deque
from dataclasses import dataclass, field, replace
import math

from gcs import commandlog, estimation, linkstats, missionstate, paramcodec
from gcs.estimation import ErrorTrack, Sample
from gcs.geo import Home, quaternion_to_euler_rad
from gcs.mav import mavlink
from gcs.names import enum_name, mode_name
from gcs.sanitize import wire_text
from gcs.truth import truth_samples
from sitl.mav.protocol import COMPILED_TEXT, COMPILING_REPEAT_S, COMPILING_TEXT, GCS_SYSID


NAN = math.nan
new_tuple = tuple.__new__
NOT_VEHICLE_TYPES = {mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_TYPE_GIMBAL,
                     mavlink.MAV_TYPE_ADSB}
STATUSTEXT_KEEP = 30
POSE_COVARIANCE_DIAGONAL = (0, 6, 11, 15, 18, 20)
"""Indices of x, y, z, roll, pitch, yaw variances in ODOMETRY.pose_covariance (upper triangle, 6x6)."""
POSITION_COVARIANCE_DIAGONAL = (0, 9, 17)
"""Indices of x, y, z variances in LOCAL_POSITION_NED_COV.covariance (upper triangle, 9x9)."""
COMPILING_SHOWN_S = 2.5 * COMPILING_REPEAT_S
"""The vehicle counts as compiling its kernels for this long (s) after its last COMPILING_TEXT
(it repeats it every COMPILING_REPEAT_S while it compiles; a lost COMPILED_TEXT cannot leave
the notice up)."""


@dataclass(frozen=True, slots=True)
class Vehicle:
    """Identity and status from the vehicle's HEARTBEAT and EXTENDED_SYS_STATE."""

    system_id: int
    component_id: int
    mav_type: int
    autopilot: int
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    mode: str = ""
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A position target in local NED (m) with yaw (rad, NaN: free) and its MAVLink type_mask.

    What the vehicle says it tracks (POSITION_TARGET_LOCAL_NED), and what the pilot streams.
    """

    north_m: float
    east_m: float
    down_m: float
    yaw_rad: float
    type_mask: int


@dataclass(frozen=True, slots=True)
class StatusText:
    """One STATUSTEXT; text is escaped (gcs.sanitize.safe_text)."""

    received_s: float
    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class Battery:
    """The vehicle's battery (BATTERY_STATUS, else SYS_STATUS): V, A, %, mAh drawn, s left (NaN:
    unknown), MAV_BATTERY_CHARGE_STATE (0: unknown)."""

    voltage_v: float
    current_a: float
    remaining_pct: float
    consumed_mah: float = NAN
    time_left_s: float = NAN
    charge_state: int = 0


@dataclass(frozen=True, slots=True)
class Param:
    value: float
    param_type: int
    index: int


def _nan6() -> list[float]:
    return [NAN] * 6


@dataclass(slots=True)
class GcsState:
    """What the monitor shows. estimate/truth: latest six axes (see estimation.AXES), NaN unknown."""

    started_s: float
    target_system: int = 0
    """0: lock onto the first vehicle heartbeat."""
    vehicle: Vehicle | None = None
    link: linkstats.LinkStats = field(default_factory=linkstats.LinkStats)
    home: Home | None = None
    estimate: list[float] = field(default_factory=_nan6)
    estimate_two_sigma: list[float] = field(default_factory=_nan6)
    truth: list[float] = field(default_factory=_nan6)
    estimate_source: str = ""
    truth_source: str = ""
    errors: ErrorTrack = field(default_factory=ErrorTrack)
    setpoint: Setpoint | None = None
    statustext: deque = field(default_factory=lambda: deque(maxlen=STATUSTEXT_KEEP))
    """The last STATUSTEXT_KEEP StatusTexts, oldest first."""
    statustext_total: int = 0
    """STATUSTEXTs received so far (the newest statustext_total - n were not there n messages ago)."""
    commands: tuple[commandlog.CommandRecord, ...] = ()
    next_command_key: int = 1
    params: dict[str, Param] = field(default_factory=dict)
    """Parameter id (escaped) -> value."""
    param_count: int | None = None
    mission: missionstate.MissionState = field(default_factory=missionstate.MissionState)
    battery: Battery | None = None
    signing: bool = False
    """True when this monitor signs the link (--signing-key)."""
    compiling_said_s: float | None = None
    """When the vehicle last said it compiles its kernels (protocol.COMPILING_TEXT); None before,
    and again once it said they are compiled."""

    def vehicle_compiling(self, now_s: float) -> bool:
        """The vehicle is compiling its kernels (its first run after install): it said so within
        COMPILING_SHOWN_S and has not said it is done."""
        return self.compiling_said_s is not None and now_s - self.compiling_said_s <= COMPILING_SHOWN_S

    @property
    def params_complete(self) -> bool:
        return self.param_count is not None and len(self.params) >= self.param_count


def is_vehicle_heartbeat(msg) -> bool:
    """A HEARTBEAT from something that flies (pymavlink's probably_vehicle_heartbeat rule)."""
    return (msg.get_type() == "HEARTBEAT" and msg.type not in NOT_VEHICLE_TYPES
            and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID and msg.get_srcComponent() != mavlink.MAV_COMP_ID_GIMBAL)


def is_bad(msg) -> bool:
    """A frame that did not decode: bad CRC, garbage bytes, or an id this dialect does not know."""
    msg_type = msg.get_type()
    if msg_type in DIALECT_TYPES:  # decoded as (or the header of) one of the dialect's types: good, the common case
        return False
    return msg_type == "BAD_DATA" or msg_type.startswith("UNKNOWN") or msg.get_msgId() < 0


def apply(state: GcsState, msg, now_s: float) -> GcsState:
    """Update state with msg (a pymavlink message, or any object with its get_* header methods and,
    for the types in HANDLERS, its fields) received at now_s. Returns state."""
    if is_bad(msg):
        linkstats.count_bad_frame(state.link, getattr(msg, "reason", ""), bytes(getattr(msg, "data", b"") or b""))
        return state
    return apply_valid(state, msg, now_s, msg.get_type(), msg.get_srcSystem())


def apply_valid(state: GcsState, msg, now_s: float, msg_type: str, system: int) -> GcsState:
    """apply() of a message known to be valid (not is_bad), whose type and system the caller has read
    already (gcs.fleet reads them for every message: they are not read twice). Returns state."""
    link = state.link
    vehicle = state.vehicle
    if vehicle is None:
        if not (is_vehicle_heartbeat(msg) and state.target_system in (0, system)):
            link.other_messages += 1
            return state
        state.vehicle = Vehicle(system, msg.get_srcComponent(), msg.type, msg.autopilot)
    elif system != vehicle.system_id:
        link.other_messages += 1
        return state
    if msg.get_signed():
        link.signed += 1
    linkstats.count_message(link, msg_type, (system, msg.get_srcComponent()), msg.get_seq(), len(msg.get_msgbuf()),
                            now_s)
    handler = HANDLERS.get(msg_type)
    if handler is not None:
        handler(state, msg, now_s)
    return state


def tick(state: GcsState, now_s: float) -> GcsState:
    """Advance time without a message: rates, link-loss detection, command time-outs. Returns state."""
    linkstats.tick(state.link, now_s)
    if state.commands:
        state.commands = commandlog.expire(state.commands, now_s)
    return state


def _heartbeat(state: GcsState, msg, now_s: float) -> None:
    if msg.get_srcComponent() != state.vehicle.component_id or not is_vehicle_heartbeat(msg):
        return
    vehicle = state.vehicle
    if (vehicle.mav_type, vehicle.autopilot, vehicle.base_mode, vehicle.custom_mode, vehicle.system_status) != \
            (msg.type, msg.autopilot, msg.base_mode, msg.custom_mode, msg.system_status) or not vehicle.mode:
        state.vehicle = replace(vehicle, mav_type=msg.type, autopilot=msg.autopilot, base_mode=msg.base_mode,
                                custom_mode=msg.custom_mode, system_status=msg.system_status, mode=mode_name(msg))
    linkstats.count_heartbeat(state.link, now_s)


def _two_sigma(covariance, indices) -> tuple[float, ...]:
    """2 * sqrt of the given diagonal entries; NaN for all when the first entry is NaN (unknown)."""
    if not covariance or not math.isfinite(covariance[0]):
        return (NAN,) * len(indices)
    return tuple(2.0 * math.sqrt(covariance[i]) if covariance[i] >= 0.0 else NAN for i in indices)


def _estimate(state: GcsState, group: int, sample: Sample, source: str, now_s: float) -> None:
    """Show an estimate sample of group 0 (position) or 1 (attitude) and offer it for pairing.

    A sample without a covariance is judged against the last 2-sigma known for its axes.
    """
    axes = estimation.GROUPS[group]
    estimate, sigma = state.estimate, state.estimate_two_sigma
    for axis, value, two_sigma in zip(axes, sample.values, sample.two_sigma):
        estimate[axis] = value
        if not math.isnan(two_sigma):
            sigma[axis] = two_sigma
    if state.estimate_source == "ODOMETRY" and source != "ODOMETRY":
        return
    sample = sample._replace(two_sigma=(sigma[axes[0]], sigma[axes[1]], sigma[axes[2]]))
    estimation.add_sample(state.errors, group, sample, is_truth=False, now_s=now_s)
    state.estimate_source = source


def _estimate_without_sigma(state: GcsState, group: int, time_s: float, values: tuple[float, float, float],
                            source: str, now_s: float) -> None:
    """_estimate of a sample that carries no covariance (LOCAL_POSITION_NED, ATTITUDE), its Sample
    built once with the last 2-sigma known (the fleet's most frequent messages: 20 a second per
    vehicle), by tuple.__new__ (the same Sample as Sample(...), without its Python __new__)."""
    a, b, c = estimation.GROUPS[group]
    estimate, sigma = state.estimate, state.estimate_two_sigma
    estimate[a], estimate[b], estimate[c] = values
    if state.estimate_source == "ODOMETRY" and source != "ODOMETRY":
        return
    estimation.add_sample(state.errors, group, new_tuple(Sample, (time_s, values, (sigma[a], sigma[b], sigma[c]))),
                          False, now_s)
    state.estimate_source = source


def _local_position_ned(state, msg, now_s):
    _estimate_without_sigma(state, 0, msg.time_boot_ms / 1e3, (msg.x, msg.y, msg.z), "LOCAL_POSITION_NED+ATTITUDE",
                            now_s)


def _attitude(state, msg, now_s):
    _estimate_without_sigma(state, 1, msg.time_boot_ms / 1e3, (msg.roll, msg.pitch, msg.yaw),
                            "LOCAL_POSITION_NED+ATTITUDE", now_s)


def _odometry(state, msg, now_s):
    if msg.frame_id != mavlink.MAV_FRAME_LOCAL_NED:
        return
    sigma = _two_sigma(msg.pose_covariance, POSE_COVARIANCE_DIAGONAL)
    time_s = msg.time_usec / 1e6
    _estimate(state, 0, Sample(time_s, (msg.x, msg.y, msg.z), sigma[:3]), "ODOMETRY", now_s)
    _estimate(state, 1, Sample(time_s, quaternion_to_euler_rad(*msg.q), sigma[3:]), "ODOMETRY", now_s)


def _local_position_ned_cov(state, msg, now_s):
    sigma = _two_sigma(msg.covariance, POSITION_COVARIANCE_DIAGONAL)
    if all(math.isfinite(s) for s in sigma):
        state.estimate_two_sigma[:3] = sigma


def _truth(state, msg, now_s):
    source = msg.get_type()
    if state.truth_source == "HIL_STATE_QUATERNION" and source != "HIL_STATE_QUATERNION":
        return
    truth = state.truth
    for group, sample in enumerate(truth_samples(msg, state.home)):
        if sample is not None:
            for axis, value in zip(estimation.GROUPS[group], sample.values):
                truth[axis] = value
            estimation.add_sample(state.errors, group, sample, is_truth=True, now_s=now_s)
    state.truth_source = source


def _home_position(state, msg, now_s):
    state.home = Home(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3, msg.x, msg.y, msg.z)


def _position_target(state, msg, now_s):
    yaw_rad = NAN if msg.type_mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE else msg.yaw
    state.setpoint = Setpoint(msg.x, msg.y, msg.z, yaw_rad, msg.type_mask)


def _extended_sys_state(state, msg, now_s):
    if msg.landed_state != state.vehicle.landed_state:
        state.vehicle = replace(state.vehicle, landed_state=msg.landed_state)


def _statustext(state, msg, now_s):
    text = wire_text(msg, "text")
    state.statustext.append(StatusText(now_s, msg.severity, text))
    state.statustext_total += 1
    if text == COMPILING_TEXT:
        state.compiling_said_s = now_s
    elif text == COMPILED_TEXT:
        state.compiling_said_s = None


def _command_ack(state, msg, now_s):
    if msg.target_system not in (0, GCS_SYSID):
        return
    state.commands = commandlog.resolve_ack(state.commands, msg.command, enum_name("MAV_RESULT", msg.result),
                                            msg.progress, now_s)


def _param_value(state, msg, now_s):
    name = wire_text(msg, "param_id")
    bytewise = state.vehicle.autopilot == mavlink.MAV_AUTOPILOT_PX4
    value = paramcodec.decode(msg.param_value, msg.param_type, bytewise)
    state.params[name] = Param(value, msg.param_type, msg.param_index)
    state.param_count = msg.param_count
    if state.commands:
        state.commands = commandlog.resolve_param(state.commands, name, value, now_s)


def _unknown(value: float, unknown: float) -> float:
    return NAN if value == unknown else value


def _battery_status(state, msg, now_s):
    cells = [c for c in msg.voltages if c != 65535] + [c for c in getattr(msg, "voltages_ext", ()) if c]
    state.battery = Battery(sum(cells) / 1000.0 if cells else NAN, _unknown(msg.current_battery, -1) / 100.0,
                            _unknown(msg.battery_remaining, -1), _unknown(msg.current_consumed, -1),
                            _unknown(getattr(msg, "time_remaining", 0), 0), getattr(msg, "charge_state", 0))


def _sys_status(state, msg, now_s):
    state.link.vehicle_dropped = msg.errors_comm
    if state.battery is None or math.isnan(state.battery.consumed_mah):  # no BATTERY_STATUS (yet)
        state.battery = Battery(_unknown(msg.voltage_battery, 65535) / 1000.0,
                                _unknown(msg.current_battery, -1) / 100.0, _unknown(msg.battery_remaining, -1))


HANDLERS = {
    "HEARTBEAT": _heartbeat,
    "SYS_STATUS": _sys_status,
    "BATTERY_STATUS": _battery_status,
    "LOCAL_POSITION_NED": _local_position_ned,
    "ATTITUDE": _attitude,
    "ODOMETRY": _odometry,
    "LOCAL_POSITION_NED_COV": _local_position_ned_cov,
    "HIL_STATE_QUATERNION": _truth,
    "SIM_STATE": _truth,
    "HOME_POSITION": _home_position,
    "POSITION_TARGET_LOCAL_NED": _position_target,
    "EXTENDED_SYS_STATE": _extended_sys_state,
    "STATUSTEXT": _statustext,
    "COMMAND_ACK": _command_ack,
    "PARAM_VALUE": _param_value,
    **missionstate.HANDLERS,
}
"""Message type -> handler(state, msg, now_s) for messages from the vehicle; they update state."""
USED_TYPES = frozenset(HANDLERS)
"""The message types whose fields the model reads; of any other type only the header counts."""
DIALECT_TYPES = frozenset(USED_TYPES | {cls.msgname for cls in mavlink.mavlink_map.values()})
"""Every message type of the dialect by name (no BAD_DATA, no UNKNOWN_n): is_bad's quick answer."""


def add_command(state: GcsState, **fields) -> tuple[GcsState, commandlog.CommandRecord]:
    """Record a command just sent; returns the state and the record (with its key)."""
    record = commandlog.CommandRecord(key=state.next_command_key, **fields)
    state.commands = commandlog.add(state.commands, record)
    state.next_command_key += 1
    return state, record
