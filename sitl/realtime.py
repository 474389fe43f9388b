"""Pacing around the server's control period: real time by absolute deadlines on a monotonic
clock (never a relative sleep, which drifts), faster than real time with a speed factor, or
lock-step, where the simulation advances only when told.

The clock is injected: `WallClock` in production, any object with now() and wait_until(t) in
tests (a fake clock gives a run that is bit-identical to the batch run with the same seed).
"""

from __future__ import annotations

import logging
import selectors
import sys
import time
from typing import Callable, Protocol, TextIO

log = logging.getLogger(__name__)

BEHIND_RESYNC_S = 0.5
"""A loop this far behind its deadlines (wall s) stops catching up and starts afresh."""


class Clock(Protocol):
    def now(self) -> float: ...

    def wait_until(self, deadline: float, sockets: list) -> bool:
        """Wait until `deadline` (s on this clock) or until a socket is readable: True if one is."""
        ...


class WallClock:
    """time.monotonic(), waiting on a selector (epoll where there is one: no 1024-descriptor limit
    as with select()) so that a command is answered at once."""

    def __init__(self):
        self._selector = selectors.DefaultSelector()
        self._unwatchable: set = set()
        self._watched: tuple | None = None

    def now(self) -> float:
        return time.monotonic()

    def wait_until(self, deadline: float, sockets: list) -> bool:
        timeout = deadline - time.monotonic()
        if timeout <= 0.0:
            return False
        if not self._watch(sockets):
            return True  # a socket that cannot be watched: reading it tells its endpoint what is wrong
        return bool(self._selector.select(timeout))

    def _watch(self, sockets) -> bool:
        """Watch exactly `sockets` for reading; False when one of them newly cannot be (a bad descriptor).
        The same tuple object as last time (a fleet's thousand sockets) is taken as unchanged."""
        if type(sockets) is tuple and sockets is self._watched:
            return True
        want = set(sockets)
        self._unwatchable &= want
        for key in list(self._selector.get_map().values()):
            if key.fileobj not in want:
                try:
                    self._selector.unregister(key.fileobj)
                except (KeyError, ValueError):
                    log.debug("socket %r was no longer registered", key.fileobj)
        ok = True
        registered = {key.fileobj for key in self._selector.get_map().values()}
        for sock in want - registered - self._unwatchable:
            try:
                self._selector.register(sock, selectors.EVENT_READ)
            except (KeyError, ValueError, OSError) as exc:
                log.debug("cannot watch socket %r: %s", sock, exc)
                self._unwatchable.add(sock)
                ok = False
        self._watched = sockets if ok and type(sockets) is tuple and not self._unwatchable else None
        return ok

    def close(self) -> None:
        self._selector.close()


class Periodic(Protocol):
    """What the pacing drives (sitl.mav.server.Server, sitl.mav.fleetserver.FleetServer)."""

    def period(self, send: bool = True) -> None: ...

    def handle_incoming(self, send: bool = True) -> int: ...

    def send_pending(self) -> None: ...


def run_paced(server: Periodic, clock: Clock, period_s: float, speed: float, sockets: Callable[[], list],
              periods: int | None = None) -> int:
    """Run `periods` control periods (None: until interrupted), the k-th due at t0 + k T / speed,
    where t0 is when the first period is done: the clock starts when the loop is ready (whatever
    the first period cost, the vehicle's simulated time then tracks the wall clock from its first
    HEARTBEAT, with no burst of periods to catch up).

    Between deadlines, messages are handled as they arrive. Returns the number of periods run.
    """
    wall_period = period_s / speed
    start = 0.0
    k = 0
    warned_behind = False
    while periods is None or k < periods:
        server.period()
        k += 1
        if k == 1:
            start = clock.now()
        deadline = start + k * wall_period
        late = clock.now() - deadline
        if late > BEHIND_RESYNC_S:
            start += late
            deadline += late
            if not warned_behind:
                log.warning("running %.2f s behind real time x%g: the machine is too slow or stalled; "
                            "resynchronising", late, speed)
                warned_behind = True
        while clock.wait_until(deadline, sockets()):
            server.handle_incoming()
    return k


def run_lockstep(server: Periodic, commands: TextIO, out: TextIO, period_s: float) -> int:
    """Advance only when told: `step N` runs N periods and answers `stepped K t=SECONDS`;
    `quit` (or end of input) stops. Returns the number of periods run.

    The frames of the N periods leave in full datagrams as they fill and the rest when the step
    ends, before its answer (docs/protocol.md): every frame is on the wire when `stepped` is
    read, and a fast run pays one send per ~1400 bytes instead of one per period."""
    k = 0
    for line in commands:
        words = line.split()
        if not words:
            continue
        if words[0] == "quit":
            break
        if words[0] == "step" and len(words) <= 2:
            try:
                n = int(words[1]) if len(words) == 2 else 1
            except ValueError:
                n = -1
            if n >= 0:
                for _ in range(n):
                    server.period(send=False)
                server.send_pending()
                k += n
                out.write(f"stepped {k} t={k * period_s:.6f}\n")
                out.flush()
                continue
        out.write(f"error: expected 'step N' (N >= 0) or 'quit', got {line.strip()!r}\n")
        out.flush()
    return k


def run(server, args, dt: float, sockets, close) -> int:
    """Print the links and `ready`, then drive server (a Periodic) paced (args.speed) or lock-step
    (args.lockstep) until the end of input or Ctrl-C; close() at the end. Returns the exit status
    (0). sitl-quad's single vehicle and its fleet (sitl.cli, sitl.fleetcli) both run this."""
    for line in server.describe():
        print(line)
    print("ready", flush=True)
    try:
        if args.lockstep:
            run_lockstep(server, sys.stdin, sys.stdout, dt)
        else:
            run_paced(server, WallClock(), dt, args.speed, sockets)
    except KeyboardInterrupt:
        log.info("interrupted")
    finally:
        close()
    return 0
