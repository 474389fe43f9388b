"""The snapshot's compiled telemetry (sitl.mav.snapshot) against the field rules one by one
(sitl.mav.fields) and sitl.frames: the same numbers the streams computed field by field before."""

import math

import numpy as np

from sitl import frames
from sitl.mav import fields, snapshot

HOME = frames.Home(47.397742, 8.545594, 488.0)


def _states(n, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(scale=30.0, size=(n, 12))
    acc = rng.normal(scale=30.0, size=(n, 6))
    x[::7, 0] = 1e12  # beyond int32 in mm and degE7
    x[1::7, 7] = math.nan
    x[2::7, 8] = math.inf
    acc[3::7, 2] = -1e9
    x[4::7, 5] = math.nan  # heading unknown
    return x, acc


def test_kinematics_integers_follow_the_field_rules():
    x, acc = _states(400, 5)
    for xi, ai in zip(x, acc):
        k = snapshot._kinematics(xi, ai, HOME)
        v = frames.kinematics_ned_one(xi, ai, HOME)
        w = fields.wire_floats(v)
        assert k.pos_ned_m + k.vel_ned_m_s + k.acc_ned_m_s2 == w[0:9] or any(map(math.isnan, w[0:9]))
        assert (k.lat_e7, k.lon_e7, k.alt_mm) == (fields.e7(w[19]), fields.e7(w[20]), fields.mm(w[21]))
        assert k.rel_alt_mm == fields.mm(-w[2])
        assert k.vel_cm_s == [fields.cm_s(c) for c in w[3:6]]
        assert k.hdg_cdeg == fields.hdg_cdeg(w[11])
        assert k.acc_mg == [fields.clamped_int(a / 9.80665 * 1000.0, fields.INT16) for a in w[6:9]]
        speed = math.hypot(w[3], w[4])
        assert k.groundspeed_cm_s == fields.clamped_int(100.0 * speed, fields.UINT16)
        # numba's hypot may differ from CPython's in the last bit of a double (the field is a float32)
        assert math.isclose(k.groundspeed_m_s, fields.f32(speed), rel_tol=1e-15) or (
            math.isnan(speed) and math.isnan(k.groundspeed_m_s))
        assert all(isinstance(i, int) for i in (k.lat_e7, k.alt_mm, k.hdg_cdeg, *k.vel_cm_s, *k.acc_mg))


def test_kinematics_from_vector_is_the_compiled_path():
    x, acc = _states(50, 6)
    for xi, ai in zip(x, acc):
        a = snapshot._kinematics(xi, ai, HOME)
        b = snapshot.kinematics_from_vector(frames.kinematics_ned_one(xi, ai, HOME))
        assert repr(a) == repr(b)  # repr: NaN == NaN


def test_covariance_triangles():
    rng = np.random.default_rng(7)
    P = np.abs(rng.normal(size=(6, 2, 2)))
    P[2, 0, 0] = math.inf
    out = np.empty(snapshot._COV_LAYOUT["size"])
    snapshot._wire_covariances(P, out)
    c = out.tolist()
    pose21, cov45 = c[15:36], c[57:102]
    want21 = fields.wire_floats(frames.upper_triangle_21(P[:, 0, 0]))
    assert repr(pose21) == repr(want21)
    full = np.zeros((9, 9))
    for a in range(3):
        full[a, a], full[a + 3, a + 3], full[a, a + 3] = P[a, 0, 0], P[a, 1, 1], P[a, 0, 1]
    full[:, 6:] = math.nan
    want45 = fields.wire_floats([full[i, j] for i in range(9) for j in range(i, 9)])
    assert repr(cov45) == repr(want45)


def test_rows_at_once_equal_one_by_one():
    x, acc = _states(40, 8)
    homes = np.array([[47.0 + i * 1e-3, 8.0 - i * 1e-3, 400.0 + i] for i in range(40)]).T.copy()
    rows = [3, 0, 17, 39, 22]
    got = snapshot.kinematics_rows(rows, x, acc, homes)
    for i, (k, f, n) in zip(rows, got):
        assert repr(k) == repr(snapshot._kinematics(x[i], acc[i], frames.Home(*homes[:, i])))
        assert repr(k) == repr(snapshot._split(f.tolist(), n.tolist()))


def test_each_stream_reads_only_the_parts_its_needs_entry_names():
    """A snapshot told a stream's NEEDS converts once when that stream runs: the table is complete."""
    from sitl import params
    from sitl.mav import streams
    from sitl.mav.link import Link
    from sitl.mav.server import Identity, Server
    from sitl.mav.mavlink import mavlink
    from sitl.flight.vehicle import Vehicle

    v = Vehicle(params.defaults(), np.random.default_rng(2), paper="4.2")
    server = Server(v, Link([]), Identity(1, 1, mavlink.MAV_AUTOPILOT_PX4, HOME))
    for _ in range(20):
        server.period()
    st = server.status()
    calls = []
    real = snapshot._wire_parts

    def counting(parts, *args):
        calls.append(parts)
        return real(parts, *args)

    snapshot._wire_parts = counting
    try:
        for name, fn in streams.STREAMS.items():
            calls.clear()
            snap = snapshot.take(v, HOME)
            snap.needs(streams.NEEDS[name])
            fn(snap, st, server.packing)
            want = [int(streams.NEEDS[name])] if streams.NEEDS[name] else []
            assert calls == want, name
    finally:
        snapshot._wire_parts = real
