"""A fleet on the wire: its vehicles in networks of at most 254, each network's streams on its
own shared ground-station socket, each vehicle's own API socket, incoming frames routed by target
system within the network they arrived on, one batched step per period.

As PX4's multi-vehicle SITL: all vehicles of a network stream to its ground-station port (14550
for the first), so one QGroundControl link sees the whole network; vehicle i also has its own UDP
endpoint sending to api_port_base + i, for a MAVSDK or MAVROS script that flies that vehicle alone.
A network is one MAVLink id space (system ids 1-254), as a drone-show tool's several links: past
254 vehicles the fleet has several networks, the same system ids in each (docs/fleet.md). On a
shared socket each vehicle's frames carry its own system id and its own sequence numbers; a frame
that arrives there goes to the vehicle of that network it names (target_system), to all of that
network's vehicles when it names none (0, or a message without a target such as HEARTBEAT). An API
endpoint nobody has spoken to sends only HEARTBEAT (see docs/fleet.md). Sockets are waited on with
`selectors` (epoll), so a fleet is not limited to select()'s 1024 descriptors, and only the
readable ones are read.

Signing (sitl.mav.signing.FleetSigning): each vehicle signs what it writes with its own state
(on its SharedChannel and its API endpoint: frames are signed where they are written); a frame
arriving on a network's socket is checked once by that network's verifier, then handed to the
vehicles it is for, which count it when it was dropped.

Each vehicle keeps its own sitl.mav.server.Server (handlers, parameters, stream scheduler,
STATUSTEXT queue): one vehicle's code is the single vehicle's code.
"""

from __future__ import annotations

import logging
import math
import selectors
import struct
import time

import numpy as np

from sitl import frames
from sitl.flight.types import Mode
from sitl.flight.rows import Fleet
from sitl.mav import protocol
from sitl.mav.context import Identity
from sitl.mav.link import Endpoint, Link, LinkError, UdpEndpoint
from sitl.mav.scheduler import StreamScheduler
from sitl.mav.mavlink import mavlink
from sitl.mav.server import Server
from sitl.mav.signing import FleetSigning, Signing
from sitl.mav.snapshot import kinematics_rows

log = logging.getLogger(__name__)

PEER_CHECK_PERIODS = 50
"""Every this many periods the endpoints forget silent peers (and a quiet API port goes quiet again)."""
PHASE_PERIODS = 50
"""Vehicle i's streams are first due at period i mod PHASE_PERIODS: a fleet's telemetry is spread
over the periods instead of all vehicles sending in the same one."""


class SharedChannel(Endpoint):
    """One vehicle's side of a socket the fleet shares: its own encoder (system id, sequence
    numbers); the frames go into the shared endpoint's datagrams. Receiving is the fleet's job."""

    def __init__(self, shared: UdpEndpoint, sysid: int, compid: int):
        super().__init__(sysid, compid)
        self.shared = shared
        self.description = shared.description

    @property
    def closed(self) -> bool:
        return self.shared.closed

    def fileno_list(self) -> list:
        return []

    def receive(self) -> list[object]:
        return []

    def write(self, buf: bytes) -> None:
        self.shared.write(buf)

    def close(self) -> None:
        """The shared socket stays open for the other vehicles (FleetServer.close closes it)."""


class Network:
    """One MAVLink network of a fleet: its shared ground-station endpoints and its vehicles (one
    id space: sitl-quad gives them distinct system ids)."""

    def __init__(self, index: int, shared: list[UdpEndpoint], servers: list[Server]):
        self.index = index
        self.shared = shared
        self.servers = servers
        self.by_sysid = {s.ident.sysid: s for s in servers}
        """System id -> vehicle (sitl-quad gives distinct ids; benchmarks/bench_fleet.py repeats
        them in one network, and a frame for a repeated id reaches the last vehicle with it)."""

    def describe(self) -> str:
        sysids = [s.ident.sysid for s in self.servers]
        links = "; ".join(ep.description for ep in self.shared)
        return f"network {self.index} {links} systems {min(sysids)}..{max(sysids)} vehicles {len(sysids)}"


_UNVERIFIED = mavlink.MAVLink(None)
"""Decodes a frame a signature check dropped, only to learn which vehicles it was for."""


def _dropped_target(msg) -> int:
    """The target_system of a frame the signature check dropped (0: every vehicle of its network)."""
    try:
        return getattr(_UNVERIFIED.decode(bytearray(msg.data)), "target_system", 0)
    except (mavlink.MAVError, struct.error, IndexError, TypeError, KeyError):
        return 0


class FleetServer:
    """The fleet's period (sitl.realtime.Periodic): route what arrived, step every vehicle at once,
    queue every vehicle's due streams, send one datagram per peer per endpoint."""

    def __init__(self, fleet: Fleet, servers: list[Server], shared: list[UdpEndpoint], apis: list[Endpoint],
                 networks: list[Network] | None = None, signing: FleetSigning | None = None,
                 verbose: bool = True):
        self.fleet = fleet
        self.servers = servers
        self.shared = shared
        """Every network's shared endpoints."""
        self.apis = apis
        self.networks = networks if networks is not None else [Network(0, shared, servers)]
        self.signing = signing
        """The fleet's signing (None: the vehicles do not sign, as without --signing-* flags)."""
        self.verbose = verbose
        """describe() lists every vehicle (sitl-quad --verbose), not only the networks."""
        self.logging: list[Server] = []
        """The vehicles with a flight log (sitl-quad --count N --log-dir DIR): logged every period."""
        self._channels = {id(s): {ep.shared: ep for ep in s.link.endpoints if isinstance(ep, SharedChannel)}
                          for s in servers}
        """Per vehicle (id of its Server): shared endpoint -> that vehicle's channel on it."""
        self._selector = selectors.DefaultSelector()
        for network in self.networks:
            for ep in network.shared:
                self._selector.register(ep.sock, selectors.EVENT_READ, (ep, None, network))
        for server, ep in zip(servers, apis):
            for sock in ep.fileno_list():
                self._selector.register(sock, selectors.EVENT_READ, (ep, server, None))
        self._sockets = tuple(key.fileobj for key in self._selector.get_map().values())
        self._index = {id(s): i for i, s in enumerate(servers)}
        self._homes = np.array([list(s.ident.home) for s in servers], dtype=np.float64).T.copy()
        """(3, n): each vehicle's home (lat0, lon0 deg, alt0 m), for the estimates converted at once."""
        self._periods = 0
        self._modes = [s.v.mode for s in servers]
        """Each vehicle's mode when its mission protocol last ticked. An idle vehicle's mission
        protocol (Server.tick_missions) is not looked at every period: only when MISSION_CURRENT
        is due (_mission_due), a transfer is in progress or it is in AUTO.MISSION (_mission_busy),
        its mode changed, or a message was handled for it (_touched), which are the only ways
        what MISSION_CURRENT reports can change."""
        self._mission_due = [0.0] * len(servers)
        self._mission_busy = [False] * len(servers)
        self._touched: set[int] = set()
        """id() of the Servers whose handlers ran since the last period (their mission may have changed)."""

    def sockets(self) -> tuple:
        """The sockets to wait on (the same tuple object while none has closed)."""
        return self._sockets

    def handle_incoming(self, send: bool = True) -> int:
        """Read the readable sockets and hand each message to its vehicle(s); returns how many.
        The replies go out now unless not `send` (Server.handle_incoming)."""
        if self.signing is not None:
            self.signing.tick()
        count = 0
        touched: dict[int, Server] = {}
        for key, _ in self._selector.select(0):
            ep, server, network = key.data
            received = ep.receive()
            if ep.closed:
                self._forget(key.fileobj)
            count += len(received)
            for msg in received:
                if server is not None:
                    server.handlers.handle(ep, msg)
                    touched[id(server)] = server
                    continue
                drop = getattr(msg, "signing_drop", None)  # checked once, by the network's verifier
                for target in self._targets(msg, network, drop):
                    if drop is not None:
                        target.signing.record(*drop)
                    target.handlers.handle(self._channels[id(target)][ep], msg)
                    touched[id(target)] = target
        self._touched.update(touched)
        for server in touched.values():
            if server.v.messages:
                server.flush_statustext()
        if count and send:
            self.send_pending()
        return count

    def _targets(self, msg, network: Network, drop=None) -> list[Server]:
        """The vehicles of `network` a message on its shared socket is for: the one it names, or
        all of them (a dropped frame: the one its unverified bytes name)."""
        target = _dropped_target(msg) if drop is not None else getattr(msg, "target_system", 0)
        if not target:
            return network.servers
        server = network.by_sysid.get(target)
        return [] if server is None else [server]

    def _forget(self, sock) -> None:
        try:
            self._selector.unregister(sock)
        except (KeyError, ValueError):
            return
        self._sockets = tuple(key.fileobj for key in self._selector.get_map().values())

    def period(self, send: bool = True) -> None:
        """One step of the whole fleet, then what each vehicle has due; not `send`: as Server.period."""
        self.handle_incoming(send)
        self.fleet.step()
        t = (self.fleet.k - 1) * self.fleet.dt + 1e-9
        modes, touched, mission_due, busy = self._modes, self._touched, self._mission_due, self._mission_busy
        servers = self.servers
        due = {i for i, server in enumerate(servers) if t >= server.schedule.next_due_s}
        fresh = [i for i in sorted(due) if servers[i].v.has_sample]  # a vehicle just reset reports its state
        estimates = dict(zip(fresh, kinematics_rows(fresh, self.fleet.record["est"], self.fleet.current.acc_cmd,
                                                    self._homes))) if fresh else {}
        for i, server in enumerate(servers):  # most vehicles have nothing due in a given period
            v = server.v
            if i in due or v.messages:
                server.emit(estimates.get(i))
            elif t >= mission_due[i] or busy[i] or v.mode is not modes[i] or id(server) in touched:
                server.tick_missions()  # what MISSION_CURRENT reports may have changed (see below)
            else:
                continue
            missions = server.handlers.ctx.missions
            modes[i], mission_due[i] = v.mode, missions.next_current_s
            busy[i] = missions.transferring or v.mode is Mode.MISSION
        touched.clear()
        for server in self.logging:
            server.log_period()
        self._periods += 1
        if self._periods % PEER_CHECK_PERIODS == 0:
            for ep in self.shared:
                ep.flush()
            for ep in self.apis:
                ep.flush()
        if send:
            self.send_pending()

    def send_pending(self) -> None:
        for ep in self.shared:
            ep.send_pending()
        for ep in self.apis:
            if ep._pending:
                ep.send_pending()

    def describe(self) -> list[str]:
        """The start-up listing: every shared link (`link udp L -> R`), one line per network, a
        summary; every vehicle's API link (`vehicle SYSID network K udp L -> R`) only if verbose."""
        lines = [f"link {ep.description}" for ep in self.shared]
        lines += [network.describe() for network in self.networks]
        ports = [ep.remote[1] for ep in self.apis if isinstance(ep, UdpEndpoint)]
        api = f"API ports {min(ports)}..{max(ports)}" if ports else "no API ports"
        signing = "signing on" if self.signing is not None and self.signing.enabled else "signing off"
        lines.append(f"fleet {len(self.servers)} vehicles in {len(self.networks)} network"
                     f"{'s' if len(self.networks) != 1 else ''}, {api}, {signing}")
        if self.verbose:
            for network in self.networks:
                for server in network.servers:
                    ep = self.apis[self._index[id(server)]]
                    lines.append(f"vehicle {server.ident.sysid} network {network.index} {ep.description}")
        return lines

    def close(self) -> None:
        for server in self.logging:
            server.flight_log.close()
        for ep in self.apis + self.shared:
            ep.close()
        self._selector.close()
        if self.signing is not None:
            self.signing.save()


def vehicle_link(shared: list[UdpEndpoint], api: Endpoint, sysid: int, compid: int,
                 signing: Signing | None = None) -> Link:
    """One vehicle's link: its channel on every shared socket of its network, then its own API
    endpoint; `signing` its own signing state (sitl.mav.signing.FleetSigning.vehicle)."""
    return Link([SharedChannel(ep, sysid, compid) for ep in shared] + [api], signing)


def open_fleet(fleet: Fleet, idents: list[Identity], shared_ports: list[tuple[int, int]], api_base: int,
               target_host: str, rates_hz: dict[str, float], clock=time.monotonic, *,
               networks: list[list[tuple[int, int]]] | None = None, network_size: int | None = None,
               signing: FleetSigning | None = None, verbose: bool = True) -> FleetServer:
    """Open the fleet's sockets (LinkError naming what failed; nothing stays open then). Vehicle i
    is in network i // network_size (default: one network of them all); network k has one shared
    UDP endpoint per (remote, local) ground-station port of networks[k] (default: shared_ports for
    the only network); vehicle i's API endpoint sends to api_base + i from an ephemeral local port.
    Vehicle i's streams start at rates_hz, their first period spread over PHASE_PERIODS. With
    `signing`, every vehicle signs with its own state and every network socket checks with its
    network's verifier."""
    n = len(idents)
    size = n if network_size is None else network_size
    port_lists = [shared_ports] if networks is None else networks
    count = -(-n // size) if n else 0
    if len(port_lists) < count:
        raise ValueError(f"{count} networks of {size} vehicles need {count} port lists, got {len(port_lists)}")
    opened: list[Endpoint] = []
    try:
        shared_by_network = []
        for k in range(count):
            first = idents[k * size]
            eps = []
            for remote, local in port_lists[k]:
                eps.append(UdpEndpoint((target_host, remote), local, first.sysid, first.compid, clock=clock))
                opened.append(eps[-1])
                if signing is not None:
                    eps[-1].signing = signing.network()
            shared_by_network.append(eps)
        apis = []
        for i, ident in enumerate(idents):
            api = UdpEndpoint((target_host, api_base + i * protocol.FLEET_API_PORT_STEP), 0, ident.sysid,
                              ident.compid, clock=clock)
            api.quiet = True
            apis.append(api)
            opened.append(api)
    except LinkError:
        for ep in opened:
            ep.close()
        raise
    servers = []
    for i, (v, ident, api) in enumerate(zip(fleet.vehicles, idents, apis)):
        schedule = StreamScheduler(rates_hz, phase_s=(i % PHASE_PERIODS) * fleet.dt)
        link = vehicle_link(shared_by_network[i // size], api, ident.sysid, ident.compid,
                            None if signing is None else signing.vehicle())
        servers.append(Server(v, link, ident, schedule))
    nets = [Network(k, shared_by_network[k], servers[k * size:(k + 1) * size]) for k in range(count)]
    shared = [ep for eps in shared_by_network for ep in eps]
    return FleetServer(fleet, servers, shared, apis, nets, signing, verbose)


def grid_offsets_m(n: int, spacing_m: float) -> list[tuple[float, float]]:
    """(north_m, east_m) of n homes on a square grid, spacing_m apart, row by row from the first."""
    side = max(1, math.ceil(math.sqrt(n)))
    return [((i // side) * spacing_m, (i % side) * spacing_m) for i in range(n)]


def grid_homes(home: frames.Home, n: int, spacing_m: float) -> list[frames.Home]:
    """n homes on a square grid spacing_m apart, north and east of `home` (grid_offsets_m)."""
    out = []
    for north_m, east_m in grid_offsets_m(n, spacing_m):
        lat, lon, alt = frames.geodetic_from_ned(north_m, east_m, 0.0, home)
        out.append(frames.Home(float(lat), float(lon), float(alt)))
    return out
