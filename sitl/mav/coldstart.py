"""sitl-quad's start: the live vehicle serves at once, its kernels compile in the background.

On a cold numba cache (the first run after install, or after editing a compiled module) numba
compiles sitl's kernels on the first call of each: about 20 s on a quiet host of this 2-core
machine, up to 45 s on a loaded one. The live vehicle (sitl-quad paced, one vehicle) does not wait for that:

1. it starts on the interpreted kernels (sitl.jit.use_interpreted: the same functions, run by
   CPython; a period costs about 0.6 ms instead of 0.1 ms, still far above real time at T =
   0.02 s) and starts a child process, `python -m sitl.mav.coldstart`, that runs `exercise` on a
   throwaway copy of the vehicle. That calls every kernel the live vehicle calls, with the same
   argument types, so numba compiles them there, on the other core (the live loop shares no GIL
   with the compiler), and stores them in its cache; on a warm cache it only loads them;
2. the child reports on its stdout `compiling` at its first compilation, then `done` with the
   signatures it has machine code for (`jit.signatures`). A thread of the vehicle's process then
   loads that machine code from the cache (`jit.load`);
3. at the next period boundary, `Switch` puts the compiled kernels back (jit.use_compiled).

While the child compiles, sitl-quad says so on stderr (the child's own lines name each kernel
and its compile time) and the vehicle sends the STATUSTEXT protocol.COMPILING_TEXT every
protocol.COMPILING_REPEAT_S of simulated time (a ground station that connects later learns it
too), then protocol.COMPILED_TEXT once. Should the child fail, the vehicle switches anyway: the
kernels then compile in its own process on their first call, as they did before this existed.
The child ends with sitl-quad however sitl-quad ends (PR_SET_PDEATHSIG on Linux, else `close`).

Lock-step, fleets and sitl-batch do not come here: they run compiled code from their first
period (a lock-step or batch run is bit-identical for a seed); `announce_compiles` makes any
process say on stderr what numba compiles, and for how long.
"""

from __future__ import annotations

import base64
import json
import logging
import math
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba.core import event

from sitl import frames, jit
from sitl.flight.types import Refused
from sitl.flight.vehicle import Vehicle
from sitl.mav import protocol, streams
from sitl.mav.context import Identity
from sitl.mav.flightlog import FlightLog
from sitl.mav.link import Endpoint, Link
from sitl.mav.mavlink import mavlink
from sitl.mav.scheduler import StreamScheduler
from sitl.mav.server import Server

log = logging.getLogger(__name__)

EXERCISE_S = 2.0
"""Simulated time the throwaway vehicle of `exercise` runs for (every default stream comes due)."""
MAV_SEVERITY_INFO = 6
PR_SET_PDEATHSIG = 1


class Setup(NamedTuple):
    """What the throwaway vehicle of `exercise` copies from the live one (JSON for the child)."""

    params: dict
    paper: str | None
    sysid: int
    home: tuple[float, float, float]


# ----- what numba compiles, said on stderr ---------------------------------------------------------
class _CompileLog(event.Listener):
    """Logs the first compilation of a process, and each outermost one with its duration."""

    def __init__(self, on_first=None):
        self.on_first = on_first
        self.first = True
        self.local = threading.local()

    def on_start(self, ev) -> None:
        depth = getattr(self.local, "depth", 0)
        self.local.depth = depth + 1
        if depth:
            return
        self.local.started = time.monotonic()
        if self.first:
            self.first = False
            log.info("compiling the numba kernels: first run after install or after an edit of a compiled "
                     "module (cached afterwards)")
            if self.on_first is not None:
                self.on_first()

    def on_end(self, ev) -> None:
        self.local.depth -= 1
        if not self.local.depth:
            d = ev.data["dispatcher"].py_func
            log.info("compiled %s.%s in %.1f s", d.__module__, d.__qualname__, time.monotonic() - self.local.started)


def announce_compiles(on_first=None) -> None:
    """From now on, log on stderr what numba compiles in this process (nothing on a warm cache);
    on_first() is called when the first compilation starts."""
    event.register("numba:compile", _CompileLog(on_first))


# ----- the throwaway vehicle -----------------------------------------------------------------------
class _Discard(Endpoint):
    """Frames everything (as a UDP endpoint does) and throws the bytes away."""

    description = "discard"

    def fileno_list(self):
        return []

    def receive(self):
        return []

    def write(self, buf):
        pass

    def close(self):
        self.closed = True


def exercise(setup: Setup, seconds: float = EXERCISE_S) -> None:
    """Run a throwaway copy of the vehicle through the per-period path for `seconds` of simulated
    time (on the ground, then taking off), with every default stream and each stream once more on
    request, on an endpoint that frames and discards: every kernel the live vehicle calls is
    called with the live vehicle's argument types (compiled or loaded from the cache), logging
    from arming on to a temporary folder (SDLOG_MODE 0 whatever the vehicle's)."""
    p = dict(setup.params, sdlog_mode=0.0)
    vehicle = Vehicle(p, np.random.default_rng(0), paper=setup.paper)
    server = Server(vehicle, Link([_Discard(setup.sysid, protocol.VEHICLE_COMPID)]),
                    Identity(setup.sysid, protocol.VEHICLE_COMPID, mavlink.MAV_AUTOPILOT_PX4, frames.Home(*setup.home)),
                    StreamScheduler(protocol.DEFAULT_STREAM_RATES_HZ))
    with tempfile.TemporaryDirectory(prefix="sitl-exercise-") as tmp:
        server.flight_log = FlightLog(Path(tmp), setup.sysid, protocol.VEHICLE_COMPID, mavlink.MAV_TYPE_QUADROTOR)
        _exercise_periods(server, vehicle, setup, max(2, math.ceil(seconds / p["dt"])))
        server.flight_log.close()
    for name in streams.STREAMS:
        server.send_stream(None, name)


def _exercise_periods(server: Server, vehicle: Vehicle, setup: Setup, periods: int) -> None:
    """The periods of exercise(): on the ground, then armed and taking off (logging, so that the
    flight log's packing is compiled too)."""
    for k in range(periods):
        if k == periods // 2 and setup.paper is None:
            try:
                vehicle.arm()
                vehicle.takeoff(None)
            except Refused as exc:
                log.debug("exercise: %s", exc)
        server.period()


def main() -> int:
    """The child: read a Setup (JSON) on stdin, exercise it, say `compiling` at the first
    compilation and `done BASE64` (the pickled jit.signatures) at the end, on stdout."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is sitl-quad's to handle: it ends this child
    raw = json.load(sys.stdin)
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s sitl-quad kernel build %(levelname)s: %(message)s")
    log.setLevel(raw.get("log_level", "INFO"))  # what it compiles; not the throwaway vehicle's texts
    setup = Setup(raw["params"], raw["paper"], raw["sysid"], tuple(raw["home"]))

    def compiling() -> None:
        print("compiling", flush=True)

    announce_compiles(compiling)
    exercise(setup)
    print("done " + base64.b64encode(pickle.dumps(jit.signatures())).decode("ascii"), flush=True)
    return 0


# ----- the vehicle's side --------------------------------------------------------------------------
def _die_with_parent() -> None:
    """In the child before exec: Linux sends it SIGTERM when sitl-quad ends, however it ends."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        log.debug("no PR_SET_PDEATHSIG here: the kernel build ends when it is done")


class Build:
    """The child process that compiles, and the thread that loads what it compiled.

    `compiling` is set when the child says it compiles, `ready` when this process has the machine
    code (or when the child failed: `failed` says why, and the kernels compile on first call).
    `elapsed_s`: seconds from start to ready."""

    def __init__(self, setup: Setup, log_level: str = "INFO", command: list[str] | None = None):
        self.compiling = threading.Event()
        self.ready = threading.Event()
        self.failed: str | None = None
        self.elapsed_s: float | None = None
        self._started = time.monotonic()
        self._proc: subprocess.Popen | None = None
        request = dict(setup._asdict(), log_level=log_level)
        try:
            self._proc = subprocess.Popen(command or [sys.executable, "-m", "sitl.mav.coldstart"], stdin=subprocess.PIPE,
                                          stdout=subprocess.PIPE, text=True, env=dict(os.environ),
                                          preexec_fn=_die_with_parent if sys.platform == "linux" else None)
            self._proc.stdin.write(json.dumps(request))
            self._proc.stdin.close()
        except OSError as exc:
            self._finish(f"cannot start the kernel build: {exc}")
            return
        self._thread = threading.Thread(target=self._follow, name="kernel-build", daemon=True)
        self._thread.start()

    def _follow(self) -> None:
        done = None
        for line in self._proc.stdout:
            word, _, rest = line.strip().partition(" ")
            if word == "compiling":
                self.compiling.set()
            elif word == "done":
                done = rest
        code = self._proc.wait()
        if done is None:
            self._finish(f"the kernel build exited with {code} before it was done")
            return
        try:
            jit.load(pickle.loads(base64.b64decode(done)))
        except Exception as exc:  # noqa: BLE001 - whatever went wrong, the vehicle flies on
            log.exception("loading the compiled kernels failed")
            self._finish(f"loading the compiled kernels failed: {exc}")
            return
        self._finish(None)

    def _finish(self, failed: str | None) -> None:
        self.failed = failed
        self.elapsed_s = time.monotonic() - self._started
        self.ready.set()

    def close(self) -> None:
        """End the child (by its own handle) if it still runs."""
        proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


class Switch:
    """A realtime.Periodic around the live Server: interpreted kernels until `build` is ready,
    compiled from the next period on; while the build compiles, the vehicle says so.

    build: anything with `compiling` and `ready` (threading.Event-like: is_set()), `failed` and
    `elapsed_s` (a Build). Call jit.use_interpreted() before the first period."""

    def __init__(self, server, build, repeat_s: float = protocol.COMPILING_REPEAT_S):
        self.server = server
        self.build = build
        self.repeat_s = repeat_s
        self.switched = False
        self.told_compiling = False
        self._told_at: float | None = None

    def period(self, send: bool = True) -> None:
        if not self.switched:
            self._poll()
        self.server.period(send)

    def handle_incoming(self, send: bool = True) -> int:
        return self.server.handle_incoming(send)

    def send_pending(self) -> None:
        self.server.send_pending()

    def _tell(self, text: str) -> None:
        self.server.v.messages.append((MAV_SEVERITY_INFO, text))

    def describe(self) -> list[str]:
        return self.server.describe()

    def _poll(self) -> None:
        b = self.build
        if b.ready.is_set():
            jit.use_compiled()
            self.switched = True
            if b.failed:
                log.warning("%s; the kernels compile in this process on their first call", b.failed)
            else:
                log.info("compiled kernels in use (%.1f s after start)", b.elapsed_s)
            if self.told_compiling:
                self._tell(protocol.COMPILED_TEXT)
            return
        if not b.compiling.is_set():
            return
        if not self.told_compiling:
            self.told_compiling = True
            log.info("the vehicle runs on the interpreted kernels until their machine code is ready")
        t = self.server.v.t
        if self._told_at is None or t - self._told_at >= self.repeat_s:
            self._told_at = t
            self._tell(protocol.COMPILING_TEXT)


if __name__ == "__main__":
    sys.exit(main())
