"""sitl.jit: the compiled functions run by the interpreter (what the live vehicle runs while its
kernels compile, sitl.mav.coldstart) give the same numbers and the same bytes as their machine code,
and an interpreted vehicle compiles nothing."""

import json
import logging
import math
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np
import pytest

from sitl import battery, frames, jit, kernels, loop, params, scenarios, smc
from sitl.flight import envelope
from sitl.mav import snapshot, wirespec

from tests.test_realtime import _server

ROOT = Path(__file__).resolve().parents[1]
SEED = 20261218


@pytest.fixture
def interpreted():
    jit.use_interpreted()
    try:
        yield
    finally:
        jit.use_compiled()


def _compiled_names():
    """(module, name) -> dispatcher for every name of a loaded sitl module bound to one."""
    out = {}
    for name, module in list(sys.modules.items()):
        if module is not None and name.startswith("sitl"):
            for key, value in list(vars(module).items()):
                if jit._ours(value):
                    out[name, key] = value
    return out


def test_use_interpreted_rebinds_every_compiled_name_and_use_compiled_puts_back_the_same_objects():
    before = _compiled_names()
    assert ("sitl.kernels", "step_one") in before and ("sitl.mav.snapshot", "_wire_parts") in before
    assert ("sitl.flight.envelope", "breach_code") in before and ("sitl.battery", "_discharged_by_rotors") in before
    assert not jit.interpreting()
    jit.use_interpreted()
    try:
        assert jit.interpreting()
        for (module, key), d in before.items():
            now = vars(sys.modules[module])[key]
            if d.py_func.__module__ in jit.COMPILED_ONLY:
                assert now is d, f"{module}.{key} is never interpreted"
            else:
                assert isinstance(now, jit.Interpreted) and now.dispatcher is d, f"{module}.{key}"
        assert set(jit.dispatchers().values()) == set(before.values())
    finally:
        jit.use_compiled()
    assert not jit.interpreting()
    assert _compiled_names() == before


def test_an_interpreted_function_is_the_dispatchers_own_code_calling_interpreted_functions():
    fn = jit.interpreted(kernels.step_one)
    assert fn.__code__ is kernels.step_one.py_func.__code__
    assert fn.__globals__["vehicle_period"] is jit.interpreted(kernels.vehicle_period)
    assert not jit._ours(fn.__globals__["vehicle_period"])
    wire = jit.interpreted(snapshot._wire_parts)
    assert wire.__globals__["frames"].kinematics_ned_into is jit.interpreted(frames.kinematics_ned_into)
    assert wire.__globals__["fields"].wire_f32.__code__ is snapshot.fields.wire_f32.py_func.__code__


def _random_states(rng, n):
    x = rng.normal(scale=0.5, size=(n, 12))
    x[:, 3:5] = rng.uniform(-0.6, 0.6, (n, 2))
    x[:, 5] = rng.uniform(-4.0, 4.0, n)
    return x


@pytest.mark.parametrize("over", [{}, {"filter": "adaptive"}, {"dt": 0.01, "controller": "paper"},
                                  {"rotor_clip": "clip", "ground": 0, "filter": "paper"}])
def test_one_period_interpreted_is_bit_identical_to_compiled(over):
    p = params.with_overrides(params.defaults(), {"dt": 0.02, "ground": 1} | over)
    noise = scenarios.SCENARIOS["4.2"].noise._replace(start_s=0.0)
    ref = smc.hold(np.array([0.8, -0.3, 1.5, 0.0, 0.0, 0.4]))
    rng = np.random.default_rng(SEED)
    for i, x in enumerate(_random_states(rng, 25)):
        s = loop.initial_state(p, x0=x)
        for _ in range(3):  # a filter with some history
            s, _ = loop.step(s, ref, p, noise, np.random.default_rng(i))
        armed = i % 5 != 0
        compiled = loop.step(s, ref, p, noise, np.random.default_rng(i), armed)
        jit.use_interpreted()
        try:
            interp = loop.step(s, ref, p, noise, np.random.default_rng(i), armed)
        finally:
            jit.use_compiled()
        for name, a, b in zip(loop.VehicleState._fields + loop.Sample._fields, compiled[0] + compiled[1],
                              interp[0] + interp[1]):
            if a is None:
                assert b is None
            else:
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)


def test_the_vehicle_on_the_wire_is_byte_identical_interpreted_and_compiled():
    """What the live vehicle sends while its kernels compile is what it sends once they have:
    the same seed gives the same frames, stream functions instead of compiled framing included."""
    outputs = []
    for interpret in (False, True):
        if interpret:
            jit.use_interpreted()
        try:
            server, ep, _ = _server("4.2", seed=9, dt=0.02, paper=False)
            for k in range(300):
                if k == 20:
                    server.v.arm()
                    server.v.takeoff(2.0)
                server.period()
        finally:
            jit.use_compiled()
        outputs.append((b"".join(ep.frames), server.v.estimate))
    assert len(outputs[0][0]) > 50_000 and outputs[0][1][2] > 1.0  # it flew
    assert outputs[0][0] == outputs[1][0]
    np.testing.assert_array_equal(outputs[0][1], outputs[1][1])


def _wire(parts, est, acc, truth, truth_acc, P):
    f = np.empty(2 * snapshot._N_FLOATS + snapshot._COV_LAYOUT["size"])
    n = np.empty(2 * snapshot._N_INTS, dtype=np.int64)
    snapshot._wire_parts(parts, est, acc, truth, truth_acc, P, 47.4, 8.5, 488.0, f, n)
    return f, n


def test_wire_battery_and_envelope_kernels_interpreted_equal_compiled_with_nan_and_extremes(interpreted):
    rng = np.random.default_rng(SEED)
    row = battery.row_array(params.defaults())
    for i in range(60):
        est, truth = _random_states(rng, 2) * (1.0 if i % 3 else 1e4)
        acc, truth_acc = rng.normal(size=(2, 6)) * (1.0 if i % 4 else 1e6)
        P = np.abs(rng.normal(size=(6, 2, 2)))
        if i % 7 == 0:
            est[rng.integers(12)] = math.nan
            P[rng.integers(6), 0, 0] = math.nan
        args = (7, est, acc, truth, truth_acc, P)
        got = _wire(*args)
        jit.use_compiled()
        want = _wire(*args)
        jit.use_interpreted()
        np.testing.assert_allclose(got[0], want[0], rtol=1e-15, atol=0.0)  # hypot: CPython's own, to 1 ulp
        np.testing.assert_array_equal(got[1], want[1])
        omega = np.abs(rng.normal(scale=600.0, size=4))
        charge = float(rng.uniform(0.0, 6000.0))
        got_b = battery._discharged_by_rotors(charge, 10.0, 1, omega, 0.02, row)
        got_e = envelope.breach_code(truth)
        jit.use_compiled()
        assert got_b == battery._discharged_by_rotors(charge, 10.0, 1, omega, 0.02, row)
        assert got_e == envelope.breach_code(truth)
        jit.use_interpreted()
    x = np.zeros(12)
    for value, code in ((math.inf, 1), (math.nan, 1), (2e4, 2)):
        x[0] = value
        assert envelope.breach_code(x) == code


def test_a_value_the_interpreter_refuses_runs_compiled_with_one_warning(interpreted, caplog):
    x, acc, out = np.zeros(12), np.zeros(6), np.empty(22)
    x[3] = math.inf  # math.sin(inf) raises in Python; machine code gives NaN
    with caplog.at_level(logging.WARNING, logger="sitl.jit"):
        frames.kinematics_ned_into(x, acc, 47.0, 8.0, 500.0, out)
        frames.kinematics_ned_into(x, acc, 47.0, 8.0, 500.0, out)
    assert isinstance(frames.kinematics_ned_into, jit.Interpreted)
    want = np.empty(22)
    frames.kinematics_ned_into.dispatcher(x, acc, 47.0, 8.0, 500.0, want)
    np.testing.assert_array_equal(out, want)
    assert np.isnan(out[12:19]).any()
    refused = [r for r in caplog.records if "refused a value" in r.getMessage()]
    assert len(refused) == 1 and "kinematics_ned_into" in refused[0].getMessage()


def test_signatures_pickle_and_load_again():
    import pickle

    sigs = pickle.loads(pickle.dumps(jit.signatures()))
    names = {f"{m}.{q}" for m, q, _ in sigs}
    assert "sitl.kernels.step_one" in names
    jit.load(sigs)  # already there: nothing to do, nothing raised


COMPILES_NOTHING = textwrap.dedent("""
    import json, sys
    from numba.core import event
    from sitl import jit
    from sitl.mav.coldstart import _Discard
    import numpy as np
    from sitl import frames, params
    from sitl.mav import streams
    from sitl.mav.context import Identity
    from sitl.mav.link import Link
    from sitl.mav.mavlink import mavlink
    from sitl.mav.server import Server
    from sitl.flight.vehicle import Vehicle

    class Count(event.Listener):
        n = 0
        def on_start(self, ev):
            Count.n += 1
        def on_end(self, ev):
            pass

    event.register("numba:compile", Count())
    jit.use_interpreted()
    p = params.with_overrides(params.vehicle_defaults(), {"dt": 0.02})
    v = Vehicle(p, np.random.default_rng(1), paper=sys.argv[1] or None)
    server = Server(v, Link([_Discard(1, 1), _Discard(1, 1)]),
                    Identity(1, 1, mavlink.MAV_AUTOPILOT_PX4, frames.Home(47.39, 8.54, 488.0)))
    for k in range(200):
        if k == 20 and not sys.argv[1]:
            v.arm()
            v.takeoff(2.0)
        server.period()
    for name in streams.STREAMS:
        server.send_stream(None, name)
    print(json.dumps({"compiles": Count.n, "z": float(v.estimate[2]),
                      "compiled": sorted(n for n, d in jit.dispatchers().items() if d.signatures)}))
""")


@pytest.mark.parametrize("paper", ["", "4.1"])
def test_an_interpreted_vehicle_compiles_nothing_on_a_cold_cache(paper):
    """In a fresh process with an empty numba cache: periods on the ground, armed and climbing
    (or the paper's experiment), every stream, and not one function compiled or loaded."""
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT))
        out = subprocess.run([sys.executable, "-c", COMPILES_NOTHING, paper], capture_output=True, text=True,
                             env=env, cwd=ROOT, timeout=300)
        assert out.returncode == 0, out.stderr
        result = json.loads(out.stdout.splitlines()[-1])
        assert not os.listdir(cache) or not any(Path(cache).rglob("*.nbc"))
    assert result["compiles"] == 0 and result["compiled"] == []
    assert result["z"] > 0.3  # it flew, interpreted
