"""A raw-pymavlink client of `sitl-quad --count N`: each network's shared ground-station socket
(its vehicles' telemetry, each with its own system id) and one socket per vehicle on its API port.

`Fleet` is a vehicle_client.Vehicle (the process, lock-step stepping, the GCS socket of network 0)
that also binds one ground-station socket per further network (`--udp P0,P1,...`), binds the API
ports api_base + i before the vehicle starts, starts it with --verbose and reads each vehicle's
API address from its `vehicle SYSID network K udp LOCAL -> REMOTE` line.
"""

from __future__ import annotations

import random
import re
import socket
import time

import vehicle_client
from vehicle_client import GCS_COMPID, GCS_SYSID, Received, mavlink, mavutil

VEHICLE_LINE_RE = re.compile(r"^vehicle (\d+) network (\d+) udp ([\d.]+):(\d+) -> ([\w.\-]+):(\d+)\s*$")
NETWORK_LINE_RE = re.compile(r"^network (\d+) udp ([\d.]+):(\d+) -> ([\w.\-]+):(\d+) systems (\d+)\.\.(\d+) "
                             r"vehicles (\d+)\s*$")


def free_port_run(n: int, tries: int = 50) -> tuple[int, list[socket.socket]]:
    """n consecutive free UDP ports, bound (the sockets stay open: they are the API clients)."""
    for _ in range(tries):
        base = random.randrange(20000, 60000 - n)
        socks = []
        try:
            for i in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + i))
        except OSError:
            for s in socks:
                s.close()
            continue
        for s in socks:
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        return base, socks
    raise RuntimeError(f"no {n} consecutive free UDP ports")


class ApiClient:
    """One vehicle's API port, as a MAVSDK script would hold it: its own socket and encoder."""

    def __init__(self, sock: socket.socket, sysid: int):
        self.sock = sock
        self.sysid = sysid
        self.mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.parser = mavlink.MAVLink(None)
        self.addr: tuple[str, int] | None = None
        self.log: list[Received] = []
        self.last: dict[str, object] = {}

    def send(self, msg) -> None:
        assert self.addr is not None
        self.sock.sendto(msg.pack(self.mav), self.addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def drain(self, k: int, t: float) -> None:
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, ConnectionRefusedError):
                return
            for msg in self.parser.parse_buffer(data) or []:
                self.log.append(Received(k, t, time.monotonic(), msg))
                self.last[msg.get_type()] = msg

    def command_long(self, command: int, *params: float, target_system: int | None = None) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(self.sysid if target_system is None else target_system, 1, command,
                                               0, *p))

    def setpoint(self, north: float, east: float, down: float) -> None:
        self.send(self.mav.set_position_target_local_ned_encode(
            0, self.sysid, 1, mavlink.MAV_FRAME_LOCAL_NED, vehicle_client.MASK_POSITION, north, east, down,
            0, 0, 0, 0, 0, 0, 0, 0))

    def acks(self, command: int) -> list:
        return [r.msg for r in self.log if r.type == "COMMAND_ACK" and r.msg.command == command]


class Fleet(vehicle_client.Vehicle):
    """sitl-quad --count n, lock-step by default, with an ApiClient per vehicle (`api[i]`) and a
    ground-station socket per network (`gcs(k)`; network 0's is the Vehicle's own `conn`)."""

    def __init__(self, n: int, args=(), **kw):
        args = list(args)
        self.api_base, socks = free_port_run(n)
        self.first = int(args[args.index("--sysid") + 1]) if "--sysid" in args else 1
        self.size = int(args[args.index("--network-size") + 1]) if "--network-size" in args else 254
        self.network_count = -(-n // self.size)
        self.api = [ApiClient(s, self.first + i % self.size) for i, s in enumerate(socks)]
        self.net_log: list[list[Received]] = [[] for _ in range(self.network_count)]
        """Network k's telemetry (network 0's is also `log`)."""
        self.net_addr: dict[int, tuple[str, int]] = {}
        self.network_lines: list[tuple[int, int, int, int]] = []
        """(network, first system id, last system id, vehicles) of each `network` line."""
        try:
            super().__init__(["--count", str(n), "--api-port-base", str(self.api_base), "--verbose", *args],
                             extra_udp=self.network_count - 1, **kw)
        except BaseException:
            for s in socks:
                s.close()
            raise
        for line in self.stdout_all:
            m = VEHICLE_LINE_RE.match(line.strip())
            if m:
                sysid, network, port = int(m.group(1)), int(m.group(2)), int(m.group(4))
                self.api[network * self.size + sysid - self.first].addr = ("127.0.0.1", port)
            m = NETWORK_LINE_RE.match(line.strip())
            if m:
                k, remote = int(m.group(1)), int(m.group(5))
                self.network_lines.append((k, int(m.group(6)), int(m.group(7)), int(m.group(8))))
                assert remote == self.udp_ports[k], (line, self.udp_ports)
                self.net_addr[k] = ("127.0.0.1", int(m.group(3)))
        for k in range(1, self.network_count):  # pin each udpin socket to its network's vehicle socket
            conn = self.extra_conns[k - 1]
            conn.clients.add(self.net_addr[k])
            conn.clients_last_alive[self.net_addr[k]] = time.time()

    def gcs(self, k: int):
        """Network k's ground-station connection (pymavlink udpin)."""
        return self.conn if k == 0 else self.extra_conns[k - 1]

    def send_on(self, k: int, msg) -> None:
        """Encode with network k's GCS encoder and send to that network's socket."""
        conn = self.gcs(k)
        buf = msg.pack(conn.mav)
        conn.mav.seq = (conn.mav.seq + 1) % 256
        conn.port.sendto(buf, self.net_addr[k])

    def drain(self, conn=None):
        got = super().drain(conn)
        if conn is None:
            self.net_log[0].extend(got)
            for k in range(1, self.network_count):
                self.net_log[k].extend(super().drain(self.gcs(k)))
            for api in self.api:
                api.drain(self.k, self.t)
        return got

    def on_network(self, k: int, sysid: int, mtype: str) -> list:
        return [r.msg for r in self.net_log[k] if r.type == mtype and r.msg.get_srcSystem() == sysid]

    def from_system(self, sysid: int, mtype: str) -> list:
        return [r.msg for r in self.log if r.type == mtype and r.msg.get_srcSystem() == sysid]

    def close(self):
        super().close()
        for api in self.api:
            api.sock.close()


__all__ = ["Fleet", "ApiClient", "free_port_run", "mavutil"]
