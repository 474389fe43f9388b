"""A short soak of a fleet over two networks (issue 19's hour-long soak, kept short for the suite):
a simulated minute (FLEET_SOAK_SIM_S in the environment for longer, e.g. 120) of `sitl-quad
--count 300 --network-size 150 --streams fleet --lockstep` with a live listener on each network's
port (reading everything, sending a GCS HEARTBEAT every simulated second): no error line on
stderr, every vehicle still heard at the end, each system id once per network. Two simulated
minutes took 66 s of wall time on this 2-core machine when it was quiet and over 130 s when
it was shared (2026-12-18), so the suite runs one minute: 33 to 95 s."""

from __future__ import annotations

import os
import socket
import subprocess

from fleet_client import free_port_run
from vehicle_client import GCS_COMPID, GCS_SYSID, REPO, child_env, mavlink, sitl_command

VEHICLES = 300
NETWORK_SIZE = 150
SIM_S = float(os.environ.get("FLEET_SOAK_SIM_S", "60"))
DT_S = 0.02
STEP = 50
"""Periods per `step` line: one simulated second, then the listeners drain their sockets."""
TAIL_S = 2.0
"""The last this many simulated seconds are parsed (the earlier datagrams are read and counted)."""


def _listener() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 * 1024 * 1024)
    return s


def _drain(sock: socket.socket) -> tuple[list[bytes], tuple | None]:
    got, addr = [], None
    while True:
        try:
            data, addr = sock.recvfrom(65535)
        except BlockingIOError:
            return got, addr
        got.append(data)


def test_300_vehicles_over_two_networks_for_a_simulated_minute():
    listeners = [_listener(), _listener()]
    api_base, api_socks = free_port_run(VEHICLES)
    ports = [s.getsockname()[1] for s in listeners]
    cmd = sitl_command() + ["--count", str(VEHICLES), "--network-size", str(NETWORK_SIZE), "--streams", "fleet",
                            "--udp", ",".join(map(str, ports)), "--api-port-base", str(api_base), "--lockstep"]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO, env=child_env())
    try:
        listing = []
        while (line := proc.stdout.readline()) and line.strip() != "ready":
            listing.append(line.strip())
        assert line.strip() == "ready", (listing, proc.stderr.read() if proc.poll() is not None else "")
        gcs = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        peers: list[tuple | None] = [None, None]
        datagrams, tail = [0, 0], [[], []]
        k, steps = 0, int(round(SIM_S / DT_S))
        while k < steps:
            proc.stdin.write(f"step {STEP}\n")
            proc.stdin.flush()
            answer = proc.stdout.readline()
            assert answer.startswith("stepped "), (answer, proc.stderr.read() if proc.poll() is not None else "")
            k += STEP
            for i, sock in enumerate(listeners):
                got, addr = _drain(sock)
                peers[i] = addr or peers[i]
                datagrams[i] += len(got)
                if k * DT_S > SIM_S - TAIL_S:
                    tail[i] += got
                if peers[i] is not None:
                    sock.sendto(gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                                .pack(gcs), peers[i])
        assert answer.strip() == f"stepped {steps} t={steps * DT_S:.6f}"
        proc.stdin.write("quit\n")
        proc.stdin.flush()
        assert proc.wait(timeout=30) == 0
        stderr = proc.stderr.read().splitlines()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        for s in listeners + api_socks:
            s.close()
    bad = [line for line in stderr if " ERROR" in line or " CRITICAL" in line or "Traceback" in line]
    assert not bad, bad[:10]
    for i in (0, 1):
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        seqs: dict[int, list[int]] = {}
        for data in tail[i]:
            for msg in parser.parse_buffer(data) or []:
                assert msg.get_type() != "BAD_DATA", msg
                seqs.setdefault(msg.get_srcSystem(), []).append(msg.get_seq())
        assert set(seqs) == set(range(1, NETWORK_SIZE + 1)), \
            f"network {i}: not heard in the last {TAIL_S} s: {sorted(set(range(1, NETWORK_SIZE + 1)) - set(seqs))}"
        for sysid, s in seqs.items():
            assert {(b - a) % 256 for a, b in zip(s, s[1:])} <= {1}, f"network {i} system {sysid}: two numberings"
        assert datagrams[i] > SIM_S  # the listener read the whole run, not only the tail
