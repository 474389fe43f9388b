"""Plant, Eqs. 1-3: hover equilibrium, mixer round trip, RK4 against scipy's solve_ivp."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sitl import params, plant


@pytest.fixture
def p():
    return params.defaults()


def test_hover_thrust_holds_the_plant_still(p):
    x0 = np.zeros(12)
    x0[0:3] = [1.0, -2.0, 3.0]
    u = np.array([p["m"] * p["g"], 0.0, 0.0, 0.0])
    x = plant.rk4(x0, u, p, 5.0, 0.01)
    np.testing.assert_allclose(x, x0, atol=1e-12)


def test_less_thrust_falls_more_thrust_climbs(p):
    hover = p["m"] * p["g"]
    down = plant.rk4(np.zeros(12), np.array([0.9 * hover, 0, 0, 0]), p, 1.0, 0.01)
    up = plant.rk4(np.zeros(12), np.array([1.1 * hover, 0, 0, 0]), p, 1.0, 0.01)
    assert down[2] < -0.4 and up[2] > 0.4


def test_positive_pitch_accelerates_along_plus_x(p):
    x = np.zeros(12)
    x[4] = 0.1
    acc = plant.accelerations(x, np.array([p["m"] * p["g"], 0, 0, 0]), np.zeros(4), p)
    assert acc[0] == pytest.approx(p["g"] * np.sin(0.1))
    assert acc[1] == 0.0


def test_mixer_round_trip(p):
    rng = np.random.default_rng(1)
    omega_sq = rng.uniform(0.5, 2.0, size=(50, 4))
    u = plant.mix(omega_sq, p)
    np.testing.assert_allclose(plant.rotor_speeds_squared(u, p), omega_sq, rtol=1e-12)
    np.testing.assert_allclose(plant.mixer_matrix(p) @ omega_sq[0], u[0])


def test_torque_beyond_authority_needs_negative_squared_speed(p):
    hover = p["m"] * p["g"]
    limit = p["l"] * hover / 2.0  # 1.96 N m with Table 1
    assert plant.rotor_speeds_squared(np.array([hover, 0, 0.99 * limit, 0]), p).min() > 0
    assert plant.rotor_speeds_squared(np.array([hover, 0, 1.01 * limit, 0]), p).min() < 0


def test_rotor_clip_option_limits_the_delivered_torque(p):
    u = np.array([p["m"] * p["g"], 0.0, 3.0, 0.0])
    ideal, _ = plant.applied_input(u, {**p, "rotor_clip": 0})
    clipped, omega = plant.applied_input(u, {**p, "rotor_clip": 1})
    np.testing.assert_array_equal(ideal, u)
    assert clipped[2] < u[2] and omega.min() == 0.0


def test_rk4_matches_solve_ivp_over_10_s(p):
    x0 = np.zeros(12)
    x0[9:12] = [0.05, -0.03, 0.02]
    u = np.array([1.02 * p["m"] * p["g"], 0.01, -0.02, 0.03])
    x = x0
    for _ in range(500):
        x = plant.rk4(x, u, p, 0.02, 0.005)
    ref = solve_ivp(lambda t, s: plant.derivative(s, u, p), (0, 10), x0, rtol=1e-11, atol=1e-12,
                    method="DOP853").y[:, -1]
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-7)
    assert np.abs(x[0:3]).max() > 0.5


def test_batch_axis_gives_the_same_as_single_runs(p):
    rng = np.random.default_rng(2)
    xs = rng.normal(0, 0.1, size=(3, 12))
    us = np.array([p["m"] * p["g"], 0, 0, 0]) + rng.normal(0, 0.1, size=(3, 4))
    together = plant.rk4(xs, us, p, 0.2, 0.005)
    for i in range(3):
        np.testing.assert_array_equal(together[i], plant.rk4(xs[i], us[i], p, 0.2, 0.005))


def test_ground_plane_holds_a_vehicle_without_enough_thrust(p):
    x = plant.rk4(np.zeros(12), np.array([0.5 * p["m"] * p["g"], 0, 0.1, 0]), p, 1.0, 0.005, ground=True)
    assert x[2] == 0.0 and x[8] == 0.0 and x[4] == 0.0
    assert plant.on_ground(x)
