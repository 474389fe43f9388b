"""The ground station's only sockets: the vehicle link and the forwarded links (MAVProxy's --out).

Any pymavlink URL works (udpin:, udpout:, tcp:, tcpin:, serial devices). The monitor talks as system
GCS_SYSID, component GCS_COMPID, MAVLink 2. Every valid frame from the vehicle is passed on, byte for
byte, to each forward link, and every valid frame from a forward link is passed to the vehicle, so a
second ground station (QGroundControl, MAVSDK) can watch and command through this one. Every frame
received or sent on the vehicle link is handed to an optional recorder (the tlog).

With a signing key (--signing-key) the vehicle link is signed with pymavlink's MAVLink 2 signing:
every frame sent is signed, every frame received must be signed with the key (others come out as
BAD_DATA "Invalid signature" and are counted, never acted on), and an unsigned frame from a forward
link is signed again on its way to the vehicle (as MAVProxy's mavfwd_signing), so a QGroundControl
behind the monitor can command a signing vehicle without knowing the key.
"""

import errno
import logging
import math
import time
from typing import Callable

from gcs import fastwire, outgoing
from gcs.mav import mavlink, mavutil
from gcs.model import is_bad
from gcs.sanitize import safe_text
from sitl.mav.protocol import GCS_COMPID, GCS_PORT, GCS_SYSID

log = logging.getLogger(__name__)

DEFAULT_CONNECT = f"udpin:0.0.0.0:{GCS_PORT}"
"""Where sitl-quad --udp 14550 (and PX4 SITL) sends: listen on the ground-station port."""
MAX_MESSAGES_PER_POLL = 1000
"""Messages taken from one link in one poll, so the screen and the setpoint stream keep their rate."""
UDP_MAX_DATAGRAM = 65535


def open_connection(url: str):
    """A pymavlink connection for url, speaking as this ground station."""
    return mavutil.mavlink_connection(url, source_system=GCS_SYSID, source_component=GCS_COMPID,
                                      robust_parsing=True, autoreconnect=True)


def _drain(connection, name: str) -> list:
    """Every message the connection has ready (decoded or BAD_DATA); socket errors are logged."""
    messages = []
    while len(messages) < MAX_MESSAGES_PER_POLL:
        try:
            msg = connection.recv_msg()
        except (OSError, mavlink.MAVError) as error:
            log.warning("%s: receive failed: %s", name, safe_text(str(error)))
            break
        if msg is None:
            break
        msg.gcs_source = getattr(connection, "last_address", None)
        """Where the datagram came from (gcs.fleet tells two vehicles with one system id apart)."""
        messages.append(msg)
    return messages


def _drain_datagrams(connection, name: str, link: int) -> list:
    """Every message of the datagrams waiting on a UDP connection, decoded by gcs.fastwire (the
    frequent telemetry) or by the connection's pymavlink parser (the rest, and anything odd), each
    tagged with its link and the address it came from. The connection's clients are kept as
    pymavlink's own receive keeps them (a udpin link answers every address it heard)."""
    port, mav = connection.port, connection.mav
    server = connection.udp_server
    messages: list = []

    def slow(data: bytes) -> list:
        decoded = mav.parse_buffer(data) or []
        for msg in decoded:
            msg.gcs_link, msg.gcs_source = link, address
        return decoded

    while len(messages) < MAX_MESSAGES_PER_POLL:
        try:
            data, address = port.recvfrom(UDP_MAX_DATAGRAM)
        except BlockingIOError:
            break
        except OSError as error:
            if error.errno != errno.ECONNREFUSED:
                log.warning("%s: receive failed: %s", name, safe_text(str(error)))
            break
        if server:
            if address not in connection.clients:
                connection.clients.add(address)
            connection.clients_last_alive[address] = time.time()
        elif connection.broadcast:
            connection.last_address = address
        try:
            messages += fastwire.decode_datagram(data, link, address, slow)
        except mavlink.MAVError as error:
            log.warning("%s: receive failed: %s", name, safe_text(str(error)))
    return messages


class Link:
    """The vehicle connection plus forward connections. Not thread-safe; poll from one loop.

    `index`: the link's place among the monitor's links (each message received carries it as
    gcs_link). An unsigned UDP link is read datagram by datagram through gcs.fastwire; a signed one,
    and every other kind, through pymavlink's recv_msg."""

    def __init__(self, url: str, forward_urls: list[str] = (),
                 record: Callable[[bytes], None] | None = None, signing_key: bytes | None = None,
                 index: int = 0):
        self.url = url
        self.index = index
        self.connection = open_connection(url)
        self.signing = signing_key is not None
        if signing_key is not None:
            self.connection.setup_signing(signing_key, sign_outgoing=True)
        self.fast = not self.signing and isinstance(self.connection, mavutil.mavudp)
        """Datagrams decoded by gcs.fastwire (else by pymavlink's recv_msg)."""
        self.forwards = [(forward_url, open_connection(forward_url)) for forward_url in forward_urls]
        self.record = record or (lambda frame: None)
        self.forwarded_out = 0
        self.forwarded_in = 0

    def fds(self) -> list[int]:
        """File descriptors to wait on with select (serial links without one are polled each turn)."""
        return [c.fd for c in self._connections() if isinstance(c.fd, int) and c.fd >= 0]

    def _connections(self):
        return [self.connection] + [connection for _, connection in self.forwards]

    def receive(self) -> list:
        """Messages from the vehicle link, after forwarding them; frames from forward links go on to the vehicle."""
        if self.fast:
            messages = _drain_datagrams(self.connection, self.url, self.index)
        else:
            messages = _drain(self.connection, self.url)
            for msg in messages:
                msg.gcs_link = self.index
        for msg in messages:
            if is_bad(msg):
                continue
            frame = msg.get_msgbuf()
            self.record(frame)
            for _, forward in self.forwards:
                self._write(forward, frame)
                self.forwarded_out += 1
        for forward_url, forward in self.forwards:
            for msg in _drain(forward, forward_url):
                if not is_bad(msg):
                    if self.signing and not msg.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED:
                        msg.pack(self.connection.mav)  # signed with our key, as MAVProxy re-signs
                    frame = msg.get_msgbuf()
                    self._write(self.connection, frame)
                    self.record(frame)
                    self.forwarded_in += 1
        return messages

    @staticmethod
    def _write(connection, frame: bytes) -> None:
        try:
            connection.write(frame)
        except OSError as error:
            log.debug("write failed: %s", error)

    def send(self, message: outgoing.Outgoing, target_system: int, target_component: int) -> None:
        """Encode and send one outgoing message to the vehicle, and record it."""
        msg = encode(self.connection.mav, message, target_system, target_component)
        try:
            self.connection.mav.send(msg)
        except OSError as error:
            log.debug("send failed: %s", error)
            return
        self.record(msg.get_msgbuf())

    def close(self) -> None:
        for connection in self._connections():
            connection.close()


def _mission_item(mav, message: outgoing.MissionItem, target_system: int, target_component: int):
    item, current = message.item, int(message.seq == 0)
    frame, x, y, z = item.wire()
    return mav.mission_item_int_encode(target_system, target_component, message.seq, frame, item.command, current,
                                       item.autocontinue, *item.params, x, y, z, mavlink.MAV_MISSION_TYPE_MISSION)


def encode(mav, message: outgoing.Outgoing, target_system: int, target_component: int):
    """The pymavlink message for an outgoing description."""
    if isinstance(message, outgoing.GcsHeartbeat):
        return mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                    mavlink.MAV_STATE_ACTIVE)
    if isinstance(message, outgoing.CommandLong):
        return mav.command_long_encode(target_system, target_component, message.command, message.confirmation,
                                       *message.params)
    if isinstance(message, outgoing.PositionTarget):
        target = message.target
        return mav.set_position_target_local_ned_encode(
            message.time_boot_ms, target_system, target_component, mavlink.MAV_FRAME_LOCAL_NED,
            target.type_mask, target.north_m, target.east_m, target.down_m, 0, 0, 0, 0, 0, 0,
            0.0 if math.isnan(target.yaw_rad) else target.yaw_rad, 0)
    if isinstance(message, outgoing.ParamSet):
        return mav.param_set_encode(target_system, target_component, message.name.encode(), message.wire_value,
                                    message.param_type)
    if isinstance(message, outgoing.ParamRequestList):
        return mav.param_request_list_encode(target_system, target_component)
    if isinstance(message, outgoing.MissionCount):
        return mav.mission_count_encode(target_system, target_component, message.count,
                                        mavlink.MAV_MISSION_TYPE_MISSION)
    if isinstance(message, outgoing.MissionItem):
        return _mission_item(mav, message, target_system, target_component)
    raise TypeError(f"cannot encode {message!r}")
