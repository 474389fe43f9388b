"""Anything the vehicle accepts never kills it: legal extremes are flown, a vehicle that leaves the
envelope crashes like a vehicle (not like a program), and a reboot brings it back. Lock-step."""

from __future__ import annotations

import math

from vehicle_client import (MASK_POSITION, MASK_VELOCITY, MODE_HOLD, MODE_OFFBOARD, STREAMED, dist, mavlink,
                            protocol, rate_counts)

FLT_MAX = 3.4028234663852886e38
CONTROL_BITS = (mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL)


def _fields_in_range(msg) -> list[str]:
    """Names of float fields of msg that are neither NaN nor within float32's finite range, and of
    heading fields outside their documented values: what a broken encoder would let through."""
    bad = []
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        values = value if isinstance(value, (list, tuple)) else [value]
        for x in values:
            if isinstance(x, float) and not (math.isnan(x) or abs(x) <= FLT_MAX):
                bad.append(f"{msg.get_type()}.{name}={x}")
    if msg.get_type() == "GLOBAL_POSITION_INT" and not (msg.hdg < 36000 or msg.hdg == 65535):
        bad.append(f"GLOBAL_POSITION_INT.hdg={msg.hdg}")
    return bad


def _every_stream_kept_its_rate(v, k0: int, k1: int) -> None:
    counts = rate_counts(v.log, k0, k1)
    seconds = (k1 - k0) * v.dt
    for name in STREAMED:
        want = protocol.DEFAULT_STREAM_RATES_HZ[name] * seconds
        assert counts.get(name, 0) >= 0.8 * want - 1, f"{name}: {counts.get(name, 0)} in {seconds:.1f} s, want ~{want:.0f}"


def test_legal_extremes_are_flown_and_every_field_stays_in_range(start_vehicle):
    """The climb to 200 m that killed the process (HIL_STATE_QUATERNION mG overflow), setpoints at the
    accepted limits (1000 m away, 20 m/s) and a plunge at 20 m/s: every period runs, every stream keeps
    its rate, and every field decodes in range."""
    v = start_vehicle()
    v.step(5)
    v.takeoff_to(1.0)
    k_start = v.k
    stream = v.enter_offboard(0.0, 0.0, -200.0)
    v.until_true(lambda: v.position_ned()[2] < -150.0, 80.0, "climbing past 150 m")
    stream.active = False
    v.stop_periodic()
    v.stream_setpoints(1000.0, -1000.0, -200.0, hz=10.0)
    v.advance(10.0)
    v.stop_periodic()
    v.stream_setpoints(vx=20.0, vy=20.0, vz=-20.0, mask=MASK_VELOCITY, hz=10.0)
    v.advance(5.0)
    v.stop_periodic()
    v.stream_setpoints(vx=-20.0, vy=20.0, vz=20.0, mask=MASK_VELOCITY, hz=10.0)
    v.advance(5.0)
    assert v.mode() == MODE_OFFBOARD and v.armed(), v.describe_heartbeat()
    assert v.alive(), v.stderr_tail()
    _every_stream_kept_its_rate(v, k_start, v.k)
    bad = [b for r in v.log for b in _fields_in_range(r.msg)]
    assert not bad, bad[:10]
    assert not any("Traceback" in line or "failed" in line for line in v.stderr_all), v.stderr_tail()
    pos = v.position_ned()
    assert pos[2] < -100.0 and math.hypot(pos[0], pos[1]) > 100.0, f"did not fly the extremes: {pos}"


def test_the_papers_diverging_configuration_crashes_like_a_vehicle_and_reboots(start_vehicle):
    """Eq. 4 as printed at the printed T = 0.2 s diverges (docs/paper.md): a crash, not a dead process."""
    v = start_vehicle("--paper", "4.2", "--dt", "0.2", "--param", "SMC_FORM=paper", dt=0.2)
    crash = v.until(lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith("Crash"), 60.0, "a crash")
    assert crash.msg.severity == mavlink.MAV_SEVERITY_CRITICAL
    v.advance(2.0)
    hb = v.heartbeat()
    assert hb.system_status == mavlink.MAV_STATE_EMERGENCY, v.describe_heartbeat()
    assert not v.armed()
    assert v.last["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    sys_status = v.last["SYS_STATUS"]
    assert sys_status.onboard_control_sensors_health & CONTROL_BITS == 0, hex(sys_status.onboard_control_sensors_health)
    assert v.last["ESTIMATOR_STATUS"].flags & mavlink.ESTIMATOR_POS_HORIZ_ABS == 0
    bad = [b for r in v.log for b in _fields_in_range(r.msg)]
    assert not bad, bad[:10]
    # still answering: a parameter read, an acknowledged (refused) arm, streams at their rates
    v.param_read("SMC_FORM")
    assert v.wait_param("SMC_FORM", 1.0).param_value != 1.0  # bytewise INT32 0 is not the float 1.0
    assert v.arm() == mavlink.MAV_RESULT_DENIED
    assert any("reboot" in t.lower() for t in v.texts(crash.k)), v.texts(crash.k)
    k0 = v.k
    v.advance(4.0)
    assert rate_counts(v.log, k0, v.k).get("HEARTBEAT", 0) >= 3
    # reboot: back at home, healthy, flyable
    assert v.ack(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    v.advance(1.0)
    hb = v.heartbeat()
    assert hb.system_status == mavlink.MAV_STATE_STANDBY and hb.custom_mode == MODE_HOLD, v.describe_heartbeat()
    assert dist(v.position_ned(), (0.0, 0.0, 0.0)) < 0.2
    assert v.last["SYS_STATUS"].onboard_control_sensors_health & CONTROL_BITS == CONTROL_BITS


def test_reboot_is_refused_while_armed_and_shutdown_is_unsupported(vehicle):
    v = vehicle
    v.step(5)
    v.takeoff_to(1.0)
    assert v.ack(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0) == mavlink.MAV_RESULT_DENIED
    assert v.ack(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2.0) == mavlink.MAV_RESULT_UNSUPPORTED
    v.advance(1.0)
    assert v.armed() and abs(v.position_ned()[2] + 1.0) < 0.1


def test_a_flood_of_unsupported_setpoints_says_so_once_per_second(vehicle):
    v = vehicle
    v.step(5)
    k0 = v.k
    for _ in range(5):
        for _ in range(10):
            v.send_setpoint(0.0, 0.0, -1.0, frame=mavlink.MAV_FRAME_BODY_FRD)
        v.step(5)
    said = [t for t in v.texts(k0) if "frame 12" in t]
    assert len(said) == 1, said
    v.advance(1.1)
    v.send_setpoint(0.0, 0.0, -1.0, frame=mavlink.MAV_FRAME_BODY_FRD, mask=MASK_POSITION)
    v.step(2)
    assert len([t for t in v.texts(k0) if "frame 12" in t]) == 2
