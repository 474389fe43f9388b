"""The offboard-loss failsafe, timed in lock-step sim time."""

from __future__ import annotations

import math

import pytest

from vehicle_client import MODE_HOLD, MODE_LAND, MODE_OFFBOARD, MODE_RTL, dist, mavlink, protocol

SETPOINT = (0.5, 0.0, -1.0)


def _offboard_then_silence(v, setpoint_hz: float = 10.0):
    """Fly offboard, stop the setpoints; return the sim time reported by the step in which the
    last setpoint was handled, and the step count before silence."""
    v.step(5)
    v.takeoff_to(1.0)
    stream = v.enter_offboard(*SETPOINT, hz=setpoint_hz)
    v.advance(2.0)
    stream.active = False
    v.stop_periodic()
    v.send_setpoint(*SETPOINT)
    k_last = v.k
    v.step(1)
    return v.t, k_last


FAILSAFE_WORDS = ("offboard", "setpoint", "failsafe", "loss", "lost", "timeout")


def _is_failsafe_text(m) -> bool:
    return m.get_type() == "STATUSTEXT" and any(w in m.text.lower() for w in FAILSAFE_WORDS)


def _fire(v, k_from: int, timeout_s: float):
    """Step one period at a time until the failsafe STATUSTEXT arrives."""
    r = v.until(_is_failsafe_text, timeout_s, f"a STATUSTEXT mentioning one of {FAILSAFE_WORDS}")
    assert r.k > k_from
    return r


@pytest.mark.parametrize("loss_t", [1.0, 0.4])
def test_offboard_loss_holds_within_one_control_period(start_vehicle, loss_t):
    v = start_vehicle()
    if loss_t != 1.0:
        v.step(2)
        v.set_param_checked("COM_OF_LOSS_T", loss_t)
    t_last, k_last = _offboard_then_silence(v)
    assert v.mode() == MODE_OFFBOARD
    fired = _fire(v, k_last, loss_t + 1.0)
    waited = fired.t - t_last
    assert abs(waited - loss_t) <= v.dt + 1e-6, \
        f"failsafe fired {waited:.3f} s after the last setpoint, COM_OF_LOSS_T = {loss_t}, period {v.dt}"
    v.wait_mode(MODE_HOLD, 1.5)
    here = v.position_ned()
    v.advance(3.0)
    assert v.armed(), "disarmed in the air by the hold failsafe"
    assert dist(v.position_ned(), SETPOINT) < 0.15, f"failsafe hold drifted to {v.position_ned()}"
    assert dist(v.position_ned(), here) < 0.1


def test_offboard_loss_lands_when_com_obl_rc_act_is_4(start_vehicle):
    v = start_vehicle()
    v.step(2)
    v.set_param_checked("COM_OBL_RC_ACT", 4)
    t_last, k_last = _offboard_then_silence(v)
    t_fire = _fire(v, k_last, 2.0).t
    assert abs(t_fire - t_last - 1.0) <= v.dt + 1e-6, f"fired after {t_fire - t_last:.3f} s"
    v.wait_mode(MODE_LAND, 1.5)
    v.wait_armed(False, 15.0)
    assert abs(v.truth_sim_state_ned()[2]) < 0.05


def test_setpoints_at_2hz_keep_offboard_alive(start_vehicle):
    v = start_vehicle()
    v.step(2)
    v.takeoff_to(1.0)
    v.enter_offboard(*SETPOINT, hz=4.0)
    v.stop_periodic()
    v.stream_setpoints(*SETPOINT, hz=2.0)
    n = len(v.statustexts)
    v.advance(6.0)
    assert v.mode() == MODE_OFFBOARD, f"left OFFBOARD with setpoints at 2 Hz: {v.describe_heartbeat()}; " \
                                      f"{v.texts()[n:]}"


def test_invalid_setpoints_do_not_keep_offboard_alive(start_vehicle):
    """Only valid setpoints are proof of life: a stream of NaN setpoints must not stop the failsafe."""
    v = start_vehicle()
    t_last, k_last = _offboard_then_silence(v)
    v.every(5, lambda: v.send_setpoint(math.nan, 0.0, -1.0))
    v.advance(1.0 + 4 * v.dt)
    v.until(lambda m: m.get_type() == "HEARTBEAT", 1.5)
    assert v.mode() == MODE_HOLD, f"NaN setpoints kept the vehicle in {v.describe_heartbeat()}"
    assert dist(v.position_ned(), SETPOINT) < 0.15


def test_failsafe_hold_then_offboard_again(start_vehicle):
    v = start_vehicle()
    t_last, k_last = _offboard_then_silence(v)
    v.wait_mode(MODE_HOLD, 2.5)
    v.enter_offboard(0.0, 0.5, -1.2)
    v.until_true(lambda: dist(v.position_ned(), (0.0, 0.5, -1.2)) < 0.1, 10.0, "offboard again after failsafe")
    assert v.armed() and v.mode() == MODE_OFFBOARD, v.describe_heartbeat()


def test_offboard_loss_returns_home_when_com_obl_rc_act_is_3(start_vehicle):
    v = start_vehicle()
    v.step(2)
    v.set_param_checked("COM_OBL_RC_ACT", 3)
    v.step(5)
    v.takeoff_to(1.0)
    stream = v.enter_offboard(3.0, -2.0, -1.5)
    v.until_true(lambda: dist(v.position_ned(), (3.0, -2.0, -1.5)) < 0.15, 10.0, "at the setpoint")
    stream.active = False
    v.stop_periodic()
    v.wait_mode(MODE_RTL, 2.0)
    v.wait_armed(False, 40.0)
    north, east, down = v.truth_sim_state_ned()
    assert math.hypot(north, east) < 0.3 and abs(down) < 0.05, f"returned to {north, east, down}"


def test_offboard_loss_while_disarmed_is_a_no_op_not_a_crash(start_vehicle):
    """OFFBOARD chosen on the ground while disarmed, COM_OBL_RC_ACT = land, setpoints stop: the
    failsafe says so once and the vehicle stays on the ground, answering."""
    v = start_vehicle()
    v.step(2)
    v.set_param_checked("COM_OBL_RC_ACT", 4)
    v.send_setpoint(0.0, 0.0, -1.0)
    assert v.set_mode(protocol.PX4_MAIN_MODE_OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED
    k0 = v.k
    v.advance(3.0)
    assert v.alive(), v.stderr_tail()
    said = [t for t in v.texts(k0) if "failsafe" in t.lower()]
    assert len(said) == 1, said
    assert not v.armed() and v.mode() == MODE_HOLD, v.describe_heartbeat()
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED  # still a working vehicle


def test_a_refused_offboard_request_does_not_switch_the_failsafe_off(start_vehicle):
    v = start_vehicle()
    t_last, k_last = _offboard_then_silence(v)
    v.advance(0.3)
    v.set_mode(protocol.PX4_MAIN_MODE_OFFBOARD)  # accepted or not, the failsafe must still come
    fired = _fire(v, k_last, 2.0)
    assert abs(fired.t - t_last - 1.0) <= v.dt + 1e-6, f"fired {fired.t - t_last:.3f} s after the last setpoint"
    v.wait_mode(MODE_HOLD, 1.5)


def test_data_link_loss_returns_when_nav_dll_act_is_2(start_vehicle):
    v = start_vehicle()
    v.step(2)
    v.set_param_checked("NAV_DLL_ACT", 2)
    v.set_param_checked("COM_DL_LOSS_T", 2)
    beat = v.every(1.0 / v.dt, v.gcs_heartbeat)
    v.step(5)
    v.takeoff_to(1.0)
    v.advance(3.0)
    assert v.mode() == MODE_HOLD, "data-link failsafe while the GCS heartbeat was alive"
    beat.active = False
    v.stop_periodic()
    k0 = v.k
    fired = v.until(lambda m: m.get_type() == "STATUSTEXT" and "data link lost" in m.text.lower(), 4.0,
                    "the data-link failsafe")
    assert 1.0 <= (fired.k - k0) * v.dt <= 3.0 + v.dt
    v.wait_mode(MODE_RTL, 1.0)
    v.gcs_heartbeat()
    v.until(lambda m: m.get_type() == "STATUSTEXT" and "regained" in m.text.lower(), 1.0, "link regained")


def test_data_link_loss_is_off_by_default_as_in_px4_sitl(start_vehicle):
    v = start_vehicle()
    v.gcs_heartbeat()
    v.step(5)
    v.takeoff_to(1.0)
    v.advance(15.0)
    assert v.mode() == MODE_HOLD and v.armed(), v.describe_heartbeat()
    assert not any("data link" in t.lower() for t in v.texts())
