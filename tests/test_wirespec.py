"""The compiled frames of sitl.mav.wirespec against the stream functions framed by sitl.mav.framing."""

import math

import numpy as np
import pytest

from sitl import frames, params
from sitl.mav import framing, snapshot, streams, wirespec
from sitl.mav.link import Link
from sitl.mav.mavlink import mavlink
from sitl.mav.server import Identity, Server
from sitl.flight.vehicle import Vehicle

HOME = frames.Home(47.397742, 8.545594, 488.0)


def _server(scenario="4.2", seed=3):
    v = Vehicle(params.defaults(), np.random.default_rng(seed), paper=scenario)
    return v, Server(v, Link([]), Identity(7, 1, mavlink.MAV_AUTOPILOT_PX4, HOME))


def _compare(server, v, seq):
    st = server.status()
    for name, index in wirespec.INDEX.items():
        snap = snapshot.take(v, HOME)
        want = framing.frame(streams.STREAMS[name](snap, st, server.packing), seq, 7, 1)
        floats, ints = snap.wire_arrays()
        got = wirespec.frames(np.array([index]), floats, ints, st.time_boot_ms, snap.time_usec, seq, 7, 1)
        assert got == want, name


def test_every_compiled_message_is_the_stream_functions_frame():
    v, server = _server()
    for k in range(300):
        server.period()
        if k % 7 == 0:
            _compare(server, v, k % 256)


def test_extreme_and_non_finite_values_frame_alike():
    """NaN, infinities and values beyond every field's range: the same clamps and NaNs."""
    v, server = _server("4.1", 5)
    for _ in range(20):
        server.period()
    rng = np.random.default_rng(9)
    for trial in range(40):
        s = v.last_sample
        for a in (s.truth, s.est, s.truth_acc):
            a[:] = rng.normal(scale=10.0 ** rng.integers(0, 12), size=a.shape)
            a[rng.integers(0, a.size)] = [math.nan, math.inf, -math.inf, 1e300][trial % 4]
        v.state.P[rng.integers(0, 6), 0, 0] = [math.nan, math.inf, 1e300, -1.0][trial % 4]
        _compare(server, v, trial)


def test_several_frames_in_one_buffer_are_the_frames_in_a_row():
    v, server = _server()
    for _ in range(50):
        server.period()
    st, snap = server.status(), snapshot.take(v, HOME)
    names = list(wirespec.INDEX)
    floats, ints = snap.wire_arrays()
    got = wirespec.frames(np.array([wirespec.INDEX[n] for n in names]), floats, ints, st.time_boot_ms,
                          snap.time_usec, 250, 7, 1)
    want = b"".join(framing.frame(streams.STREAMS[n](snapshot.take(v, HOME), st, server.packing), (250 + i) % 256, 7, 1)
                    for i, n in enumerate(names))
    assert got == want


def test_the_spec_covers_every_wire_field():
    for name in wirespec.SOURCES:
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
        assert len(wirespec.SOURCES[name]) == sum(max(n, 1) for n in cls.array_lengths), name
    with pytest.raises(KeyError):
        wirespec.INDEX["HEARTBEAT"]
