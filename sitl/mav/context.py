"""What every message handler shares: the Context it is given, the vehicle's Identity, the one
form of a command (Command) and the errors a handler raises (BadValue, Unsupported).

The job modules (commands.py, setpoints.py, paramproto.py, mission.py, services.py) import this
module and never sitl.mav.handlers, which routes messages to them: the dispatch sits above the
jobs, the shared vocabulary below them. The Context is handed the job state it carries (the
mission protocol, the parameter server's factory) by sitl.mav.handlers.new_context, so that it
imports no job module either.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

from sitl import frames
from sitl.mav.mavlink import mavlink
from sitl.mav.scheduler import StreamScheduler
from sitl.mav.signing import Signing
from sitl.flight.vehicle import Vehicle


class Identity(NamedTuple):
    sysid: int
    compid: int
    autopilot: int
    home: frames.Home


class Command(NamedTuple):
    """A COMMAND_LONG or COMMAND_INT reduced to one form.

    params: p1..p7 as floats; for COMMAND_INT p5, p6 are x, y scaled by the frame (degrees for a
    global frame, metres for a local one; NaN when INT32_MAX) and p7 is z. frame: None for
    COMMAND_LONG (positions global, altitude AMSL).
    """

    command: int
    params: tuple[float, ...]
    frame: int | None


class BadValue(Exception):
    """A value in a command or setpoint that is not finite or not in range."""


class Unsupported(Exception):
    """A command form this vehicle does not support (MAV_RESULT_UNSUPPORTED)."""


class Context:
    """What a handler may use: the vehicle, who we are, and the ways to answer.

    reply(endpoint, msg) answers on the endpoint a request came from; broadcast(msg) goes to every
    link; send_now(endpoint, name) sends one stream message at once; schedule owns stream rates;
    signing is the vehicle's signing state (SETUP_SIGNING); missions is the mission protocol's
    state (a sitl.mav.mission.MissionProtocol: stored mission, transfers, what was last streamed);
    params(endpoint) is the parameter protocol answering that endpoint (a
    sitl.mav.paramproto.ParamServer, built by param_server(ctx, endpoint)).
    """

    def __init__(self, vehicle: Vehicle, ident: Identity, reply: Callable[[object, object], None],
                 broadcast: Callable[[object], None], schedule: StreamScheduler,
                 send_now: Callable[[object, str], None], mav: mavlink.MAVLink,
                 params_changed: Callable[[], None] = lambda: None, signing: Signing | None = None, *,
                 missions: Any, param_server: Callable[[Context, object], Any], ftp: Any = None, logs: Any = None):
        self.v = vehicle
        self.ident = ident
        self.reply = reply
        self.broadcast = broadcast
        self.schedule = schedule
        self.send_now = send_now
        self.mav = mav
        self.params_changed = params_changed
        self.missions = missions
        self.signing = signing if signing is not None else Signing()
        self._param_server = param_server
        self.ftp = ftp
        """The MAVLink FTP server of each link (sitl.mav.ftp.LinkServers)."""
        self.logs = logs
        """The log download of each link (sitl.mav.logproto.LinkLogs)."""

    def params(self, endpoint) -> Any:
        return self._param_server(self, endpoint)
