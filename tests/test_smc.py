"""Controller, Eq. 4: the reaching law it was derived from, hover, signs, the sampled-data limit.

The central check is independent of how Eq. 4 is written: with the estimate equal to the truth,
the surfaces s1..s4 are evaluated from their printed definitions (Table 2's c1, c2, c5, c6) and
their time derivatives from the plant's Eqs. 1-2 (tested on their own in test_plant.py) under the
command u that `smc.control` returns. Eq. 4 is correct exactly when s' = -eps sgn(s) - eta s. This
holds only with the misprint corrections documented in sitl/smc.py (Iy / c3 for I_c3, Ix / c7
for I_c7, the first derivative c4 (theta_d' - theta') for the printed c4 (theta_d'' - theta''),
d2 with theta' for psi', d3 with + K5 theta', d4 with Iz for Ix and without the stray / l); the
parameter sets below make each of these terms count.
"""

import numpy as np
import pytest

from sitl import params, plant, smc

ASYM = {"Ix": 1.0, "Iy": 1.5, "Iz": 2.2, "Jr": 0.3, "K4": 0.05, "K5": 0.08, "K6": 0.11, "K3": 0.2,
        "c3": 2.0, "c7": 0.5, "c4": 5.0, "c8": 7.0}
"""Three different inertias, a heavy rotor, strong drags, c3, c7 != 1."""


@pytest.fixture
def p():
    return params.defaults()


def _control(p, est, ref_pos, T=0.02):
    return smc.control(est, smc.hold(np.asarray(ref_pos, float)), np.zeros(4), p, T)


def _consistent_control(est, ref, p, T):
    """(u, s, rotor speeds) with Omega_r taken from the rotor speeds of u itself (a fixed point of
    Eq. 4's algebraic loop), so that the controller and the plant see the same Omega_r."""
    omega = np.zeros(4)
    for _ in range(100):
        u, s = smc.control(est, ref, omega, p, T)
        new = plant.applied_input(u, p)[1]
        if np.allclose(new, omega, rtol=0, atol=1e-15):
            return u, s, omega
        omega = new
    raise AssertionError("Omega_r fixed point not reached")


def _surfaces_and_rates(x, ref, u, omega, p, heading):
    """s1..s4 from their printed definitions and s' with q'' from Eqs. 1-2 at (x, u).

    c1, c2, c5, c6 are Table 2's k m / (u1 cos ...) held constant, as the derivation holds them;
    `heading` is cos(psi) (paper form) or 1 (fixed form at psi = 0).
    """
    acc = plant.accelerations(x, u, omega, p)
    e, ed, ea = ref.pos - x[0:6], ref.vel - x[6:12], ref.acc - acc
    u1, cphi = u[0], np.cos(x[3])
    c1, c2 = p["k1"] * p["m"] / (u1 * cphi * heading), p["k2"] * p["m"] / (u1 * cphi * heading)
    c5, c6 = -p["k5"] * p["m"] / (u1 * heading), -p["k6"] * p["m"] / (u1 * heading)
    s = np.array([
        p["cz"] * e[2] + ed[2],
        p["cpsi"] * e[5] + ed[5],
        c1 * ed[0] + c2 * e[0] + p["c3"] * ed[4] + p["c4"] * e[4],
        c5 * ed[1] + c6 * e[1] + p["c7"] * ed[3] + p["c8"] * e[3],
    ])
    sd = np.array([
        p["cz"] * ed[2] + ea[2],
        p["cpsi"] * ed[5] + ea[5],
        c1 * ea[0] + c2 * ed[0] + p["c3"] * ea[4] + p["c4"] * ed[4],
        c5 * ea[1] + c6 * ed[1] + p["c7"] * ea[3] + p["c8"] * ed[3],
    ])
    return s, sd


def _random_flight(rng, level_heading=False):
    est = np.concatenate([rng.normal(0, 0.3, 3), rng.normal(0, 0.1, 3), rng.normal(0, 0.2, 3),
                          rng.normal(0, 0.3, 3)])
    ref = smc.Reference(est[0:6] + rng.normal(0, 0.2, 6) * [1, 1, 1, 0.3, 0.3, 1],
                        rng.normal(0, 0.2, 6), rng.normal(0, 0.2, 6))
    if level_heading:
        est[5] = est[11] = 0.0
    return est, ref


def _gains(p):
    eps = np.array([p["eps1"], p["eps2"], p["eps3"], p["eps4"]])
    eta = np.array([p["eta1"], p["eta2"], p["eta3"], p["eta4"]])
    return eps, eta


@pytest.mark.parametrize("over", [{}, ASYM], ids=["table", "asymmetric"])
def test_paper_form_makes_every_surface_obey_the_reaching_law(p, over):
    p = {**p, **over, "controller": 0}
    eps, eta = _gains(p)
    rng = np.random.default_rng(21)
    for _ in range(40):
        est, ref = _random_flight(rng)
        u, s, omega = _consistent_control(est, ref, p, 0.02)
        s_def, sd = _surfaces_and_rates(est, ref, u, omega, p, np.cos(est[5]))
        np.testing.assert_allclose(s, s_def, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sd, -eps * np.sign(s) - eta * s, rtol=0, atol=1e-9)


@pytest.mark.parametrize("over", [{}, ASYM], ids=["table", "asymmetric"])
def test_fixed_form_obeys_the_boundary_layer_law_at_zero_heading(p, over):
    """sat(s / phi) for sgn(s), the attitude gains of `attitude_gains`; psi = psi' = 0 so that the
    heading frame is the world frame, errors small enough that the tilt limit is not reached."""
    T = 0.2
    p = {**p, **over, "controller": 1}
    eta3, w3 = smc.attitude_gains(p, T, p["c3"], p["c4"], p["eps3"], p["eta3"], p["phi3"])
    eta4, w4 = smc.attitude_gains(p, T, p["c7"], p["c8"], p["eps4"], p["eta4"], p["phi4"])
    assert eta3 < p["eta3"]  # T = 0.2 s lowers the attitude gain: the check covers that too
    eps, _ = _gains(p)
    eta = np.array([p["eta1"], p["eta2"], eta3, eta4])
    width = np.array([p["phi1"], p["phi2"], w3, w4])
    rng = np.random.default_rng(22)
    for _ in range(40):
        est, ref = _random_flight(rng, level_heading=True)
        u, s, omega = _consistent_control(est, ref, p, T)
        s_def, sd = _surfaces_and_rates(est, ref, u, omega, p, 1.0)
        np.testing.assert_allclose(s, s_def, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sd, -eps * np.clip(s / width, -1, 1) - eta * s, rtol=0, atol=1e-9)


def test_sampled_closed_loop_follows_the_reaching_law_for_a_short_period(p):
    """Estimate = truth, u held for T = 1 ms while RK4 integrates Eqs. 1-2:
    s(k+1) = s(k) - T (eps sgn(s(k)) + eta s(k)) + O(T^2). The x/y errors start at zero so that
    the variation of Table 2's c1, c2, c5, c6 with u1 (which the derivation neglects) stays O(T^2)."""
    T = 1e-3
    p = {**p, **ASYM, "controller": 0}
    eps, eta = _gains(p)
    rng = np.random.default_rng(23)
    for _ in range(20):
        est, ref = _random_flight(rng)
        est[[0, 1, 6, 7]] = 0.0
        ref = smc.Reference(np.r_[0.0, 0.0, ref.pos[2:]], np.r_[0.0, 0.0, ref.vel[2:]], ref.acc)
        u, s, _ = _consistent_control(est, ref, p, T)
        nxt = plant.rk4(est, u, p, T, T / 4)
        later = smc.Reference(ref.pos + T * ref.vel + 0.5 * T * T * ref.acc, ref.vel + T * ref.acc, ref.acc)
        _, s_next, _ = _consistent_control(nxt, later, p, T)
        reach = -eps * np.sign(s) - eta * s
        np.testing.assert_allclose((s_next - s) / T, reach, rtol=0, atol=0.05)
        assert np.all(np.abs(s_next) < np.abs(s) + 1e-12)  # every surface is approached


@pytest.mark.parametrize("form", [0, 1])
def test_level_hover_at_the_reference_is_an_equilibrium_at_any_heading(p, form):
    p["controller"] = form
    for psi in (0.0, 0.7, -2.5):
        est = np.zeros(12)
        est[0:3], est[5] = [0.8, -0.4, 1.3], psi
        u, s = _control(p, est, [*est[0:6]])
        np.testing.assert_allclose(s, 0.0, atol=1e-12)
        np.testing.assert_allclose(u, [p["m"] * p["g"], 0, 0, 0], atol=1e-12)
        np.testing.assert_allclose(plant.accelerations(est, u, np.zeros(4), p), 0.0, atol=1e-12)


@pytest.mark.parametrize("form", [0, 1])
def test_tilted_at_the_reference_altitude_the_thrust_holds_the_altitude(p, form):
    """u1 = m g / (cos phi cos theta): its vertical part carries the weight, z'' = 0 by Eq. 1."""
    p["controller"] = form
    est = np.zeros(12)
    est[2:5] = [1.0, 0.2, -0.15]
    u, s = _control(p, est, [0.0, 0.0, 1.0, 0.2, -0.15, 0.0])
    assert s[0] == 0.0 and u[3] == 0.0
    assert u[0] == pytest.approx(p["m"] * p["g"] / (np.cos(0.2) * np.cos(-0.15)), rel=1e-12)
    assert plant.accelerations(est, u, np.zeros(4), p)[2] == pytest.approx(0.0, abs=1e-12)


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


@pytest.mark.parametrize("form", [0, 1])
def test_yaw_error_turns_the_vehicle_towards_the_reference(p, form):
    p["controller"] = form
    for psi_d in (0.3, -0.3):
        u, s = _control(p, np.zeros(12), [0, 0, 0, 0, 0, psi_d])
        psi_acc = plant.accelerations(np.zeros(12), u, np.zeros(4), p)[5]
        assert np.sign(s[1]) == np.sign(psi_d) == np.sign(psi_acc)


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
