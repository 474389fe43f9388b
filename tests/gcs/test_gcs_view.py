"""The screen rendered into a recording console: what it says in each situation, at every size."""

import pytest
from rich.console import Console

from gcs import model
from gcs.keys import UiState
from gcs.mav import mavlink
from gcs.model import GcsState, apply, tick
from gcs.view import COLUMNS, render
from sitl.mav import protocol
from tests.gcs.gcs_wire import HOME_ALT_MM, HOME_LAT_E7, Sender

TITLE = "gcs-monitor · udpin:0.0.0.0:14550"


def screen(state, now_s, ui=UiState(), width=120, height=40) -> str:
    console = Console(record=True, width=width, height=height, color_system=None)
    console.print(render(state, ui, now_s, width, height, TITLE))
    return console.export_text()


def flying_state():
    vehicle = Sender()
    state = GcsState(started_s=0.0)
    state = apply(state, vehicle.heartbeat(armed=True, custom_mode=protocol.px4_custom_mode(6)), 1.0)
    state = apply(state, vehicle("extended_sys_state", 0, mavlink.MAV_LANDED_STATE_IN_AIR), 1.0)
    state = apply(state, vehicle.home(), 1.0)
    for i in range(20):
        t_us = 2_000_000 + 40_000 * i
        state = apply(state, vehicle.odometry(t_us, (0.79, 0.8, -0.8), variances=(1e-4,) * 3 + (1e-6,) * 3), 1 + i * 0.04)
        state = apply(state, vehicle.hil_state(t_us, lat_e7=HOME_LAT_E7 + 71, alt_mm=HOME_ALT_MM + 800), 1 + i * 0.04)
    state = apply(state, vehicle("position_target_local_ned", 0, 1, 3576, 0.8, 0.8, -0.8, 0, 0, 0, 0, 0, 0, 0, 0), 1.8)
    state = apply(state, vehicle("statustext", 6, b"Offboard", 0, 0), 1.8)
    return state, vehicle


def test_waiting_for_a_vehicle_says_so():
    text = screen(GcsState(started_s=0.0), 3.0)
    assert "Waiting for a vehicle HEARTBEAT (nothing received yet)" in text
    assert TITLE in text


def test_flying_vehicle_shows_identity_axes_and_setpoint():
    state, _ = flying_state()
    text = screen(state, 2.0)
    for words in ("OFFBOARD", "ARMED", "IN_AIR", "system 1 component 1", "QUADROTOR", "PX4",
                  "north m", "yaw °", "±2σ", "RMS", "ODOMETRY", "HIL_STATE_QUATERNION",
                  "target    N 0.800 E 0.800 D -0.800", "Offboard"):
        assert words in text, words
    north_row = next(line for line in text.splitlines() if line.strip().startswith("north m"))
    # estimate 0.790, truth 0.790 (71e-7 deg = 0.790 m), error ~0, 2 sigma 0.020, inside
    assert "0.790" in north_row and "0.020" in north_row and "yes" in north_row


def test_the_filters_predicted_sigma_stands_beside_the_observed_rms():
    state, vehicle = flying_state()  # ODOMETRY variance 1e-4 m^2: sigma 0.010 m
    for i in range(20, 40):  # now a filter that says 0.050 m (variance 25e-4) and errs by 0.050 m
        t_us = 2_000_000 + 40_000 * i
        state = apply(state, vehicle.odometry(t_us, (0.84, 0.8, -0.8), variances=(25e-4,) * 3 + (1e-6,) * 3), 2.0)
        state = apply(state, vehicle.hil_state(t_us, lat_e7=HOME_LAT_E7 + 71, alt_mm=HOME_ALT_MM + 800), 2.0)
    lines = screen(state, 2.0).splitlines()
    header = next(line for line in lines if line.strip().startswith("axis")).split()
    assert header[header.index("RMS") + 1] == "σ"  # the predicted sigma stands beside the observed RMS
    north = next(line for line in lines if line.strip().startswith("north m")).split()
    cells = {title: north[COLUMNS.index(title) + 1] for title in ("RMS", "σ")}  # "north m" is two words
    stats = state.errors.stats[0]
    assert cells["σ"] == f"{stats.predicted_rms:.3f}" == f"{(0.5 * (1e-4 + 25e-4)) ** 0.5:.3f}"
    assert cells["RMS"] == f"{stats.judged_rms:.3f}" != cells["σ"]


def test_error_outside_two_sigma_is_flagged():
    state, vehicle = flying_state()
    state = apply(state, vehicle.odometry(9_000_000, (1.5, 0.8, -0.8), variances=(1e-4,) * 6), 2.0)
    state = apply(state, vehicle.hil_state(9_000_000, lat_e7=HOME_LAT_E7 + 71, alt_mm=HOME_ALT_MM + 800), 2.0)
    north_row = next(line for line in screen(state, 2.0).splitlines() if line.strip().startswith("north m"))
    assert "NO" in north_row and "+0.710" in north_row


def test_link_lost_is_shown():
    state, _ = flying_state()
    state = tick(state, 1.0 + protocol.HEARTBEAT_TIMEOUT_S + 0.5)
    assert "LINK LOST" in screen(state, 1.0 + protocol.HEARTBEAT_TIMEOUT_S + 0.5)


def test_rejected_command_shows_the_vehicle_result():
    state, vehicle = flying_state()
    state, _ = model.add_command(state, label="SET_MODE OFFBOARD", sent_s=1.0, last_sent_s=1.0,
                                 command_id=mavlink.MAV_CMD_DO_SET_MODE, params=(1, 6, 0, 0, 0, 0, 0))
    state = apply(state, vehicle.command_ack(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_TEMPORARILY_REJECTED), 1.9)
    assert "TEMPORARILY_REJECTED" in screen(state, 2.0)


def test_typing_and_notices_and_help():
    state, _ = flying_state()
    assert ": goto 1 2" in screen(state, 2.0, UiState(editing=True, text="goto 1 2"))
    assert "not sent: down" in screen(state, 2.0, UiState(notice="not sent: down must be ..."))
    help_text = screen(state, 2.0, UiState(help=True))
    assert "goto N E D [YAW_DEG]" in help_text and "param NAME VALUE" in help_text
    assert "stream    goto 1 1 -1 yaw 90°" in screen(state, 2.0, UiState(streaming=(1, 1, -1, 90.0)))


@pytest.mark.parametrize("width, height", [(120, 40), (100, 30), (80, 24), (60, 15), (40, 10), (20, 5), (10, 3)])
def test_small_terminals_degrade_and_fit(width, height):
    state, _ = flying_state()
    for ui in (UiState(), UiState(help=True, notice="not sent: x"), UiState(editing=True, text="goto")):
        text = screen(state, 2.0, ui, width, height)
        lines = text.rstrip("\n").split("\n")
        assert len(lines) <= height, (width, height, len(lines))
        assert all(len(line) <= width for line in lines)
    if height >= 15:
        assert "OFFBOARD" in text and "north" in text


def test_battery_and_signing_are_shown():
    state, vehicle = flying_state()
    cells = [3870] * 4 + [65535] * 6
    state = apply(state, vehicle("battery_status", 0, 0, 1, 32767, cells, 1640, 650, 9360, 62, 980,
                                 mavlink.MAV_BATTERY_CHARGE_STATE_LOW, [0, 0, 0, 0]), 1.9)
    state = apply(state, vehicle("sys_status", 0, 0, 0, 100, 15480, 1640, 62, 0, 3, 0, 0, 0, 0), 1.9)
    state.signing = True
    text = screen(state, 2.0)
    assert "battery 15.48 V · 16.4 A · 62 % · 650 mAh used · 16.3 min left · LOW" in text
    assert "signing   on · 0 signed · vehicle dropped 3" in text
    assert "dropped   0 unsigned, 0 bad/replayed/stale" in text


def test_a_vehicle_compiling_its_kernels_says_so_under_the_vehicle_line_until_it_is_done():
    state, vehicle = flying_state()
    notice = "vehicle compiling its kernels, first run after install"
    assert notice not in screen(state, 2.0)
    state = apply(state, vehicle("statustext", 6, protocol.COMPILING_TEXT.encode(), 0, 0), 2.0)
    lines = screen(state, 2.5).splitlines()
    at = next(i for i, line in enumerate(lines) if notice in line)
    assert "OFFBOARD" in lines[at - 1]  # right under the vehicle line
    assert notice in screen(state, 2.0 + model.COMPILING_SHOWN_S)  # still within the repeat's slack
    assert notice not in screen(state, 2.1 + model.COMPILING_SHOWN_S)  # no repeat came: not compiling any more
    state = apply(state, vehicle("statustext", 6, protocol.COMPILING_TEXT.encode(), 0, 0), 4.0)
    assert notice in screen(state, 4.5)
    state = apply(state, vehicle("statustext", 6, protocol.COMPILED_TEXT.encode(), 0, 0), 5.0)
    text = screen(state, 5.1)
    assert notice not in text and protocol.COMPILED_TEXT in text  # the vehicle messages keep both texts
