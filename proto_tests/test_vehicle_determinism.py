"""Lock-step: the same seed and the same inputs give the same bytes on the wire."""

from __future__ import annotations

import math

from vehicle_client import Vehicle, mavlink


def _paper_script(v: Vehicle):
    """--paper 4.2 (process + measurement noise from t = 10 s) with a few requests on the way."""
    v.step(5)
    v.send(v.mav.param_request_list_encode(1, 1))
    v.step(50)
    v.send(v.mav.ping_encode(1000, 1, 0, 0))
    v.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    v.step(50)
    v.param_set("SMC_ETA1", 2.5)
    v.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 40_000)
    v.step(100)
    v.send_setpoint(math.nan, 0.0, 0.0)
    v.command_long(31000)
    v.step(400)  # to t = 12.1 s: two seconds of noise
    v.send(v.mav.mission_request_list_encode(1, 1, 0))
    v.step(50)


def _flight_script(v: Vehicle):
    """Default start (measurement noise on): takeoff, offboard, a failsafe, land."""
    v.step(5)
    home_alt = 488.0
    nan = math.nan
    v.command_long(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, home_alt + 1.0)
    v.step(1)
    v.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    v.step(300)
    stream = v.stream_setpoints(0.5, 0.5, -1.0, hz=10.0)
    v.step(60)
    v.command_long(mavlink.MAV_CMD_DO_SET_MODE, 1 | 128, 6, 0)
    v.step(200)
    stream.active = False
    v.step(100)  # offboard loss -> hold
    v.command_long(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)
    v.step(200)


def _record(start_vehicle, seed: str, script, *args) -> list[tuple[int, bytes]]:
    v = start_vehicle("--seed", seed, *args, record_raw=True)
    script(v)
    v.step(1)
    v.close()
    return v.raw


def _frames(datagrams: list[tuple[int, bytes]]) -> int:
    """How many MAVLink frames the recorded datagrams carry (a datagram carries a period's frames)."""
    parser = mavlink.MAVLink(None)
    return sum(len(parser.parse_buffer(d) or []) for _, d in datagrams)


def _first_difference(a, b) -> str:
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return f"datagram {i} (after period {x[0]} / {y[0]}): {x[1][:24].hex()} vs {y[1][:24].hex()}"
    return f"lengths {len(a)} vs {len(b)}"


def test_same_seed_same_bytes_paper_experiment(start_vehicle):
    a = _record(start_vehicle, "7", _paper_script, "--paper", "4.2")
    b = _record(start_vehicle, "7", _paper_script, "--paper", "4.2")
    assert _frames(a) > 1000
    assert a == b, f"two runs with --seed 7 differ: {_first_difference(a, b)}"
    c = _record(start_vehicle, "8", _paper_script, "--paper", "4.2")
    assert a != c, "--seed 7 and --seed 8 give the same bytes: the noise is not seeded"
    # before the noise starts (t < 10 s) the seed must not matter
    early = [d for d in a if d[0] <= 450]
    assert early == [d for d in c if d[0] <= 450], "bytes depend on the seed before the noise starts (t < 10 s)"


def test_same_seed_same_bytes_flight(start_vehicle):
    a = _record(start_vehicle, "5", _flight_script, "--home", "47.0,8.0,488.0")
    b = _record(start_vehicle, "5", _flight_script, "--home", "47.0,8.0,488.0")
    assert _frames(a) > 1000
    assert a == b, f"two runs with --seed 5 differ: {_first_difference(a, b)}"
