"""Incoming messages: routed by message type to the module that handles that job.

Only the servers (server.py, and fleetserver.py through it) import this module; the job modules
share sitl.mav.context (Context, Identity, Command, BadValue, Unsupported) instead.

One dispatch style everywhere: each job's module has a table `HANDLERS = {message type:
handler(ctx, endpoint, msg)}` (commands.py, setpoints.py, paramproto.py, mission.py, services.py, ftp.py,
logproto.py), and the commands have `COMMANDS = {MAV_CMD: handler(ctx, endpoint, cmd)}`. Messages addressed to another
system or component are not ours to act on or to acknowledge.
"""

from __future__ import annotations

import logging
from typing import Callable

from sitl.mav import commands, ftp, logproto, metadata, mission, paramproto, services, setpoints
from sitl.mav.context import Context, Identity
from sitl.mav.mavlink import mavlink
from sitl.mav.paramproto import ParamServer
from sitl.mav.scheduler import StreamScheduler
from sitl.mav.signing import INVALID_SIGNATURE, Signing
from sitl.flight.vehicle import Vehicle

log = logging.getLogger(__name__)


def new_context(vehicle: Vehicle, ident: Identity, reply: Callable[[object, object], None],
                broadcast: Callable[[object], None], schedule: StreamScheduler,
                send_now: Callable[[object, str], None], mav: mavlink.MAVLink,
                params_changed: Callable[[], None] = lambda: None, signing: Signing | None = None) -> Context:
    """The Context of one vehicle's handlers (sitl.mav.context), with a fresh mission protocol, the
    parameter server of this package, an FTP server per link (the component metadata files) and
    the log download per link (no logs until its log_dir is set: sitl-quad --log-dir)."""
    return Context(vehicle, ident, reply, broadcast, schedule, send_now, mav, params_changed, signing,
                   missions=mission.MissionProtocol(), param_server=param_server,
                   ftp=ftp.LinkServers(lambda: metadata.build().files), logs=logproto.LinkLogs())


def param_server(ctx: Context, endpoint) -> ParamServer:
    """The parameter protocol answering `endpoint` (Context.params)."""
    return ParamServer(ctx.v.p, ctx.v.pending_params, lambda m: ctx.reply(endpoint, m), ctx.broadcast,
                       ctx.v.say, ctx.mav, ctx.params_changed)


HANDLERS = {**commands.HANDLERS, **setpoints.HANDLERS, **paramproto.HANDLERS, **mission.HANDLERS,
            **services.HANDLERS, **ftp.HANDLERS, **logproto.HANDLERS}
"""Every handled message type; anything else is ignored."""


class Handlers:
    """Dispatches one received message to its handler."""

    def __init__(self, ctx: Context):
        self.ctx = ctx
        self.unknown_seen: set[str] = set()
        self.bad_frames = 0
        self.failures: set[str] = set()

    @property
    def dropped_frames(self) -> int:
        """Frames dropped: before any handler saw them (bad CRC, truncated, unsigned, badly signed), and
        unsigned SETUP_SIGNINGs refused for their source (signing.Drop.INSECURE_SETUP)."""
        return self.bad_frames + self.ctx.signing.dropped

    def handle(self, endpoint, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if getattr(msg, "reason", "") == INVALID_SIGNATURE:
                self._signature_dropped()
            else:
                self.bad_frames += 1
            return
        if kind.startswith("UNKNOWN_"):
            if kind not in self.unknown_seen:
                self.unknown_seen.add(kind)
                self.ctx.v.say(4, f"Ignoring unknown message id {kind[8:]}")
            return
        target = getattr(msg, "target_system", None)
        component = getattr(msg, "target_component", None)
        ident = self.ctx.ident
        if target not in (None, 0, ident.sysid) or component not in (None, 0, ident.compid):
            return
        handler = HANDLERS.get(kind)
        if handler is None:
            return
        try:
            handler(self.ctx, endpoint, msg)
        except Exception as exc:  # noqa: BLE001 - no message may stop the vehicle
            key = f"{kind}: {type(exc).__name__}"
            if key not in self.failures:
                self.failures.add(key)
                log.exception("handling %s failed; the message was dropped", kind)
            self.ctx.v.notice(key, 3, f"Internal error handling {kind}: message dropped")

    def _signature_dropped(self) -> None:
        """A frame the signature check dropped (counted by cause in ctx.signing): one STATUSTEXT
        per cause per second at most."""
        last = self.ctx.signing.last_drop
        if last is None:
            return
        cause, msg_id = last
        self.ctx.v.notice(f"signing {cause.value}", 4,
                          f"Dropped {cause.value} msg {msg_id} ({self.ctx.signing.drops[cause]} so far)")
