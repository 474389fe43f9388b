"""GcsState, everything the monitor knows, and apply(state, msg, now_s) -> state.

Pure: no sockets, no clock, no printing; the caller passes each received pymavlink message and the
time it arrived (seconds, monotonic when live, the log's clock when replaying). State is immutable;
apply returns a new one. Frames and units: positions in local NED metres, attitudes as ZYX Euler
angles of the FRD body in NED (rad), vehicle times in seconds since vehicle boot.

The vehicle is the first system whose HEARTBEAT looks like an autopilot (not a GCS, not INVALID), or
the system given as target. Only valid messages from it count as link activity.
"""

from dataclasses import dataclass, field, replace
import math
from types import MappingProxyType
from typing import Mapping

from gcs import commandlog, estimation, linkstats, paramcodec
from gcs.estimation import ErrorTrack, Sample
from gcs.geo import Home, quaternion_to_euler_rad
from gcs.mav import mavlink
from gcs.names import enum_name, mode_name
from gcs.truth import truth_samples
from sitl.mav.protocol import GCS_SYSID


NAN6 = (math.nan,) * 6
NOT_VEHICLE_TYPES = {mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_TYPE_GIMBAL,
                     mavlink.MAV_TYPE_ADSB}
STATUSTEXT_KEEP = 30
POSE_COVARIANCE_DIAGONAL = (0, 6, 11, 15, 18, 20)
"""Indices of x, y, z, roll, pitch, yaw variances in ODOMETRY.pose_covariance (upper triangle, 6x6)."""
POSITION_COVARIANCE_DIAGONAL = (0, 9, 17)
"""Indices of x, y, z variances in LOCAL_POSITION_NED_COV.covariance (upper triangle, 9x9)."""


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
    received_s: float
    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class Param:
    value: float
    param_type: int
    index: int


@dataclass(frozen=True, slots=True)
class GcsState:
    """What the monitor shows. estimate/truth: latest six axes (see estimation.AXES), NaN unknown."""

    started_s: float
    target_system: int = 0
    """0: lock onto the first vehicle heartbeat."""
    vehicle: Vehicle | None = None
    link: linkstats.LinkStats = field(default_factory=linkstats.LinkStats)
    home: Home | None = None
    estimate: tuple[float, ...] = NAN6
    estimate_two_sigma: tuple[float, ...] = NAN6
    truth: tuple[float, ...] = NAN6
    estimate_source: str = ""
    truth_source: str = ""
    errors: ErrorTrack = field(default_factory=ErrorTrack)
    setpoint: Setpoint | None = None
    statustext: tuple[StatusText, ...] = ()
    commands: tuple[commandlog.CommandRecord, ...] = ()
    next_command_key: int = 1
    params: Mapping[str, Param] = field(default_factory=lambda: MappingProxyType({}))
    param_count: int | None = None

    @property
    def params_complete(self) -> bool:
        return self.param_count is not None and len(self.params) >= self.param_count


def is_vehicle_heartbeat(msg) -> bool:
    """A HEARTBEAT from something that flies (pymavlink's probably_vehicle_heartbeat rule)."""
    return (msg.get_type() == "HEARTBEAT" and msg.type not in NOT_VEHICLE_TYPES
            and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID and msg.get_srcComponent() != mavlink.MAV_COMP_ID_GIMBAL)


def is_bad(msg) -> bool:
    """A frame that did not decode: bad CRC, garbage bytes, or an id this dialect does not know."""
    return msg.get_type() == "BAD_DATA" or msg.get_msgId() < 0 or msg.get_type().startswith("UNKNOWN")


def apply(state: GcsState, msg, now_s: float) -> GcsState:
    """The state after receiving msg (a pymavlink message) at now_s."""
    if is_bad(msg):
        return replace(state, link=replace(state.link, bad_frames=state.link.bad_frames + 1))
    if state.vehicle is None and is_vehicle_heartbeat(msg) and state.target_system in (0, msg.get_srcSystem()):
        state = replace(state, vehicle=Vehicle(msg.get_srcSystem(), msg.get_srcComponent(), msg.type, msg.autopilot))
    if state.vehicle is None or msg.get_srcSystem() != state.vehicle.system_id:
        return replace(state, link=replace(state.link, other_messages=state.link.other_messages + 1))
    link = linkstats.count_message(state.link, msg.get_type(), (msg.get_srcSystem(), msg.get_srcComponent()),
                                   msg.get_seq(), len(msg.get_msgbuf()), now_s)
    state = replace(state, link=link)
    handler = HANDLERS.get(msg.get_type())
    return handler(state, msg, now_s) if handler else state


def tick(state: GcsState, now_s: float) -> GcsState:
    """Advance time without a message: rates, link-loss detection, command time-outs."""
    return replace(state, link=linkstats.tick(state.link, now_s), commands=commandlog.expire(state.commands, now_s))


def _heartbeat(state: GcsState, msg, now_s: float) -> GcsState:
    if msg.get_srcComponent() != state.vehicle.component_id or not is_vehicle_heartbeat(msg):
        return state
    vehicle = replace(state.vehicle, mav_type=msg.type, autopilot=msg.autopilot, base_mode=msg.base_mode,
                      custom_mode=msg.custom_mode, system_status=msg.system_status, mode=mode_name(msg))
    return replace(state, vehicle=vehicle, link=linkstats.count_heartbeat(state.link, now_s))


def _two_sigma(covariance, indices) -> tuple[float, ...]:
    """2 * sqrt of the given diagonal entries; NaN for all when the first entry is NaN (unknown)."""
    if not covariance or not math.isfinite(covariance[0]):
        return (math.nan,) * len(indices)
    return tuple(2.0 * math.sqrt(covariance[i]) if covariance[i] >= 0.0 else math.nan for i in indices)


def _merge(current: tuple[float, ...], axes: tuple[int, ...], new: tuple[float, ...],
           keep_when_nan: bool = False) -> tuple[float, ...]:
    """The six values current with those at axes replaced by new (NaN keeps the old one if keep_when_nan)."""
    merged = list(current)
    for axis, value in zip(axes, new):
        if not (keep_when_nan and math.isnan(value)):
            merged[axis] = value
    return tuple(merged)


def _estimate(state: GcsState, group: int, sample: Sample, source: str, now_s: float) -> GcsState:
    """Show an estimate sample of group 0 (position) or 1 (attitude) and offer it for pairing.

    A sample without a covariance is judged against the last 2-sigma known for its axes.
    """
    axes = estimation.GROUPS[group]
    sigma = _merge(state.estimate_two_sigma, axes, sample.two_sigma, keep_when_nan=True)
    state = replace(state, estimate=_merge(state.estimate, axes, sample.values), estimate_two_sigma=sigma)
    if state.estimate_source == "ODOMETRY" and source != "ODOMETRY":
        return state
    sample = replace(sample, two_sigma=tuple(sigma[i] for i in axes))
    errors = estimation.add_sample(state.errors, group, sample, is_truth=False, now_s=now_s)
    return replace(state, errors=errors, estimate_source=source)


def _local_position_ned(state, msg, now_s):
    sample = Sample(msg.time_boot_ms / 1e3, (msg.x, msg.y, msg.z))
    return _estimate(state, 0, sample, "LOCAL_POSITION_NED+ATTITUDE", now_s)


def _attitude(state, msg, now_s):
    sample = Sample(msg.time_boot_ms / 1e3, (msg.roll, msg.pitch, msg.yaw))
    return _estimate(state, 1, sample, "LOCAL_POSITION_NED+ATTITUDE", now_s)


def _odometry(state, msg, now_s):
    if msg.frame_id != mavlink.MAV_FRAME_LOCAL_NED:
        return state
    sigma = _two_sigma(msg.pose_covariance, POSE_COVARIANCE_DIAGONAL)
    time_s = msg.time_usec / 1e6
    state = _estimate(state, 0, Sample(time_s, (msg.x, msg.y, msg.z), sigma[:3]), "ODOMETRY", now_s)
    return _estimate(state, 1, Sample(time_s, quaternion_to_euler_rad(*msg.q), sigma[3:]), "ODOMETRY", now_s)


def _local_position_ned_cov(state, msg, now_s):
    sigma = _two_sigma(msg.covariance, POSITION_COVARIANCE_DIAGONAL)
    if not all(math.isfinite(s) for s in sigma):
        return state
    return replace(state, estimate_two_sigma=sigma + state.estimate_two_sigma[3:])


def _truth(state, msg, now_s):
    source = msg.get_type()
    if state.truth_source == "HIL_STATE_QUATERNION" and source != "HIL_STATE_QUATERNION":
        return state
    truth, errors = state.truth, state.errors
    for group, sample in enumerate(truth_samples(msg, state.home)):
        if sample is not None:
            truth = _merge(truth, estimation.GROUPS[group], sample.values)
            errors = estimation.add_sample(errors, group, sample, is_truth=True, now_s=now_s)
    return replace(state, truth=truth, errors=errors, truth_source=source)


def _home_position(state, msg, now_s):
    home = Home(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3, msg.x, msg.y, msg.z)
    return replace(state, home=home)


def _position_target(state, msg, now_s):
    yaw_rad = math.nan if msg.type_mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE else msg.yaw
    return replace(state, setpoint=Setpoint(msg.x, msg.y, msg.z, yaw_rad, msg.type_mask))


def _extended_sys_state(state, msg, now_s):
    return replace(state, vehicle=replace(state.vehicle, landed_state=msg.landed_state))


def _statustext(state, msg, now_s):
    text = StatusText(now_s, msg.severity, msg.text.rstrip("\0"))
    return replace(state, statustext=(state.statustext + (text,))[-STATUSTEXT_KEEP:])


def _command_ack(state, msg, now_s):
    if msg.target_system not in (0, GCS_SYSID):
        return state
    commands = commandlog.resolve_ack(state.commands, msg.command, enum_name("MAV_RESULT", msg.result),
                                      msg.progress, now_s)
    return replace(state, commands=commands)


def _param_value(state, msg, now_s):
    name = msg.param_id.rstrip("\0") if isinstance(msg.param_id, str) else str(msg.param_id)
    bytewise = state.vehicle.autopilot == mavlink.MAV_AUTOPILOT_PX4
    value = paramcodec.decode(msg.param_value, msg.param_type, bytewise)
    params = dict(state.params)
    params[name] = Param(value, msg.param_type, msg.param_index)
    return replace(state, params=MappingProxyType(params), param_count=msg.param_count,
                   commands=commandlog.resolve_param(state.commands, name, value, now_s))


HANDLERS = {
    "HEARTBEAT": _heartbeat,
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
}
"""Message type -> handler(state, msg, now_s) for messages from the vehicle."""


def add_command(state: GcsState, **fields) -> tuple[GcsState, commandlog.CommandRecord]:
    """Record a command just sent; returns the new state and the record (with its key)."""
    record = commandlog.CommandRecord(key=state.next_command_key, **fields)
    return replace(state, commands=commandlog.add(state.commands, record),
                   next_command_key=state.next_command_key + 1), record
