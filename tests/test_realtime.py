"""The real-time loop, driven by a fake clock and a fake link, against the batch run."""

import io

import numpy as np

from sitl import frames, params, realtime, scenarios

from sitl.campaign import batch
from sitl.mav.context import Identity
from sitl.mav.link import Endpoint, Link
from sitl.mav.mavlink import mavlink
from sitl.mav.server import Server
from sitl.flight.vehicle import Vehicle


class FakeClock:
    """Simulated wall time: waiting jumps straight to the deadline; no socket is ever readable."""

    def __init__(self):
        self.t = 100.0
        self.waits = []

    def now(self):
        return self.t

    def wait_until(self, deadline, sockets):
        self.waits.append(deadline)
        self.t = max(self.t, deadline)
        return False


class RecordingEndpoint(Endpoint):
    """An in-memory endpoint: keeps every frame written to it, receives nothing."""

    description = "memory"

    def __init__(self):
        super().__init__(1, 1)
        self.frames = []

    def fileno_list(self):
        return []

    def receive(self):
        return []

    def write(self, buf):
        self.frames.append(bytes(buf))

    def close(self):
        pass


class Recorder:
    def __init__(self, server):
        self.server = server
        self.samples = []

    def period(self):
        self.server.period()
        s = self.server.v.last_sample  # valid until the next period: keep a copy
        self.samples.append(s._replace(**{f: np.copy(a) for f, a in s._asdict().items() if isinstance(a, np.ndarray)}))

    def handle_incoming(self):
        return self.server.handle_incoming()


def _server(scenario="4.1", seed=5, dt=0.2, paper=True, ep=None):
    p = params.with_overrides(params.defaults(), {"dt": dt, "ground": 1})
    p = scenarios.scenario_params(p, scenarios.SCENARIOS[scenario])
    ep = RecordingEndpoint() if ep is None else ep
    vehicle = Vehicle(p, np.random.default_rng(seed), paper=scenario if paper else None)
    ident = Identity(1, 1, mavlink.MAV_AUTOPILOT_PX4, frames.Home(47.0, 8.0, 500.0))
    return Server(vehicle, Link([ep]), ident), ep, p


def test_paced_loop_with_fake_clock_is_bit_identical_to_the_batch_run():
    server, _, p = _server()
    rec = Recorder(server)
    clock = FakeClock()
    n = realtime.run_paced(rec, clock, p["dt"], 4.0, lambda: [], periods=200)
    assert n == 200
    np.testing.assert_allclose(np.diff(clock.waits), p["dt"] / 4.0)  # absolute deadlines, T / speed apart
    tr = batch.run(p, scenarios.SCENARIOS["4.1"], [5])
    for field in ("truth", "est", "P", "u", "y"):
        live = np.stack([getattr(s, field) for s in rec.samples])
        np.testing.assert_array_equal(live, getattr(tr, field)[0], err_msg=field)


def test_lockstep_same_seed_same_bytes_and_steps_on_command():
    outputs = []
    for _ in range(2):
        server, ep, p = _server("4.2", seed=9, dt=0.02, paper=False)
        out = io.StringIO()
        k = realtime.run_lockstep(server, io.StringIO("step 30\nstep 20\nbogus\nquit\nstep 5\n"), out, p["dt"])
        assert k == 50
        assert out.getvalue().splitlines()[:2] == ["stepped 30 t=0.600000", "stepped 50 t=1.000000"]
        assert out.getvalue().splitlines()[2].startswith("error:")
        outputs.append(b"".join(ep.frames))
    assert outputs[0] == outputs[1] and len(outputs[0]) > 10_000
    server, ep, p = _server("4.2", seed=10, dt=0.02, paper=False)
    realtime.run_lockstep(server, io.StringIO("step 50\n"), io.StringIO(), p["dt"])
    assert b"".join(ep.frames) != outputs[0]


def test_paced_loop_falls_behind_then_resynchronises_instead_of_bursting():
    server, _, p = _server()

    class StallingClock(FakeClock):
        def now(self):
            if len(self.waits) == 3:
                self.t += 5.0  # the OS stalled the process for 5 s
                self.waits.append(None)
            return self.t

        def wait_until(self, deadline, sockets):
            self.waits.append(deadline)
            self.t = max(self.t, deadline)
            return False

    clock = StallingClock()
    realtime.run_paced(server, clock, p["dt"], 1.0, lambda: [], periods=10)
    deadlines = [w for w in clock.waits if w is not None]
    gaps = np.diff(deadlines)
    assert np.all(gaps > 0) and gaps.max() > 4.0 and np.allclose(np.sort(gaps)[:-1], p["dt"])


def test_the_clock_starts_when_the_first_period_is_out_so_time_boot_ms_tracks_the_wall_from_0():
    """A first period that costs 0.3 s (loading kernels, say) delays the first HEARTBEAT, not the
    vehicle's clock: ATTITUDE.time_boot_ms starts at 0 and keeps to the wall clock from there,
    with no burst of periods to catch up (each period waits for its deadline)."""
    clock = FakeClock()

    class TimedEndpoint(RecordingEndpoint):
        def write(self, buf):
            self.frames.append((clock.t, bytes(buf)))

    server, ep, p = _server("4.2", seed=3, dt=0.02, paper=False, ep=TimedEndpoint())

    class SlowFirstPeriod:
        def __init__(self):
            self.n = 0

        def period(self):
            if self.n == 0:
                clock.t += 0.3
            self.n += 1
            server.period()

        def handle_incoming(self):
            return server.handle_incoming()

    realtime.run_paced(SlowFirstPeriod(), clock, p["dt"], 1.0, lambda: [], periods=100)
    assert len(clock.waits) == 100 and np.all(np.array(clock.waits) > 100.3)  # a wait before every period
    parser = mavlink.MAVLink(None)
    attitude = [(wall, m.time_boot_ms) for wall, buf in ep.frames for m in parser.parse_buffer(buf) or []
                if m.get_type() == "ATTITUDE"]
    assert len(attitude) > 40 and attitude[0][1] == 0
    first_wall = attitude[0][0]
    for wall, boot_ms in attitude:
        assert abs(boot_ms / 1000.0 - (wall - first_wall)) < 1e-3, (wall - first_wall, boot_ms)
