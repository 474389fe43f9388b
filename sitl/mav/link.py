"""The vehicle's only sockets: UDP endpoints (as PX4 SITL) and an ArduPilot-style TCP server.

A UDP endpoint is bound to a local port and sends to its remote (the ground station port on
127.0.0.1 by default, never forgotten) and to every address that has sent to it within the last
PEER_TIMEOUT_S seconds (at most MAX_PEERS of them; a new sender replaces the one heard from
least recently). A TCP server accepts clients and sends every frame whole and in order to each
of them: what a client's socket does not take at once waits in that client's backlog, which is
flushed on every write and every poll (each control period); a client whose backlog grows past
MAX_BACKLOG_BYTES is dropped. Each endpoint has its own MAVLink encoder (its own sequence
numbers). Every datagram is parsed on its own (a broken one cannot spoil the next); a TCP stream
keeps its parser per client.

Every endpoint signs and checks with the vehicle's one signing state (sitl.mav.signing), which Link
hands to each of them: parsers check signatures against it, encoders sign with it.

Nothing here blocks. An error that will not go away (a closed descriptor, errors on every
receive) closes the endpoint with one log line and the others carry on; the ICMP errors a UDP
socket reports after sending to a port nobody listens on are expected and ignored.
"""

from __future__ import annotations

import errno
import ipaddress
import logging
import select
import socket
import time
from collections import OrderedDict
from typing import Callable, NamedTuple

from sitl.mav import framing
from sitl.mav.mavlink import mavlink
from sitl.mav.signing import Signing

log = logging.getLogger(__name__)

PEER_TIMEOUT_S = 10.0
"""A UDP sender not heard from for this long (s, on the endpoint's clock) is no longer sent to."""
DATAGRAM_BYTES = 1400
"""A UDP datagram carries whole MAVLink frames up to this many bytes (one Ethernet MTU less the
IP and UDP headers): a period's telemetry leaves in one datagram per peer, as ArduPilot's UDP
packetiser sends it, instead of one datagram per message as PX4 does (docs/protocol.md)."""
MAX_PEERS = 256
"""At most this many UDP senders per endpoint (besides the remote); a new one evicts the stalest."""
MAX_BACKLOG_BYTES = 256 * 1024
"""A TCP client with more than this waiting to be sent (bytes; ~15 s of the default streams at
17.7 kB/s, after the kernel's buffers, ~100-250 kB, are full) is dropped."""
TCP_SNDBUF_BYTES = 64 * 1024
"""SO_SNDBUF of a TCP client (Linux doubles it): without it the kernel's send buffer grows to
megabytes for a client that does not read, hiding it from MAX_BACKLOG_BYTES for minutes."""
MAX_TCP_CLIENTS = 64
"""Further TCP clients are accepted and closed at once, with a log line."""
RECV_BYTES = 65535
ERRORS_PER_CALL = 64
"""Transient receive errors handled in one receive() before it gives up for this call."""
PERSISTENT_CALLS = 20
"""receive() calls in a row that end on ERRORS_PER_CALL errors: the endpoint is closed."""

TRANSIENT_ERRNOS = frozenset({
    errno.ECONNREFUSED,  # ICMP port unreachable after a sendto: nobody listens there (yet)
    errno.EHOSTUNREACH, errno.ENETUNREACH, errno.EHOSTDOWN, errno.ENETDOWN, errno.ECONNRESET,
    errno.ENOBUFS, errno.ENOMEM, errno.EMSGSIZE, errno.EAGAIN, errno.EINTR,
})
"""Errors of one datagram or one moment; any other error means the socket itself is broken."""
SOCKET_GONE_ERRNOS = frozenset({errno.EBADF, errno.ENOTSOCK})
"""sendto() errors about the socket itself (any other is about one address: EPERM from a firewall,
EACCES for a broadcast address, ...)."""
ACCEPT_RETRY_ERRNOS = frozenset({errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM})
"""accept() errors for want of descriptors or memory: stop watching the listener until next poll."""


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


def _close(sock: socket.socket) -> None:
    """Close a socket whose descriptor may already be gone (closed under it: EBADF)."""
    try:
        sock.close()
    except OSError as exc:
        log.debug("closing %r: %s", sock, exc)


def _transient(exc: OSError) -> bool:
    return isinstance(exc, (BlockingIOError, InterruptedError)) or exc.errno in TRANSIENT_ERRNOS


class Endpoint:
    """Base: an encoder bound to this endpoint (`mav.send(msg)` writes here).

    Subclasses implement fileno_list, receive, write and close; flush (called by Link.poll before
    receiving) is for work due every period and does nothing by default. `closed` is True once
    the endpoint has been closed (by close() or after an error it cannot recover from).
    """

    description = ""
    closed = False
    quiet = False
    """A quiet endpoint sends only HEARTBEAT until `spoken` (a fleet's API ports, docs/fleet.md)."""
    spoken = False
    """Someone has sent to this endpoint within the last PEER_TIMEOUT_S (UDP) or is connected."""
    signing: Signing | None = None
    """The vehicle's signing, set by Link: parsers check against it and `mav` signs with it."""

    def secure_source(self, msg) -> bool:
        """msg came over a link the operator holds (sitl-quad's TCP server from a client on this
        machine: the SITL's wired port, as ArduPilot SITL's serial0): an unsigned SETUP_SIGNING is
        accepted only from such a source (signing.SetupPolicy). UDP never is."""
        return False

    def __init__(self, sysid: int, compid: int):
        self.mav = mavlink.MAVLink(self, srcSystem=sysid, srcComponent=compid)
        self.bytes_sent = 0
        self.send_errors = 0

    def new_parser(self) -> mavlink.MAVLink:
        """A robust parser (checking signatures when the vehicle signs)."""
        return self.signing.parser() if self.signing is not None else _parser()

    def fileno_list(self) -> list[socket.socket]:
        raise NotImplementedError

    def receive(self) -> list[object]:
        raise NotImplementedError

    def write(self, buf: bytes) -> None:
        raise NotImplementedError

    def flush(self) -> None:
        """Periodic housekeeping (send backlogs, forget silent peers); must not block."""

    def send_pending(self) -> None:
        """Send what write() queued (UDP: one datagram of whole frames); nothing by default."""

    def close(self) -> None:
        raise NotImplementedError

    def fail(self, what: str, exc: OSError) -> None:
        """Close after an unrecoverable error, with one log line (later calls do nothing)."""
        if self.closed:
            return
        log.error("%s: %s failed (%s); endpoint closed, the others carry on", self.description, what,
                  exc.strerror or exc)
        self.close()


class UdpEndpoint(Endpoint):
    def __init__(self, remote: tuple[str, int], local_port: int, sysid: int, compid: int, bind_host: str = "0.0.0.0",
                 clock: Callable[[], float] = time.monotonic, peer_timeout_s: float = PEER_TIMEOUT_S,
                 max_peers: int = MAX_PEERS):
        super().__init__(sysid, compid)
        try:
            remote_ip = socket.getaddrinfo(remote[0], remote[1], socket.AF_INET, socket.SOCK_DGRAM)[0][4][0]
        except OSError as exc:
            raise LinkError(f"--target-host: cannot resolve {remote[0]!r}: {exc.strerror or exc}") from None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((bind_host, local_port))
        except OSError as exc:
            sock.close()
            raise LinkError(f"--udp: cannot bind local UDP port {local_port}: {exc.strerror}") from None
        sock.setblocking(False)
        self.sock = sock
        self.remote = (remote_ip, remote[1])
        self.heard: OrderedDict[tuple[str, int], float] = OrderedDict()
        """Senders other than the remote -> when last heard (clock s), least recent first."""
        self.clock = clock
        self.peer_timeout_s = peer_timeout_s
        self.max_peers = max_peers
        self._error_calls = 0
        self.recv_errors = 0
        self._refused: set[tuple[str, int]] = set()
        self._pending: list[bytes] = []
        """Whole frames written since the last datagram went out."""
        self._pending_bytes = 0
        self.spoken_at = 0.0
        """When anyone (the remote too) last sent to this endpoint (clock s)."""
        self.local = self.sock.getsockname()
        self.description = f"udp {bind_host}:{self.local[1]} -> {remote[0]}:{remote[1]}"

    @property
    def sock(self) -> socket.socket:
        """The endpoint's socket; setting it also watches its readiness (a poll object asked
        before each receive: an empty socket costs one poll(0), not a recvfrom that raises, and
        most periods of a fast run receive nothing)."""
        return self._sock

    @sock.setter
    def sock(self, sock) -> None:
        self._sock = sock
        self._ready = select.poll()
        self._ready.register(sock, select.POLLIN | select.POLLERR)

    @property
    def peers(self) -> list[tuple[str, int]]:
        """Every address a frame goes to: the remote first, then the senders heard recently."""
        return [self.remote, *self.heard]

    def fileno_list(self) -> list[socket.socket]:
        return [] if self.closed else [self.sock]

    def write(self, buf: bytes) -> None:
        """Queue one frame; the queue goes out as one datagram per peer at send_pending(), or
        sooner when the next frame would make it longer than DATAGRAM_BYTES."""
        if self._pending_bytes + len(buf) > DATAGRAM_BYTES:
            self.send_pending()
        self._pending.append(buf)
        self._pending_bytes += len(buf)

    def write_frames(self, data: bytes, ends: list[int]) -> None:
        """Queue the runs data[0:ends[0]], data[ends[0]:ends[1]], ... as that many write()s would
        (the same datagrams go out, cut before the run that would make one longer than
        DATAGRAM_BYTES), with one slice per datagram instead of one write per run."""
        start = prev = 0
        pending_bytes = self._pending_bytes
        for end in ends:
            if pending_bytes + end - prev > DATAGRAM_BYTES:
                if prev > start:
                    self._pending.append(data[start:prev])
                    start = prev
                self.send_pending()
                pending_bytes = 0
            pending_bytes += end - prev
            prev = end
        if prev > start:
            self._pending.append(data[start:prev])
        self._pending_bytes = pending_bytes

    def send_pending(self) -> None:
        if not self._pending:
            return
        buf = b"".join(self._pending)
        self._pending.clear()
        self._pending_bytes = 0
        for addr in self.peers:
            if self.closed:
                return
            try:
                self.sock.sendto(buf, addr)
                self.bytes_sent += len(buf)
            except OSError as exc:
                if exc.errno in SOCKET_GONE_ERRNOS:
                    self.fail("sendto", exc)
                    return
                self.send_errors += 1  # nobody listening yet (ICMP refused), a full buffer, ...
                if not _transient(exc) and addr not in self._refused:
                    self._refused.add(addr)
                    log.warning("%s: cannot send to %s:%d (%s); still trying", self.description, *addr,
                                exc.strerror or exc)

    def flush(self) -> None:
        if self.spoken or self.heard:  # else nothing can expire: no clock read
            self._expire(self.clock())

    def _expire(self, now: float) -> None:
        if self.spoken and now - self.spoken_at >= self.peer_timeout_s:
            self.spoken = False
        while self.heard:
            addr, last = next(iter(self.heard.items()))
            if now - last < self.peer_timeout_s:
                return
            del self.heard[addr]
            log.info("udp %d: peer %s:%d silent for %.0f s, no longer sent to", self.local[1], *addr,
                     self.peer_timeout_s)

    def _heard_from(self, addr: tuple[str, int]) -> None:
        self.spoken, self.spoken_at = True, self.clock()
        if addr == self.remote:
            return
        if addr in self.heard:
            self.heard.move_to_end(addr)
        else:
            if len(self.heard) >= self.max_peers:
                old = next(iter(self.heard))
                del self.heard[old]
                log.info("udp %d: %d peers, forgetting %s:%d (heard from least recently)", self.local[1],
                         self.max_peers, *old)
            log.info("udp %d: new peer %s:%d", self.local[1], *addr)
        self.heard[addr] = self.clock()

    def receive(self) -> list[object]:
        out: list[object] = []
        if self.closed:
            return out
        if not self._ready.poll(0):
            self._error_calls = 0
            return out
        for _ in range(ERRORS_PER_CALL):
            while True:
                try:
                    data, addr = self.sock.recvfrom(RECV_BYTES)
                except (BlockingIOError, InterruptedError):
                    self._error_calls = 0
                    return out
                except OSError as exc:
                    if not _transient(exc):
                        self.fail("recvfrom", exc)
                        return out
                    self.recv_errors += 1
                    break  # a previous sendto's ICMP error surfaced here; the next datagram may be fine
                self._heard_from(addr)
                out.extend(self.new_parser().parse_buffer(data) or [])
        self._error_calls += 1
        if self._error_calls >= PERSISTENT_CALLS:
            self.fail("recvfrom", OSError(f"an error on every receive, {PERSISTENT_CALLS} polls in a row"))
        return out

    def close(self) -> None:
        self.closed = True
        _close(self.sock)


class _Client:
    """One TCP client: its socket, address, stream parser and the bytes it has yet to be sent."""

    def __init__(self, sock: socket.socket, addr: tuple[str, int], parser: mavlink.MAVLink | None = None):
        self.sock = sock
        self.addr = addr
        self.parser = parser if parser is not None else _parser()
        self.backlog = bytearray()
        self.local = ipaddress.ip_address(addr[0]).is_loopback
        """The client is on this machine (loopback): its frames count as from the secure link."""


class TcpServer(Endpoint):
    def __init__(self, host: str, port: int, sysid: int, compid: int, max_backlog: int = MAX_BACKLOG_BYTES,
                 max_clients: int = MAX_TCP_CLIENTS):
        super().__init__(sysid, compid)
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.listener.bind((host, port))
        except OSError as exc:
            self.listener.close()
            raise LinkError(f"--tcp: cannot listen on TCP port {port}: {exc.strerror}") from None
        self.listener.listen(16)
        self.listener.setblocking(False)
        self.max_backlog = max_backlog
        self.max_clients = max_clients
        self.clients: dict[socket.socket, _Client] = {}
        self.dropped_slow = 0
        self._accepting = True
        self.description = f"tcp listening {host}:{self.listener.getsockname()[1]}"

    def fileno_list(self) -> list[socket.socket]:
        if self.closed:
            return []
        return ([self.listener] if self._accepting else []) + list(self.clients)

    def _accept(self) -> None:
        while True:
            try:
                conn, addr = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                self._accepting = True
                return
            except OSError as exc:
                if exc.errno in ACCEPT_RETRY_ERRNOS:
                    if self._accepting:
                        log.warning("tcp: cannot accept a client now (%s); retrying every period", exc.strerror)
                    self._accepting = False
                    return
                if exc.errno in (errno.ECONNABORTED, errno.EPROTO, errno.EPERM):
                    continue  # that client gave up before it was accepted
                self.fail("accept", exc)
                return
            if len(self.clients) >= self.max_clients:
                log.warning("tcp: refusing client %s:%d: %d clients already", *addr, self.max_clients)
                conn.close()
                continue
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, TCP_SNDBUF_BYTES)
            self.clients[conn] = _Client(conn, addr, self.new_parser())
            log.info("tcp: client %s:%d", *addr)

    def write(self, buf: bytes) -> None:
        for client in list(self.clients.values()):
            idle = not client.backlog
            client.backlog += buf
            if idle:
                self._flush(client)  # otherwise the socket was full a moment ago: flush() retries
            if client.sock in self.clients and len(client.backlog) > self.max_backlog:
                self.dropped_slow += 1
                self._drop(client, f"not reading: {len(client.backlog)} bytes waiting "
                                   f"(limit {self.max_backlog})", logging.WARNING)

    def _flush(self, client: _Client) -> None:
        """Send as much of the backlog as the socket takes now; frames stay whole and in order."""
        while client.backlog:
            try:
                n = client.sock.send(client.backlog)
            except (BlockingIOError, InterruptedError):
                self.send_errors += 1
                return
            except OSError as exc:
                self._drop(client, f"send failed ({exc.strerror})")
                return
            self.bytes_sent += n
            del client.backlog[:n]

    def flush(self) -> None:
        for client in list(self.clients.values()):
            if client.backlog:
                self._flush(client)

    def receive(self) -> list[object]:
        out: list[object] = []
        if self.closed:
            return out
        self._accept()
        for client in list(self.clients.values()):
            while not self.closed:
                try:
                    data = client.sock.recv(RECV_BYTES)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError as exc:
                    self._drop(client, f"receive failed ({exc.strerror})")
                    break
                if not data:
                    self._drop(client, "left")
                    break
                msgs = client.parser.parse_buffer(data) or []
                if client.local:
                    for msg in msgs:
                        msg._secure_source = True  # read by secure_source()
                out.extend(msgs)
        return out

    def secure_source(self, msg) -> bool:
        return getattr(msg, "_secure_source", False)

    def _drop(self, client: _Client, why: str, level: int = logging.INFO) -> None:
        if self.clients.pop(client.sock, None) is None:
            return
        _close(client.sock)
        log.log(level, "tcp: client %s:%d %s", *client.addr, why)

    def close(self) -> None:
        self.closed = True
        for client in self.clients.values():
            _close(client.sock)
        self.clients.clear()
        _close(self.listener)


class Link:
    """All endpoints of one vehicle, sharing one signing state (off unless given a key)."""

    def __init__(self, endpoints: list[Endpoint], signing: Signing | None = None):
        self.endpoints = endpoints
        self.signing = signing if signing is not None else Signing()
        for ep in endpoints:
            ep.signing = self.signing
            self.signing.attach(ep.mav)

    def open_endpoints(self) -> list[Endpoint]:
        return [ep for ep in self.endpoints if not ep.closed]

    def poll(self) -> list[Received]:
        """Flush every endpoint, then every message that has arrived on any endpoint, in arrival
        order per endpoint."""
        self.flush()
        return [Received(ep, m) for ep in self.endpoints if not ep.closed for m in ep.receive()]

    def flush(self) -> None:
        """Send what waits in the TCP backlogs and forget silent UDP peers (never blocks)."""
        for ep in self.endpoints:
            if not ep.closed:
                ep.flush()

    def send(self, msg) -> None:
        """Send to every open endpoint, each with its own sequence numbers (packed once: framing)."""
        framing.send_to_all(msg, self.endpoints)

    def send_all(self, msgs) -> None:
        """send() of each of msgs, in order (one pass over the endpoints: a period's streams)."""
        framing.send_all_to_all(msgs, self.endpoints)

    def send_pending(self) -> None:
        """Put what the endpoints queued on the wire (the server calls it at the end of each
        period and after handling input)."""
        for ep in self.endpoints:
            if not ep.closed:
                ep.send_pending()

    def sockets(self) -> list[socket.socket]:
        """The sockets worth waiting on now (none of a closed endpoint)."""
        return [s for ep in self.open_endpoints() for s in ep.fileno_list()]

    def close(self) -> None:
        for ep in self.open_endpoints():
            ep.close()


def open_link(udp: list[tuple[int, int]], target_host: str, tcp: list[int], sysid: int, compid: int,
              clock: Callable[[], float] = time.monotonic, signing: Signing | None = None) -> Link:
    """Open every endpoint: `udp` as (remote_port, local_port) pairs (local 0: any free port).
    `clock` (s, monotonic) times the UDP peers' silence; `signing` is shared by every endpoint."""
    endpoints: list[Endpoint] = []
    try:
        for remote_port, local_port in udp:
            endpoints.append(UdpEndpoint((target_host, remote_port), local_port, sysid, compid, clock=clock))
        for port in tcp:
            endpoints.append(TcpServer("0.0.0.0", port, sysid, compid))
    except LinkError:
        for ep in endpoints:
            ep.close()
        raise
    return Link(endpoints, signing)
