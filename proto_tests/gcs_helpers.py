"""Helpers of the gcs-monitor end-to-end tests: real sitl-quad and real gcs-monitor subprocesses.

Every process is started here with its output in a file, waited on with deadlines (never fixed
sleeps where a condition can be polled), and stopped by its own PID. The independent checks (reading
tlogs, pairing estimate with truth) use pymavlink and scipy directly, not the gcs package.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from scipy.spatial.transform import Rotation

from vehicle_client import REPO, child_env, free_port, ned_from_geodetic, sitl_command  # noqa: F401

POLL_S = 0.05
STOP_TIMEOUT_S = 5.0


def wait_until(condition, timeout_s: float, what: str, poll_s: float = POLL_S):
    """condition()'s first truthy value within timeout_s, else an AssertionError naming what."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)


class Proc:
    """A child process with stdout+stderr in a file."""

    def __init__(self, cmd: list[str], log_path: Path, env: dict[str, str], name: str):
        self.cmd, self.log_path, self.name = cmd, log_path, name
        self._log = open(log_path, "wb")
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
                                     cwd=REPO, env=env)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_for_text(self, text: str, timeout_s: float) -> str:
        def seen():
            if text in self.output():
                return True
            if self.proc.poll() is not None and text not in self.output():
                raise AssertionError(f"{self.name} exited ({self.proc.returncode}) before saying {text!r}:\n"
                                     f"{self.output()[-3000:]}")
            return False
        wait_until(seen, timeout_s, f"{self.name} to say {text!r}; output:\n{self.output()[-2000:]}")
        return self.output()

    def wait_exit(self, timeout_s: float) -> int:
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.name} did not exit within {timeout_s} s:\n{self.output()[-2000:]}")

    def signal(self, signum: int) -> None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signum)

    def stop(self) -> None:
        """Terminate, then kill, by PID; close the log."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(STOP_TIMEOUT_S)
        self._log.close()


def monitor_env() -> dict[str, str]:
    env = dict(os.environ, MAVLINK20="1", OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def monitor_command() -> list[str]:
    """gcs-monitor: the console script beside this Python when installed, else `python -m gcs`."""
    script = Path(sys.executable).with_name("gcs-monitor")
    return [str(script)] if script.exists() else [sys.executable, "-m", "gcs"]


class Processes:
    """Starts sitl-quad and gcs-monitor for one test and stops all of them afterwards."""

    def __init__(self, directory: Path):
        self.directory = directory
        self.started: list[Proc] = []

    def _start(self, cmd, env, name) -> Proc:
        log_path = self.directory / f"{name}-{len(self.started)}.log"
        proc = Proc(cmd, log_path, env, name)
        self.started.append(proc)
        return proc

    def sitl(self, gcs_port: int, *args: str, ready_timeout_s: float = 30.0) -> Proc:
        """sitl-quad sending to 127.0.0.1:gcs_port, real time, after it has printed 'ready'."""
        proc = self._start(sitl_command() + ["--udp", str(gcs_port), *args], child_env(), "sitl-quad")
        proc.wait_for_text("ready", ready_timeout_s)
        return proc

    def monitor(self, *args: str) -> Proc:
        return self._start(monitor_command() + list(args), monitor_env(), "gcs-monitor")

    def stop_all(self) -> None:
        for proc in reversed(self.started):
            proc.stop()


@pytest.fixture
def processes(tmp_path):
    procs = Processes(tmp_path)
    yield procs
    procs.stop_all()


def read_summary(path: Path) -> dict:
    return json.loads(path.read_text())


def pid_alive(pid: int) -> bool:
    """Whether a process with this PID exists (and is not a zombie)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    status = Path(f"/proc/{pid}/stat")
    return not (status.exists() and status.read_text().split(")")[-1].split()[0] == "Z")



def read_tlog_messages(path: Path) -> list:
    """Every message of a tlog, through pymavlink's own log reader (msg._timestamp = record time)."""
    log = mavutil.mavlink_connection(str(path))
    messages = []
    while True:
        msg = log.recv_msg()
        if msg is None:
            break
        messages.append(msg)
    log.close()
    return messages


AXES = ("north", "east", "down", "roll", "pitch", "yaw")


def rms_from_vehicle_streams(messages: list, sysid: int = 1) -> dict[str, tuple[float, int]]:
    """Per axis (RMS of estimate - truth, sample count), computed independently of gcs:

    estimate from LOCAL_POSITION_NED and ATTITUDE (time_boot_ms), truth from HIL_STATE_QUATERNION
    (time_usec) paired at equal milliseconds, geodetic -> NED with vehicle_client's formula, the
    truth quaternion -> ZYX Euler with scipy. Like a ground station, it starts at the vehicle's first
    HEARTBEAT.
    """
    home, heard = None, False
    position, attitude, truth = {}, {}, {}
    for msg in messages:
        if msg.get_srcSystem() != sysid:
            continue
        kind = msg.get_type()
        heard = heard or kind == "HEARTBEAT"
        if not heard:
            continue
        if kind == "HOME_POSITION":
            home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
        elif kind == "LOCAL_POSITION_NED":
            position[msg.time_boot_ms] = (msg.x, msg.y, msg.z)
        elif kind == "ATTITUDE":
            attitude[msg.time_boot_ms] = (msg.roll, msg.pitch, msg.yaw)
        elif kind == "HIL_STATE_QUATERNION" and home is not None:
            w, x, y, z = msg.attitude_quaternion
            yaw, pitch, roll = Rotation.from_quat([x, y, z, w]).as_euler("ZYX")
            ned = ned_from_geodetic(msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3, home)
            truth[msg.time_usec // 1000] = (*ned, roll, pitch, yaw)
    errors = [[] for _ in AXES]
    for time_ms, true in truth.items():
        for axes, estimate in ((range(0, 3), position.get(time_ms)), (range(3, 6), attitude.get(time_ms))):
            if estimate is None:
                continue
            for k, axis in enumerate(axes):
                error = estimate[k] - true[axis]
                if axis >= 3:
                    error = (error + np.pi) % (2 * np.pi) - np.pi
                errors[axis].append(error)
    return {name: (float(np.sqrt(np.mean(np.square(e)))) if e else float("nan"), len(e))
            for name, e in zip(AXES, errors)}


def truth_ned_track(messages: list, sysid: int = 1) -> list[tuple[float, tuple[float, float, float]]]:
    """(record time s, truth NED m) from SIM_STATE (lat_int/lon_int, alt) about HOME_POSITION."""
    home, track = None, []
    for msg in messages:
        if msg.get_srcSystem() != sysid:
            continue
        if msg.get_type() == "HOME_POSITION":
            home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
        elif msg.get_type() == "SIM_STATE" and home is not None:
            track.append((msg._timestamp, ned_from_geodetic(msg.lat_int / 1e7, msg.lon_int / 1e7, msg.alt, home)))
    return track
