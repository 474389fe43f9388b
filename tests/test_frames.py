"""sitl.frames: hand-worked cases, rotations checked against independently built matrices, round trips."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gcs.geo import Home as GcsHome, geodetic_to_local_ned
from sitl import frames, params, plant

D = np.diag([1.0, -1.0, -1.0])
RNG_SEED = 20240611


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def paper_rotation(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi): FLU body -> NWU world (the paper's Eq. 1 uses its third column)."""
    return rot_z(psi) @ rot_y(theta) @ rot_x(phi)


def matrix_from_quaternion(q):
    """Rotation matrix of a Hamilton quaternion [w, x, y, z] (textbook formula)."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def state(**values):
    """A paper state (12,) with the named entries set and the others zero."""
    names = ["x", "y", "z", "phi", "theta", "psi", "xd", "yd", "zd", "phid", "thetad", "psid"]
    x = np.zeros(12)
    for name, value in values.items():
        x[names.index(name)] = value
    return x


def random_states(n, rng):
    """n paper states with angles well inside the Z-Y-X chart (|theta| < pi/2)."""
    x = rng.normal(size=(n, 12))
    x[:, 3] = rng.uniform(-1.2, 1.2, n)
    x[:, 4] = rng.uniform(-1.2, 1.2, n)
    x[:, 5] = rng.uniform(-10.0, 10.0, n)
    return x


def test_hovering_0p8_m_up_is_down_minus_0p8_and_climbing_is_vd_negative():
    x = state(z=0.8, zd=0.5)
    np.testing.assert_allclose(frames.pos_ned_m(x), [0.0, 0.0, -0.8])
    np.testing.assert_allclose(frames.vel_ned_m_s(x), [0.0, 0.0, -0.5])


def test_one_metre_west_is_east_minus_one():
    np.testing.assert_allclose(frames.pos_ned_m(state(x=2.0, y=1.0)), [2.0, -1.0, 0.0])
    np.testing.assert_allclose(frames.vel_ned_m_s(state(yd=1.0)), [0.0, -1.0, 0.0])


def test_accel_ned_flips_y_and_z_of_the_first_three():
    acc6 = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    np.testing.assert_allclose(frames.accel_ned_m_s2(acc6), [1.0, -2.0, -3.0])


def test_psi_plus_90_deg_nose_west_is_mavlink_yaw_minus_90_deg():
    roll, pitch, yaw = frames.euler_ned_frd_rad(state(psi=math.pi / 2))
    assert (roll, pitch) == (0.0, 0.0)
    assert yaw == pytest.approx(-math.pi / 2)
    nose_ned = matrix_from_quaternion(frames.quaternion_ned_frd(state(psi=math.pi / 2))) @ [1.0, 0.0, 0.0]
    np.testing.assert_allclose(nose_ned, [0.0, -1.0, 0.0], atol=1e-12)  # pointing west: east = -1


def test_yaw_is_wrapped_into_minus_pi_pi():
    for psi, yaw in [(-math.pi, math.pi), (math.pi, math.pi), (3 * math.pi / 2, math.pi / 2), (-7.0, 7.0 - 2 * math.pi)]:
        assert frames.euler_ned_frd_rad(state(psi=psi))[2] == pytest.approx(yaw)


def test_paper_theta_positive_is_nose_down_forward_thrust_and_mavlink_pitch_negative():
    # Worked by hand, phi = psi = 0, theta = 0.3 > 0, so R = Ry(theta) = [[c, 0, s], [0, 1, 0], [-s, 0, c]].
    # Nose (body forward e1) in NWU: R e1 = (c, 0, -s), below the horizon: nose DOWN.
    # Thrust (body up e3) in NWU: R e3 = (s, 0, c), tilted north: Eq. 1 gives x'' = sin(theta) u1 / m > 0.
    # In NED, R_ned_frd = D R D, so R_ned_frd[2, 0] = (-1)(-s)(1) = s, and MAVLink's
    # pitch = asin(-R_ned_frd[2, 0]) = -theta < 0: nose down is negative pitch, as MAVLink defines it.
    theta = 0.3
    x = state(theta=theta)
    p = params.defaults()
    u = np.array([p["m"] * p["g"], 0.0, 0.0, 0.0])
    xdd = plant.accelerations(x, u, np.zeros(4), p)[0]
    assert xdd > 0.0
    roll, pitch, yaw = frames.euler_ned_frd_rad(x)
    assert pitch == pytest.approx(-theta) and pitch < 0.0
    nose_ned = matrix_from_quaternion(frames.quaternion_ned_frd(x)) @ [1.0, 0.0, 0.0]
    assert nose_ned[0] > 0.0 and nose_ned[2] > 0.0  # forward and down in NED


def test_thrust_axis_from_quaternion_equals_d_times_paper_third_column():
    # Thrust points along body Up: +z in FLU, -z in FRD. Expressed in NED through the quaternion it is
    # -R_q[:, 2]; in the paper it is R[:, 2] in NWU, which is D R[:, 2] in NED.
    rng = np.random.default_rng(RNG_SEED)
    for x in random_states(50, rng):
        thrust_ned = -matrix_from_quaternion(frames.quaternion_ned_frd(x))[:, 2]
        np.testing.assert_allclose(thrust_ned, D @ paper_rotation(*x[3:6])[:, 2], atol=1e-12)


def test_quaternion_is_unit_and_matches_rotation_from_roll_pitch_yaw():
    rng = np.random.default_rng(RNG_SEED + 1)
    x = random_states(50, rng)
    q = frames.quaternion_ned_frd(x)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    euler = frames.euler_ned_frd_rad(x)
    for qi, (roll, pitch, yaw), xi in zip(q, euler, x):
        expected = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
        np.testing.assert_allclose(matrix_from_quaternion(qi), expected, atol=1e-12)
        np.testing.assert_allclose(expected, D @ paper_rotation(*xi[3:6]) @ D, atol=1e-12)
    scipy_q = Rotation.from_euler("ZYX", euler[:, ::-1]).as_quat()  # scalar last
    same_rotation = np.abs(np.sum(scipy_q[:, [3, 0, 1, 2]] * q, axis=-1))
    np.testing.assert_allclose(same_rotation, 1.0, atol=1e-12)


def test_body_rates_hand_cases():
    np.testing.assert_allclose(frames.body_rates_frd_rad_s(state(psid=1.0)), [0.0, 0.0, -1.0])
    np.testing.assert_allclose(frames.body_rates_frd_rad_s(state(phid=1.0)), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(frames.body_rates_frd_rad_s(state(thetad=1.0)), [0.0, -1.0, 0.0])
    # Rolled 90 degrees about forward, a yaw rate about world Up is a rate about the body's left/right axis.
    np.testing.assert_allclose(frames.body_rates_flu_rad_s(state(phi=math.pi / 2, psid=1.0)), [0.0, 1.0, 0.0],
                               atol=1e-12)


def test_body_rates_match_the_derivative_of_the_attitude():
    # R' = R [omega]x with omega in the body frame: differentiate R_ned_frd numerically along the
    # Euler-angle rates and compare with D W(phi, theta) eta'.
    rng = np.random.default_rng(RNG_SEED + 2)
    h = 1e-6
    for x in random_states(20, rng):
        rates = x[9:12]
        r_of = lambda t: D @ paper_rotation(*(x[3:6] + t * rates)) @ D
        skew = r_of(0.0).T @ (r_of(h) - r_of(-h)) / (2 * h)
        omega_frd = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        np.testing.assert_allclose(frames.body_rates_frd_rad_s(x), omega_frd, atol=1e-7)


def test_broadcasting_over_leading_axes():
    x = random_states(6, np.random.default_rng(RNG_SEED + 3)).reshape(2, 3, 12)
    assert frames.pos_ned_m(x).shape == (2, 3, 3)
    assert frames.euler_ned_frd_rad(x).shape == (2, 3, 3)
    assert frames.body_rates_frd_rad_s(x).shape == (2, 3, 3)
    assert frames.quaternion_ned_frd(x).shape == (2, 3, 4)


def test_setpoint_round_trip_ned_to_paper_to_ned():
    rng = np.random.default_rng(RNG_SEED + 4)
    n = 100
    north, east, down = rng.normal(scale=50.0, size=(3, n))
    yaw = rng.uniform(-math.pi, math.pi, n)
    dof = frames.dof_pos_from_ned(north, east, down, yaw)
    x = np.zeros((n, 12))
    x[:, 0:3], x[:, 5] = dof[:, 0:3], dof[:, 3]
    vn, ve, vd = rng.normal(size=(3, n))
    x[:, 6:9] = frames.vel_paper_from_ned(vn, ve, vd)
    np.testing.assert_allclose(frames.pos_ned_m(x), np.stack([north, east, down], axis=-1))
    np.testing.assert_allclose(frames.euler_ned_frd_rad(x)[:, 2], yaw, atol=1e-12)
    np.testing.assert_allclose(frames.vel_ned_m_s(x), np.stack([vn, ve, vd], axis=-1))


def test_setpoint_hand_case_and_scalar_inputs():
    np.testing.assert_allclose(frames.dof_pos_from_ned(1.0, 2.0, -3.0, math.pi / 2), [1.0, -2.0, 3.0, -math.pi / 2])
    np.testing.assert_allclose(frames.vel_paper_from_ned(1.0, 2.0, 3.0), [1.0, -2.0, -3.0])
    assert frames.yaw_paper_from_ned(0.25) == -0.25


def test_unwrap_yaw_near_never_asks_for_a_full_turn():
    assert frames.unwrap_yaw_near(0.1, 6 * math.pi + 0.05) == pytest.approx(6 * math.pi + 0.1)
    assert frames.unwrap_yaw_near(math.pi - 0.1, -math.pi + 0.1) == pytest.approx(-math.pi - 0.1)
    assert frames.unwrap_yaw_near(-3.0, 0.0) == pytest.approx(-3.0)
    rng = np.random.default_rng(RNG_SEED + 5)
    target, now = rng.uniform(-20.0, 20.0, (2, 200))
    got = frames.unwrap_yaw_near(target, now)
    assert np.all(np.abs(got - now) <= math.pi + 1e-12)
    turns = (got - target) / (2 * math.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)


def test_cov_ned_from_paper_flips_only_mixed_sign_off_diagonals():
    P = np.eye(6) * np.arange(1.0, 7.0)
    P[0, 1] = P[1, 0] = 0.3   # x-y: y flips, x does not -> sign changes
    P[1, 2] = P[2, 1] = 0.2   # y-z: both flip -> unchanged
    P[3, 4] = P[4, 3] = 0.1   # phi-theta: theta flips -> sign changes
    got = frames.cov_ned_from_paper(P)
    np.testing.assert_allclose(np.diag(got), np.arange(1.0, 7.0))
    assert (got[0, 1], got[1, 2], got[3, 4]) == (-0.3, 0.2, -0.1)
    S = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
    batch = np.stack([P, 2 * P])
    np.testing.assert_allclose(frames.cov_ned_from_paper(batch), S @ batch @ S)


def test_variances_ned_from_dof_cov():
    P = np.zeros((2, 6, 2, 2))
    P[..., 0, 0] = np.arange(1.0, 7.0)
    P[..., 1, 1] = np.arange(11.0, 17.0)
    P[..., 0, 1] = P[..., 1, 0] = 0.5
    pose_var, vel_var = frames.variances_ned_from_dof_cov(P)
    assert pose_var.shape == vel_var.shape == (2, 6)
    np.testing.assert_allclose(pose_var[1], np.arange(1.0, 7.0))
    np.testing.assert_allclose(vel_var[0], np.arange(11.0, 17.0))


def test_upper_triangle_21_is_row_major_upper_triangle_of_the_diagonal_matrix():
    diag6 = np.arange(1.0, 7.0)
    expected = [np.diag(diag6)[i, j] for i in range(6) for j in range(i, 6)]
    got = frames.upper_triangle_21(diag6)
    np.testing.assert_array_equal(got, expected)
    assert [i for i, v in enumerate(got) if v] == [0, 6, 11, 15, 18, 20]
    assert frames.upper_triangle_21(np.ones((4, 6))).shape == (4, 21)


def test_geodetic_one_arc_second_of_latitude():
    # radians(1 / 3600) * 6378137 m = 4.8481e-6 * 6378137 = 30.922 m (the equatorial radius; with the
    # mean radius 6371000 m it would be 30.887 m). Longitude at 60 deg latitude shrinks by cos 60 = 1/2.
    home = frames.Home(47.0, 8.0, 400.0)
    north, east, down = frames.ned_from_geodetic(47.0 + 1.0 / 3600, 8.0, 410.0, home)
    assert north == pytest.approx(30.922, abs=5e-4)
    assert (east, down) == (0.0, -10.0)
    _, east_60, _ = frames.ned_from_geodetic(60.0, 1.0 / 3600, 0.0, (60.0, 0.0, 0.0))
    assert east_60 == pytest.approx(30.922 / 2, abs=5e-4)


def test_geodetic_round_trip_within_1_mm_over_1_km():
    rng = np.random.default_rng(RNG_SEED + 6)
    home = frames.Home(-33.9, 151.2, 25.0)
    ned = rng.uniform(-1000.0, 1000.0, (3, 500))
    back = frames.ned_from_geodetic(*frames.geodetic_from_ned(*ned, home), home)
    np.testing.assert_allclose(np.stack(back), ned, atol=1e-3, rtol=0)


def test_geodetic_agrees_with_the_ground_station():
    home = frames.Home(47.397742, 8.545594, 488.0)
    lat, lon, alt = frames.geodetic_from_ned(123.0, -456.0, -7.0, home)
    gcs_ned = geodetic_to_local_ned(float(lat), float(lon), float(alt), GcsHome(*home))
    np.testing.assert_allclose(gcs_ned, [123.0, -456.0, -7.0], atol=1e-6)
