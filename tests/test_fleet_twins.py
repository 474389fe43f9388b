"""A fleet of 3 (sitl.flight.vehicle.fleet_of) against its 3 single twins (fleets of one), bit for bit per period.

Vehicle i of a fleet has its own parameters, generator and paper scenario; a single Vehicle with the
same seed, parameters and scenario must give the same numbers and the same discrete state in every
period: every scenario of sitl/scenarios.py (qstep switches its process noise on at 20 s), a fleet
mixing them, and the scripted flight of tests/vehicle_script.py (every command, mode and failsafe,
parameter changes, a crash, reboots) flown by three vehicles at once.
"""

from __future__ import annotations

import numpy as np
import pytest

from sitl import scenarios

from sitl.flight.vehicle import fleet_of
from sitl.flight.vehicle import Vehicle
from tests import vehicle_script as vs

SEEDS = (3, 4, 5)


def _paper_params(name: str) -> dict[str, float]:
    return scenarios.scenario_params(vs.flight_params(), scenarios.SCENARIOS[name])


def _compare(k: int, twins: list[tuple[Vehicle, Vehicle]], messages: list[int]) -> None:
    for i, (fv, sv) in enumerate(twins):
        a, b = vs.floats(fv), vs.floats(sv)
        for group in vs.FLOAT_GROUPS:
            if not np.array_equal(a[group], b[group]):
                diff = np.flatnonzero(a[group] != b[group])
                raise AssertionError(f"vehicle {i}, period {k} (t = {sv.last_sample_t:.2f} s), {group}: "
                                     f"entries {diff.tolist()} differ: fleet {a[group][diff]}, single {b[group][diff]}")
        da, db = vs.ints(fv, messages[i]), vs.ints(sv, messages[i])
        assert da == db, (i, k, {key: (da[key], db[key]) for key in da if da[key] != db[key]})
        assert list(fv.messages) == list(sv.messages), (i, k)


def _fly_paper(names: list[str], periods: int) -> None:
    ps = [_paper_params(name) for name in names]
    fl = fleet_of([dict(p) for p in ps], [np.random.default_rng(s) for s in SEEDS], names)
    singles = [Vehicle(dict(p), np.random.default_rng(s), paper=name) for p, s, name in zip(ps, SEEDS, names)]
    twins = list(zip(fl.vehicles, singles))
    for k in range(periods):
        fl.step()
        for sv in singles:
            sv.advance()
        _compare(k, twins, [0, 0, 0])


@pytest.mark.parametrize("name", sorted(scenarios.SCENARIOS))
def test_a_fleet_flies_every_scenario_as_its_single_twins(name):
    sc = scenarios.SCENARIOS[name]
    _fly_paper([name] * 3, scenarios.steps(sc, _paper_params(name)))


def test_a_fleet_of_different_scenarios_flies_as_its_single_twins():
    _fly_paper(["qstep", "4.2", "none"], int(round(24.0 / 0.02)))


def test_a_fleet_flies_the_scripted_flight_as_its_single_twins():
    """Three vehicles (seeds 3, 4, 5) each fly the whole script inside one fleet, their twins alone."""
    ps = [vs.flight_params() for _ in SEEDS]
    fl = fleet_of(ps, [np.random.default_rng(s) for s in SEEDS])
    singles = [Vehicle(vs.flight_params(), np.random.default_rng(s)) for s in SEEDS]
    vehicles = fl.vehicles + singles
    pilots = [vs.Pilot(v) for v in vehicles]
    flights = [vs.flight(v, pilot) for v, pilot in zip(vehicles, pilots)]
    done = [False] * len(vehicles)
    said = [[] for _ in vehicles]
    k = 0
    while not all(done):
        for j, g in enumerate(flights):
            if not done[j]:
                try:
                    next(g)
                except StopIteration:
                    done[j] = True
            pilots[j].tick()
        assert done[:3] == done[3:], (k, done)
        fl.step()
        for sv in singles:
            sv.advance()
        _compare(k, list(zip(fl.vehicles, singles)), [len(s) for s in said[:3]])
        for j, v in enumerate(vehicles):
            said[j].extend(v.messages)
            v.messages.clear()
        k += 1
    assert said[:3] == said[3:]
    assert all(any(text.startswith("Crash") for _, text in s) for s in said)
