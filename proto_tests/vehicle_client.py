"""A raw-pymavlink ground station that starts the real `sitl-quad` and talks to it over loopback.

Only `sitl.mav.protocol` (wire constants) and `sitl.params` (the parameter table) are imported
from the vehicle's package; everything else is observed on the wire.

Two ways of running the vehicle:

- lock-step (`lockstep=True`): the vehicle advances only on `step N` lines written to its stdin.
  `Vehicle.step(n)` writes the line, reads the `stepped K t=SECONDS` answer and then drains the
  UDP socket, so every message received is stamped with the step count and sim time after which
  it was read. Sending a message before a step is deterministic (a loopback sendto has landed in
  the vehicle's socket buffer when it returns).
- real time (`lockstep=False`, usually with `--speed`): `Vehicle.wait_for` polls the socket with
  short timeouts until a wall-clock deadline.

`Vehicle.until(...)` works in both: its timeout is sim seconds in lock-step, wall seconds otherwise.
"""

from __future__ import annotations

import math
import os
import queue
import re
import select
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set first)

from sitl.mav import protocol  # noqa: E402

mavlink = mavutil.mavlink

REPO = Path(__file__).resolve().parents[1]
EARTH_RADIUS_M = 6378137.0
GCS_SYSID = 255
GCS_COMPID = 190

MODE_OFFBOARD = protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_OFFBOARD)
MODE_HOLD = protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_LOITER)
MODE_TAKEOFF = protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_TAKEOFF)
MODE_LAND = protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_LAND)
MODE_RTL = protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_AUTO, protocol.PX4_AUTO_SUB_RTL)

# SET_POSITION_TARGET_LOCAL_NED type masks as MAVSDK sends them (yaw and yaw rate ignored).
MASK_POSITION = 0x0DF8  # 3576
MASK_VELOCITY = 0x0DC7  # 3527
MASK_POS_VEL = 0x0DC0  # 3520

STREAMED = tuple(protocol.DEFAULT_STREAM_RATES_HZ)
MSG_IDS = {
    name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in STREAMED
}

STEPPED_RE = re.compile(r"^stepped (\d+) t=([-+0-9.eEinfa]+)\s*$")
LINK_UDP_RE = re.compile(r"^link udp ([\d.]+):(\d+) -> ([\w.\-]+):(\d+)\s*$")
LINK_TCP_RE = re.compile(r"^link tcp listening ([\d.]+):(\d+)\s*$")


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port that was free a moment ago (bind to 0, read it back, close)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sitl_command() -> list[str]:
    """How to start the vehicle: the venv's console script if present, else `python -m sitl.cli`."""
    script = Path(sys.executable).with_name("sitl-quad")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "sitl.cli"]


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["OPENBLAS_NUM_THREADS"] = "1"
    env["PYTHONUNBUFFERED"] = "1"
    env.pop("MAVLINK20", None)  # the vehicle must choose MAVLink 2 by itself
    env.pop("MAVLINK_DIALECT", None)
    return env


def run_cli(args: list[str], timeout: float = 30.0, stdin_text: str = "quit\n") -> subprocess.CompletedProcess:
    """Run sitl-quad to completion (for the bad-flag tests)."""
    return subprocess.run(sitl_command() + list(args), input=stdin_text, capture_output=True, text=True,
                          timeout=timeout, cwd=REPO, env=child_env())


def drain_socket(sock: socket.socket, parser) -> list:
    """Every message waiting on a non-blocking UDP socket now, parsed with `parser` (a pymavlink
    MAVLink object: its dialect decides what it decodes)."""
    got: list = []
    while True:
        try:
            data = sock.recv(65535)
        except BlockingIOError:
            return got
        got.extend(parser.parse_buffer(data) or [])


def ned_from_geodetic(lat_deg: float, lon_deg: float, alt_m: float,
                      home: tuple[float, float, float]) -> tuple[float, float, float]:
    """Flat-earth NED (m) of a geodetic point about home (lat0_deg, lon0_deg, alt0_m), R = 6378137."""
    lat0, lon0, alt0 = home
    north = math.radians(lat_deg - lat0) * EARTH_RADIUS_M
    east = math.radians(lon_deg - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return north, east, -(alt_m - alt0)


def geodetic_from_ned(north: float, east: float, down: float,
                      home: tuple[float, float, float]) -> tuple[float, float, float]:
    lat0, lon0, alt0 = home
    lat = lat0 + math.degrees(north / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - down


def f32(x: float) -> float:
    """x rounded to float32, as a PARAM_VALUE carries it."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def param_wire(name: str, value: float) -> tuple[float, int]:
    """(float field, param_type) of a PARAM_SET as PX4's clients send it: a declared integer
    parameter with a whole value goes bytewise as INT32, anything else as REAL32."""
    from sitl import params as sp

    decl = sp.BY_MAV_NAME.get(name)
    if decl is not None and decl.integer and math.isfinite(value) and float(value).is_integer() \
            and -2 ** 31 <= value < 2 ** 31:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], mavlink.MAV_PARAM_TYPE_INT32
    return float(value), mavlink.MAV_PARAM_TYPE_REAL32


def param_number(pv) -> float:
    """The value a PARAM_VALUE carries: INT32 bytewise (PX4), REAL32 as it is."""
    if pv.param_type == mavlink.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", pv.param_value))[0])
    return pv.param_value


def mode_name(custom_mode: int) -> str:
    return protocol.PX4_MODE_NAMES.get(custom_mode, f"custom_mode=0x{custom_mode:08x}")


class VehicleDied(AssertionError):
    pass


@dataclass
class Received:
    """One message as received: after `k` periods, at sim time `t` (lock-step) / wall time `wall`."""

    k: int
    t: float
    wall: float
    msg: Any

    @property
    def type(self) -> str:
        return self.msg.get_type()


@dataclass
class Periodic:
    period: float  # periods (lock-step) or wall seconds (real time)
    fn: Callable[[], None]
    next_due: float = 0.0
    active: bool = True


class Vehicle:
    """One running sitl-quad and the GCS socket that talks to it."""

    def __init__(self, args: Iterable[str] = (), *, lockstep: bool = True, gcs_port: int | None = None,
                 bind_gcs: bool = True, extra_udp: int = 0, start_timeout: float = 30.0,
                 dt: float = 0.02, record_raw: bool = False, port_shift: int = 0,
                 local_port: int | None = None, cwd: Path | None = None, env: dict[str, str] | None = None):
        self.lockstep = lockstep
        self.dt = dt
        self.args = list(args)
        self.proc: subprocess.Popen | None = None
        self.conn = None
        self.extra_conns: list = []
        self.stdout_lines: "queue.Queue[str]" = queue.Queue()
        self.stdout_all: list[str] = []
        self.stderr_all: list[str] = []
        self.links: list[tuple] = []
        self.k = 0
        self.t = 0.0
        self.log: list[Received] = []
        self.raw: list[tuple[int, bytes]] = []
        self.record_raw = record_raw
        self.last: dict[str, Any] = {}
        self.statustexts: list[Received] = []
        self.periodic: list[Periodic] = []
        self.vehicle_addr: tuple[str, int] | None = None
        self._threads: list[threading.Thread] = []
        self.gcs_port = gcs_port if gcs_port is not None else free_port()
        if bind_gcs:
            self.conn = self._open_gcs(self.gcs_port)
        ports = [self.gcs_port]
        for _ in range(extra_udp):
            p = free_port()
            self.extra_conns.append(self._open_gcs(p))
            ports.append(p)
        self.udp_ports = ports
        cmd = sitl_command()
        for i, p in enumerate(ports):
            arg = str(p - port_shift)  # --instance N adds N to every port
            if i == 0 and local_port is not None:
                arg += f":{local_port}"
            cmd += ["--udp", arg]
        if lockstep:
            cmd.append("--lockstep")
        cmd += self.args
        self.cmd = cmd
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, bufsize=1, cwd=cwd or REPO, env={**child_env(), **(env or {})})
        self._reader(self.proc.stdout, self._on_stdout)
        self._reader(self.proc.stderr, self.stderr_all.append)
        try:
            self._wait_ready(start_timeout)
        except BaseException:
            self.close()
            raise

    # --- process plumbing -----------------------------------------------------------------------
    def _open_gcs(self, port: int):
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=GCS_SYSID,
                                          source_component=GCS_COMPID)
        conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        return conn

    def _reader(self, stream, sink):
        def run():
            for line in stream:
                sink(line.rstrip("\n"))
        th = threading.Thread(target=run, daemon=True)
        th.start()
        self._threads.append(th)

    def _on_stdout(self, line: str):
        self.stdout_all.append(line)
        self.stdout_lines.put(line)

    def stderr_tail(self, n: int = 30) -> str:
        return "\n".join(self.stderr_all[-n:])

    def _next_stdout(self, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self.stdout_lines.get(timeout=0.05)
            except queue.Empty:
                if self.proc.poll() is not None and self.stdout_lines.empty():
                    time.sleep(0.05)  # let the reader threads finish
                    if self.stdout_lines.empty():
                        raise VehicleDied(f"sitl-quad exited with {self.proc.returncode}; "
                                          f"stderr:\n{self.stderr_tail()}")
                if time.monotonic() > deadline:
                    raise TimeoutError(f"no line on sitl-quad's stdout within {timeout} s; "
                                       f"stdout so far {self.stdout_all[-5:]}; stderr:\n{self.stderr_tail()}")

    def _wait_ready(self, timeout: float):
        deadline = time.monotonic() + timeout
        while True:
            line = self._next_stdout(max(0.1, deadline - time.monotonic()))
            if line.strip() == "ready":
                break
            m = LINK_UDP_RE.match(line.strip())
            if m:
                self.links.append(("udp", (m.group(1), int(m.group(2))), (m.group(3), int(m.group(4)))))
                continue
            m = LINK_TCP_RE.match(line.strip())
            if m:
                self.links.append(("tcp", (m.group(1), int(m.group(2)))))
                continue
        for link in self.links:
            if link[0] == "udp" and link[2][1] == self.gcs_port:
                host, port = link[1]
                self.vehicle_addr = ("127.0.0.1" if host in ("0.0.0.0", "") else host, port)
        if self.conn is not None and self.vehicle_addr is not None:
            # the udpin connection sends to every address it has heard from: pin it to the vehicle
            self.conn.clients.add(self.vehicle_addr)
            self.conn.clients_last_alive[self.vehicle_addr] = time.time()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self):
        """Stop the vehicle (quit, then kill by PID) and close the sockets. Safe to call twice."""
        if self.proc is not None and self.proc.poll() is None:
            try:
                if self.lockstep:
                    self.proc.stdin.write("quit\n")
                    self.proc.stdin.flush()
                    self.proc.wait(timeout=3)
            except (BrokenPipeError, OSError, subprocess.TimeoutExpired, ValueError):
                pass
            if self.proc.poll() is None:
                self.proc.kill()
                try:
                    self.proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    pass
        if self.proc is not None:
            for s in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
                try:
                    s.close()
                except Exception:
                    pass
        for c in [self.conn] + self.extra_conns:
            if c is not None:
                try:
                    c.close()
                except Exception:
                    pass
        self.conn = None
        self.extra_conns = []

    # --- receiving ------------------------------------------------------------------------------
    def _recv_datagram(self, conn) -> bytes:
        try:
            data, addr = conn.port.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return b""
        except ConnectionRefusedError:
            return b""
        return data

    def drain(self, conn=None) -> list[Received]:
        """Everything waiting on the GCS socket now, parsed, stamped and recorded."""
        conn = conn or self.conn
        got = []
        while True:
            data = self._recv_datagram(conn)
            if not data:
                break
            if self.record_raw and conn is self.conn:
                self.raw.append((self.k, data))
            msgs = conn.mav.parse_buffer(data) or []
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    raise AssertionError(f"the vehicle sent a frame pymavlink cannot parse: {msg}")
                r = Received(self.k, self.t, time.monotonic(), msg)
                got.append(r)
                if conn is self.conn:
                    self.log.append(r)
                    self.last[msg.get_type()] = msg
                    if msg.get_type() == "STATUSTEXT":
                        self.statustexts.append(r)
        return got

    # --- sending --------------------------------------------------------------------------------
    def send(self, msg):
        """Encode with the GCS's MAVLink 2 encoder (sysid 255, compid 190) and send to the vehicle."""
        buf = msg.pack(self.conn.mav)
        self.conn.mav.seq = (self.conn.mav.seq + 1) % 256
        self.conn.mav.total_packets_sent += 1
        self.conn.mav.total_bytes_sent += len(buf)
        self.send_raw(buf)

    def send_raw(self, data: bytes):
        assert self.vehicle_addr is not None, f"no udp link line naming port {self.gcs_port}: {self.links}"
        self.conn.port.sendto(data, self.vehicle_addr)

    @property
    def mav(self):
        return self.conn.mav

    # --- advancing time -------------------------------------------------------------------------
    def _run_periodic_lockstep(self):
        for p in self.periodic:
            if p.active and self.k >= p.next_due:
                p.fn()
                p.next_due = self.k + p.period

    def _run_periodic_realtime(self):
        now = time.monotonic()
        for p in self.periodic:
            if p.active and now >= p.next_due:
                p.fn()
                p.next_due = now + p.period

    def every(self, period: float, fn: Callable[[], None]) -> Periodic:
        """Call fn every `period` control periods (lock-step) or wall seconds (real time)."""
        p = Periodic(period, fn, next_due=self.k if self.lockstep else time.monotonic())
        self.periodic.append(p)
        return p

    def step_raw(self, n: int = 1, timeout: float = 60.0) -> tuple[int, float]:
        """Write `step n`, read the `stepped K t=` line; do not drain."""
        assert self.lockstep
        try:
            self.proc.stdin.write(f"step {n}\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError) as e:
            raise VehicleDied(f"cannot write to sitl-quad's stdin ({e}); stderr:\n{self.stderr_tail()}")
        deadline = time.monotonic() + timeout
        while True:
            line = self._next_stdout(max(0.1, deadline - time.monotonic()))
            m = STEPPED_RE.match(line.strip())
            if m:
                self.k, self.t = int(m.group(1)), float(m.group(2))
                if self.k > 0 and self.t > 0:
                    self.dt = self.t / self.k  # the control period the vehicle really runs
                return self.k, self.t

    def step(self, n: int = 1, chunk: int = 10) -> list[Received]:
        """Advance n periods (running periodic senders at their due periods), at most `chunk` periods
        per `step` line; return what arrived."""
        got: list[Received] = []
        remaining = n
        while remaining > 0:
            self._run_periodic_lockstep()
            due = [p.next_due for p in self.periodic if p.active]
            n_now = min(remaining, chunk, 10)  # keep the socket buffer far from overflowing
            if due:
                n_now = max(1, min(n_now, math.ceil(min(due) - self.k)))
            self.step_raw(n_now)
            got += self.drain()
            remaining -= n_now
        return got

    def advance(self, seconds: float, chunk: int = 10) -> list[Received]:
        """Lock-step: step for `seconds` of sim time. Real time: receive for `seconds` of wall time."""
        if self.lockstep:
            return self.step(max(1, int(round(seconds / self.dt))), chunk)
        got = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self._run_periodic_realtime()
            got += self._poll(min(0.02, max(0.0, deadline - time.monotonic())))
        return got

    def _poll(self, timeout: float) -> list[Received]:
        if self.proc.poll() is not None:
            raise VehicleDied(f"sitl-quad exited with {self.proc.returncode}; stderr:\n{self.stderr_tail()}")
        r, _, _ = select.select([self.conn.port], [], [], timeout)
        return self.drain() if r else []

    def until(self, cond: Callable[[Any], bool], timeout: float, what: str = "") -> Received:
        """The first new message m with cond(m), within `timeout` (sim s in lock-step, wall s otherwise)."""
        if self.lockstep:
            end_k = self.k + max(1, int(round(timeout / self.dt)))
            while self.k < end_k:
                for r in self.step(1):
                    if cond(r.msg):
                        return r
            raise AssertionError(f"timed out after {timeout} s sim waiting for {what or cond}; "
                                 f"last heartbeat {self.describe_heartbeat()}; "
                                 f"statustexts {self.texts()[-5:]}; stderr:\n{self.stderr_tail(10)}")
        return self.wait_for(cond, timeout, what)

    def wait_for(self, cond: Callable[[Any], bool], timeout: float, what: str = "") -> Received:
        """Real time: poll with short timeouts until cond(message) or the wall-clock deadline."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self._run_periodic_realtime()
            for r in self._poll(0.02):
                if cond(r.msg):
                    return r
        raise AssertionError(f"timed out after {timeout} s waiting for {what or cond}; "
                             f"last heartbeat {self.describe_heartbeat()}; statustexts {self.texts()[-5:]}; "
                             f"stderr:\n{self.stderr_tail(10)}")

    def until_true(self, fn: Callable[[], bool], timeout: float, what: str = "") -> None:
        """Advance until fn() (checked after each step / poll) or the timeout."""
        if fn():
            return
        if self.lockstep:
            end_k = self.k + max(1, int(round(timeout / self.dt)))
            while self.k < end_k:
                self.step(1)
                if fn():
                    return
        else:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                self._run_periodic_realtime()
                self._poll(0.02)
                if fn():
                    return
        raise AssertionError(f"timed out after {timeout} s waiting for {what or fn}; "
                             f"last heartbeat {self.describe_heartbeat()}; statustexts {self.texts()[-5:]}; "
                             f"stderr:\n{self.stderr_tail(10)}")

    def of_type(self, mtype: str, since_k: int = -1) -> list[Received]:
        return [r for r in self.log if r.type == mtype and r.k > since_k]

    def texts(self, since_k: int = -1) -> list[str]:
        return [r.msg.text for r in self.statustexts if r.k > since_k]

    # --- state shortcuts ------------------------------------------------------------------------
    def heartbeat(self, timeout: float = 3.0):
        """A fresh HEARTBEAT from the vehicle (sysid any, compid 1)."""
        return self.until(lambda m: m.get_type() == "HEARTBEAT", timeout, "HEARTBEAT").msg

    def describe_heartbeat(self) -> str:
        hb = self.last.get("HEARTBEAT")
        if hb is None:
            return "none"
        armed = bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        return f"{mode_name(hb.custom_mode)} armed={armed} base_mode={hb.base_mode}"

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def mode(self) -> int | None:
        hb = self.last.get("HEARTBEAT")
        return None if hb is None else hb.custom_mode

    def wait_heartbeat_where(self, pred: Callable[[Any], bool], timeout: float, what: str) -> Any:
        return self.until(lambda m: m.get_type() == "HEARTBEAT" and pred(m), timeout, what).msg

    def wait_mode(self, custom_mode: int, timeout: float = 5.0):
        return self.wait_heartbeat_where(lambda m: m.custom_mode == custom_mode, timeout,
                                         f"heartbeat in {mode_name(custom_mode)}")

    def wait_armed(self, armed: bool = True, timeout: float = 5.0):
        return self.wait_heartbeat_where(
            lambda m: bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) == armed, timeout,
            f"heartbeat armed={armed}")

    def position_ned(self) -> tuple[float, float, float]:
        lp = self.last["LOCAL_POSITION_NED"]
        return lp.x, lp.y, lp.z

    def home(self, timeout: float = 3.0) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m AMSL) of HOME_POSITION (requested if none received yet)."""
        hp = self.last.get("HOME_POSITION")
        if hp is None:
            self.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            hp = self.until(lambda m: m.get_type() == "HOME_POSITION", timeout, "HOME_POSITION").msg
        return hp.latitude / 1e7, hp.longitude / 1e7, hp.altitude / 1e3

    def truth_sim_state_ned(self) -> tuple[float, float, float]:
        """NED of the true position from SIM_STATE, about HOME_POSITION."""
        ss = self.last["SIM_STATE"]
        lat = ss.lat_int / 1e7 if getattr(ss, "lat_int", 0) else ss.lat
        lon = ss.lon_int / 1e7 if getattr(ss, "lon_int", 0) else ss.lon
        return ned_from_geodetic(lat, lon, ss.alt, self.home())

    def truth_hil_ned(self) -> tuple[float, float, float]:
        hs = self.last["HIL_STATE_QUATERNION"]
        return ned_from_geodetic(hs.lat / 1e7, hs.lon / 1e7, hs.alt / 1e3, self.home())

    # --- commands -------------------------------------------------------------------------------
    def command_long(self, command: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, p5=0.0, p6=0.0, p7=0.0, *,
                     target_system: int | None = None, target_component: int = 1, confirmation: int = 0):
        ts = self.sysid if target_system is None else target_system
        self.send(self.mav.command_long_encode(ts, target_component, command, confirmation,
                                               p1, p2, p3, p4, p5, p6, p7))

    def command_int(self, command: int, frame: int = mavlink.MAV_FRAME_GLOBAL, p1=0.0, p2=0.0, p3=0.0, p4=0.0,
                    x: int = 0, y: int = 0, z: float = 0.0, *, target_system: int | None = None,
                    target_component: int = 1):
        ts = self.sysid if target_system is None else target_system
        self.send(self.mav.command_int_encode(ts, target_component, frame, command, 0, 0,
                                              p1, p2, p3, p4, x, y, z))

    def wait_ack(self, command: int, timeout: float = 0.5):
        return self.until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout,
                          f"COMMAND_ACK for command {command}").msg

    def ack(self, command: int, *params, timeout: float = 0.5, **kw) -> int:
        """Send COMMAND_LONG, return the COMMAND_ACK result."""
        self.command_long(command, *params, **kw)
        return self.wait_ack(command, timeout).result

    sysid = 1

    def set_mode(self, main: int, sub: int = 0) -> int:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed() else 0)
        return self.ack(mavlink.MAV_CMD_DO_SET_MODE, base, main, sub)

    def arm(self, arm: bool = True) -> int:
        return self.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def gcs_heartbeat(self):
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                            mavlink.MAV_MODE_MANUAL_ARMED, 0, mavlink.MAV_STATE_ACTIVE))

    # --- setpoints ------------------------------------------------------------------------------
    def setpoint_msg(self, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, mask: int = MASK_POSITION,
                     frame: int = mavlink.MAV_FRAME_LOCAL_NED, target_system: int | None = None, yaw=0.0):
        ts = self.sysid if target_system is None else target_system
        return self.mav.set_position_target_local_ned_encode(
            int(self.t * 1000) & 0xFFFFFFFF, ts, 1, frame, mask, x, y, z, vx, vy, vz, 0.0, 0.0, 0.0, yaw, 0.0)

    def send_setpoint(self, *a, **kw):
        self.send(self.setpoint_msg(*a, **kw))

    def stream_setpoints(self, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, mask: int = MASK_POSITION,
                         hz: float = 10.0) -> Periodic:
        """Send a setpoint at `hz` (sim time in lock-step, wall time otherwise) until stopped."""
        period = (1.0 / hz) / self.dt if self.lockstep else 1.0 / hz
        return self.every(period, lambda: self.send_setpoint(x, y, z, vx, vy, vz, mask))

    def stop_periodic(self):
        for p in self.periodic:
            p.active = False
        self.periodic = []

    # --- parameters -----------------------------------------------------------------------------
    def param_set(self, name: str, value: float, ptype: int | None = None):
        """PARAM_SET; ptype None: as param_wire() encodes the declared type."""
        wire, kind = param_wire(name, value)
        if ptype is not None:
            wire, kind = float(value), ptype
        self.send(self.mav.param_set_encode(self.sysid, 1, name.encode(), wire, kind))

    def param_read(self, name: str = "", index: int = -1):
        self.send(self.mav.param_request_read_encode(self.sysid, 1, name.encode(), index))

    def wait_param(self, name: str, timeout: float = 0.5):
        return self.until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, timeout,
                          f"PARAM_VALUE {name}").msg

    def set_param_checked(self, name: str, value: float) -> None:
        self.param_set(name, value)
        pv = self.wait_param(name)
        assert param_number(pv) == f32(value), f"PARAM_SET {name}={value} echoed {param_number(pv)}"

    # --- flight recipes (each step is asserted) -------------------------------------------------
    def takeoff_to(self, height_m: float, timeout: float = 15.0):
        """QGC style: NAV_TAKEOFF with param7 = home AMSL + height, then arm; wait for HOLD at height."""
        home = self.home()
        r = self.ack(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, home[2] + height_m)
        assert r == mavlink.MAV_RESULT_ACCEPTED, f"NAV_TAKEOFF result {r}"
        r = self.arm()
        assert r == mavlink.MAV_RESULT_ACCEPTED, f"arm result {r}"
        self.wait_mode(MODE_HOLD, timeout)
        self.until_true(lambda: abs(self.position_ned()[2] + height_m) < 0.1, timeout,
                        f"LOCAL_POSITION_NED z near {-height_m}")

    def enter_offboard(self, x, y, z, hz: float = 10.0, warmup_s: float = 1.0) -> Periodic:
        """Stream position setpoints for warmup_s, then switch to OFFBOARD (asserted)."""
        stream = self.stream_setpoints(x, y, z, hz=hz)
        self.advance(warmup_s)
        r = self.set_mode(protocol.PX4_MAIN_MODE_OFFBOARD)
        assert r == mavlink.MAV_RESULT_ACCEPTED, f"DO_SET_MODE OFFBOARD result {r}"
        self.wait_mode(MODE_OFFBOARD, 2.0)
        return stream


def dist(a, b) -> float:
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


def rate_counts(records: list[Received], t0_k: int, t1_k: int) -> dict[str, int]:
    """Number of messages of each type received in periods (t0_k, t1_k]."""
    out: dict[str, int] = {}
    for r in records:
        if t0_k < r.k <= t1_k:
            out[r.type] = out.get(r.type, 0) + 1
    return out


def build_v2_frame(msgid: int, payload: bytes, seq: int = 0, sysid: int = GCS_SYSID, compid: int = GCS_COMPID,
                   crc_extra: int = 0) -> bytes:
    """A MAVLink 2 frame by hand (for message ids pymavlink does not know)."""
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, sysid, compid,
                         msgid & 0xFFFF, (msgid >> 16) & 0xFF)
    crc = mavlink.x25crc(header[1:] + payload)
    crc.accumulate(bytes([crc_extra]))
    return header + payload + struct.pack("<H", crc.crc)
