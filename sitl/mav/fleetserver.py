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

from sitl import frames, jit
from sitl.flight.types import Mode
from sitl.flight.rows import Fleet
from sitl.mav import framing, protocol, streams, wirespec
from sitl.mav.context import Identity
from sitl.mav.link import Endpoint, Link, LinkError, UdpEndpoint
from sitl.mav.mavlink import mavlink
from sitl.mav.scheduler import StreamScheduler
from sitl.mav.server import Server
from sitl.mav.signing import FleetSigning, Signing
from sitl.mav.snapshot import kinematics_rows

log = logging.getLogger(__name__)

PEER_CHECK_PERIODS = 50
"""Every this many periods the endpoints forget silent peers (and a quiet API port goes quiet again)."""
PHASE_PERIODS = 50
"""Vehicle i's streams are first due at period i mod PHASE_PERIODS: a fleet's telemetry is spread
over the periods instead of all vehicles sending in the same one."""


class ChannelTable:
    """Per shared endpoint: the MAVLink counters of every vehicle's channel on it, as arrays (one
    slot per channel, in the order they were made): the next sequence number, packets and bytes
    sent, system and component id. The channels' encoders read and write their slot
    (_ChannelMAV), and the fleet's batch (sitl.mav.wirespec.fleet_frames_into) advances the
    slots of all the vehicles it frames at once: one set of numbers whichever path frames."""

    def __init__(self, capacity: int = 16):
        self.n = 0
        self.seq = np.zeros(capacity, dtype=np.int64)
        self.packets = np.zeros(capacity, dtype=np.int64)
        self.sent_bytes = np.zeros(capacity, dtype=np.int64)
        self.sysid = np.zeros(capacity, dtype=np.int64)
        self.compid = np.zeros(capacity, dtype=np.int64)

    def add(self, sysid: int, compid: int) -> int:
        """A new channel's slot (counters zero)."""
        if self.n == self.seq.shape[0]:
            for name in ("seq", "packets", "sent_bytes", "sysid", "compid"):
                old = getattr(self, name)
                grown = np.zeros(2 * old.shape[0], dtype=np.int64)
                grown[:old.shape[0]] = old
                setattr(self, name, grown)
        slot, self.n = self.n, self.n + 1
        self.sysid[slot], self.compid[slot] = sysid, compid
        return slot


def channel_table(shared: Endpoint, capacity: int = 16) -> ChannelTable:
    """The ChannelTable of the channels on a shared endpoint (made with its first channel)."""
    table = getattr(shared, "channel_table", None)
    if table is None:
        table = shared.channel_table = ChannelTable(capacity)
    return table


def _slot_property(column: str) -> property:
    def get(self) -> int:
        return int(getattr(self._table, column)[self._slot])

    def put(self, value: int) -> None:
        getattr(self._table, column)[self._slot] = value
    return property(get, put, doc=f"This channel's {column} in its ChannelTable.")


class _ChannelMAV(mavlink.MAVLink):
    """A channel's encoder: pymavlink's, with its sequence number, counters and ids kept in the
    shared endpoint's ChannelTable (pymavlink reads and writes them as attributes)."""

    seq = _slot_property("seq")
    total_packets_sent = _slot_property("packets")
    total_bytes_sent = _slot_property("sent_bytes")
    srcSystem = _slot_property("sysid")
    srcComponent = _slot_property("compid")

    def __init__(self, file, table: ChannelTable, sysid: int, compid: int):
        self._table, self._slot = table, table.add(sysid, compid)
        super().__init__(file, srcSystem=sysid, srcComponent=compid)


class SharedChannel(Endpoint):
    """One vehicle's side of a socket the fleet shares: its own encoder (system id, sequence
    numbers, kept in the shared endpoint's ChannelTable, `table`); the frames go into the shared
    endpoint's datagrams. Receiving is the fleet's job."""

    def __init__(self, shared: UdpEndpoint, sysid: int, compid: int):
        super().__init__(sysid, compid)
        self.table = channel_table(shared)
        self.mav = _ChannelMAV(self, self.table, sysid, compid)
        self.slot = self.mav._slot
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
        self._vehicles = [s.v for s in servers]
        self._modes = [s.v.mode for s in servers]
        """Each vehicle's mode when its mission protocol last ticked. An idle vehicle's mission
        protocol (Server.tick_missions) is not looked at every period: only when MISSION_CURRENT
        is due (_mission_due), a transfer is in progress or it is in AUTO.MISSION (_mission_busy),
        its mode changed, or a message was handled for it (_touched), which are the only ways
        what MISSION_CURRENT reports can change."""
        self._mission_due = np.zeros(len(servers))
        self._mission_busy = np.zeros(len(servers), dtype=bool)
        self._looked: set[int] = set()
        """The rows whose Server emitted or ticked its missions in the last period."""
        self._touched: set[int] = set()
        """id() of the Servers whose handlers ran since the last period (their mission or their
        stream rates may have changed)."""
        self._index = {id(s): i for i, s in enumerate(servers)}
        self._next_due = np.array([s.schedule.next_due_s for s in servers], dtype=np.float64)
        """Each vehicle's schedule.next_due_s, read again after its schedule was asked (due) or a
        message was handled for it (SET_MESSAGE_INTERVAL changes rates): only the vehicles with a
        stream due are looked at in a period."""
        self._channels_of = [tuple(ep for ep in s.link.endpoints if isinstance(ep, SharedChannel)) for s in servers]
        self._others = [tuple(ep for ep in s.link.endpoints if not isinstance(ep, SharedChannel)) for s in servers]
        """Per vehicle: its channels on the shared endpoints, and its other endpoints (its API port)."""
        self._slots: dict[UdpEndpoint, tuple[ChannelTable, np.ndarray]] = {}
        """Per shared endpoint: its ChannelTable and each vehicle's slot in it (-1: no channel there)."""
        for i, channels in enumerate(self._channels_of):
            for ch in channels:
                if ch.shared not in self._slots:
                    self._slots[ch.shared] = (ch.table, np.full(len(servers), -1, dtype=np.int64))
                slot_of = self._slots[ch.shared][1]
                slot_of[i] = ch.slot
        self._api_table, self._api_slots = _api_slots(self._others)
        self._eligible = np.zeros(len(servers), dtype=bool)
        self._beats = np.zeros(len(servers), dtype=bool)
        """Per vehicle: _check's verdicts (batched at all; its HEARTBEATs too), checked again for the
        vehicles a message was handled for and for all every PEER_CHECK_PERIODS periods."""
        self.batching = len(servers) > 1
        """Frame the vehicles whose due streams are all compiled ones in one call per shared endpoint
        (_frame_batch); off for a fleet of one (its rows are views of its own: Fleet._step_one),
        and after the batch failed once."""
        self._plans: dict[tuple[str, ...], tuple[list[int], int, bool]] = {}
        """Due streams (in the schedule's order) -> their wirespec rows, the snapshot parts they
        read, and whether HEARTBEAT is among them."""
        self._out = np.empty(0, dtype=np.uint8)
        self.resting = False
        """Nothing acts on the vehicles but the messages this server hands them (sitl-quad --count,
        sitl.fleetcli): the fleet steps with the vehicles a message was handled for as `changed`
        and skips the prepare() of the others that rest, disarmed with nothing to do
        (sitl.flight.rows.Fleet.step). False (an in-process driver that also calls the vehicles'
        methods): every vehicle prepares every period."""
        self.batched = np.zeros(len(servers), dtype=np.int64)
        """Per vehicle: the periods whose streams the batch framed (the rest went through its Server)."""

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
            if server is not None:
                touched[id(server)] = server  # its API port may have been spoken to: _check it again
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
        """One step of the whole fleet, then what each vehicle has due; not `send`: as Server.period.

        A vehicle whose due streams are all framed in compiled code (sitl.mav.wirespec), with
        nothing else to send (no STATUSTEXT queued, no log transfer, no flight log) on channels
        that take frames built elsewhere (none signs) and no other endpoint that would take them
        (its API port quiet), is framed with the others like it in one compiled call per shared
        endpoint (_frame_batch); every other due vehicle goes through its Server (Server.emit)."""
        self.handle_incoming(send)
        touched_rows = [self._index[key] for key in self._touched]
        self.fleet.step(touched_rows if self.resting else None)
        t = (self.fleet.k - 1) * self.fleet.dt + 1e-9
        modes, touched, mission_due, busy = self._modes, self._touched, self._mission_due, self._mission_busy
        servers, next_due = self.servers, self._next_due
        for i in touched_rows:
            next_due[i] = servers[i].schedule.next_due_s
        for i in (range(len(servers)) if self._periods % PEER_CHECK_PERIODS == 0 else touched_rows):
            self._check(i)
        candidates = np.flatnonzero(next_due <= t).tolist()
        batching = self.batching and not jit.interpreting()
        singles: dict[int, list[str] | None] = {}
        batch: list[int] = []
        plans: list[tuple[list[int], int]] = []
        dues: list[list[str]] = []
        vehicles = self._vehicles
        t_sample = (self.fleet.k - 1) * self.fleet.dt  # Vehicle.last_sample_t of a vehicle with a sample
        for i in candidates:
            server = servers[i]
            v = vehicles[i]
            if not (batching and v.has_sample):  # a vehicle just reset reports its state: its Server
                singles[i] = None
                continue
            due = server.schedule.due(t_sample)
            plan = self._plan(i, due)
            if plan is None:
                singles[i] = due
            else:
                batch.append(i)
                plans.append(plan)
                dues.append(due)
        if batch and not self._frame_batch(batch, plans):
            singles.update(zip(batch, dues))  # the batch failed: each Server frames its own
            batch = []
        fresh = [i for i in sorted(singles) if servers[i].v.has_sample]
        estimates = dict(zip(fresh, kinematics_rows(fresh, self.fleet.record["est"], self.fleet.current.acc_cmd,
                                                    self._homes))) if fresh else {}
        batched = set(batch)
        t_next = self.fleet.k * self.fleet.dt + 1e-9  # the vehicles' clock (Vehicle.t), which Server.emit ticks at
        looked = set(singles)  # and the vehicles whose mission protocol may have something to do (see below)
        looked.update(touched_rows)
        looked.update(np.flatnonzero((mission_due <= t_next) | busy).tolist())
        prepared = self.fleet.prepared  # (with resting) the others' mode and messages are as they were
        scan = range(len(vehicles)) if prepared is None else set(prepared).union(self._looked)
        looked.update(i for i in scan if vehicles[i].messages or vehicles[i].commander.mode is not modes[i])
        self._looked = looked  # a mission protocol that ticked may have queued a message since
        for i in sorted(looked):
            server = servers[i]
            v = server.v
            if i in singles or v.messages:
                server.emit(estimates.get(i), singles.get(i))
            elif (t_next if i in batched else t) >= mission_due[i] or busy[i] or v.mode is not modes[i] \
                    or id(server) in touched:
                server.tick_missions()  # what MISSION_CURRENT reports may have changed (see below)
            else:
                continue
            missions = server.handlers.ctx.missions
            modes[i], mission_due[i] = v.mode, missions.next_current_s
            busy[i] = missions.transferring or v.mode is Mode.MISSION
        for i in candidates:
            next_due[i] = servers[i].schedule.next_due_s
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

    def _check(self, i: int) -> None:
        """Whether vehicle i's due streams may be batched, as far as what changes only when a
        message is handled for it (or its API port falls silent) goes: no flight log, no log
        transfer, channels that take frames built elsewhere (none signs), its other endpoints
        closed or quiet (an API port nobody spoke to takes only HEARTBEATs, which the batch frames
        only where the port's counters are in the fleet's table), its compiled framing working."""
        server = self.servers[i]
        quiet, beats = True, True
        for ep in self._others[i]:
            if ep.closed:
                continue
            quiet = quiet and ep.quiet and not ep.spoken
            beats = beats and self._api_slots[i] >= 0
        self._eligible[i] = quiet and server.flight_log is None and not server.handlers.ctx.logs.servers \
            and framing.can_take_frames(self._channels_of[i]) and len(server._framed) == len(wirespec.INDEX)
        self._beats[i] = beats

    def _plan(self, i: int, due: list[str]) -> tuple[list[int], int, bool] | None:
        """(wirespec rows, snapshot parts, HEARTBEAT among them) of vehicle i's due streams when
        the batch can frame them (see period and _check), else None: its Server sends them."""
        if not due or self._vehicles[i].messages or not self._eligible[i]:
            return None
        key = tuple(due)
        plan = self._plans.get(key)
        if plan is None:
            if not all(name in wirespec.FLEET_INDEX for name in due):
                return None
            parts = 0
            for name in due:
                parts |= streams.NEEDS[name]
            plan = self._plans[key] = ([wirespec.FLEET_INDEX[name] for name in due], parts, "HEARTBEAT" in key)
        if plan[2] and not self._beats[i]:
            return None
        return plan

    def _frame_batch(self, batch: list[int], plans: list[tuple[list[int], int, bool]]) -> bool:
        """Frame vehicles `batch` (fleet rows, ascending) with their plans (_plan), one compiled
        call per shared endpoint (wirespec.fleet_frames_into) from the fleet's arrays, and write
        each vehicle's frames into that endpoint's datagrams as its Server would (one write of its
        run of frames); the HEARTBEATs due go to the quiet API ports too (one more call). False
        when a compiled call failed: nothing was written, the counters are as they were, batching
        is off from now on (logged) and the Servers frame their own."""
        f = self.fleet
        first, msgs = [0], []
        status = np.zeros((len(batch), wirespec.N_STATUS), dtype=np.int64)
        beats = []
        for j, (rows, _, heartbeat) in enumerate(plans):
            msgs.extend(rows)
            first.append(len(msgs))
            if heartbeat:
                i = batch[j]
                server = self.servers[i]
                base, custom, system_status, _, _ = server.heartbeat_fields()
                status[j] = custom, base, system_status, server.ident.autopilot
                if self._api_slots[i] >= 0 and not self._others[i][0].closed:
                    beats.append(j)
        rows_all = np.array(batch, dtype=np.int64)
        parts_all = np.array([plan[1] for plan in plans], dtype=np.int64)
        first_all = np.array(first, dtype=np.int64)
        msgs_all = np.array(msgs, dtype=np.int64)
        counts_all = np.diff(first_all)  # each vehicle's number of due messages
        usec = int(round((f.k - 1) * f.dt * 1e6))  # Snapshot.time_usec of this period's sample
        need = wirespec.MAX_FRAME_BYTES * len(msgs)
        if self._out.shape[0] < need:
            self._out = np.empty(2 * need, dtype=np.uint8)
        arrays = (f.record["est"], f.current.acc_cmd, f.previous.x, f.record["truth_acc"], f.current.P,
                  self._homes[0], self._homes[1], self._homes[2], wirespec.TABLE, wirespec.SPEC, usec // 1000, usec)
        writes = []
        saved = []

        def frame(table, rows, firsts, sel, parts, stat, slots):
            saved.append((table, table.seq.copy(), table.packets.copy(), table.sent_bytes.copy()))
            ends = np.empty(rows.shape[0], dtype=np.int64)
            n = wirespec.fleet_frames_into(rows, firsts, sel, parts, stat, *arrays, slots, table.seq, table.packets,
                                           table.sent_bytes, table.sysid, table.compid, self._out, ends)
            return self._out[:n].tobytes(), ends.tolist()

        try:
            for ep, (table, slot_of) in self._slots.items():
                if ep.closed:
                    continue
                slots = slot_of[rows_all]
                on = slots >= 0
                if on.all():
                    rows, parts, firsts, sel, stat = rows_all, parts_all, first_all, msgs_all, status
                else:  # with several networks, a shared endpoint carries only some of the vehicles
                    if not on.any():
                        continue
                    slots, rows, parts, stat = slots[on], rows_all[on], parts_all[on], status[on]
                    firsts = np.concatenate(([0], np.cumsum(counts_all[on])))
                    sel = msgs_all[np.repeat(on, counts_all)]  # those vehicles' runs of messages, in order
                data, ends = frame(table, rows, firsts, sel, parts, stat, slots)
                writes.append((ep, data, ends))
            if beats:
                rows = rows_all[beats]
                data, ends = frame(self._api_table, rows, np.arange(len(beats) + 1, dtype=np.int64),
                                   np.full(len(beats), wirespec.FLEET_INDEX["HEARTBEAT"], dtype=np.int64),
                                   np.zeros(len(beats), dtype=np.int64), status[beats], self._api_slots[rows])
                writes.append(([self._others[i][0] for i in rows.tolist()], data, ends))
        except Exception:  # noqa: BLE001 - the fleet flies on with each vehicle's own framing
            log.exception("the fleet's compiled framing failed; each vehicle frames its own streams from now on")
            for table, seq, packets, sent_bytes in saved:
                table.seq[:], table.packets[:], table.sent_bytes[:] = seq, packets, sent_bytes
            self.batching = False
            return False
        self.batched[rows_all] += 1
        for eps, data, ends in writes:
            if not isinstance(eps, list):  # one shared endpoint: every run goes into its datagrams
                if isinstance(eps, UdpEndpoint):
                    eps.write_frames(data, ends)
                    continue
                eps = [eps] * len(ends)
            start = 0
            for ep, end in zip(eps, ends):
                ep.write(data[start:end])
                start = end
        return True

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


def _api_slots(others: list[tuple[Endpoint, ...]]) -> tuple[ChannelTable | None, np.ndarray]:
    """The table of the vehicles' API ports and each vehicle's slot in it (-1: its other endpoints
    are not one API port whose counters are in that table: its HEARTBEATs go through its Server)."""
    tables = {id(eps[0].mav._table): eps[0].mav._table for eps in others
              if len(eps) == 1 and isinstance(eps[0].mav, _ChannelMAV)}
    table = next(iter(tables.values())) if len(tables) == 1 else None
    slots = np.full(len(others), -1, dtype=np.int64)
    for i, eps in enumerate(others):
        if table is not None and len(eps) == 1 and isinstance(eps[0].mav, _ChannelMAV) and eps[0].mav._table is table:
            slots[i] = eps[0].mav._slot
    return table, slots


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
        api_table = ChannelTable(len(idents))
        for i, ident in enumerate(idents):
            api = UdpEndpoint((target_host, api_base + i * protocol.FLEET_API_PORT_STEP), 0, ident.sysid,
                              ident.compid, clock=clock)
            api.mav = _ChannelMAV(api, api_table, ident.sysid, ident.compid)  # its counters in the fleet's arrays
            api.quiet = True
            apis.append(api)
            opened.append(api)
    except LinkError:
        for ep in opened:
            ep.close()
        raise
    servers = []
    for k, eps in enumerate(shared_by_network):
        for ep in eps:
            channel_table(ep, len(idents[k * size:(k + 1) * size]))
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
