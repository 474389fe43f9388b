"""gcs.model.apply on hand-built pymavlink messages: identity, link health, estimate/truth, answers."""

import math
import random

import pytest

from gcs import model
from gcs.mav import mavlink
from gcs.model import GcsState, apply, tick
from sitl.mav import protocol
from tests.gcs.gcs_wire import HOME_ALT_MM, HOME_LAT_E7, HOME_LON_E7, Sender, garbage_messages


@pytest.fixture
def vehicle():
    return Sender()


def _connected(vehicle, now_s=1.0, **heartbeat):
    return apply(GcsState(started_s=0.0), vehicle.heartbeat(**heartbeat), now_s)


def test_waits_until_an_autopilot_heartbeat(vehicle):
    gcs = Sender(protocol.GCS_SYSID, protocol.GCS_COMPID)
    state = apply(GcsState(started_s=0.0), gcs("heartbeat", mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                0, 0, 0), 0.5)
    state = apply(state, vehicle("attitude", 0, 0, 0, 0, 0, 0, 0), 0.6)
    assert state.vehicle is None
    assert state.link.other_messages == 2 and state.link.messages == 0
    state = apply(state, vehicle.heartbeat(), 1.0)
    assert (state.vehicle.system_id, state.vehicle.component_id) == (1, 1)
    assert state.link.heartbeats == 1 and state.link.messages == 1


def test_target_system_ignores_other_vehicles(vehicle):
    state = apply(GcsState(started_s=0.0, target_system=2), vehicle.heartbeat(), 1.0)
    assert state.vehicle is None
    state = apply(state, Sender(system=2).heartbeat(), 1.1)
    assert state.vehicle.system_id == 2


def test_heartbeat_gives_mode_armed_and_px4_names(vehicle):
    offboard = protocol.px4_custom_mode(protocol.PX4_MAIN_MODE_OFFBOARD)
    state = _connected(vehicle, armed=True, custom_mode=offboard)
    assert state.vehicle.mode == "OFFBOARD" and state.vehicle.armed
    state = apply(state, vehicle.heartbeat(armed=False, custom_mode=protocol.px4_custom_mode(4, 3)), 2.0)
    assert state.vehicle.mode == "HOLD" and not state.vehicle.armed
    state = apply(state, vehicle("extended_sys_state", 0, mavlink.MAV_LANDED_STATE_IN_AIR), 2.1)
    assert state.vehicle.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR


def test_sequence_gaps_count_as_loss(vehicle):
    state = _connected(vehicle)
    vehicle.mav.seq = (vehicle.mav.seq + 3) % 256  # three frames lost on the way
    state = apply(state, vehicle("attitude", 0, 0, 0, 0, 0, 0, 0), 1.1)
    assert state.link.seq_lost == 3
    assert state.link.messages == 2


def test_link_is_lost_after_the_timeout_and_recovers_with_a_heartbeat(vehicle):
    state = _connected(vehicle, now_s=10.0)
    state = tick(state, 10.0 + protocol.HEARTBEAT_TIMEOUT_S - 0.01)
    assert not state.link.lost
    state = tick(state, 10.0 + protocol.HEARTBEAT_TIMEOUT_S + 0.01)
    assert state.link.lost and state.link.lost_events == 1
    restarted = Sender()  # a restarted vehicle counts its sequence from 0 again
    restarted.mav.seq = 200
    state = apply(state, restarted.heartbeat(), 20.0)
    assert not state.link.lost and state.link.recoveries == 1 and state.link.seq_lost == 0


def test_non_heartbeat_traffic_does_not_keep_a_link_alive(vehicle):
    state = _connected(vehicle, now_s=0.0)
    for i in range(1, 50):
        state = apply(state, vehicle("attitude", i, 0, 0, 0, 0, 0, 0), i * 0.1)
    state = tick(state, 4.9)
    assert state.link.lost


def test_rates_are_counts_over_the_window(vehicle):
    state = _connected(vehicle, now_s=0.0)
    state = tick(state, 0.0)
    sizes = []
    for i in range(25):
        msg = vehicle("attitude", i, 0.1, 0.2, 0.3, 0, 0, 0)
        sizes.append(len(msg.get_msgbuf()))
        state = apply(state, msg, 0.04 * i)
    state = tick(state, 1.0)
    assert state.link.rates_hz["ATTITUDE"] == pytest.approx(25.0)
    assert state.link.bytes_per_s == pytest.approx(sum(sizes) + len(vehicle.heartbeat().get_msgbuf()))


def test_garbage_and_corrupt_frames_never_count_as_activity(vehicle):
    state = _connected(vehicle, now_s=0.0)
    good = vehicle.frame(vehicle.mav.attitude_encode(0, 0, 0, 0, 0, 0, 0))
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF
    unknown = bytearray(vehicle.frame(vehicle.mav.heartbeat_encode(2, 12, 1, 0, 3)))
    unknown[7:10] = b"\xee\xee\x00"  # a message id this dialect does not know
    rng = random.Random(4)
    noise = bytes(rng.randrange(256) for _ in range(4000)) + b"\xfd\x09\x00\x00"
    bad = garbage_messages(bytes(corrupt)) + garbage_messages(bytes(unknown)) + garbage_messages(noise)
    assert bad, "the parser made nothing of the garbage"
    for msg in bad:
        assert model.is_bad(msg)
        state = apply(state, msg, 2.0)
    state = tick(state, protocol.HEARTBEAT_TIMEOUT_S + 0.1)
    assert state.link.lost
    assert state.link.messages == 1 and state.link.bad_frames == len(bad)


def test_random_mutations_of_real_frames_never_crash(vehicle):
    rng = random.Random(7)
    frames = [vehicle.frame(vehicle.mav.odometry_encode(1, 1, 12, 1, 2, 3, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0,
                                                        [0.1] * 21, [0.1] * 21)),
              vehicle.frame(vehicle.mav.statustext_encode(6, b"hello")),
              vehicle.frame(vehicle.mav.param_value_encode(b"MPC_XY", 1.0, 9, 1, 0))]
    state = _connected(vehicle)
    for _ in range(500):
        data = bytearray(rng.choice(frames))
        for _ in range(rng.randrange(1, 4)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        for msg in garbage_messages(bytes(data)):
            state = apply(state, msg, 1.5)
    assert state.vehicle is not None


def _flying(vehicle):
    state = _connected(vehicle)
    return apply(state, vehicle.home(), 1.0)


def test_odometry_gives_estimate_and_two_sigma(vehicle):
    state = _flying(vehicle)
    state = apply(state, vehicle.odometry(2_000_000, (0.8, 0.7, -0.6), variances=(0.01, 0.04, 0.09, 1e-4, 4e-4, 9e-4)), 1.1)
    assert state.estimate[:3] == pytest.approx((0.8, 0.7, -0.6))
    assert state.estimate_two_sigma == pytest.approx((0.2, 0.4, 0.6, 0.02, 0.04, 0.06))
    assert state.estimate_source == "ODOMETRY"


def test_unknown_covariance_leaves_sigma_unknown(vehicle):
    state = apply(_flying(vehicle), vehicle.odometry(2_000_000, (0.8, 0.7, -0.6)), 1.1)
    assert all(math.isnan(s) for s in state.estimate_two_sigma)


def test_truth_from_hil_state_is_converted_about_home_and_paired(vehicle):
    state = _flying(vehicle)
    state = apply(state, vehicle.odometry(2_000_000, (0.12, 0.0, -0.8), variances=(0.01,) * 6), 1.1)
    # 1e-6 deg north = 0.1113 m; 0.8 m up
    state = apply(state, vehicle.hil_state(2_000_000, lat_e7=HOME_LAT_E7 + 10, alt_mm=HOME_ALT_MM + 800), 1.1)
    assert state.truth[:3] == pytest.approx((0.11132, 0.0, -0.8), abs=1e-5)
    assert state.errors.last_error[0] == pytest.approx(0.12 - 0.11132, abs=1e-5)
    assert state.errors.stats[0].samples == 1 and state.errors.stats[3].samples == 1
    assert state.truth_source == "HIL_STATE_QUATERNION"


def test_truth_position_waits_for_home(vehicle):
    state = _connected(vehicle)
    state = apply(state, vehicle.hil_state(2_000_000), 1.1)
    assert math.isnan(state.truth[0]) and state.truth[3] == pytest.approx(0.0)


def test_sim_state_is_the_truth_only_without_hil_state(vehicle):
    state = _flying(vehicle)
    state = apply(state, vehicle("attitude", 2000, 0.1, 0, 0, 0, 0, 0), 1.1)
    state = apply(state, vehicle.sim_state(roll=0.05), 1.1)
    assert state.truth_source == "SIM_STATE" and state.errors.last_error[3] == pytest.approx(0.05)
    state = apply(state, vehicle.hil_state(3_000_000), 1.2)
    state = apply(state, vehicle.sim_state(roll=0.5), 1.2)
    assert state.truth_source == "HIL_STATE_QUATERNION" and state.truth[3] == pytest.approx(0.0)


def test_position_target_is_the_vehicles_setpoint(vehicle):
    state = apply(_flying(vehicle), vehicle("position_target_local_ned", 0, 1, 3576, 0.8, 0.8, -0.8,
                                            0, 0, 0, 0, 0, 0, 0.3, 0), 1.1)
    assert (state.setpoint.north_m, state.setpoint.down_m) == pytest.approx((0.8, -0.8))
    assert math.isnan(state.setpoint.yaw_rad)  # the mask says yaw is ignored


def test_command_ack_resolves_the_pending_command(vehicle):
    state, record = model.add_command(_flying(vehicle), label="ARM", sent_s=1.0, last_sent_s=1.0,
                                      command_id=mavlink.MAV_CMD_COMPONENT_ARM_DISARM, params=(1,) + (0,) * 6)
    other = vehicle.command_ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_ACCEPTED, target_system=245)
    state = apply(state, other, 1.1)
    assert state.commands[-1].pending, "an ACK for another ground station is not ours"
    state = apply(state, vehicle.command_ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED), 1.2)
    assert state.commands[-1].result == "DENIED"


def test_param_value_fills_the_table_and_answers_a_write(vehicle):
    state = _flying(vehicle)
    state, _ = model.add_command(state, label="PARAM X", sent_s=1.0, last_sent_s=1.0, param_name="SMC_ETA1",
                                 param_value=2.5)
    state = apply(state, vehicle.param_value("SMC_ETA1", 2.0, index=0, count=2), 1.1)
    assert state.params["SMC_ETA1"].value == 2.0 and not state.params_complete
    assert state.commands[-1].result == "REJECTED" and "kept" in state.commands[-1].detail
    state = apply(state, vehicle.param_value("SMC_ETA2", 1.0, index=1, count=2), 1.2)
    assert state.params_complete


def test_px4_integer_parameters_are_bytewise(vehicle):
    import struct
    wire = struct.unpack("<f", struct.pack("<i", 7))[0]
    state = apply(_flying(vehicle), vehicle.param_value("COM_RC_IN_MODE", wire,
                                                        param_type=mavlink.MAV_PARAM_TYPE_INT32), 1.1)
    assert state.params["COM_RC_IN_MODE"].value == 7.0


def test_statustext_is_kept(vehicle):
    state = apply(_flying(vehicle), vehicle("statustext", 4, b"Setpoint rejected: below ground", 0, 0), 1.1)
    assert state.statustext[-1].text == "Setpoint rejected: below ground"
    assert state.statustext[-1].severity == 4 and state.statustext[-1].received_s == 1.1


def test_battery_from_battery_status_and_sys_status(vehicle):
    state = _connected(vehicle)
    state = apply(state, vehicle("sys_status", 0, 0, 0, 100, 16200, -1, 100, 0, 0, 0, 0, 0, 0), 1.1)
    assert (state.battery.voltage_v, state.battery.remaining_pct) == (16.2, 100)
    assert math.isnan(state.battery.current_a) and math.isnan(state.battery.consumed_mah)
    cells = [3900] * 12 + [65535] * 0
    state = apply(state, vehicle("battery_status", 0, 0, 1, 32767, cells[:10], 1500, 120, 700, 90, 0,
                                 mavlink.MAV_BATTERY_CHARGE_STATE_OK, [3900, 3900, 0, 0]), 1.2)
    b = state.battery
    assert b.voltage_v == pytest.approx(12 * 3.9) and b.current_a == 15.0 and b.consumed_mah == 120
    assert math.isnan(b.time_left_s) and b.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK
    state = apply(state, vehicle("sys_status", 0, 0, 0, 100, 15000, 1500, 89, 0, 7, 0, 0, 0, 0), 1.3)
    assert state.battery.remaining_pct == 90, "SYS_STATUS overrode the fuller BATTERY_STATUS"
    assert state.link.vehicle_dropped == 7


def test_signature_drops_are_counted_apart_from_garbage(vehicle):
    key = bytes(range(32))
    signer = Sender()
    signer.mav.signing.secret_key, signer.mav.signing.sign_outgoing = key, True
    checker = mavlink.MAVLink(None)
    checker.robust_parsing = True
    checker.signing.secret_key = bytes(32)  # another key: signed frames fail, unsigned ones too
    signed = checker.parse_buffer(signer.frame(signer.mav.heartbeat_encode(2, 12, 0, 0, 0)))[0]
    unsigned = checker.parse_buffer(vehicle.frame(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 0)))[0]
    assert signed.get_type() == unsigned.get_type() == "BAD_DATA"
    state = apply(GcsState(started_s=0.0), signed, 1.0)
    state = apply(state, unsigned, 1.0)
    state = apply(state, unsigned, 1.0)
    link = state.link
    assert (link.bad_signature_dropped, link.unsigned_dropped, link.bad_frames) == (1, 2, 0)
    assert state.vehicle is None
