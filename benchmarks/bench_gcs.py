"""Ground-station costs, measured side by side (interleaved rounds, medians and spread).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_gcs.py [--rounds 5] [--messages 50000] [--baseline-rev 7b093c7]
                                                          [--record] [--from-tlog RECORDED.tlog]
                                                          [--only fleet] [--fleet-baseline-rev a4fd1ac]

Writes a deterministic PX4-like tlog (sitl-quad's default streams, about 195 vehicle messages/s, plus
the ground station's heartbeat and 20 Hz setpoints, a STATUSTEXT every 10 s) with pymavlink, then
prints messages per CPU second (time.process_time) of:

- pymavlink alone: MAVLink.parse_buffer over the log's frames (every message decoded), and pymavlink's
  own tlog reader (mavutil.mavlink_connection(path).recv_msg until the end);
- the headless replay, `gcs-monitor --replay F --headless --summary-json S` (gcs.cli.main in a child
  process, timed around main), of this checkout ("new") and, with --baseline-rev, of that revision
  ("old", extracted with git archive into a temporary directory; empty string: skip);

and the live screen's cost: the CPU share of one core the monitor takes at 200 msg/s (each message
parsed by pymavlink as a datagram, turns every 10 ms as gcs.runner's loop, the screen drawn at the
default 5 Hz through rich Live onto a Console(file=io.StringIO()), 120 x 40) over --screen-s seconds
of simulated time. Every measurement is a fresh child process; variants run interleaved per round,
and each replay is also given as a ratio to parse_buffer's rate in the same round (median and spread
of those ratios). --record also records a real sitl-quad flight of this checkout with every default
stream (`gcs-monitor --goto 0.8 0.8 -0.8 --duration 26 --tlog F --sitl --speed 10`: about 49k
records on a quiet host, fewer when sitl-quad cannot keep up with --speed 10; ODOMETRY, SIM_STATE
and HIL_STATE_QUATERNION included) and measures it the same way;
--from-tlog measures a given recorded log as well.

The fleet case (`--only fleet` runs it alone): 1000 vehicles over 4 links (system ids 1-250 on each)
streaming sitl-quad's --streams fleet profile (about 36,000 messages/s), the monitor taking every
datagram as gcs.link does (gcs.fastwire), every message applied, the fleet screen (the table sorted by
error/2-sigma with the map beside it, 160 x 50) drawn at 5 Hz, over --fleet-s simulated seconds: its
CPU share of one core beside pymavlink's bare parse_buffer of the same datagrams in the same round;
--fleet-baseline-rev REV runs REV's monitor over it as well, interleaved ("old").
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import statistics
import struct
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SCREEN_RATE_HZ = 200.0
SCREEN_TURN_S = 0.01
SCREEN_REFRESH_HZ = 5.0


TICK_S = 0.01
START_EPOCH_S = 1_700_000_000.0
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0
EARTH_RADIUS_M = 6378137.0
PERIOD_TICKS = {  # message -> every so many ticks of 10 ms
    "HEARTBEAT": 100, "SYS_STATUS": 100, "ATTITUDE": 4, "ATTITUDE_QUATERNION": 4, "LOCAL_POSITION_NED": 4,
    "GLOBAL_POSITION_INT": 10, "ODOMETRY": 4, "LOCAL_POSITION_NED_COV": 10, "ESTIMATOR_STATUS": 100,
    "GPS_RAW_INT": 20, "VFR_HUD": 25, "EXTENDED_SYS_STATE": 100, "HOME_POSITION": 200, "BATTERY_STATUS": 100,
    "POSITION_TARGET_LOCAL_NED": 10, "SIM_STATE": 4, "HIL_STATE_QUATERNION": 4, "STATUSTEXT": 1000,
    "GCS_HEARTBEAT": 100, "GCS_SETPOINT": 5,
}
NAN = math.nan


def _quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2),
                              math.cos(yaw / 2), math.sin(yaw / 2))
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy]


def _vehicle_message(mav, name: str, t_s: float, tick: int):
    """One message of the vehicle at t_s seconds since boot: estimate = truth + a small wobble."""
    ms, us = int(t_s * 1000), int(t_s * 1e6)
    north, east, down = math.cos(0.1 * t_s), math.sin(0.1 * t_s), -1.0
    roll, pitch, yaw = 0.02 * math.sin(t_s), 0.02 * math.cos(t_s), (0.1 * t_s) % (2 * math.pi) - math.pi
    wobble = 0.005 * math.sin(7.3 * t_s)
    est = (north + wobble, east - wobble, down + wobble)
    q = _quaternion(roll + wobble / 10, pitch, yaw)
    lat = HOME_LAT_DEG + math.degrees(north / EARTH_RADIUS_M)
    lon = HOME_LON_DEG + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT_DEG))))
    alt = HOME_ALT_M - down
    if name == "HEARTBEAT":
        return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 129 | 28, 6 << 16,
                                    mavlink.MAV_STATE_ACTIVE)
    if name == "SYS_STATUS":
        return mav.sys_status_encode(0x3FFFFF, 0x3FFFFF, 0x3FFFFF, 100, 16200, -1, 100, 0, 0, 0, 0, 0, 0)
    if name == "ATTITUDE":
        return mav.attitude_encode(ms, roll + wobble / 10, pitch, yaw, 0.01, 0.01, 0.1)
    if name == "ATTITUDE_QUATERNION":
        return mav.attitude_quaternion_encode(ms, *q, 0.01, 0.01, 0.1)
    if name == "LOCAL_POSITION_NED":
        return mav.local_position_ned_encode(ms, *est, -0.1 * east, 0.1 * north, 0.0)
    if name == "GLOBAL_POSITION_INT":
        return mav.global_position_int_encode(ms, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 1000,
                                              0, 0, 0, 0)
    if name == "ODOMETRY":
        pose_cov = [0.0] * 21
        for index, variance in zip((0, 6, 11, 15, 18, 20), (1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6)):
            pose_cov[index] = variance
        return mav.odometry_encode(us, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED, *est, q,
                                   -0.1 * east, 0.1 * north, 0, 0.01, 0.01, 0.1, pose_cov, [NAN] + [0.0] * 20,
                                   0, mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)
    if name == "LOCAL_POSITION_NED_COV":
        cov = [0.0] * 45
        for index in (0, 9, 17):
            cov[index] = 1e-4
        return mav.local_position_ned_cov_encode(us, mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, *est, 0, 0, 0, 0, 0, 0,
                                                 cov)
    if name == "ESTIMATOR_STATUS":
        return mav.estimator_status_encode(us, 0x3FF, 0.1, 0.1, 0.1, 0, 0, 0, 0.01, 0.01)
    if name == "GPS_RAW_INT":
        return mav.gps_raw_int_encode(us, 3, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 80, 120, 10, 65535, 12)
    if name == "VFR_HUD":
        return mav.vfr_hud_encode(0.1, 0.1, int(math.degrees(yaw)) % 360, 50, alt, 0.0)
    if name == "EXTENDED_SYS_STATE":
        return mav.extended_sys_state_encode(0, mavlink.MAV_LANDED_STATE_IN_AIR)
    if name == "LOCAL_POSITION_NED_COV":  # variances of x, y, z at indices 0, 9, 17 of the upper triangle
        covariance = [0.0] * 45
        covariance[0] = covariance[9] = covariance[17] = 1e-4
        return mav.local_position_ned_cov_encode(us, 2, north + wobble, east, down, 0, 0, 0, 0, 0, 0, covariance)
    if name == "HOME_POSITION":
        return mav.home_position_encode(int(HOME_LAT_DEG * 1e7), int(HOME_LON_DEG * 1e7), int(HOME_ALT_M * 1000),
                                        0, 0, 0, [1, 0, 0, 0], 0, 0, 0, us)
    if name == "BATTERY_STATUS":
        return mav.battery_status_encode(0, 0, 1, 32767, [16200] + [65535] * 9, -1, -1, -1, 100)
    if name == "POSITION_TARGET_LOCAL_NED":
        return mav.position_target_local_ned_encode(ms, 1, 3576, north, east, down, 0, 0, 0, 0, 0, 0, 0, 0)
    if name == "SIM_STATE":
        return mav.sim_state_encode(*_quaternion(roll, pitch, yaw), roll, pitch, yaw, 0, 0, 0, 0, 0, 0,
                                    lat, lon, alt, 0, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7))
    if name == "HIL_STATE_QUATERNION":
        return mav.hil_state_quaternion_encode(us, _quaternion(roll, pitch, yaw), 0, 0, 0, int(lat * 1e7),
                                               int(lon * 1e7), int(alt * 1000), 0, 0, 0, 10, 10, 0, 0, 0)
    if name == "STATUSTEXT":
        return mav.statustext_encode(mavlink.MAV_SEVERITY_INFO, f"tick {tick}: all good".encode(), 0, 0)
    raise KeyError(name)


def _frame(mav, msg) -> bytes:
    data = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return data


def px4_like_records(messages: int) -> list[tuple[float, bytes]]:
    """(epoch time s, frame) for the first `messages` messages of the flight, in order."""
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    records: list[tuple[float, bytes]] = []
    tick = 0
    while len(records) < messages:
        t_s = tick * TICK_S
        stamp_s = START_EPOCH_S + t_s
        for name, period in PERIOD_TICKS.items():
            if tick % period:
                continue
            if name == "GCS_HEARTBEAT":
                msg = gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4)
                records.append((stamp_s, _frame(gcs, msg)))
            elif name == "GCS_SETPOINT":
                msg = gcs.set_position_target_local_ned_encode(int(t_s * 1000), 1, 1, 1, 3576, 1, 0, -1,
                                                               0, 0, 0, 0, 0, 0, 0, 0)
                records.append((stamp_s, _frame(gcs, msg)))
            else:
                records.append((stamp_s, _frame(vehicle, _vehicle_message(vehicle, name, t_s + 1.0, tick))))
        tick += 1
    return records[:messages]


def write_px4_like_tlog(path: str, messages: int = 50_000) -> int:
    """Write the log; returns its number of records."""
    records = px4_like_records(messages)
    with open(path, "wb") as out:
        for stamp_s, frame in records:
            out.write(struct.pack(">Q", int(stamp_s * 1e6)) + frame)
    return len(records)


def _frames_of(path: str) -> list[bytes]:
    data = Path(path).read_bytes()
    frames, at = [], 0
    while at + 8 + 3 <= len(data):
        size = data[at + 9] + (12 if data[at + 8] == 0xFD else 8)
        frames.append(data[at + 8:at + 8 + size])
        at += 8 + size
    return frames


def child_parse_buffer(path: str) -> dict:
    frames = b"".join(_frames_of(path))
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    start = time.process_time()
    count = len(parser.parse_buffer(frames) or [])
    return {"messages": count, "cpu_s": time.process_time() - start}


def child_pymavlink_reader(path: str) -> dict:
    from pymavlink import mavutil
    start = time.process_time()
    log = mavutil.mavlink_connection(path)
    count = 0
    while log.recv_msg() is not None:
        count += 1
    return {"messages": count, "cpu_s": time.process_time() - start}


def child_replay(path: str) -> dict:
    import logging
    from gcs import cli
    logging.getLogger().addHandler(logging.NullHandler())
    out = tempfile.NamedTemporaryFile(suffix=".json", delete=False).name
    stderr, sys.stderr = sys.stderr, io.StringIO()
    try:
        start = time.process_time()
        cli.main(["--replay", path, "--headless", "--summary-json", out])
        cpu_s = time.process_time() - start
    finally:
        sys.stderr = stderr
    summary = json.loads(Path(out).read_text())
    os.unlink(out)
    counted = summary["link"]["messages"] + summary["link"]["other_messages"] + summary["link"]["bad_frames"]
    return {"messages": counted, "cpu_s": cpu_s, "north_rms": summary["error"]["north"]["rms"],
            "north_samples": summary["error"]["north"]["samples"]}


class _PacedSource:
    """Vehicle frames arriving at SCREEN_RATE_HZ on a simulated clock, parsed by pymavlink as datagrams."""

    can_send = False
    finished = False

    def __init__(self, frames: list[bytes]):
        from gcs.mav import mavlink as gcs_mavlink
        self.parser = gcs_mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.frames, self.sent, self.now_s = frames, 0, 0.0

    def clock(self) -> float:
        return self.now_s

    def receive(self) -> list:
        due = min(len(self.frames), int(self.now_s * SCREEN_RATE_HZ))
        out = []
        for frame in self.frames[self.sent:due]:
            out += [(self.now_s, msg) for msg in self.parser.parse_buffer(frame) or []]
        self.sent = due
        return out

    @staticmethod
    def fds() -> list:
        return []


def child_screen(path: str, seconds: float) -> dict:
    from rich.console import Console
    from rich.live import Live
    from gcs.runner import Monitor, RunOptions
    from gcs.keys import UiState
    from gcs.view import render
    frames = [f for f in _frames_of(path) if f[5] == 1][:int(seconds * SCREEN_RATE_HZ) + 1]
    source = _PacedSource(frames)
    monitor = Monitor(source, RunOptions(title="bench", connect="bench", replay=True))
    console = Console(file=io.StringIO(), width=120, height=40, force_terminal=True, color_system="truecolor")
    draw = lambda: render(monitor.state, UiState(), source.clock(), 120, 40, "bench")  # noqa: E731
    turns, draws, next_draw_s = int(seconds / SCREEN_TURN_S), 0, 0.0
    with Live(draw(), console=console, screen=True, auto_refresh=False, redirect_stderr=False,
              redirect_stdout=False) as live:
        start = time.process_time()
        for turn in range(1, turns + 1):
            source.now_s = turn * SCREEN_TURN_S
            monitor.step()
            if source.now_s >= next_draw_s:
                live.update(draw(), refresh=True)
                draws += 1
                next_draw_s = source.now_s + 1.0 / SCREEN_REFRESH_HZ
            if console.file.tell() > 1 << 22:
                console.file.seek(0)
                console.file.truncate()
        cpu_s = time.process_time() - start
    return {"messages": source.sent, "cpu_s": cpu_s, "seconds": seconds, "draws": draws,
            "cpu_share": cpu_s / seconds}


FLEET_VEHICLES = 1000
FLEET_LINKS = 4
FLEET_RATES_HZ = {"HEARTBEAT": 1.0, "GLOBAL_POSITION_INT": 10.0, "ATTITUDE": 10.0, "LOCAL_POSITION_NED": 10.0,
                  "SIM_STATE": 2.0, "HIL_STATE_QUATERNION": 2.0, "LOCAL_POSITION_NED_COV": 1.0}
"""sitl-quad's --streams fleet (sitl.mav.protocol.FLEET_STREAM_RATES_HZ; checked in fleet_datagrams)."""
FLEET_SPACING_M = 5.0
FLEET_SCREEN = (160, 50)
"""Columns, lines of the fleet screen: the table with the map beside it."""


def fleet_datagrams(seconds: float, vehicles: int = FLEET_VEHICLES, links: int = FLEET_LINKS) -> list[list[bytes]]:
    """Per 10 ms tick, the datagrams that arrive in it: (link, frame) pairs of `vehicles` vehicles over
    `links` links (system ids 1.. on each link, repeating across links), each streaming the fleet
    profile, its home on a grid FLEET_SPACING_M apart, each vehicle's HOME_POSITION after its first HEARTBEAT."""
    from sitl.mav.protocol import FLEET_STREAM_RATES_HZ
    assert {k: v for k, v in FLEET_STREAM_RATES_HZ.items() if v} == FLEET_RATES_HZ
    per_link = -(-vehicles // links)
    side = math.ceil(math.sqrt(vehicles))
    encoders = []
    homes_sent: set[int] = set()
    for index in range(vehicles):
        link, sysid = divmod(index, per_link)
        mav = mavlink.MAVLink(None, srcSystem=sysid + 1, srcComponent=1)
        north0, east0 = FLEET_SPACING_M * (index // side), FLEET_SPACING_M * (index % side)
        lat0 = HOME_LAT_DEG + math.degrees(north0 / EARTH_RADIUS_M)
        lon0 = HOME_LON_DEG + math.degrees(east0 / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT_DEG))))
        encoders.append((link, mav, lat0, lon0, index))
    periods = {name: round(1.0 / (rate * TICK_S)) for name, rate in FLEET_RATES_HZ.items()}
    ticks: list[list[tuple[int, bytes]]] = []
    for tick in range(int(seconds / TICK_S) + 1):
        t_s = 1.0 + tick * TICK_S
        due = []
        for link, mav, lat0, lon0, index in encoders:
            phase = index % 10  # spread the vehicles' periods over the ticks, as the real fleet does
            names = [n for n, p in periods.items() if (tick + phase) % p == 0]
            if "HEARTBEAT" in names and index not in homes_sent:  # the answer to the station's request
                names.append("HOME_POSITION")
                homes_sent.add(index)
            for name in names:
                due.append((link, _frame(mav, _fleet_message(mav, name, t_s, lat0, lon0, index))))
        ticks.append(due)
    return ticks


def _fleet_message(mav, name: str, t_s: float, lat0: float, lon0: float, index: int):
    """One fleet-profile message of vehicle `index` at t_s since boot: circling its home, estimate =
    truth + a wobble (1 in 50 vehicles with a 2 m offset)."""
    ms, us = int(t_s * 1000), int(t_s * 1e6)
    north, east, down = math.cos(0.1 * t_s + index), math.sin(0.1 * t_s + index), -1.0
    wobble = 0.005 * math.sin(7.3 * t_s + index) + (2.0 if index % 50 == 0 else 0.0)
    roll, pitch, yaw = 0.02 * math.sin(t_s), 0.02 * math.cos(t_s), (0.1 * t_s) % (2 * math.pi) - math.pi
    lat = lat0 + math.degrees(north / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    alt = HOME_ALT_M - down
    if name == "HEARTBEAT":
        return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 129 | 28,
                                    (6 << 16) if index % 3 else (4 << 16) | (3 << 24), mavlink.MAV_STATE_ACTIVE)
    if name == "GLOBAL_POSITION_INT":
        return mav.global_position_int_encode(ms, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 1000, 0, 0, 0, 0)
    if name == "ATTITUDE":
        return mav.attitude_encode(ms, roll, pitch, yaw, 0.01, 0.01, 0.1)
    if name == "LOCAL_POSITION_NED":
        return mav.local_position_ned_encode(ms, north + wobble, east, down, 0, 0, 0)
    if name == "SIM_STATE":
        return mav.sim_state_encode(*_quaternion(roll, pitch, yaw), roll, pitch, yaw, 0, 0, 0, 0, 0, 0,
                                    lat, lon, alt, 0, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7))
    if name == "HIL_STATE_QUATERNION":
        return mav.hil_state_quaternion_encode(us, _quaternion(roll, pitch, yaw), 0, 0, 0, int(lat * 1e7),
                                               int(lon * 1e7), int(alt * 1000), 0, 0, 0, 10, 10, 0, 0, 0)
    if name == "LOCAL_POSITION_NED_COV":  # variances of x, y, z at indices 0, 9, 17 of the upper triangle
        covariance = [0.0] * 45
        covariance[0] = covariance[9] = covariance[17] = 1e-4
        return mav.local_position_ned_cov_encode(us, 2, north + wobble, east, down, 0, 0, 0, 0, 0, 0, covariance)
    if name == "HOME_POSITION":
        return mav.home_position_encode(int(lat0 * 1e7), int(lon0 * 1e7), int(HOME_ALT_M * 1000), 0, 0, 0,
                                        [1, 0, 0, 0], 0, 0, 0, us)
    raise KeyError(name)


def child_fleet_parse(seconds: float) -> dict:
    """The baseline: pymavlink's parse_buffer of every datagram of the fleet case (a parser per link)."""
    ticks = fleet_datagrams(seconds)
    parsers = [mavlink.MAVLink(None) for _ in range(FLEET_LINKS)]
    for parser in parsers:
        parser.robust_parsing = True
    count = 0
    start = time.process_time()
    for due in ticks:
        for link, frame in due:
            count += len(parsers[link].parse_buffer(frame) or [])
    cpu_s = time.process_time() - start
    return {"messages": count, "cpu_s": cpu_s, "seconds": seconds, "cpu_share": cpu_s / seconds}


class _PacedFleetSource:
    """The fleet case's datagrams, tick by tick on a simulated clock, decoded as gcs.link decodes a UDP
    datagram (gcs.fastwire, pymavlink's parser of the link for the rest), each message tagged with its link."""

    can_send = False
    finished = False

    def __init__(self, ticks: list):
        from gcs.mav import mavlink as gcs_mavlink
        self.parsers = [gcs_mavlink.MAVLink(None) for _ in range(FLEET_LINKS)]
        for parser in self.parsers:
            parser.robust_parsing = True
        self.ticks, self.tick, self.now_s, self.messages = ticks, 0, 0.0, 0

    def clock(self) -> float:
        return self.now_s

    def receive(self) -> list:
        out = []
        parsers = self.parsers
        try:
            from gcs import fastwire
            from gcs.fastwire import decode_datagram
            AVAILABLE = getattr(fastwire, "AVAILABLE", True)  # a revision whose decoder needed fastcrc
        except ImportError:  # a revision before gcs.fastwire
            AVAILABLE = False
        while self.tick < len(self.ticks) and self.tick * TICK_S <= self.now_s:
            for link, frame in self.ticks[self.tick]:
                if AVAILABLE:  # gcs.link's path for a UDP datagram
                    out += [(self.now_s, msg) for msg in
                            decode_datagram(frame, link, ("127.0.0.1", 14600 + link), parsers[link].parse_buffer)]
                    continue
                for msg in parsers[link].parse_buffer(frame) or []:
                    msg.gcs_link = link
                    out.append((self.now_s, msg))
            self.tick += 1
        self.messages += len(out)
        return out

    @staticmethod
    def fds() -> list:
        return []


def child_fleet_screen(seconds: float) -> dict:
    """The monitor over the fleet case: every message applied, the fleet screen (table + map) drawn at
    the default refresh through rich Live onto a Console(file=io.StringIO()) of FLEET_SCREEN."""
    from rich.console import Console
    from rich.live import Live
    from gcs.runner import Monitor, RunOptions
    from gcs.fleetview import render_fleet
    from gcs.keys import UiState
    source = _PacedFleetSource(fleet_datagrams(seconds))
    links = [f"udpin:0.0.0.0:{14550 + k}" for k in range(FLEET_LINKS)]
    monitor = Monitor(source, RunOptions(title="bench", connect=" ".join(links), links=links))
    width, height = FLEET_SCREEN
    console = Console(file=io.StringIO(), width=width, height=height, force_terminal=True, color_system="truecolor")
    ui = UiState(map=True, sort="error/2σ")
    draw = lambda: render_fleet(monitor.fleet, ui, source.clock(), width, height, "bench",  # noqa: E731
                                monitor.focused_key())
    turns, draws, next_draw_s = int(seconds / SCREEN_TURN_S), 0, 0.0
    draw_cpu_s = 0.0
    with Live(draw(), console=console, screen=True, auto_refresh=False, redirect_stderr=False,
              redirect_stdout=False) as live:
        start = time.process_time()
        for turn in range(1, turns + 1):
            source.now_s = turn * SCREEN_TURN_S
            monitor.step()
            if source.now_s >= next_draw_s:
                drawing_s = time.process_time()
                live.update(draw(), refresh=True)
                draw_cpu_s += time.process_time() - drawing_s
                draws += 1
                next_draw_s = source.now_s + 1.0 / SCREEN_REFRESH_HZ
            if console.file.tell() > 1 << 22:
                console.file.seek(0)
                console.file.truncate()
        cpu_s = time.process_time() - start
    placed = sum(1 for s in monitor.fleet.states.values() if s.home is not None)
    return {"messages": source.messages, "cpu_s": cpu_s, "seconds": seconds, "draws": draws,
            "cpu_share": cpu_s / seconds, "draw_share": draw_cpu_s / seconds,
            "vehicles": len(monitor.fleet.states), "with_home": placed}


def _run_child(kind: str, path: str, root: Path | None, seconds: float, fleet_s: float = 10.0) -> dict:
    env = dict(os.environ, MAVLINK20="1", OPENBLAS_NUM_THREADS="1")
    if root is not None:
        env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    args = [sys.executable, str(Path(__file__).resolve()), "--child", kind, "--tlog", path, "--screen-s", str(seconds),
            "--fleet-s", str(fleet_s)]
    done = subprocess.run(args, env=env, capture_output=True, text=True, check=True, cwd=tempfile.gettempdir())
    return json.loads(done.stdout.strip().splitlines()[-1])


def _extract(rev: str, into: Path) -> Path:
    """The gcs/ and sitl/ packages of a git revision, unpacked under into (nothing is checked out)."""
    archive = subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", rev, "gcs", "sitl"],
                             capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(into, filter="data")
    return into


def _spread(values: list[float], digits: int = 0) -> str:
    return (f"{statistics.median(values):9.{digits}f}  ({min(values):.{digits}f} .. {max(values):.{digits}f})")


def record_sitl_flight(path: str) -> None:
    """A real sitl-quad flight of this checkout through gcs-monitor: `--goto 0.8 0.8 -0.8 --duration 26
    --tlog PATH --sitl --speed 10` (every default stream; about 49k records)."""
    env = dict(os.environ, MAVLINK20="1", OPENBLAS_NUM_THREADS="1")
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    sitl = f"{sys.executable} -c 'import sys; from sitl.cli import main; sys.exit(main())'"
    subprocess.run([sys.executable, "-m", "gcs", "--goto", "0.8", "0.8", "-0.8", "--duration", "26", "--tlog", path,
                    "--summary-json", os.devnull, "--sitl-command", sitl, "--sitl", "--speed", "10"],
                   env=env, capture_output=True, check=True, cwd=tempfile.gettempdir())


def _report(label: str, count: int, results: dict[str, list[dict]], rounds: int) -> None:
    print(f"{label}: {count} records, {rounds} interleaved rounds; medians (min .. max)")
    print(f"{'case':52s} {'messages per CPU second':>30s}")
    for name, runs in results.items():
        if not name.startswith("screen"):
            print(f"{name:52s} {_spread([r['messages'] / r['cpu_s'] for r in runs])}")
    parse = results["pymavlink parse_buffer (all decoded)"]
    for name, runs in results.items():
        if name.startswith("gcs-monitor"):
            ratios = [(r["messages"] / r["cpu_s"]) / (p["messages"] / p["cpu_s"]) for r, p in zip(runs, parse)]
            print(f"{'  ratio ' + name.split(', ')[-1] + ' / parse_buffer (same round)':52s} {_spread(ratios, 2)}")
    screens = {n: r for n, r in results.items() if n.startswith("screen")}
    if screens:
        print(f"{'case':52s} {'% of one core':>30s}")
        for name, runs in screens.items():
            share = [100.0 * r["cpu_share"] for r in runs]
            print(f"{name:52s} {_spread(share, 2)}  {runs[0]['draws']} draws, {runs[0]['messages']} messages "
                  f"in {runs[0]['seconds']:g} s")
    checks = {n: (r[0]["north_samples"], r[0]["north_rms"]) for n, r in results.items() if n.startswith("gcs-monitor")}
    print("replay summaries (north samples, RMS m):", "; ".join(f"{n.split(', ')[-1]} {v[0]}, {v[1]:.6f}"
                                                              for n, v in checks.items()))
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--messages", type=int, default=50_000)
    ap.add_argument("--screen-s", type=float, default=30.0, help="simulated seconds of the screen measurement")
    ap.add_argument("--baseline-rev", default="7b093c7",
                    help="git revision of the 'old' ground station (default: before the replay's own decoder; "
                    "'' to skip)")
    ap.add_argument("--from-tlog", metavar="PATH", help="also measure this recorded tlog")
    ap.add_argument("--record", action="store_true",
                    help="also record a sitl-quad flight (record_sitl_flight) and measure it")
    ap.add_argument("--fleet-s", type=float, default=10.0,
                    help="simulated seconds of the fleet case (1000 vehicles x the fleet streams over 4 links)")
    ap.add_argument("--only", choices=("single", "fleet"), help="run only the one-vehicle cases or the fleet case")
    ap.add_argument("--fleet-baseline-rev", default="",
                    help="git revision of an 'old' monitor to run the fleet case with as well, interleaved "
                    "(one with the fleet table: a4fd1ac or later)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--tlog", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        children = {"parse_buffer": child_parse_buffer, "pymavlink_reader": child_pymavlink_reader,
                    "replay": child_replay, "screen": lambda p: child_screen(p, args.screen_s),
                    "fleet_parse": lambda p: child_fleet_parse(args.fleet_s),
                    "fleet_screen": lambda p: child_fleet_screen(args.fleet_s)}
        print(json.dumps(children[args.child](args.tlog)))
        return
    with tempfile.TemporaryDirectory(prefix="bench-gcs-") as tmp:
        generated = str(Path(tmp) / "px4_like.tlog")
        logs = {"generated PX4-like log": (generated, write_px4_like_tlog(generated, args.messages))}
        if args.record:
            recorded = str(Path(tmp) / "sitl_quad.tlog")
            record_sitl_flight(recorded)
            logs["recorded sitl-quad flight (--record)"] = (recorded, len(_frames_of(recorded)))
        if args.from_tlog:
            path = str(Path(args.from_tlog).resolve())
            logs[f"recorded {Path(path).name}"] = (path, len(_frames_of(path)))
        roots = {"new": REPO}
        if args.baseline_rev:
            roots = {"old": _extract(args.baseline_rev, Path(tmp) / "old"), **roots}
        cases: dict[tuple[str, str], tuple[str, str, Path]] = {}
        if args.only != "fleet":
            for label, (path, _) in logs.items():
                cases[(label, "pymavlink parse_buffer (all decoded)")] = ("parse_buffer", path, REPO)
                cases[(label, "pymavlink tlog reader (mavlink_connection)")] = ("pymavlink_reader", path, REPO)
                for name, root in roots.items():
                    cases[(label, f"gcs-monitor --replay --headless, {name}")] = ("replay", path, root)
            for name, root in roots.items():
                screen = f"screen at 200 msg/s, 5 Hz refresh, {name}"
                cases[("generated PX4-like log", screen)] = ("screen", generated, root)
        if args.only != "single":
            cases[("fleet", FLEET_BASELINE)] = ("fleet_parse", generated, REPO)
            if args.fleet_baseline_rev:
                old_root = _extract(args.fleet_baseline_rev, Path(tmp) / "fleet-old")
                cases[("fleet", f"{FLEET_CASE}, old")] = ("fleet_screen", generated, old_root)
            cases[("fleet", FLEET_CASE)] = ("fleet_screen", generated, REPO)
        results: dict[tuple[str, str], list[dict]] = {key: [] for key in cases}
        for _ in range(args.rounds):
            for key, (kind, path, root) in cases.items():
                results[key].append(_run_child(kind, path, root, args.screen_s, args.fleet_s))
    print(f"baseline ('old'): {args.baseline_rev or 'none'}; {time.strftime('%Y-%m-%d')}")
    print()
    if args.only != "fleet":
        for label, (_, count) in logs.items():
            _report(label, count, {name: runs for (lab, name), runs in results.items() if lab == label},
                    args.rounds)
    if args.only != "single":
        if args.fleet_baseline_rev:
            print(f"fleet baseline ('old'): {args.fleet_baseline_rev}")
        _print_fleet({name: runs for (lab, name), runs in results.items() if lab == "fleet"}, args.rounds)


FLEET_BASELINE = "fleet: pymavlink parse_buffer of the datagrams"
FLEET_CASE = "fleet: gcs-monitor, table + map at 5 Hz"


def _print_fleet(results: dict, rounds: int) -> None:
    """The fleet case: % of one core of the monitor (this checkout, and the old one when run) and of
    pymavlink's bare parse of the same datagrams, and their ratio per round."""
    base, case = results[FLEET_BASELINE], results[FLEET_CASE]
    first = case[0]
    print(f"fleet case: {first['vehicles']} vehicles over {FLEET_LINKS} links x the fleet streams, "
          f"{first['messages'] / first['seconds']:.0f} messages/s, {first['seconds']:g} simulated s, "
          f"{first['draws']} draws ({FLEET_SCREEN[0]} x {FLEET_SCREEN[1]}); {rounds} interleaved rounds, "
          f"medians (min .. max)")
    print(f"{'case':52s} {'% of one core':>30s}")
    monitors = [name for name in results if name != FLEET_BASELINE]
    for name in [FLEET_BASELINE] + monitors:
        share = [100.0 * r["cpu_share"] for r in results[name]]
        print(f"{name:52s} {statistics.median(share):9.2f}  ({min(share):.2f} .. {max(share):.2f})")
        if name != FLEET_BASELINE:
            drawing = [100.0 * r["draw_share"] for r in results[name]]
            print(f"{'  of which drawing the screen':52s} {statistics.median(drawing):9.2f}  "
                  f"({min(drawing):.2f} .. {max(drawing):.2f})")
    for name in monitors:
        ratio = [c["cpu_share"] / b["cpu_share"] for b, c in zip(base, results[name])]
        label = "monitor / bare pymavlink parse, same round" + name[len(FLEET_CASE):]
        print(f"{label:52s} {statistics.median(ratio):9.2f}  ({min(ratio):.2f} .. {max(ratio):.2f})")


if __name__ == "__main__":
    main()
