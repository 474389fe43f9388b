"""The vehicle's only sockets: UDP endpoints (as PX4 SITL) and an ArduPilot-style TCP server.

A UDP endpoint is bound to a local port and sends to its remote (the ground station port on
127.0.0.1 by default) and to every address that has sent to it. A TCP server accepts clients
and sends to all of them. Each endpoint has its own MAVLink encoder (its own sequence numbers).
Every datagram is parsed on its own (a broken one cannot spoil the next); a TCP stream keeps
its parser per client. Nothing here blocks.
"""

from __future__ import annotations

import logging
import socket
from typing import NamedTuple

from sitl.mav.mavlink import mavlink

log = logging.getLogger(__name__)

MAX_PEERS = 16
"""How many distinct UDP senders an endpoint answers."""
RECV_BYTES = 65535


class LinkError(Exception):
    """An endpoint could not be opened (the message names it)."""


class Received(NamedTuple):
    """One parsed message (or pymavlink's bad-data / unknown placeholder) and where it came from."""

    endpoint: "Endpoint"
    msg: object


def _parser() -> mavlink.MAVLink:
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    return p


class Endpoint:
    """Base: an encoder bound to this endpoint (`mav.send(msg)` writes here)."""

    description = ""

    def __init__(self, sysid: int, compid: int):
        self.mav = mavlink.MAVLink(self, srcSystem=sysid, srcComponent=compid)
        self.bytes_sent = 0
        self.send_errors = 0

    def fileno_list(self) -> list[socket.socket]:
        raise NotImplementedError

    def receive(self) -> list[object]:
        raise NotImplementedError

    def write(self, buf: bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class UdpEndpoint(Endpoint):
    def __init__(self, remote: tuple[str, int], local_port: int, sysid: int, compid: int, bind_host: str = "0.0.0.0"):
        super().__init__(sysid, compid)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((bind_host, local_port))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"--udp: cannot bind local UDP port {local_port}: {exc.strerror}") from None
        self.sock.setblocking(False)
        self.peers: list[tuple[str, int]] = [remote]
        self.local = self.sock.getsockname()
        self.description = f"udp {bind_host}:{self.local[1]} -> {remote[0]}:{remote[1]}"

    def fileno_list(self) -> list[socket.socket]:
        return [self.sock]

    def write(self, buf: bytes) -> None:
        for addr in self.peers:
            try:
                self.sock.sendto(buf, addr)
                self.bytes_sent += len(buf)
            except OSError:
                self.send_errors += 1  # nobody listening yet (ICMP refused) or a full buffer

    def receive(self) -> list[object]:
        out: list[object] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                continue  # a previous sendto's ICMP error surfaced here; the next datagram may be fine
            if addr not in self.peers and len(self.peers) < MAX_PEERS:
                self.peers.append(addr)
                log.info("udp %s: new peer %s:%d", self.local[1], *addr)
            out.extend(_parser().parse_buffer(data) or [])

    def close(self) -> None:
        self.sock.close()


class TcpServer(Endpoint):
    def __init__(self, host: str, port: int, sysid: int, compid: int):
        super().__init__(sysid, compid)
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.listener.bind((host, port))
        except OSError as exc:
            self.listener.close()
            raise LinkError(f"--tcp: cannot listen on TCP port {port}: {exc.strerror}") from None
        self.listener.listen(4)
        self.listener.setblocking(False)
        self.clients: dict[socket.socket, mavlink.MAVLink] = {}
        self.description = f"tcp listening {host}:{self.listener.getsockname()[1]}"

    def fileno_list(self) -> list[socket.socket]:
        return [self.listener, *self.clients]

    def _accept(self) -> None:
        while True:
            try:
                conn, addr = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.clients[conn] = _parser()
            log.info("tcp: client %s:%d", *addr)

    def write(self, buf: bytes) -> None:
        for conn in list(self.clients):
            try:
                conn.send(buf)
                self.bytes_sent += len(buf)
            except (BlockingIOError, InterruptedError):
                self.send_errors += 1  # a slow client loses this frame, the vehicle does not wait
            except OSError:
                self._drop(conn)

    def receive(self) -> list[object]:
        self._accept()
        out: list[object] = []
        for conn, parser in list(self.clients.items()):
            while True:
                try:
                    data = conn.recv(RECV_BYTES)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    data = b""
                if not data:
                    self._drop(conn)
                    break
                out.extend(parser.parse_buffer(data) or [])
        return out

    def _drop(self, conn: socket.socket) -> None:
        self.clients.pop(conn, None)
        conn.close()
        log.info("tcp: client left")

    def close(self) -> None:
        for conn in list(self.clients):
            self._drop(conn)
        self.listener.close()


class Link:
    """All endpoints of one vehicle."""

    def __init__(self, endpoints: list[Endpoint]):
        self.endpoints = endpoints

    def poll(self) -> list[Received]:
        """Every message that has arrived on any endpoint, in arrival order per endpoint."""
        return [Received(ep, m) for ep in self.endpoints for m in ep.receive()]

    def send(self, msg) -> None:
        """Send to every endpoint, each with its own sequence numbers."""
        for ep in self.endpoints:
            ep.mav.send(msg)

    def sockets(self) -> list[socket.socket]:
        return [s for ep in self.endpoints for s in ep.fileno_list()]

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()


def open_link(udp: list[tuple[int, int]], target_host: str, tcp: list[int], sysid: int, compid: int) -> Link:
    """Open every endpoint: `udp` as (remote_port, local_port) pairs (local 0: any free port)."""
    endpoints: list[Endpoint] = []
    try:
        for remote_port, local_port in udp:
            endpoints.append(UdpEndpoint((target_host, remote_port), local_port, sysid, compid))
        for port in tcp:
            endpoints.append(TcpServer("0.0.0.0", port, sysid, compid))
    except LinkError:
        for ep in endpoints:
            ep.close()
        raise
    return Link(endpoints)
