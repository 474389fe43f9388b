"""The small services: ground-station heartbeats, PING, TIMESYNC and SETUP_SIGNING (the mission
protocol is sitl/mav/mission.py, FTP sitl/mav/ftp.py).

REQUEST_DATA_STREAM (deprecated; DroneKit and MAVProxy send it on connect) is ignored, as PX4
ignores it: it has no handler. One client's request would otherwise change the rates every link
sends at (the stream schedule is the vehicle's); SET_MESSAGE_INTERVAL is the way to ask for a rate."""

from __future__ import annotations

from typing import TYPE_CHECKING

from sitl.mav.mavlink import mavlink

if TYPE_CHECKING:
    from sitl.mav.context import Context

M = mavlink
MAX_SIGNING_TIMESTAMP = 2 ** 48 - 1
"""A signature block carries 48 bits of timestamp."""


def on_heartbeat(ctx: "Context", endpoint, msg) -> None:
    """A ground station's heartbeat keeps the data link alive (NAV_DLL_ACT, COM_DL_LOSS_T)."""
    if msg.type == M.MAV_TYPE_GCS:
        ctx.v.gcs_heartbeat()


def on_ping(ctx: "Context", endpoint, msg) -> None:
    if msg.target_system == 0:
        ctx.reply(endpoint, ctx.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))


def on_timesync(ctx: "Context", endpoint, msg) -> None:
    if msg.tc1 == 0:
        now_ns = int(round(ctx.v.t * 1e9))
        routed = "target_system" in M.MAVLink_timesync_message.fieldnames  # newer common.xml
        extra = (msg.get_srcSystem(), msg.get_srcComponent()) if routed else ()
        ctx.reply(endpoint, ctx.mav.timesync_encode(now_ns, msg.ts1, *extra))


def on_setup_signing(ctx: "Context", endpoint, msg) -> None:
    """A new signing key for every link, refused while armed (as ArduPilot); all-zero key and
    timestamp turn signing off. While signing, only a frame signed with the current key gets here;
    an unsigned one sets the key only from a secure link (signing.SetupPolicy)."""
    if not ctx.signing.may_set_key(msg.get_signed(), endpoint is not None and endpoint.secure_source(msg)):
        ctx.v.notice("signing setup insecure", 4, "Signing setup refused: unsigned, not on a secure link (TCP)")
        return
    if ctx.v.armed:
        ctx.v.say(4, "Won't setup signing when armed")
        return
    if msg.initial_timestamp > MAX_SIGNING_TIMESTAMP:
        ctx.v.say(4, "Signing setup refused: timestamp beyond 48 bits")
        return
    ctx.signing.set_key(bytes(msg.secret_key), msg.initial_timestamp)
    ctx.v.say(6, "Signing enabled" if ctx.signing.enabled else "Signing disabled")


HANDLERS = {
    "HEARTBEAT": on_heartbeat,
    "PING": on_ping,
    "TIMESYNC": on_timesync,
    "SETUP_SIGNING": on_setup_signing,
}
"""Message type -> handler(ctx, endpoint, msg)."""
