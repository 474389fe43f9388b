"""Controller, Eq. 4: sliding-surface signs, hover command, the fixed form's sampled-data limit."""

import numpy as np
import pytest

from sitl import params, smc


@pytest.fixture
def p():
    return params.defaults()


def _control(p, est, ref_pos, T=0.02):
    return smc.control(est, smc.hold(np.asarray(ref_pos, float)), np.zeros(4), p, T)


@pytest.mark.parametrize("form", [0, 1])
def test_at_the_reference_the_command_is_hover_and_surfaces_are_zero(p, form):
    p["controller"] = form
    est = np.zeros(12)
    est[0:3] = [0.8, 0.8, 0.8]
    u, s = _control(p, est, [0.8, 0.8, 0.8, 0, 0, 0])
    np.testing.assert_allclose(s, 0.0, atol=1e-12)
    # u1 = m g (plus eps1 sgn(0) = 0), no torques
    np.testing.assert_allclose(u, [p["m"] * p["g"], 0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("form", [0, 1])
def test_surface_signs_follow_the_errors(p, form):
    p["controller"] = form
    u, s = _control(p, np.zeros(12), [0.8, 0.8, 0.8, 0, 0, 0])
    # below and behind the reference: climb (s1 > 0, u1 > m g), pitch up to move +x (s3 > 0,
    # u3 > 0), roll negative to move +y (s4 < 0, u2 < 0), yaw untouched
    assert s[0] > 0 and u[0] > p["m"] * p["g"]
    assert s[2] > 0 and u[2] > 0
    assert s[3] < 0 and u[1] < 0
    assert s[1] == 0 and u[3] == 0


def test_yaw_error_gives_yaw_torque_of_its_sign(p):
    _, s = _control(p, np.zeros(12), [0, 0, 0, 0, 0, 0.3])
    u, _ = _control(p, np.zeros(12), [0, 0, 0, 0, 0, 0.3])
    assert s[1] > 0 and u[3] > 0


def test_fixed_form_keeps_the_sampled_attitude_loop_inside_its_limit(p):
    for T in (0.01, 0.05, 0.2):
        eta, width = smc.attitude_gains(p, T, p["c3"], p["c4"], p["eps3"], p["eta3"], p["phi3"])
        assert (p["c4"] / p["c3"] + eta + p["eps3"] / width) * T <= 2 * (1 - p["fix_margin"]) + 1e-12
        assert 0 <= eta <= p["eta3"]
    # the printed gains break the limit 2 at the paper's T = 0.2 s
    assert (p["c4"] / p["c3"] + p["eta3"]) * 0.2 > 2
    # at a fast rate the fixed form keeps Table 2's eta3
    assert smc.attitude_gains(p, 0.01, 1.0, 6.0, 0.5, 5.0, 0.5)[0] == 5.0


def test_fixed_form_limits_the_tilt_it_asks_for(p):
    far = [50.0, 0, 0, 0, 0, 0]
    _, s_fixed = _control({**p, "controller": 1}, np.zeros(12), far)
    _, s_paper = _control({**p, "controller": 0}, np.zeros(12), far)
    assert s_fixed[2] == pytest.approx(p["c4"] * p["tilt_max"])
    assert s_paper[2] > 10 * s_fixed[2]


def test_fixed_form_flies_any_heading(p):
    """With psi = 90 deg, x is moved by roll: the heading-frame form asks for it."""
    p["controller"] = 1
    est = np.zeros(12)
    est[5] = np.pi / 2
    u, _ = _control(p, est, [1.0, 0, 0, 0, 0, np.pi / 2])
    assert np.all(np.isfinite(u))
    assert abs(u[1]) > 10 * abs(u[2])  # roll torque, not pitch
