"""The fleet's batched framing (FleetServer._frame_batch) against each vehicle's own Server:
two twin fleets on real loopback sockets, one framing in batches, the other vehicle by vehicle,
send every vehicle the same frames, byte for byte, with the same sequence numbers."""

import math
import socket

import numpy as np
import pytest

from sitl import params
from sitl.flight.vehicle import fleet_of
from sitl.mav import protocol
from sitl.mav.context import Identity
from sitl.mav.fleetserver import FleetServer, grid_homes, open_fleet, vehicle_link
from sitl.mav.link import UdpEndpoint
from sitl.mav.mavlink import mavlink
from sitl.mav.scheduler import StreamScheduler
from sitl.mav.server import Server, home_from_text

M = mavlink
HOME = home_from_text("47.397742,8.545594,488.0")
N = 8
PERIODS = 400
COMMANDED = (0, 3, 6, 7)
"""The vehicles the ground station commands over the wire (network 0 in the two-network fleet)."""


def _listener(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    try:
        s.bind(("127.0.0.1", port))
    except OSError:
        s.close()
        raise
    s.setblocking(False)
    return s


def _fleet(n: int):
    p = params.with_overrides(params.defaults(), {"ground": 1})
    fleet = fleet_of([dict(p) for _ in range(n)], [np.random.default_rng(100 + i) for i in range(n)])
    homes = grid_homes(HOME, n, 5.0)
    return fleet, [Identity(1 + i, protocol.VEHICLE_COMPID, M.MAV_AUTOPILOT_PX4, homes[i]) for i in range(n)]


def _api_listeners() -> list["Gcs"]:
    """N ground stations on consecutive ports (a fleet's API ports: base + i)."""
    for base in range(47000, 60000, 97):
        out = []
        try:
            for i in range(N):
                out.append(Gcs(base + i))
        except OSError:
            for g in out:
                g.sock.close()
            continue
        return out
    raise RuntimeError("no free consecutive ports")


def _open(gcs_ports: list[int], networks: bool, api_base: int = 45000) -> FleetServer:
    """A fleet on the shared endpoints of gcs_ports: every vehicle on all of them, or (networks)
    the commanded vehicles on the first endpoint and the others on the second, as networks."""
    fleet, idents = _fleet(N)
    if not networks:
        return open_fleet(fleet, idents, [(port, 0) for port in gcs_ports], api_base, "127.0.0.1",
                          protocol.STREAM_PROFILES["fleet"])
    shared = [UdpEndpoint(("127.0.0.1", port), 0, 1, 1) for port in gcs_ports]
    apis, servers = [], []
    for i, (v, ident) in enumerate(zip(fleet.vehicles, idents)):
        api = UdpEndpoint(("127.0.0.1", 45000 + i), 0, ident.sysid, ident.compid)
        api.quiet = True
        apis.append(api)
        k = 0 if i in COMMANDED else 1
        link = vehicle_link([shared[k]], api, ident.sysid, ident.compid)
        schedule = StreamScheduler(protocol.STREAM_PROFILES["fleet"], phase_s=(i % 50) * fleet.dt)
        servers.append(Server(v, link, ident, schedule))
    return FleetServer(fleet, servers, shared, apis)


def _frames(data: bytes) -> list[bytes]:
    """The MAVLink 2 frames of one datagram (unsigned: 12 bytes around the payload)."""
    out, i = [], 0
    while i < len(data):
        assert data[i] == 253
        end = i + 12 + data[i + 1]
        out.append(data[i:end])
        i = end
    assert i == len(data)
    return out


def _msg_id(frame: bytes) -> int:
    return frame[7] | frame[8] << 8 | frame[9] << 16


class Gcs:
    """A ground station on one real UDP socket: reads every datagram, sends to a fleet's socket."""

    def __init__(self, port: int = 0):
        self.sock = _listener(port)
        self.port = self.sock.getsockname()[1]
        self.mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.by_sysid: dict[int, list[bytes]] = {}
        self.datagrams = 0

    def read(self) -> None:
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return
            assert len(data) <= 1400
            self.datagrams += 1
            for frame in _frames(data):
                self.by_sysid.setdefault(frame[5], []).append(frame)

    def send(self, msg, port: int) -> None:
        self.mav.seq = 0
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", port))


def _speak(k: int, fleet_server: FleetServer, api: list["Gcs"]) -> None:
    """A client speaks to vehicle 1's API port (from then on it streams there: its own Server's path)."""
    if k == 50:
        api[1].send(api[1].mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),
                    fleet_server.apis[1].local[1])


def _script(k: int, fleet_server: FleetServer, gcs: Gcs, port: int, broadcast: bool) -> None:
    """The same commands for both twins: hovering, on the ground, a mission, stream rates changed."""
    vs = fleet_server.fleet.vehicles
    mav = gcs.mav
    if k == 3:
        for i in (0, 1, 5, 6):
            vs[i].arm()
            vs[i].takeoff(2.0)
    if k == 5 and broadcast:  # a HEARTBEAT goes to every vehicle of the fleet (one network)
        gcs.send(mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0), port)
    if k == 10:
        gcs.send(mav.mission_count_encode(4, 1, 3, M.MAV_MISSION_TYPE_MISSION), port)
    if k in (12, 14, 16):
        seq = (k - 12) // 2
        lat, lon = frames_offset(seq)
        gcs.send(mav.mission_item_int_encode(4, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                             int(seq == 0), 1, 0.0, 0.5, 0.0, math.nan, lat, lon, 3.0), port)
    if k == 20:
        vs[3].arm()
        gcs.send(mav.command_long_encode(4, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0), port)
    if k == 30:  # vehicle 6: a faster ATTITUDE and ODOMETRY on (still compiled); vehicle 7: VFR_HUD on (not)
        for msg_id, interval_us in ((M.MAVLINK_MSG_ID_ATTITUDE, 40000), (M.MAVLINK_MSG_ID_ODOMETRY, 100000),
                                    (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 200000)):
            gcs.send(mav.command_long_encode(7, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us,
                                             0, 0, 0, 0, 0), port)
        gcs.send(mav.command_long_encode(8, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_VFR_HUD, 250000,
                                         0, 0, 0, 0, 0), port)
    if k == 200:
        gcs.send(mav.command_long_encode(7, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_SIM_STATE, -1,
                                         0, 0, 0, 0, 0), port)


def frames_offset(seq: int) -> tuple[int, int]:
    """A small square north-east of vehicle 4's home (lat, lon in 1e-7 deg)."""
    lat, lon = HOME[0] + 0.00004 * (seq in (1, 2)), HOME[1] + 0.00006 * (seq in (0, 1))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


@pytest.mark.parametrize("networks", [False, True], ids=["every-vehicle-on-two-sockets", "two-networks"])
def test_the_batch_writes_the_bytes_of_each_vehicles_server(networks):
    gcs_batched, gcs_single = [Gcs(), Gcs()], [Gcs(), Gcs()]
    api_batched, api_single = _api_listeners(), _api_listeners()  # the API ports' quiet HEARTBEATs
    batched = _open([g.port for g in gcs_batched], networks, api_batched[0].port)
    single = _open([g.port for g in gcs_single], networks, api_single[0].port)
    single.batching = False
    try:
        for k in range(PERIODS):
            for fs, gcs in ((batched, gcs_batched), (single, gcs_single)):
                for ep, g in zip(fs.shared, gcs):
                    if networks and ep is fs.shared[1]:
                        continue  # the commands go to network 0's vehicles (COMMANDED)
                    _script(k, fs, g, ep.local[1], not networks)
            if not networks:
                _speak(k, batched, api_batched)
                _speak(k, single, api_single)
            for fs in (batched, single):
                fs.period()
            for g in gcs_batched + gcs_single + api_batched + api_single:
                g.read()
        for g in gcs_batched + gcs_single + api_batched + api_single:
            g.read()
        vs = batched.fleet.vehicles
        assert vs[3].mode.name == "MISSION" and vs[3].state.x[2] > 1.0
        assert vs[0].state.x[2] > 1.5 and not vs[2].armed
        assert batched.servers[6].schedule.rates_hz["ATTITUDE"] == 25.0
        assert batched.servers[7].schedule.rates_hz["VFR_HUD"] == 4.0
        for gb, gs in zip(gcs_batched, gcs_single):
            assert gb.by_sysid.keys() == gs.by_sysid.keys() != set()
            for sysid in gs.by_sysid:
                assert gb.by_sysid[sysid] == gs.by_sysid[sysid], sysid
            kinds = {_msg_id(frame) for frames in gs.by_sysid.values() for frame in frames}
            assert {M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SIM_STATE} <= kinds
        if not networks:
            for i, (gb, gs) in enumerate(zip(api_batched, api_single)):
                assert gb.by_sysid == gs.by_sysid
                kinds = {_msg_id(f) for frames in gs.by_sysid.values() for f in frames}
                if i == 1:  # spoken to: everything it streams
                    assert {M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_ATTITUDE} <= kinds
                else:  # quiet: HEARTBEAT only
                    assert kinds == {M.MAVLINK_MSG_ID_HEARTBEAT}
                    assert len(gs.by_sysid[next(iter(gs.by_sysid))]) >= PERIODS // 50 - 1
            assert M.MAVLINK_MSG_ID_ODOMETRY in {_msg_id(f) for f in gcs_single[0].by_sysid[7]}
            assert M.MAVLINK_MSG_ID_VFR_HUD in {_msg_id(f) for f in gcs_single[0].by_sysid[8]}
            assert M.MAVLINK_MSG_ID_MISSION_CURRENT in {_msg_id(f) for f in gcs_single[0].by_sysid[4]}
        assert single.batched.sum() == 0
        assert (batched.batched > 0).all(), batched.batched  # every vehicle, in every state, was batched
        assert batched.batched[6] > 0 and batched.batched[7] < batched.batched[0]
        for fs in (batched, single):  # the counters are pymavlink's on every channel
            for server in fs.servers:
                for ch in server.link.endpoints[:-1]:
                    assert ch.mav.seq == ch.mav.total_packets_sent % 256
    finally:
        for fs in (batched, single):
            fs.close()
        for g in gcs_batched + gcs_single + api_batched + api_single:
            g.sock.close()
