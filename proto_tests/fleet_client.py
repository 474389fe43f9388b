"""A raw-pymavlink client of `sitl-quad --count N`: the shared ground-station socket (all vehicles'
telemetry, each with its own system id) and one socket per vehicle on its API port.

`Fleet` is a vehicle_client.Vehicle (the process, lock-step stepping, the GCS socket) that also
binds the API ports api_base + i before the vehicle starts and reads each vehicle's API address
from its `vehicle SYSID udp LOCAL -> REMOTE` line.
"""

from __future__ import annotations

import random
import re
import socket
import time

import vehicle_client
from vehicle_client import GCS_COMPID, GCS_SYSID, Received, mavlink, mavutil

VEHICLE_LINE_RE = re.compile(r"^vehicle (\d+) udp ([\d.]+):(\d+) -> ([\w.\-]+):(\d+)\s*$")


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
    """sitl-quad --count n, lock-step by default, with an ApiClient per vehicle (`api[i]`)."""

    def __init__(self, n: int, args=(), **kw):
        self.api_base, socks = free_port_run(n)
        first = int(args[list(args).index("--sysid") + 1]) if "--sysid" in args else 1
        self.api = [ApiClient(s, first + i) for i, s in enumerate(socks)]
        try:
            super().__init__(["--count", str(n), "--api-port-base", str(self.api_base), *args], **kw)
        except BaseException:
            for s in socks:
                s.close()
            raise
        for line in self.stdout_all:
            m = VEHICLE_LINE_RE.match(line.strip())
            if m:
                sysid, port = int(m.group(1)), int(m.group(3))
                self.api[sysid - first].addr = ("127.0.0.1", port)

    def drain(self, conn=None):
        got = super().drain(conn)
        if conn is None:
            for api in self.api:
                api.drain(self.k, self.t)
        return got

    def from_system(self, sysid: int, mtype: str) -> list:
        return [r.msg for r in self.log if r.type == mtype and r.msg.get_srcSystem() == sysid]

    def close(self):
        super().close()
        for api in self.api:
            api.sock.close()


__all__ = ["Fleet", "ApiClient", "free_port_run", "mavutil"]
