"""The vehicle's sockets (sitl/mav/link.py) over real loopback sockets: TCP frames stay whole and
in order, a client that does not read is dropped after a bounded backlog, UDP peers expire after
silence and a crowd of them cannot starve a new one, and a broken socket closes its own endpoint
once while the others carry on. Plus the real-time wait (sitl/realtime.py) past select()'s limit."""

from __future__ import annotations

import errno
import fcntl
import logging
import resource
import select
import socket
import sys
import time

import pytest

from sitl import realtime
from sitl.mav import link as linkmod
from sitl.mav.link import Link, TcpServer, UdpEndpoint, open_link
from sitl.mav.mavlink import mavlink

LOGGER = "sitl.mav.link"
TIMEOUT_S = 5.0


class FakeClock:
    """Seconds that move only when told."""

    def __init__(self, t: float = 1000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def send_now(link: Link, msg) -> None:
    """Send and put it on the wire at once (the server does send_pending at the end of a period)."""
    link.send(msg)
    link.send_pending()


def wait_for(cond, timeout: float = TIMEOUT_S, sockets=(), what: str = "") -> None:
    """Call cond() until it is true, waiting on `sockets` (or 10 ms) between calls; fail after `timeout`."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s: {what or cond}")
        socks = list(sockets() if callable(sockets) else sockets)
        if socks:
            select.select(socks, [], [], 0.01)
        else:
            time.sleep(0.01)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def udp_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def datagrams(sock: socket.socket) -> list[object]:
    """Every message waiting on a test socket now, parsed (each datagram on its own)."""
    out = []
    while True:
        try:
            data = sock.recv(65535)
        except (BlockingIOError, ConnectionRefusedError):
            return out
        out.extend(mavlink.MAVLink(None).parse_buffer(data) or [])


def heartbeat(mav):
    return mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)


def gcs_heartbeat() -> bytes:
    """One HEARTBEAT frame from a ground station (system 255, component 190)."""
    gcs = mavlink.MAVLink(None, 255, 190)
    return heartbeat(gcs).pack(gcs)


def statustext(mav, i: int):
    return mav.statustext_encode(mavlink.MAV_SEVERITY_INFO, f"frame {i:06d} {'x' * 30}".encode(), 0, 0)


def link_warnings(caplog, text: str = "") -> list[str]:
    return [r.getMessage() for r in caplog.records
            if r.name == LOGGER and r.levelno >= logging.WARNING and text in r.getMessage()]


# ----- TCP ----------------------------------------------------------------------------------------
def tcp_client(port: int, rcvbuf: int | None = None) -> socket.socket:
    c = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf is not None:
        c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)  # before connect: a small window
    c.connect(("127.0.0.1", port))
    c.setblocking(False)
    return c


class StreamReader:
    """Reads a TCP stream as a ground station would: one parser for the whole stream."""

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.msgs: list[object] = []
        self.eof = False

    def read(self) -> int:
        n = 0
        while not self.eof:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                break
            except ConnectionResetError:
                data = b""
            if not data:
                self.eof = True
                break
            n += len(data)
            self.msgs.extend(self.parser.parse_buffer(data) or [])
        return n


def assert_whole_and_in_order(msgs: list[object], expected_texts: list[str]) -> None:
    bad = [m for m in msgs if m.get_type() == "BAD_DATA"]
    assert not bad, f"{len(bad)} broken frames in the stream, first {bad[0]}"
    seqs = [m.get_seq() for m in msgs]
    gaps = [(a, b) for a, b in zip(seqs, seqs[1:]) if b != (a + 1) % 256]
    assert not gaps, f"sequence numbers jump (frames lost): first {gaps[0]}"
    assert [m.text for m in msgs] == expected_texts


def test_tcp_client_that_does_not_read_is_dropped_after_the_backlog_bound_and_the_others_get_everything(caplog):
    caplog.set_level(logging.INFO, LOGGER)
    bound = 16 * 1024
    ep = TcpServer("127.0.0.1", 0, 1, 1, max_backlog=bound)
    link = Link([ep])
    port = ep.listener.getsockname()[1]
    stalled = tcp_client(port, rcvbuf=4096)
    reader = StreamReader(tcp_client(port))
    wait_for(lambda: (link.poll(), len(ep.clients) == 2)[1], sockets=link.sockets, what="two clients accepted")
    stalled_server_side = next(c for c in ep.clients.values() if c.addr == stalled.getsockname())
    sent: list[str] = []
    max_backlog = 0
    frame_bytes = len(statustext(ep.mav, 0).pack(ep.mav))
    for i in range(20_000):  # ~1.4 MB: far more than the stalled client's buffers plus the bound
        msg = statustext(ep.mav, i)
        send_now(link, msg)
        sent.append(msg.text)
        max_backlog = max(max_backlog, len(stalled_server_side.backlog))
        if i % 50 == 0:
            link.poll()
            reader.read()
        if stalled_server_side.sock not in ep.clients and i > 1000:
            break
    assert stalled_server_side.sock not in ep.clients, "the client that never reads was never dropped"
    assert ep.dropped_slow == 1 and len(ep.clients) == 1
    assert max_backlog <= bound + frame_bytes, f"backlog reached {max_backlog} bytes, bound {bound}"
    drops = link_warnings(caplog, "not reading")
    assert len(drops) == 1 and "%s:%d" % stalled.getsockname() in drops[0], drops
    wait_for(lambda: (link.poll(), reader.read(), len(reader.msgs) >= len(sent))[2], what="the reader catches up")
    assert_whole_and_in_order(reader.msgs, sent)
    # the dropped client finds its connection closed after what it was sent
    stalled_reader = StreamReader(stalled)
    wait_for(lambda: (stalled_reader.read(), stalled_reader.eof)[1], what="EOF on the dropped client")
    assert not [m for m in stalled_reader.msgs if m.get_type() == "BAD_DATA"]
    link.close()
    stalled.close()
    reader.sock.close()


def test_tcp_partial_writes_are_completed_in_order_for_a_slow_reader():
    ep = TcpServer("127.0.0.1", 0, 1, 1, max_backlog=8 * 1024 * 1024)
    link = Link([ep])
    slow = StreamReader(tcp_client(ep.listener.getsockname()[1], rcvbuf=4096))
    wait_for(lambda: (link.poll(), len(ep.clients) == 1)[1], sockets=link.sockets, what="client accepted")
    (client,) = ep.clients.values()
    sent = []
    waited = 0
    for i in range(5000):  # a burst (a parameter list, say) much bigger than the socket buffers
        msg = statustext(ep.mav, i)
        send_now(link, msg)
        sent.append(msg.text)
        waited = max(waited, len(client.backlog))
    assert waited > 0, "the burst never filled the socket: nothing was left to complete"
    # the reader reads a little at a time; every period the link sends what the socket accepts
    wait_for(lambda: (slow.read(), link.poll(), len(slow.msgs) >= len(sent))[2], what="the whole burst arrives")
    assert_whole_and_in_order(slow.msgs, sent)
    assert not client.backlog and ep.dropped_slow == 0
    link.close()
    slow.sock.close()


class ChokedSocket:
    """A non-blocking socket stand-in that takes at most 7 bytes per send and refuses every other call."""

    def __init__(self):
        self.got = bytearray()
        self.calls = 0

    def send(self, data) -> int:
        self.calls += 1
        if self.calls % 2 == 0:
            raise BlockingIOError(errno.EAGAIN, "would block")
        chunk = bytes(data[:7])
        self.got += chunk
        return len(chunk)

    def close(self):
        pass


def test_tcp_frames_cut_by_short_sends_reach_the_client_whole_and_in_order():
    ep = TcpServer("127.0.0.1", 0, 1, 1)
    fake = ChokedSocket()
    ep.clients[fake] = linkmod._Client(fake, ("192.0.2.1", 1))
    link = Link([ep])
    sent = []
    for i in range(40):
        msg = statustext(ep.mav, i)
        send_now(link, msg)
        sent.append(msg.text)
        link.flush()
    for _ in range(2000):
        link.flush()
    assert not ep.clients[fake].backlog
    parser = mavlink.MAVLink(None)
    assert_whole_and_in_order(parser.parse_buffer(bytes(fake.got)), sent)
    ep.close()


# ----- UDP ----------------------------------------------------------------------------------------
def test_udp_peer_that_falls_silent_expires_but_the_remote_never_does(caplog):
    caplog.set_level(logging.INFO, LOGGER)
    clock = FakeClock()
    remote = udp_socket()
    ep = UdpEndpoint(remote.getsockname(), 0, 1, 1, bind_host="127.0.0.1", clock=clock)
    link = Link([ep])
    peer = udp_socket()
    vehicle = ("127.0.0.1", ep.local[1])
    peer.sendto(gcs_heartbeat(), vehicle)
    wait_for(lambda: bool(link.poll()), sockets=link.sockets, what="the peer's heartbeat")
    assert peer.getsockname() in ep.peers

    clock.t += linkmod.PEER_TIMEOUT_S - 0.1
    link.poll()
    assert peer.getsockname() in ep.peers, "forgotten before the timeout"
    clock.t += 0.1
    link.poll()
    assert ep.peers == [ep.remote], "a peer silent for PEER_TIMEOUT_S is still sent to"
    assert any("silent" in r.getMessage() for r in caplog.records if r.name == LOGGER)

    gone = statustext(ep.mav, 1)
    send_now(link, gone)
    wait_for(lambda: bool(datagrams(remote)), sockets=[remote], what="the remote gets frames after 10 s")
    peer.sendto(gcs_heartbeat(), vehicle)
    wait_for(lambda: bool(link.poll()), sockets=link.sockets, what="the peer's second heartbeat")
    back = statustext(ep.mav, 2)
    send_now(link, back)
    wait_for(lambda: select.select([peer], [], [], 0)[0] != [], sockets=[peer])
    first = datagrams(peer)[0]
    assert first.text == back.text, "the expired peer was still sent to"

    clock.t += 1000.0  # the configured remote never expires
    link.poll()
    assert ep.peers[0] == ep.remote
    send_now(link, statustext(ep.mav, 3))
    wait_for(lambda: bool(datagrams(remote)), sockets=[remote], what="the remote after 1000 s")
    link.close()
    remote.close()
    peer.close()


def test_a_peer_that_keeps_talking_stays(caplog):
    clock = FakeClock()
    ep = UdpEndpoint(("127.0.0.1", free_udp_port()), 0, 1, 1, bind_host="127.0.0.1", clock=clock)
    peer = udp_socket()
    for _ in range(5):
        peer.sendto(gcs_heartbeat(), ("127.0.0.1", ep.local[1]))
        wait_for(lambda: bool(ep.receive()), sockets=ep.fileno_list)
        clock.t += linkmod.PEER_TIMEOUT_S * 0.8
        ep.flush()
        assert peer.getsockname() in ep.peers
    ep.close()
    peer.close()


def test_300_peers_do_not_starve_a_new_one():
    clock = FakeClock()
    remote = udp_socket()
    ep = UdpEndpoint(remote.getsockname(), 0, 1, 1, bind_host="127.0.0.1", clock=clock)
    link = Link([ep])
    vehicle = ("127.0.0.1", ep.local[1])
    crowd = [udp_socket() for _ in range(300)]
    try:
        for s in crowd:
            s.sendto(gcs_heartbeat(), vehicle)
            clock.t += 0.001
            wait_for(lambda: bool(link.poll()), sockets=link.sockets, what="a heartbeat of the crowd")
        assert len(ep.heard) == linkmod.MAX_PEERS, f"{len(ep.heard)} peers kept, cap {linkmod.MAX_PEERS}"
        kept = set(ep.heard)
        assert crowd[-1].getsockname() in kept and crowd[0].getsockname() not in kept, \
            "the cap should evict the peers heard from least recently"
        newcomer = udp_socket()
        crowd.append(newcomer)
        newcomer.sendto(gcs_heartbeat(), vehicle)
        wait_for(lambda: bool(link.poll()), sockets=link.sockets, what="the newcomer's heartbeat")
        msg = statustext(ep.mav, 7)
        send_now(link, msg)
        wait_for(lambda: select.select([newcomer], [], [], 0)[0] != [], sockets=[newcomer],
                 what="a frame for the newcomer")
        assert [m.text for m in datagrams(newcomer)] == [msg.text]
        assert [m.text for m in datagrams(remote)][-1] == msg.text
    finally:
        for s in crowd:
            s.close()
        link.close()
        remote.close()


IP_RECVERR = 11
"""Linux: report ICMP errors on an unconnected UDP socket too (as Windows and connected sockets do)."""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="IP_RECVERR is Linux's")
def test_icmp_refused_from_a_port_nobody_listens_on_is_not_fatal(caplog):
    caplog.set_level(logging.INFO, LOGGER)
    ep = UdpEndpoint(("127.0.0.1", free_udp_port()), 0, 1, 1, bind_host="127.0.0.1")
    ep.sock.setsockopt(socket.IPPROTO_IP, IP_RECVERR, 1)
    link = Link([ep])
    for i in range(50):
        send_now(link, statustext(ep.mav, i))
        link.poll()
    assert ep.recv_errors + ep.send_errors >= 25, "few ICMP errors seen: the test did not test them"
    assert not ep.closed and not link_warnings(caplog)
    peer = udp_socket()
    peer.sendto(gcs_heartbeat(), ("127.0.0.1", ep.local[1]))
    wait_for(lambda: bool(link.poll()), sockets=link.sockets, what="a heartbeat after the refusals")
    link.close()
    peer.close()


class AlwaysRefused:
    """A socket stand-in that always polls readable (a datagram waits on a real socket) and whose
    every recvfrom reports an ICMP error, for ever."""

    def __init__(self):
        self.readable = udp_socket()
        self.readable.sendto(b"x", self.readable.getsockname())

    def fileno(self):
        return self.readable.fileno()

    def recvfrom(self, n):
        raise ConnectionRefusedError(errno.ECONNREFUSED, "Connection refused")

    def close(self):
        pass


def test_receive_errors_on_every_poll_close_the_endpoint_instead_of_spinning(caplog):
    caplog.set_level(logging.INFO, LOGGER)
    ep = UdpEndpoint(("127.0.0.1", free_udp_port()), 0, 1, 1, bind_host="127.0.0.1")
    real = ep.sock
    ep.sock = AlwaysRefused()
    for _ in range(linkmod.PERSISTENT_CALLS - 1):
        assert ep.receive() == [] and not ep.closed
    ep.receive()
    assert ep.closed and len(link_warnings(caplog, ep.description)) == 1
    real.close()
    ep.sock.readable.close()


def test_a_closed_socket_closes_its_endpoint_once_and_the_other_keeps_working(caplog):
    caplog.set_level(logging.INFO, LOGGER)
    remote_a, remote_b = udp_socket(), udp_socket()
    a = UdpEndpoint(remote_a.getsockname(), 0, 1, 1, bind_host="127.0.0.1")
    b = UdpEndpoint(remote_b.getsockname(), 0, 1, 1, bind_host="127.0.0.1")
    tcp = TcpServer("127.0.0.1", 0, 1, 1)
    link = Link([a, b, tcp])
    a.sock.close()  # as if the descriptor went away under the endpoint (EBADF from now on)
    tcp.listener.close()
    for i in range(20):
        link.poll()
        send_now(link, statustext(b.mav, i))
    assert a.closed and tcp.closed and not b.closed
    assert len(link_warnings(caplog, a.description)) == 1, link_warnings(caplog)
    assert len(link_warnings(caplog, tcp.description)) == 1, link_warnings(caplog)
    assert link.sockets() == [b.sock]
    wait_for(lambda: len(datagrams(remote_b)) > 0, sockets=[remote_b], what="b still sends")
    peer = udp_socket()
    peer.sendto(gcs_heartbeat(), ("127.0.0.1", b.local[1]))
    wait_for(lambda: any(r.endpoint is b for r in link.poll()), sockets=link.sockets, what="b still receives")
    assert len(link_warnings(caplog)) == 2
    link.close()
    for s in (remote_a, remote_b, peer):
        s.close()


def test_sending_on_a_closed_socket_closes_the_endpoint_once(caplog):
    caplog.set_level(logging.INFO, LOGGER)
    ep = UdpEndpoint(("127.0.0.1", free_udp_port()), 0, 1, 1, bind_host="127.0.0.1")
    link = Link([ep])
    ep.sock.close()
    for i in range(5):
        send_now(link, statustext(ep.mav, i))
    assert ep.closed and link.sockets() == [] and len(link_warnings(caplog, "sendto")) == 1


def test_an_address_that_refuses_every_send_is_reported_once_and_the_rest_carry_on(caplog):
    caplog.set_level(logging.INFO, LOGGER)
    ep = UdpEndpoint(("255.255.255.255", free_udp_port()), 0, 1, 1, bind_host="127.0.0.1")  # EACCES
    link = Link([ep])
    peer = udp_socket()
    peer.sendto(gcs_heartbeat(), ("127.0.0.1", ep.local[1]))
    wait_for(lambda: bool(link.poll()), sockets=link.sockets, what="the peer's heartbeat")
    for i in range(5):
        send_now(link, statustext(ep.mav, i))
    assert not ep.closed and ep.send_errors == 5
    assert len(link_warnings(caplog)) <= 1
    wait_for(lambda: len(datagrams(peer)) > 0, sockets=[peer], what="the peer still gets frames")
    link.close()
    peer.close()


def test_open_link_closes_what_it_opened_when_a_port_is_busy():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("0.0.0.0", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        local = free_udp_port()
        with pytest.raises(linkmod.LinkError, match=f"--tcp.*{port}"):
            open_link([(free_udp_port(), local)], "127.0.0.1", [port], 1, 1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("0.0.0.0", local))  # the UDP endpoint opened first was closed again


# ----- the real-time wait -------------------------------------------------------------------------
def test_wallclock_waits_on_descriptors_past_select_limit_and_survives_a_closed_one():
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard < 1100:
        pytest.skip(f"descriptor limit {hard}: cannot open a descriptor above 1024")
    resource.setrlimit(resource.RLIMIT_NOFILE, (max(soft, 1100), hard))
    base = udp_socket()
    high = socket.socket(fileno=fcntl.fcntl(base.fileno(), fcntl.F_DUPFD, 1050))
    base.close()
    high.setblocking(False)
    assert high.fileno() >= 1024
    clock = realtime.WallClock()
    try:
        t0 = clock.now()
        assert clock.wait_until(t0 + 0.05, [high]) is False  # nothing to read: waits out the deadline
        assert clock.now() >= t0 + 0.05
        sender = udp_socket()
        sender.sendto(b"x", high.getsockname())
        assert clock.wait_until(clock.now() + TIMEOUT_S, [high]) is True
        sender.close()
        high.close()  # a closed socket still in the list: no exception, the deadline still holds
        other = udp_socket()
        assert clock.wait_until(clock.now() + 0.02, [high, other]) in (True, False)
        assert clock.wait_until(clock.now() + 0.02, [other]) is False
        other.close()
    finally:
        clock.close()
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))


def test_only_a_tcp_client_on_this_machine_is_the_secure_link():
    """An unsigned SETUP_SIGNING sets the key only from the secure link: a loopback TCP client's
    frames are marked so, another host's (here a socketpair posing as 192.0.2.7) and UDP never."""
    import socket as socket_mod

    from sitl.mav import link as link_mod
    from sitl.mav.mavlink import mavlink as M

    ep = TcpServer("127.0.0.1", 0, 1, 1)
    try:
        port = ep.listener.getsockname()[1]
        local = socket_mod.create_connection(("127.0.0.1", port), timeout=5)
        ours, theirs = socket_mod.socketpair()
        ours.setblocking(False)
        deadline = time.monotonic() + 5.0
        while not ep.clients and time.monotonic() < deadline:
            ep.receive()
        assert ep.clients, "the loopback client was not accepted within 5 s"
        ep.clients[ours] = link_mod._Client(ours, ("192.0.2.7", 40000), ep.new_parser())
        enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
        frame = enc.setup_signing_encode(1, 1, [7] * 32, 1).pack(enc)
        local.sendall(frame)
        theirs.sendall(frame)
        got, deadline = [], time.monotonic() + 5.0
        while len(got) < 2 and time.monotonic() < deadline:
            got += [m for m in ep.receive() if m.get_type() == "SETUP_SIGNING"]
        assert sorted(ep.secure_source(m) for m in got) == [False, True]
        udp = UdpEndpoint(("127.0.0.1", 9), 0, 1, 1, bind_host="127.0.0.1")
        assert not udp.secure_source(got[0])
        udp.close()
        local.close()
        theirs.close()
    finally:
        ep.close()


def raw_datagrams(sock: socket.socket) -> list[bytes]:
    """Every datagram waiting on a test socket now (loopback delivers within sendto), as received."""
    out: list[bytes] = []
    while True:
        try:
            out.append(sock.recv(65535))
        except BlockingIOError:
            return out


def test_udp_write_frames_sends_the_same_datagrams_as_one_write_per_run():
    """UdpEndpoint.write_frames (the fleet's batch: one call per shared endpoint) cuts the runs into
    exactly the datagrams that one write() per run gives, also after frames already queued."""
    runs = [b"\x01" * 400, b"\x02" * 1400, b"\x03" * 700, b"\x04" * 700]  # datagrams of exactly DATAGRAM_BYTES
    runs += [bytes([k % 251]) * (40 + (k * 37) % 300) for k in range(60)]
    data = b"".join(runs)
    ends, end = [], 0
    for run in runs:
        end += len(run)
        ends.append(end)
    got = {}
    for how in ("write", "write_frames"):
        remote = udp_socket()
        ep = UdpEndpoint(remote.getsockname(), 0, 1, 1, bind_host="127.0.0.1")
        ep.write(b"\xfe" * 1000)  # queued before: the first run must already cut a datagram
        if how == "write":
            for run in runs:
                ep.write(run)
        else:
            ep.write_frames(data, ends)
        ep.send_pending()
        got[how] = raw_datagrams(remote)
        ep.close()
        remote.close()
    assert len(got["write"]) > 5
    assert [len(d) for d in got["write"][:3]] == [linkmod.DATAGRAM_BYTES] * 3
    assert all(len(d) <= linkmod.DATAGRAM_BYTES for d in got["write"])
    assert got["write_frames"] == got["write"]
