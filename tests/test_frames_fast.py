"""sitl.frames' compiled one-state path (telemetry) against its vectorised functions and scipy."""

import math

import numpy as np
from scipy.spatial.transform import Rotation

from sitl import frames

HOME = frames.Home(47.397742, 8.545594, 488.0)


def _states(n, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(scale=20.0, size=(n, 12))
    x[:, 3] = rng.uniform(-1.5, 1.5, n)
    x[:, 4] = rng.uniform(-1.5, 1.5, n)
    x[:, 5] = rng.uniform(-12.0, 12.0, n)
    return x, rng.normal(size=(n, 6))


def test_one_state_path_equals_the_vectorised_functions():
    x, acc = _states(300, 1)
    want = frames.kinematics_ned(x, acc, HOME)
    for xi, ai, wi in zip(x, acc, want):
        got = frames.kinematics_ned_one(xi, ai, HOME)
        np.testing.assert_allclose(got, wi, rtol=1e-12, atol=1e-12)


def test_one_state_quaternion_is_scipys_with_w_non_negative():
    x, acc = _states(300, 2)
    for xi, ai in zip(x, acc):
        v = frames.kinematics_ned_one(xi, ai, HOME)
        roll, pitch, yaw = v[frames.KINEMATICS_LAYOUT["euler_rad"]]
        q = v[frames.KINEMATICS_LAYOUT["quat"]]
        want = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat(canonical=True, scalar_first=True)
        np.testing.assert_allclose(q, want, atol=1e-12)
        assert q[0] >= 0.0


def test_one_state_hand_case_yaw_west_and_geodetic():
    x = np.zeros(12)
    x[1], x[2], x[5], x[11] = 1.0, 0.8, math.pi / 2, 1.0  # 1 m west, 0.8 m up, nose west, yawing left
    v = frames.kinematics_ned_one(x, np.zeros(6), HOME)
    k = frames.KINEMATICS_LAYOUT
    np.testing.assert_allclose(v[k["pos_ned_m"]], [0.0, -1.0, -0.8])
    np.testing.assert_allclose(v[k["euler_rad"]], [0.0, 0.0, -math.pi / 2])
    np.testing.assert_allclose(v[k["rates_frd_rad_s"]], [0.0, 0.0, -1.0])
    np.testing.assert_allclose(v[k["quat"]], [math.cos(math.pi / 4), 0.0, 0.0, -math.sin(math.pi / 4)], atol=1e-15)
    lat, lon, alt = frames.geodetic_from_ned(0.0, -1.0, -0.8, HOME)
    assert (v[k["lat_deg"]], v[k["alt_m"]]) == (HOME.lat0_deg, HOME.alt0_m + 0.8)
    assert math.isclose(v[k["lon_deg"]], lon, rel_tol=0, abs_tol=1e-12) and v[k["lon_deg"]] < HOME.lon0_deg


def test_vectorised_quaternion_is_scipy_over_leading_axes():
    x, _ = _states(12, 3)
    q = frames.quaternion_ned_frd(x.reshape(3, 4, 12))
    assert q.shape == (3, 4, 4) and np.all(q[..., 0] >= 0.0)
    euler = frames.euler_ned_frd_rad(x)
    np.testing.assert_allclose(q.reshape(12, 4), Rotation.from_euler("ZYX", euler[:, ::-1]).as_quat(
        canonical=True, scalar_first=True), atol=1e-15)
    assert frames.quaternion_from_euler_ned_frd(0.0, 0.0, 0.0).tolist() == [1.0, 0.0, 0.0, 0.0]


def test_one_vehicle_covariances_equal_the_vectorised_function():
    rng = np.random.default_rng(4)
    P = rng.normal(size=(20, 6, 2, 2))
    pose_want, vel_want = frames.variances_ned_from_dof_cov(P)
    for Pi, pw, vw in zip(P, pose_want, vel_want):
        pose, vel, pos_vel = np.empty(6), np.empty(6), np.empty(3)
        frames.dof_covariances_ned_into(Pi, pose, vel, pos_vel)
        np.testing.assert_array_equal(pose, pw)
        np.testing.assert_array_equal(vel, vw)
        np.testing.assert_array_equal(pos_vel, Pi[0:3, 0, 1])
