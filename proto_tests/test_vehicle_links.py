"""Links that stay up, against the real sitl-quad in lock-step: a TCP client that never reads is
dropped (one log line) while another TCP client and the UDP ground station keep receiving whole
frames in order; a crowd of UDP senders cannot starve a new one; the command line refuses an
instance or a port shift that would leave the system-id or port range."""

from __future__ import annotations

import select
import socket
import time

import pytest

from vehicle_client import GCS_COMPID, GCS_SYSID, drain_socket, free_port, mavlink, run_cli

DROP_LINE = "not reading"
MAX_STEPS = 4000
"""Periods (80 s sim at T = 0.02 s) within which the client that never reads must be dropped."""


class TcpReader:
    """A TCP ground station that reads everything the vehicle sends, with one stream parser."""

    def __init__(self, port: int, rcvbuf: int | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if rcvbuf is not None:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)  # a small window
        self.sock.connect(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.msgs: list = []
        self.eof = False

    def read(self, timeout: float = 0.0) -> None:
        """Everything waiting now (after waiting up to `timeout` s for the first bytes)."""
        if timeout > 0.0:
            select.select([self.sock], [], [], timeout)
        while not self.eof:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                return
            except ConnectionResetError:
                data = b""
            if not data:
                self.eof = True
                return
            self.msgs.extend(self.parser.parse_buffer(data) or [])

    def close(self) -> None:
        self.sock.close()


def assert_whole_frames_in_order(msgs: list, who: str) -> None:
    bad = [m for m in msgs if m.get_type() == "BAD_DATA"]
    assert not bad, f"{who}: {len(bad)} broken frames, first {bad[0]}"
    seqs = [m.get_seq() for m in msgs]
    gaps = [(i, a, b) for i, (a, b) in enumerate(zip(seqs, seqs[1:])) if b != (a + 1) % 256]
    assert not gaps, f"{who}: sequence numbers jump (frames lost or cut) at {gaps[:3]}"


def test_tcp_client_that_never_reads_is_dropped_and_the_other_keeps_receiving_heartbeats(start_vehicle):
    port = free_port(socket.SOCK_STREAM)
    v = start_vehicle("--tcp", str(port))
    stalled = TcpReader(port, rcvbuf=4096)  # connects and never reads
    reader = TcpReader(port)
    try:
        v.step(1)  # the vehicle accepts both
        wall0 = time.monotonic()
        steps = 0
        while not any(DROP_LINE in line for line in v.stderr_all) and steps < MAX_STEPS:
            v.step(10)
            reader.read()
            steps += 10
        wall = time.monotonic() - wall0
        drops = [line for line in v.stderr_all if DROP_LINE in line]
        assert len(drops) == 1, f"after {steps} periods ({wall:.1f} s wall), drop lines: {drops}; " \
                                f"stderr:\n{v.stderr_tail()}"
        assert "127.0.0.1:%d" % stalled.sock.getsockname()[1] in drops[0], drops[0]
        k_drop = v.k
        v.step(150)  # 3 s more: the vehicle carries on for everyone else
        reader.read(timeout=0.5)
        reader.read()
        assert v.alive()
        assert_whole_frames_in_order(reader.msgs, "the reading TCP client")
        heartbeats = [m for m in reader.msgs if m.get_type() == "HEARTBEAT"]
        sim_s = v.t
        assert len(heartbeats) >= sim_s - 2, f"{len(heartbeats)} heartbeats over TCP in {sim_s:.1f} s sim"
        assert all(m.get_srcSystem() == 1 for m in heartbeats)
        udp_heartbeats = [r for r in v.of_type("HEARTBEAT") if r.k > k_drop]
        assert len(udp_heartbeats) >= 2, "the UDP ground station stopped receiving after the drop"
        # the dropped client finds its connection closed once it reads what it was sent
        deadline = time.monotonic() + 5.0
        while not stalled.eof and time.monotonic() < deadline:
            stalled.read(timeout=0.05)
        assert stalled.eof, "the client that never read is still connected"
        assert not [m for m in stalled.msgs if m.get_type() == "BAD_DATA"]
    finally:
        stalled.close()
        reader.close()


def gcs_heartbeat_frame(mav) -> bytes:
    return mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                mavlink.MAV_STATE_ACTIVE).pack(mav)


def test_300_udp_senders_do_not_starve_a_new_one(start_vehicle):
    v = start_vehicle()
    crowd: list[socket.socket] = []
    mav = mavlink.MAVLink(None, GCS_SYSID, GCS_COMPID)
    try:
        for _ in range(300):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            crowd.append(s)
        for i in range(0, 300, 50):  # a step between batches: the vehicle's socket buffer holds them all
            for s in crowd[i:i + 50]:
                s.sendto(gcs_heartbeat_frame(mav), v.vehicle_addr)
            v.step(1)
        newcomer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        newcomer.bind(("127.0.0.1", 0))
        newcomer.setblocking(False)
        crowd.append(newcomer)
        request = mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                          mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        newcomer.sendto(request.pack(mav), v.vehicle_addr)
        v.step(60)
        got = drain_socket(newcomer, mavlink.MAVLink(None))
        types = {m.get_type() for m in got}
        assert "COMMAND_ACK" in types and "AUTOPILOT_VERSION" in types, \
            f"the 301st sender got no answer (types {sorted(types)})"
        assert "HEARTBEAT" in types, "the 301st sender gets no streams"
        assert v.of_type("HEARTBEAT", since_k=v.k - 60), "the configured ground station stopped receiving"
    finally:
        for s in crowd:
            s.close()


RANGE_ERRORS = [
    (["--instance", "254"], "--instance", "[0, 253]"),
    (["--tcp", "65535", "--instance", "1"], "--tcp", "[1, 65534]"),
    (["--udp", "65530", "--instance", "6"], "--udp", "[1, 65529]"),
    (["--udp", "14550:65535", "--instance", "1"], "--udp", "[1, 65534]"),
]


@pytest.mark.parametrize("args,flag,allowed", RANGE_ERRORS, ids=[" ".join(a) for a, _, _ in RANGE_ERRORS])
def test_instance_and_port_shift_out_of_range_are_usage_errors(args, flag, allowed):
    proc = run_cli(["--lockstep"] + args)
    assert proc.returncode == 2, f"exit {proc.returncode}; stderr:\n{proc.stderr}"
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert lines[0].startswith("usage: sitl-quad"), proc.stderr
    (error,) = [ln for ln in lines if ln.startswith("sitl-quad: error: ")]
    assert flag in error and allowed in error, f"want {flag} and {allowed} named: {error!r}"


def test_the_highest_instance_is_system_254(start_vehicle):
    v = start_vehicle("--instance", "253", port_shift=253)
    hb = v.until(lambda m: m.get_type() == "HEARTBEAT", 2.0, "HEARTBEAT").msg
    assert hb.get_srcSystem() == 254
    assert v.vehicle_addr is not None and any(link[2][1] == v.gcs_port for link in v.links if link[0] == "udp")


def test_realtime_tcp_client_that_never_reads_does_not_hold_up_the_others(start_vehicle):
    """The paced loop at --speed 10: the stalled client is dropped within the wall-clock budget while
    the reading client's heartbeats keep pace with simulated time."""
    port = free_port(socket.SOCK_STREAM)
    v = start_vehicle("--tcp", str(port), "--speed", "10", lockstep=False)
    stalled = TcpReader(port, rcvbuf=4096)
    reader = TcpReader(port)
    try:
        deadline = time.monotonic() + 30.0
        while not any(DROP_LINE in line for line in v.stderr_all) and time.monotonic() < deadline:
            reader.read(timeout=0.05)
            v.drain()
        assert any(DROP_LINE in line for line in v.stderr_all), \
            f"not dropped within 30 s wall; stderr:\n{v.stderr_tail()}"
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            reader.read(timeout=0.05)
        assert_whole_frames_in_order(reader.msgs, "the reading TCP client")
        sim_s = max(m.time_usec for m in reader.msgs if m.get_type() == "HIL_STATE_QUATERNION") / 1e6
        heartbeats = [m for m in reader.msgs if m.get_type() == "HEARTBEAT"]
        assert sim_s > 15.0 and len(heartbeats) >= sim_s - 3, \
            f"{len(heartbeats)} heartbeats over TCP in {sim_s:.1f} s sim"
    finally:
        stalled.close()
        reader.close()
