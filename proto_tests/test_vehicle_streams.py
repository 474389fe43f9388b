"""Streams: the default set at the default rates (lock-step sim time), and rate changes."""

from __future__ import annotations

import math

from vehicle_client import MSG_IDS, STREAMED, mavlink, protocol, rate_counts

WINDOW_S = 20.0


def _measure(v, seconds: float) -> dict[str, float]:
    k0 = v.k
    v.step(int(round(seconds / v.dt)))
    counts = rate_counts(v.log, k0, v.k)
    span = (v.k - k0) * v.dt
    return {name: counts.get(name, 0) / span for name in set(counts) | set(STREAMED)}


def _within(rate: float, want: float, tol: float = 0.2) -> bool:
    return abs(rate - want) <= tol * want


def test_every_default_stream_at_its_rate_within_20_percent(vehicle):
    v = vehicle
    v.step(50)
    rates = _measure(v, WINDOW_S)
    bad = {name: (round(rates[name], 3), want) for name, want in protocol.DEFAULT_STREAM_RATES_HZ.items()
           if not _within(rates[name], want)}
    assert not bad, f"stream rates off by more than 20 % (measured Hz, wanted Hz): {bad}"


def test_stream_rates_at_a_100_hz_control_loop(start_vehicle):
    """--dt 0.01: the rates are in sim time, not in periods."""
    v = start_vehicle("--dt", "0.01")
    v.step(100)
    assert abs(v.dt - 0.01) < 1e-9, f"stepped t says the period is {v.dt}"
    rates = _measure(v, 10.0)
    bad = {name: (round(rates[name], 3), want) for name, want in protocol.DEFAULT_STREAM_RATES_HZ.items()
           if want * 10.0 >= 4 and not _within(rates[name], want)}
    assert not bad, f"--dt 0.01: {bad}"


def test_streams_keep_their_rates_in_flight(vehicle):
    v = vehicle
    v.takeoff_to(1.0)
    rates = _measure(v, 10.0)
    bad = {name: (round(rates[name], 3), want) for name, want in protocol.DEFAULT_STREAM_RATES_HZ.items()
           if not _within(rates[name], want)}
    assert not bad, f"in flight: {bad}"


def test_set_message_interval_sets_disables_and_restores(vehicle):
    v = vehicle
    v.step(10)
    r = v.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_IDS["ATTITUDE"], 100_000)
    assert r == mavlink.MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL ATTITUDE 10 Hz result {r}"
    r = v.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_IDS["GPS_RAW_INT"], -1)
    assert r == mavlink.MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL GPS_RAW_INT -1 result {r}"
    r = v.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_IDS["HOME_POSITION"], 250_000)
    assert r == mavlink.MAV_RESULT_ACCEPTED
    v.step(10)
    rates = _measure(v, 10.0)
    assert _within(rates["ATTITUDE"], 10.0), f"ATTITUDE at {rates['ATTITUDE']} Hz after asking for 10 Hz"
    assert rates["GPS_RAW_INT"] == 0.0, f"GPS_RAW_INT still at {rates['GPS_RAW_INT']} Hz after -1"
    assert _within(rates["HOME_POSITION"], 4.0), f"HOME_POSITION at {rates['HOME_POSITION']} Hz"
    # the others are untouched
    for name in ("LOCAL_POSITION_NED", "HEARTBEAT", "SIM_STATE"):
        assert _within(rates[name], protocol.DEFAULT_STREAM_RATES_HZ[name]), (name, rates[name])
    # interval 0 = back to the default rate
    r = v.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_IDS["GPS_RAW_INT"], 0)
    assert r == mavlink.MAV_RESULT_ACCEPTED
    r = v.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_IDS["ATTITUDE"], 0)
    assert r == mavlink.MAV_RESULT_ACCEPTED
    v.step(10)
    rates = _measure(v, 10.0)
    assert _within(rates["GPS_RAW_INT"], protocol.DEFAULT_STREAM_RATES_HZ["GPS_RAW_INT"]), rates["GPS_RAW_INT"]
    assert _within(rates["ATTITUDE"], protocol.DEFAULT_STREAM_RATES_HZ["ATTITUDE"]), rates["ATTITUDE"]


def test_set_message_interval_rejects_bad_values(vehicle):
    v = vehicle
    v.step(5)
    for p1, p2 in ((MSG_IDS["ATTITUDE"], math.nan), (MSG_IDS["ATTITUDE"], -7.0), (math.inf, 100_000)):
        k0 = v.k
        r = v.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, p1, p2)
        assert r == mavlink.MAV_RESULT_DENIED, f"SET_MESSAGE_INTERVAL({p1}, {p2}): result {r}, want DENIED"
        v.step(2)
        assert v.texts(k0), f"no STATUSTEXT saying why SET_MESSAGE_INTERVAL({p1}, {p2}) was refused"
    rates = _measure(v, 4.0)
    assert _within(rates["ATTITUDE"], protocol.DEFAULT_STREAM_RATES_HZ["ATTITUDE"]), rates["ATTITUDE"]


def test_request_data_stream_is_ignored_as_px4_does(vehicle):
    """REQUEST_DATA_STREAM (DroneKit and MAVProxy send ALL at 4 Hz on connect) changes no rate:
    PX4 ignores it, and honouring it would slow every other client's link down too."""
    v = vehicle
    v.step(10)
    for rate_hz, start in ((2, 1), (0, 0)):
        v.send(v.mav.request_data_stream_encode(1, 1, mavlink.MAV_DATA_STREAM_ALL, rate_hz, start))
        v.step(10)
        rates = _measure(v, 6.0)
        for name in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HEARTBEAT"):
            want = protocol.DEFAULT_STREAM_RATES_HZ[name]
            assert _within(rates[name], want), \
                f"{name} at {rates[name]:.2f} Hz after REQUEST_DATA_STREAM ALL {rate_hz} Hz start={start}, want {want}"


def test_timestamps_follow_sim_time_in_lockstep(vehicle):
    v = vehicle
    v.step(100)
    k0 = v.k
    v.step(4, chunk=1)  # one period per step line, so each message's k is its own period
    att = [r for r in v.log if r.type == "ATTITUDE" and r.k > k0]
    assert len(att) >= 2
    for r in att:
        assert abs(r.msg.time_boot_ms / 1e3 - r.t) <= 2 * v.dt + 1e-3, \
            f"ATTITUDE.time_boot_ms {r.msg.time_boot_ms} at sim t={r.t}"
    hs = v.of_type("HIL_STATE_QUATERNION")[-1]
    assert abs(hs.msg.time_usec / 1e6 - hs.t) <= 2 * v.dt + 1e-3, (hs.msg.time_usec, hs.t)


def test_stream_contents_are_sane(vehicle):
    v = vehicle
    v.step(150)
    ss = v.last["SYS_STATUS"]
    gps = mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert ss.onboard_control_sensors_present & gps and ss.onboard_control_sensors_health & gps, \
        "SYS_STATUS without healthy GPS (MAVSDK's is_global_position_ok)"
    g = v.last["GPS_RAW_INT"]
    assert g.fix_type >= mavlink.GPS_FIX_TYPE_3D_FIX, g
    od = v.last["ODOMETRY"]
    assert od.frame_id == mavlink.MAV_FRAME_LOCAL_NED, od.frame_id
    q = v.last["ATTITUDE_QUATERNION"]
    assert abs(math.sqrt(q.q1 ** 2 + q.q2 ** 2 + q.q3 ** 2 + q.q4 ** 2) - 1.0) < 1e-3
    hp = v.last["HOME_POSITION"]
    assert hp.latitude != 0 and hp.longitude != 0
    assert abs(hp.x) < 1e-3 and abs(hp.y) < 1e-3 and abs(hp.z) < 1e-3
    sim = v.last["SIM_STATE"]
    if sim.lat_int:
        assert abs(sim.lat - sim.lat_int / 1e7) < 1e-5, "SIM_STATE.lat not in degrees"
        assert abs(sim.lon - sim.lon_int / 1e7) < 1e-5, "SIM_STATE.lon not in degrees"
    bs = v.last["BATTERY_STATUS"]
    assert bs.battery_remaining > 0
    assert v.last["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND


def test_estimate_channels_carry_the_estimate_and_truth_channels_the_truth(vehicle):
    """With the default measurement noise, GLOBAL_POSITION_INT agrees with LOCAL_POSITION_NED (both
    the estimate), and both differ from HIL_STATE_QUATERNION (the truth) by the estimation error."""
    from vehicle_client import ned_from_geodetic

    v = vehicle
    v.takeoff_to(1.0)
    home = v.home()
    k0 = v.k
    v.advance(4.0, chunk=1)
    lp_by_ms = {r.msg.time_boot_ms: r.msg for r in v.log if r.k > k0 and r.type == "LOCAL_POSITION_NED"}
    gp_by_ms = {r.msg.time_boot_ms: r.msg for r in v.log if r.k > k0 and r.type == "GLOBAL_POSITION_INT"}
    hs_by_ms = {r.msg.time_usec // 1000: r.msg for r in v.log if r.k > k0 and r.type == "HIL_STATE_QUATERNION"}
    common = sorted(set(lp_by_ms) & set(gp_by_ms))
    assert len(common) >= 20, "GLOBAL_POSITION_INT and LOCAL_POSITION_NED never carry the same time_boot_ms"
    gp_vs_lp, lp_vs_truth = [], []
    for ms in common:
        lp, gp = lp_by_ms[ms], gp_by_ms[ms]
        n, e, d = ned_from_geodetic(gp.lat / 1e7, gp.lon / 1e7, gp.alt / 1e3, home)
        gp_vs_lp.append(max(abs(n - lp.x), abs(e - lp.y), abs(d - lp.z), abs(-gp.relative_alt / 1e3 - lp.z)))
    for ms in sorted(set(lp_by_ms) & set(hs_by_ms)):
        lp, hs = lp_by_ms[ms], hs_by_ms[ms]
        lp_vs_truth.append(abs(lp.z - ned_from_geodetic(hs.lat / 1e7, hs.lon / 1e7, hs.alt / 1e3, home)[2]))
    assert max(gp_vs_lp) < 0.02, f"GLOBAL_POSITION_INT is {max(gp_vs_lp):.3f} m off LOCAL_POSITION_NED"
    assert lp_vs_truth, "no HIL_STATE_QUATERNION with the same timestamp as a LOCAL_POSITION_NED"
    assert max(lp_vs_truth) > 0.005, "LOCAL_POSITION_NED equals the truth: is the estimate published?"
    assert max(lp_vs_truth) < 0.1
