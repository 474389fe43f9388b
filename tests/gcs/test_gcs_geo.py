"""gcs.geo on hand-worked cases: the flat-earth formula, home offsets, quaternion -> Euler."""

import math

import pytest

from gcs.geo import EARTH_RADIUS_M, Home, geodetic_to_local_ned, quaternion_to_euler_rad, wrap_pi

HOME = Home(47.397742, 8.545594, 488.0)


def test_home_itself_is_the_origin():
    assert geodetic_to_local_ned(HOME.lat_deg, HOME.lon_deg, HOME.alt_m, HOME) == pytest.approx((0, 0, 0), abs=1e-12)


def test_one_microdegree_north_is_r_times_the_angle():
    north, east, down = geodetic_to_local_ned(HOME.lat_deg + 1e-6, HOME.lon_deg, HOME.alt_m, HOME)
    assert north == pytest.approx(EARTH_RADIUS_M * math.radians(1e-6))  # 0.1113 m
    assert north == pytest.approx(0.11132, abs=1e-5)
    assert east == pytest.approx(0.0, abs=1e-12)


def test_east_shrinks_with_the_cosine_of_the_home_latitude():
    _, east, _ = geodetic_to_local_ned(HOME.lat_deg, HOME.lon_deg + 1e-6, HOME.alt_m, HOME)
    assert east == pytest.approx(0.11132 * math.cos(math.radians(47.397742)), abs=1e-5)  # 0.0754 m


def test_higher_is_negative_down():
    assert geodetic_to_local_ned(HOME.lat_deg, HOME.lon_deg, HOME.alt_m + 0.8, HOME)[2] == pytest.approx(-0.8)


def test_home_local_coordinates_shift_the_result():
    home = Home(HOME.lat_deg, HOME.lon_deg, HOME.alt_m, north_m=1.0, east_m=-2.0, down_m=0.5)
    assert geodetic_to_local_ned(HOME.lat_deg, HOME.lon_deg, HOME.alt_m - 1.0, home) == pytest.approx((1.0, -2.0, 1.5))


def test_quaternion_identity_and_pure_yaw():
    assert quaternion_to_euler_rad(1, 0, 0, 0) == pytest.approx((0, 0, 0))
    half = math.radians(90) / 2
    assert quaternion_to_euler_rad(math.cos(half), 0, 0, math.sin(half)) == pytest.approx((0, 0, math.pi / 2))


def test_quaternion_roll_then_pitch_order_is_zyx():
    roll, pitch = math.radians(10), math.radians(-20)
    # q = q_pitch * q_roll (ZYX with zero yaw)
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    q = (cp * cr, cp * sr, sp * cr, -sp * sr)
    assert quaternion_to_euler_rad(*q) == pytest.approx((roll, pitch, 0.0))


def test_zero_quaternion_is_unknown_not_an_error():
    assert all(math.isnan(a) for a in quaternion_to_euler_rad(0, 0, 0, 0))


def test_wrap_pi():
    assert wrap_pi(math.radians(358)) == pytest.approx(math.radians(-2))
    assert wrap_pi(-math.radians(181)) == pytest.approx(math.radians(179))
