"""Fixtures of the end-to-end tests: every sitl-quad started here is stopped (by PID) and its
sockets closed, whatever the test did."""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ["SITL_QUAD_LOG_DIR"] = "none"  # every sitl-quad started here (and by gcs-monitor --sitl) logs
# nowhere unless its test gives --log-dir: the default ./log/ would be the repository

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pytest  # noqa: E402

import interop_helpers  # noqa: E402
from fleet_client import Fleet  # noqa: E402
import vehicle_client  # noqa: E402


@pytest.fixture
def start_vehicle(request):
    """Factory: start_vehicle(*args, lockstep=True, ...) -> a started vehicle_client.Vehicle."""
    started: list[vehicle_client.Vehicle] = []

    def start(*args, **kw) -> vehicle_client.Vehicle:
        v = None
        try:
            v = vehicle_client.Vehicle(list(args), **kw)
        finally:
            if v is not None:
                started.append(v)
        return v

    yield start
    for v in started:
        if v.proc is not None and v.proc.poll() is not None and v.proc.returncode not in (0, None):
            # keep the vehicle's own explanation next to the test's failure
            sys.stderr.write(f"\n[sitl-quad pid {v.pid} exited {v.proc.returncode}]\n{v.stderr_tail(20)}\n")
        v.close()


@pytest.fixture
def vehicle(start_vehicle):
    """A lock-step vehicle with default options."""
    return start_vehicle()


@pytest.fixture
def link():
    """A real-time sitl-quad sending to a RawGcs bound on a free loopback port; both closed after."""
    port = interop_helpers.free_port()
    gcs = interop_helpers.RawGcs(port)
    sitl = None
    try:
        sitl = interop_helpers.Sitl(udp=[port])
        yield sitl, gcs
    finally:
        if sitl is not None:
            sitl.stop()
        gcs.close()


_REPO_LOG = Path(__file__).resolve().parents[1] / "log"
_REPO_LOG_BEFORE = _REPO_LOG.exists()


def pytest_sessionfinish(session, exitstatus):
    """No test leaves a flight log in the tree (sitl-quad's default --log-dir is ./log/)."""
    if not _REPO_LOG_BEFORE and _REPO_LOG.exists():
        session.exitstatus = 1
        sys.stderr.write(f"\nA test wrote flight logs into the repository: {_REPO_LOG}\n")


@pytest.fixture
def start_fleet():
    """start(n, *sitl-quad flags, **Fleet options): a real `sitl-quad --count n` with its listeners
    (fleet_client.Fleet); every fleet started is closed (by PID) after the test."""
    started: list[Fleet] = []

    def start(n: int, *args: str, **kw) -> Fleet:
        f = Fleet(n, list(args), **kw)
        started.append(f)
        return f

    yield start
    for f in started:
        f.close()
