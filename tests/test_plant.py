"""Plant, Eqs. 1-3: hover equilibrium, mixer round trip, and Eqs. 1-2 and RK4 against an
independent rigid-body formulation integrated by scipy's solve_ivp.

The independent formulation (`_rigid_body`) is written from physics, not from the code:
- Eq. 1: thrust u1 along body z rotated to the world by R = Rz(psi) Ry(theta) Rx(phi)
  (scipy Rotation, intrinsic 'ZYX' with angles (psi, theta, phi)), gravity -g e_z, drag -K v / m.
- Eq. 2: Euler's equations of a rigid body with spinning rotors, I w' = tau - w x (I w + h) - K w,
  with the paper's identification of the Euler-angle rates with the body rates w (exact at
  level; the paper uses it everywhere) and h the rotors' angular momentum along body z.

Sign of h. Eq. 3's yaw row u4 = d (Omega1^2 - Omega2^2 + Omega3^2 - Omega4^2) says rotors 1 and
3 push the body about +z; a rotor's drag reaction on the body is opposite to its spin, so rotors
1 and 3 spin about -z and 2 and 4 about +z: h = -Jr (Omega1 - Omega2 + Omega3 - Omega4) e_z =
-Jr Omega_r e_z. Then -w x h = +Jr Omega_r (w x e_z) = Jr Omega_r (q, -p, 0): the printed
+Jr theta' Omega_r / Ix in phi'' and -Jr phi' Omega_r / Iy in theta''. The printed signs of Eq. 2
therefore agree with this physics, and the tests hold the code to both.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from sitl import params, plant

E_Z = np.array([0.0, 0.0, 1.0])
SPIN_ABOUT_Z = np.array([-1.0, 1.0, -1.0, 1.0])
"""Each rotor's spin direction about body z, opposite to the sign of its Eq. 3 yaw-row entry."""


@pytest.fixture
def p():
    return params.defaults()


@pytest.fixture
def asym(p):
    """Table 1 with three different inertias and a heavy rotor, so every coupling term counts."""
    return {**p, "Ix": 1.0, "Iy": 1.5, "Iz": 2.2, "Jr": 0.3, "K4": 0.05, "K5": 0.08, "K6": 0.11}


def _paper_mixer(p):
    """Eq. 3 as printed."""
    b, l, d = p["b"], p["l"], p["d"]
    return np.array([[b, b, b, b], [0, -b * l, 0, b * l], [-b * l, 0, b * l, 0], [d, -d, d, -d]])


def _rigid_body(x, u, omega, p, w=0.0):
    """[x'', y'', z'', phi'', theta'', psi''] from the independent formulation above."""
    phi, theta, psi = x[3:6]
    R = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    K_lin = np.array([p["K1"], p["K2"], p["K3"]])
    lin = R @ E_Z * u[0] / p["m"] - p["g"] * E_Z - K_lin * x[6:9] / p["m"]
    I = np.diag([p["Ix"], p["Iy"], p["Iz"]])
    K_rot = np.array([p["K4"], p["K5"], p["K6"]])
    rates = x[9:12]
    h = p["Jr"] * (SPIN_ABOUT_Z @ omega) * E_Z
    rot = np.linalg.solve(I, u[1:4] - np.cross(rates, I @ rates + h) - K_rot * rates)
    return np.concatenate([lin, rot]) + w


def _rotor_speeds(u, p):
    """Rotor speeds (rad/s) for u by inverting Eq. 3 as printed (squared speeds clipped at 0)."""
    return np.sqrt(np.maximum(np.linalg.solve(_paper_mixer(p), u), 0.0))


def test_eq1_is_thrust_along_the_rotated_body_z_minus_gravity_and_drag(asym):
    rng = np.random.default_rng(11)
    for _ in range(50):
        x = rng.normal(0, 1, 12)
        x[3:6] = rng.uniform(-np.pi, np.pi, 3)
        u = np.array([rng.uniform(5, 40), *rng.normal(0, 0.5, 3)])
        omega = rng.uniform(0, 3, 4)
        got = plant.accelerations(x, u, omega, asym)
        np.testing.assert_allclose(got[0:3], _rigid_body(x, u, omega, asym)[0:3], rtol=0, atol=1e-12)


def test_eq2_is_eulers_rigid_body_equation_with_the_rotor_gyroscopic_term(asym):
    """At level (where Euler-angle rates are body rates) for random rates, torques, rotor speeds."""
    rng = np.random.default_rng(12)
    for _ in range(50):
        x = np.zeros(12)
        x[0:3], x[5], x[6:9] = rng.normal(0, 1, 3), rng.uniform(-np.pi, np.pi), rng.normal(0, 1, 3)
        x[9:12] = rng.normal(0, 2, 3)
        u = np.array([rng.uniform(5, 40), *rng.normal(0, 0.5, 3)])
        omega = rng.uniform(0, 3, 4)
        got = plant.accelerations(x, u, omega, asym)
        np.testing.assert_allclose(got[3:6], _rigid_body(x, u, omega, asym)[3:6], rtol=0, atol=1e-12)
    # the gyroscopic term alone, by its printed sign: spinning 1 and 3 up rolls a pitching body +
    x = np.zeros(12)
    x[10] = 1.0  # theta' = q = 1 rad/s
    fast_13 = plant.accelerations(x, np.zeros(4), np.array([2.0, 0, 2.0, 0]), asym)
    assert fast_13[3] == pytest.approx(asym["Jr"] * 4.0 / asym["Ix"])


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

def test_rk4_follows_the_independent_rigid_body_solved_by_solve_ivp(asym):
    """Ten seconds of a tumbling, climbing flight under a piecewise-constant command and
    disturbance (held over each 20 ms control period, as the plant holds them)."""
    T, h_max = 0.02, 0.005
    x = np.zeros(12)
    x[9:12] = [0.3, -0.2, 0.4]
    ref = x.copy()
    hover = asym["m"] * asym["g"]
    for k in range(500):
        t = k * T
        u = np.array([hover * (1.02 + 0.05 * np.sin(0.7 * t)), 0.3 * np.sin(1.3 * t),
                      0.25 * np.cos(0.9 * t), 0.2 * np.sin(0.5 * t)])
        w = 0.1 * np.array([np.sin(t), np.cos(t), 0.0, 0.0, np.sin(2 * t), 0.0])
        omega = _rotor_speeds(u, asym)
        assert np.all(np.linalg.solve(_paper_mixer(asym), u) > 0)  # no clipping kink
        x = plant.rk4(x, u, asym, T, h_max, w)
        sol = solve_ivp(lambda _, s: np.concatenate([s[6:12], _rigid_body(s, u, omega, asym, w)]),
                        (0.0, T), ref, rtol=1e-10, atol=1e-12, method="DOP853")
        ref = sol.y[:, -1]
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-8)
    assert np.abs(x[0:3]).max() > 0.5 and np.abs(x[3:5]).max() > 0.1 and np.abs(x[9:12]).max() > 0.1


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
