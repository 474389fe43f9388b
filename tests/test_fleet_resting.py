"""A fleet stepped with `changed` (sitl.flight.rows.Fleet.step: the disarmed vehicles with nothing
to do skip their prepare) against single twins that prepare every period, bit for bit per period:
a vehicle that rests all along, one whose parameters change and that then arms and takes off, one
that reboots and arms later, and one flying the whole scripted flight (tests/vehicle_script.py)."""

from __future__ import annotations

import numpy as np

from sitl.flight.vehicle import Vehicle, fleet_of
from tests import vehicle_script as vs
from tests.test_fleet_twins import _compare

SEEDS = (7, 8, 9, 10)


def _act(k: int, j: int, v: Vehicle) -> bool:
    """What acts on vehicle j (1..3) in period k, as commands over the wire would; True if something did."""
    if j == 2 and k == 60:
        v.p["noise_pos"] = 0.2
        v.params_changed()
    elif j == 2 and k == 120:
        v.arm()
        v.takeoff(5.0)
    elif j == 3 and k == 80:
        v.reboot()
    elif j == 3 and k == 200:
        v.arm()
    elif j in (2, 3) and k % vs.HEARTBEAT_PERIODS == 0:
        v.gcs_heartbeat()
    else:
        return False
    return True


def test_resting_vehicles_of_a_fleet_fly_as_their_single_twins():
    fl = fleet_of([vs.flight_params() for _ in SEEDS], [np.random.default_rng(s) for s in SEEDS])
    singles = [Vehicle(vs.flight_params(), np.random.default_rng(s)) for s in SEEDS]
    scripted = [fl.vehicles[0], singles[0]]
    pilots = [vs.Pilot(v) for v in scripted]
    flights = [vs.flight(v, pilot) for v, pilot in zip(scripted, pilots)]
    said = [[] for _ in range(2 * len(SEEDS))]
    rested = np.zeros(len(SEEDS), dtype=int)
    done = False
    k = 0
    while not done:
        for g in flights:
            try:
                next(g)
            except StopIteration:
                done = True
        for pilot in pilots:
            pilot.tick()
        changed = [0]
        for j in (1, 2, 3):
            if _act(k, j, fl.vehicles[j]):
                changed.append(j)
            _act(k, j, singles[j])
        rested += fl._resting & ~np.isin(np.arange(len(SEEDS)), changed)
        fl.step(changed)
        for sv in singles:
            sv.advance()
        _compare(k, list(zip(fl.vehicles, singles)), [len(s) for s in said[:len(SEEDS)]])
        for j, v in enumerate(fl.vehicles + singles):
            said[j].extend(v.messages)
            v.messages.clear()
        k += 1
    assert said[:len(SEEDS)] == said[len(SEEDS):]
    assert rested[1] == k - 1  # vehicle 1 rested from its second period on
    assert 0 < rested[2] < 120 and 0 < rested[3] < 200  # the others until they armed
    assert rested[0] == 0


def test_the_fleets_idle_reference_is_position_control_idle():
    """Fleet._idle writes, for every disarmed vehicle at once, what PositionControl.idle gives one
    vehicle: the reference sits on the estimate (position and heading), at rest."""
    from sitl.flight.position import PositionControl

    fl = fleet_of([vs.flight_params() for _ in SEEDS], [np.random.default_rng(s) for s in SEEDS])
    for _ in range(25):
        before = [v.state.xh.copy() for v in fl.vehicles]  # the period's reference is set from these
        fl.step()
        for v, xh in zip(fl.vehicles, before):
            expected = PositionControl().idle(xh)
            for got, want in zip(v.ref, expected):
                np.testing.assert_array_equal(got, want)
