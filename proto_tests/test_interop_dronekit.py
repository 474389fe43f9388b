"""DroneKit-Python (package `dronekit2`, DroneKit 3, imported as `dronekit`) against a real sitl-quad
on loopback, the way its documentation and examples use it.

`connect(wait_ready=True)`, telemetry and parameters (a REAL32 one set), a mission uploaded and
downloaded through `vehicle.commands` (DroneKit speaks only the float MISSION_REQUEST / MISSION_ITEM:
the vehicle's link is in float mode for it), flown in MISSION mode, then OFFBOARD setpoints and a
landing. A second link, a bare ground station, checks from outside what DroneKit did (the parameter's
value, the stream rates DroneKit's REQUEST_DATA_STREAM did not change). What DroneKit cannot do with a
PX4 vehicle (is_armable, GUIDED, item 0 as home) is in docs/connect.md and not used here.

DroneKit runs in this process (its own threads); each test starts its own sitl-quad and stops it by
PID, and closes its DroneKit vehicle. Needs the 'interop' extra; skipped when dronekit is not
installed.
"""

from __future__ import annotations

import math
import threading

import pytest

import interop_helpers as ih

pytestmark = pytest.mark.interop

dronekit = pytest.importorskip("dronekit", exc_type=ImportError,
                               reason="DroneKit (dronekit2) is not installed/importable: pip install -e '.[interop]'")
from dronekit import Command, VehicleMode, connect  # noqa: E402
from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
CONNECT_TIMEOUT_S = 60.0
STEP_TIMEOUT_S = 20.0
EARTH_RADIUS_M = 6378137.0
POSITION_ONLY = 0x0DF8
"""SET_POSITION_TARGET_LOCAL_NED type_mask: position only (velocity, acceleration, yaw, yaw rate ignored)."""
LEG_M = 4.0
UP_M = 3.0


@pytest.fixture
def session():
    """(sitl, dronekit vehicle, raw gcs): sitl-quad on two links, DroneKit on the first."""
    port, other = ih.free_port(), ih.free_port()
    sitl = ih.Sitl(udp=[port, other])
    vehicle = gcs = None
    try:
        gcs = ih.RawGcs(other)
        vehicle = connect(f"udpin:127.0.0.1:{port}", wait_ready=True, timeout=CONNECT_TIMEOUT_S,
                          heartbeat_timeout=CONNECT_TIMEOUT_S)
        yield sitl, vehicle, gcs
    finally:
        if vehicle is not None:
            vehicle.close()
        if gcs is not None:
            gcs.close()
        sitl.stop()


def offset(home, north: float, east: float) -> tuple[float, float]:
    """(lat, lon) deg of a point north, east m of home (flat earth: legs of metres)."""
    lat = home.lat + math.degrees(north / EARTH_RADIUS_M)
    lon = home.lon + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(home.lat))))
    return lat, lon


def waypoint(command: int, lat: float, lon: float, up: float, radius: float = 0.5) -> Command:
    return Command(0, 0, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, command, 0, 1, 0, radius, 0, math.nan, lat, lon, up)


def raw_param(gcs: ih.RawGcs, name: str) -> float:
    gcs.wait(lambda m: m.get_type() == "HEARTBEAT", STEP_TIMEOUT_S, what="the vehicle's heartbeat")
    mark = gcs.mark()
    gcs.send(gcs.mav.param_request_read_encode(1, 1, name.encode(), -1))
    _, pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, STEP_TIMEOUT_S, mark,
                     f"PARAM_VALUE {name}")
    assert pv.param_type == M.MAV_PARAM_TYPE_REAL32
    return pv.param_value


def test_dronekit_connects_reads_telemetry_and_sets_a_real32_parameter(session):
    sitl, vehicle, gcs = session
    # telemetry, as DroneKit's vehicle_state example prints it
    assert vehicle.version.autopilot_type == M.MAV_AUTOPILOT_PX4
    assert vehicle.mode.name == "LOITER"  # a disarmed PX4 on the ground: AUTO.LOITER (Hold)
    assert vehicle.armed is False
    assert vehicle.gps_0.fix_type >= 3 and vehicle.gps_0.satellites_visible > 0
    assert all(math.isfinite(a) for a in (vehicle.attitude.roll, vehicle.attitude.pitch, vehicle.attitude.yaw))
    vehicle.wait_for(lambda: vehicle.home_location is not None and vehicle.location.global_frame.lat is not None,
                     timeout=STEP_TIMEOUT_S, errmsg="home_location (HOME_POSITION) and global_frame")
    here, home = vehicle.location.global_frame, vehicle.home_location
    assert (here.lat, here.lon) == (pytest.approx(home.lat, abs=1e-5), pytest.approx(home.lon, abs=1e-5))
    assert vehicle.location.global_relative_frame.alt == pytest.approx(0.0, abs=0.5)
    assert vehicle.battery.level > 90
    vehicle.wait_for(lambda: vehicle._capabilities is not None, timeout=STEP_TIMEOUT_S,
                     errmsg="AUTOPILOT_VERSION (DroneKit asks with REQUEST_AUTOPILOT_CAPABILITIES)")
    assert vehicle.capabilities.mission_float and vehicle.capabilities.mission_int
    # parameters: wait_ready=True fetched the whole table
    assert len(vehicle.parameters) > 50
    assert vehicle.parameters["MPC_XY_CRUISE"] == pytest.approx(2.0)
    assert vehicle.parameters.set("MPC_XY_CRUISE", 3.5) is True
    assert vehicle.parameters["MPC_XY_CRUISE"] == 3.5
    assert raw_param(gcs, "MPC_XY_CRUISE") == 3.5, "the other link reads the value DroneKit set"
    # DroneKit's REQUEST_DATA_STREAM(ALL, 4 Hz) at connect slowed no link: ATTITUDE at 25 Hz of sim time
    got = gcs.collect(lambda m: m.get_type() == "ATTITUDE", lambda g: len(g) >= 26, STEP_TIMEOUT_S,
                      gcs.mark(), "ATTITUDE on the other link")
    span_s = (got[-1][1].time_boot_ms - got[0][1].time_boot_ms) / 1000.0
    assert span_s == pytest.approx(1.0, abs=0.1), f"25 ATTITUDE intervals in {span_s} s of sim time"


def test_dronekit_mission_upload_download_fly_then_offboard_and_land(session):
    sitl, vehicle, gcs = session
    vehicle.wait_for(lambda: vehicle.home_location is not None, timeout=STEP_TIMEOUT_S, errmsg="home_location")
    home = vehicle.home_location
    legs = [(LEG_M, 0.0), (LEG_M, LEG_M), (0.0, LEG_M)]
    items = [waypoint(M.MAV_CMD_NAV_TAKEOFF, home.lat, home.lon, UP_M)]
    items += [waypoint(M.MAV_CMD_NAV_WAYPOINT, *offset(home, n, e), UP_M) for n, e in legs]
    # upload, as DroneKit's mission_basic example (no download first: see docs/connect.md)
    cmds = vehicle.commands
    cmds.clear()
    for cmd in items:
        cmds.add(cmd)
    cmds.upload(timeout=STEP_TIMEOUT_S)
    gcs.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.total == len(items), STEP_TIMEOUT_S,
             what=f"MISSION_CURRENT with total {len(items)} (the vehicle took the upload)")
    # download: DroneKit keeps item 0 as "home", the others are commands[0..]
    cmds.download()
    cmds.wait_ready(timeout=STEP_TIMEOUT_S)
    assert len(cmds) == len(items) - 1
    for got, want in zip(cmds[0:len(cmds)], items[1:]):
        assert (got.command, got.frame) == (want.command, M.MAV_FRAME_GLOBAL_RELATIVE_ALT)
        assert (got.x, got.y, got.z) == (pytest.approx(want.x, abs=1e-5), pytest.approx(want.y, abs=1e-5),
                                         pytest.approx(UP_M))

    reached: list[int] = []
    vehicle.add_message_listener("MISSION_ITEM_REACHED", lambda v, name, m: reached.append(m.seq))
    vehicle.arm(wait=True, timeout=STEP_TIMEOUT_S)
    vehicle.wait_for_mode("MISSION", timeout=STEP_TIMEOUT_S)
    vehicle.wait_for(lambda: len(items) - 1 in reached, timeout=90.0, errmsg=f"MISSION_ITEM_REACHED {reached}")
    assert sorted(set(reached)) == list(range(len(items)))
    frame = vehicle.location.local_frame
    assert math.hypot(frame.north - legs[-1][0], frame.east - legs[-1][1]) < 0.6
    assert -frame.down == pytest.approx(UP_M, abs=0.4)

    # offboard: a setpoint stream first (PX4 needs one), then the mode, then the target
    target = [frame.north, frame.east, frame.down]
    stop, streaming = threading.Event(), threading.Event()

    def stream() -> None:
        sent = 0
        while not stop.wait(0.1):
            vehicle.send_mavlink(vehicle.message_factory.set_position_target_local_ned_encode(
                0, 0, 0, M.MAV_FRAME_LOCAL_NED, POSITION_ONLY, *target, 0, 0, 0, 0, 0, 0, 0, 0))
            sent += 1
            if sent == 5:
                streaming.set()

    sender = threading.Thread(target=stream, name="offboard-setpoints", daemon=True)
    sender.start()
    try:
        assert streaming.wait(STEP_TIMEOUT_S), "the setpoint stream did not start"
        vehicle.wait_for_mode("OFFBOARD", timeout=STEP_TIMEOUT_S)
        target[:] = [1.0, 1.0, -2.0]

        def there() -> bool:
            f = vehicle.location.local_frame
            return math.dist((f.north, f.east, f.down), target) < 0.2

        vehicle.wait_for(there, timeout=STEP_TIMEOUT_S * 2, errmsg=f"offboard target {target}")
        assert vehicle.mode.name == "OFFBOARD"
        vehicle.wait_for_mode("LAND", timeout=STEP_TIMEOUT_S)
    finally:
        stop.set()
        sender.join(timeout=2.0)
    vehicle.wait_for(lambda: not vehicle.armed, timeout=60.0, errmsg="auto-disarm after landing")
    assert vehicle.location.global_relative_frame.alt == pytest.approx(0.0, abs=0.3)
    f = vehicle.location.local_frame
    assert math.hypot(f.north - 1.0, f.east - 1.0) < 0.5
