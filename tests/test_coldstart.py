"""sitl.mav.coldstart: the switch from the interpreted to the compiled kernels (with fakes), the child
process protocol (with stand-in children), and the throwaway vehicle that fills the cache."""

import base64
import json
import logging
import os
import pickle
import subprocess
import sys
import textwrap
import threading
from collections import deque
from pathlib import Path

import pytest

from sitl import jit, params
from sitl.mav import coldstart, protocol

ROOT = Path(__file__).resolve().parents[1]


class FakeBuild:
    def __init__(self):
        self.compiling = threading.Event()
        self.ready = threading.Event()
        self.failed = None
        self.elapsed_s = 1.5


class FakeVehicle:
    def __init__(self):
        self.messages = deque()
        self.t = 0.0


class FakeServer:
    """Counts periods, and records whether each ran interpreted; its vehicle's time advances 0.1 s."""

    def __init__(self):
        self.v = FakeVehicle()
        self.modes = []

    def period(self, send=True):
        self.modes.append(jit.interpreting())
        self.v.t += 0.1

    def handle_incoming(self, send=True):
        return 0

    def send_pending(self):
        pass

    def describe(self):
        return ["link fake"]


@pytest.fixture
def switch():
    jit.use_interpreted()
    build, server = FakeBuild(), FakeServer()
    try:
        yield coldstart.Switch(server, build, repeat_s=1.0), build, server
    finally:
        jit.use_compiled()


def _texts(server):
    return [text for _, text in server.v.messages]


def test_interpreted_until_the_build_is_ready_then_compiled_from_the_next_period(switch):
    sw, build, server = switch
    for _ in range(5):
        sw.period()
    build.ready.set()
    for _ in range(3):
        sw.period()
    assert server.modes == [True] * 5 + [False] * 3
    assert not jit.interpreting() and sw.switched
    assert _texts(server) == []  # nothing compiled (a warm cache): nothing to tell
    assert sw.describe() == ["link fake"]


def test_while_compiling_the_vehicle_says_so_every_repeat_s_then_once_that_it_is_done(switch, caplog):
    sw, build, server = switch
    sw.period()
    assert _texts(server) == []
    build.compiling.set()
    with caplog.at_level(logging.INFO, logger="sitl.mav.coldstart"):
        for _ in range(25):  # 2.5 s of simulated time at 0.1 s a period
            sw.period()
        assert _texts(server) == [protocol.COMPILING_TEXT] * 3  # at 0.1, 1.1 and 2.1 s
        assert all(severity == 6 for severity, _ in server.v.messages)  # MAV_SEVERITY_INFO
        build.ready.set()
        sw.period()
        sw.period()
    assert _texts(server) == [protocol.COMPILING_TEXT] * 3 + [protocol.COMPILED_TEXT]
    said = [r.getMessage() for r in caplog.records]
    assert sum("interpreted kernels" in m for m in said) == 1
    assert any("compiled kernels in use (1.5 s after start)" in m for m in said)
    assert len(protocol.COMPILING_TEXT) <= 50 and len(protocol.COMPILED_TEXT) <= 50  # one STATUSTEXT each


def test_a_failed_build_switches_anyway_and_says_why(switch, caplog):
    sw, build, server = switch
    build.failed = "the kernel build exited with 1 before it was done"
    build.ready.set()
    with caplog.at_level(logging.WARNING, logger="sitl.mav.coldstart"):
        sw.period()
    assert server.modes == [False] and sw.switched
    assert any("exited with 1" in r.getMessage() and "first call" in r.getMessage() for r in caplog.records)


SETUP = coldstart.Setup({"dt": 0.02}, None, 1, (47.0, 8.0, 500.0))


def _child(script: str) -> list[str]:
    """A stand-in for `python -m sitl.mav.coldstart` that reads its request and runs `script`."""
    return [sys.executable, "-c", "import sys, json; request = json.load(sys.stdin)\n" + script]


def _wait(build):
    assert build.ready.wait(60), "the build never got ready"
    build.close()


def test_build_follows_the_child_compiling_then_done_and_loads_what_it_names():
    sigs = base64.b64encode(pickle.dumps(jit.signatures())).decode()
    build = coldstart.Build(SETUP, command=_child(
        "assert request['sysid'] == 1 and request['home'] == [47.0, 8.0, 500.0]\n"
        f"print('compiling', flush=True)\nprint('done {sigs}', flush=True)"))
    _wait(build)
    assert build.compiling.is_set() and build.failed is None and build.elapsed_s > 0


def test_build_of_a_warm_cache_never_says_compiling():
    empty = base64.b64encode(pickle.dumps([])).decode()
    build = coldstart.Build(SETUP, command=_child(f"print('done {empty}')"))
    _wait(build)
    assert not build.compiling.is_set() and build.failed is None


@pytest.mark.parametrize("script, why", [
    ("print('compiling', flush=True)\nsys.exit(3)", "exited with 3 before it was done"),
    ("print('done not-base64-pickle')", "loading the compiled kernels failed"),
])
def test_build_that_fails_is_ready_with_the_reason(script, why):
    build = coldstart.Build(SETUP, command=_child(script))
    _wait(build)
    assert build.failed is not None and why in build.failed


def test_build_that_cannot_start_is_ready_with_the_reason():
    build = coldstart.Build(SETUP, command=["/nonexistent/sitl-kernel-build"])
    assert build.ready.is_set() and "cannot start" in build.failed
    build.close()


def test_build_close_ends_a_child_that_still_runs():
    build = coldstart.Build(SETUP, command=_child("import time\nprint('compiling', flush=True)\ntime.sleep(60)"))
    assert build.compiling.wait(60)
    build.close()
    assert build.ready.wait(10) and "before it was done" in build.failed


EXERCISE_COVERS = textwrap.dedent("""
    import json, sys
    import numpy as np
    from sitl import frames, jit, params
    from sitl.flight.vehicle import Vehicle
    from sitl.mav import coldstart, streams
    from sitl.mav.context import Identity
    from sitl.mav.link import Link
    from sitl.mav.mavlink import mavlink
    from sitl.mav.server import Server

    def compiled():
        return {f"{n} {s}" for n, d in jit.dispatchers().items() for s in d.signatures}

    p = params.with_overrides(params.vehicle_defaults(), {"dt": 0.02})
    coldstart.exercise(coldstart.Setup(dict(p), sys.argv[1] or None, 1, (47.39, 8.54, 488.0)))
    exercised = compiled()
    v = Vehicle(p, np.random.default_rng(7), paper=sys.argv[1] or None)
    server = Server(v, Link([coldstart._Discard(1, 1), coldstart._Discard(1, 1)]),
                    Identity(1, 1, mavlink.MAV_AUTOPILOT_PX4, frames.Home(47.39, 8.54, 488.0)))
    for k in range(400):
        if k == 50 and not sys.argv[1]:
            v.arm()
            v.takeoff(3.0)
        server.period()
    for name in streams.STREAMS:
        server.send_stream(None, name)
    print(json.dumps({"exercised": sorted(exercised), "more": sorted(compiled() - exercised),
                      "z": float(v.estimate[2])}))
""")


@pytest.mark.parametrize("paper", ["", "4.1"])
def test_the_throwaway_vehicle_reaches_every_kernel_the_live_one_calls(paper):
    """In a fresh process: after `exercise`, a vehicle flying (or the paper's experiment) with
    every stream needs no signature that exercise did not already compile or load."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", EXERCISE_COVERS, paper], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.splitlines()[-1])
    assert result["more"] == [], "the live vehicle called kernels exercise did not reach"
    names = {line.split(" ")[0] for line in result["exercised"]}
    assert {"sitl.mav.snapshot._wire_parts", "sitl.mav.wirespec.frames_into", "sitl.mav.fields.clamped"} <= names
    assert any(n.startswith("sitl.kernels.step_") for n in names)
    assert result["z"] > 1.0 if not paper else result["z"] > 0.3
