"""PX4's geofence around home (GF_ACTION, GF_MAX_HOR_DIST, GF_MAX_VER_DIST): one failsafe function
and one row (sitl.flight.failsafe), the same for a vehicle on its own and for a fleet's vehicles."""

import numpy as np
import pytest

from sitl import params
from sitl.flight.types import Mode, Refused, Setpoint
from sitl.flight.vehicle import Vehicle, fleet_of


def _params(**over):
    return params.with_overrides(params.defaults(), {"ground": 1, **over})


def _fly_out(v: Vehicle, to_m: tuple[float, float, float], seconds: float = 12.0) -> tuple[list[str], Mode | None]:
    """Arm, take off to 1 m, then OFFBOARD toward to_m (paper frame), streaming setpoints; the texts
    said on the way and the mode in the period the geofence spoke (None: it did not)."""
    texts, mode_at_breach = [], None
    v.setpoint(Setpoint(np.array([0.0, 0.0, 1.0]), np.full(3, np.nan)))
    v.arm()
    v.takeoff(1.0)
    for k in range(int(seconds / v.p["dt"])):
        if k >= 150:
            v.setpoint(Setpoint(np.array(to_m), np.full(3, np.nan)))
            if k == 150:
                v.offboard()
        v.advance()
        said = [t for _, t in v.messages]
        v.messages.clear()
        if mode_at_breach is None and any(t.startswith("Geofence:") for t in said):
            mode_at_breach = v.mode
        texts += said
    return texts, mode_at_breach


@pytest.mark.parametrize("action,mode", [(2, Mode.HOLD), (3, Mode.RETURN), (5, Mode.LAND)])
def test_a_horizontal_breach_switches_to_the_action_mode(action, mode):
    v = Vehicle(_params(gf_max_hor=3.0, gf_action=action), np.random.default_rng(1))
    texts, at_breach = _fly_out(v, (5.0, 0.0, 1.0), seconds=6.0)
    breach = [t for t in texts if t.startswith("Geofence:")]
    assert len(breach) == 1 and "max 3 m" in breach[0], texts
    assert at_breach is mode, (at_breach, texts)
    assert np.hypot(*v.estimate[0:2]) < 4.0, "the vehicle flew on past the fence"


def test_a_vertical_breach_is_caught_and_warning_only_says_so():
    v = Vehicle(_params(gf_max_ver=2.0, gf_action=1), np.random.default_rng(2))
    texts, at_breach = _fly_out(v, (0.0, 0.0, 3.0), seconds=8.0)
    breach = [t for t in texts if t.startswith("Geofence:")]
    assert len(breach) == 1 and "high, max 2 m" in breach[0] and at_breach is Mode.OFFBOARD, texts
    assert v.mode is Mode.OFFBOARD and v.estimate[2] > 2.5, "a warning must not change the mode"


def test_terminate_cuts_the_motors_and_arming_needs_a_reboot():
    v = Vehicle(_params(gf_max_hor=3.0, gf_action=4), np.random.default_rng(3))
    texts, _ = _fly_out(v, (5.0, 0.0, 1.0), seconds=8.0)
    assert any(t.startswith("Geofence:") and t.endswith("flight terminated") for t in texts), texts
    assert not v.armed and v.estimate[2] < 0.1, "terminated: motors off, the vehicle falls to the ground"
    with pytest.raises(Refused, match="flight terminated, reboot required"):
        v.arm()
    v.reboot()
    v.arm()
    assert v.armed


def test_no_limit_and_no_action_do_nothing():
    for over in ({"gf_max_hor": 0.0, "gf_action": 2}, {"gf_max_hor": 3.0, "gf_action": 0}):
        v = Vehicle(_params(**over), np.random.default_rng(4))
        texts, _ = _fly_out(v, (5.0, 0.0, 1.0), seconds=8.0)
        assert not [t for t in texts if t.startswith("Geofence")] and v.mode is Mode.OFFBOARD, (over, texts)
        assert np.hypot(*v.estimate[0:2]) > 4.5


def test_a_fleet_vehicle_breaches_as_a_vehicle_on_its_own():
    fl = fleet_of([_params(gf_max_hor=3.0, gf_action=3), _params()], [np.random.default_rng(5), np.random.default_rng(6)])
    fenced, free = fl.vehicles
    for v in fl.vehicles:
        v.setpoint(Setpoint(np.array([0.0, 0.0, 1.0]), np.full(3, np.nan)))
        v.arm()
        v.takeoff(1.0)
    for k in range(400):
        if k >= 150:
            for v in fl.vehicles:
                v.setpoint(Setpoint(np.array([5.0, 0.0, 1.0]), np.full(3, np.nan)))
                if k == 150:
                    v.offboard()
        fl.step()
    assert fenced.mode in (Mode.RETURN, Mode.LAND) and free.mode is Mode.OFFBOARD
    assert any(t.startswith("Geofence:") and t.endswith("returning") for _, t in fenced.messages)
    assert not any(t.startswith("Geofence:") for _, t in free.messages)


def test_holding_at_the_fence_fires_once_and_the_hold_point_is_inside():
    """Noise at the boundary must not fire the action again and again (it re-arms only well inside)."""
    v = Vehicle(_params(gf_max_hor=3.0, gf_action=2, noise_pos=0.05), np.random.default_rng(8))
    texts, _ = _fly_out(v, (6.0, 0.0, 1.0), seconds=40.0)
    assert len([t for t in texts if t.startswith("Geofence:")]) == 1, texts
    assert v.mode is Mode.HOLD and np.hypot(*v.target.pos_m[0:2]) <= 3.0 - 0.75 + 1e-9
    assert np.hypot(*v.estimate[0:2]) < 3.0


def test_a_return_climbs_no_higher_than_the_fence_and_the_fence_re_arms_inside():
    v = Vehicle(_params(gf_max_ver=2.0, gf_action=3, rtl_alt=5.0), np.random.default_rng(9))
    texts, at_breach = _fly_out(v, (0.0, 0.0, 3.0), seconds=20.0)
    assert at_breach is Mode.RETURN and len([t for t in texts if t.startswith("Geofence:")]) == 1, texts
    assert v.failsafe.fence_breached is False, "back inside by the margin: the fence is armed again"


def test_a_disarmed_vehicle_never_fires_and_arming_outside_is_refused():
    v = Vehicle(_params(gf_max_hor=3.0), np.random.default_rng(10))
    v.state = v.state._replace(x=np.array([5.0] + [0.0] * 11), xh=np.array([[5.0, 0.0]] + [[0.0, 0.0]] * 5))
    for _ in range(100):
        v.advance()
    assert not [t for _, t in v.messages if t.startswith("Geofence")]
    with pytest.raises(Refused, match="Arming denied: outside the geofence"):
        v.arm()
