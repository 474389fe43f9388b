"""MAVSDK-Python (package `mavsdk-grpc`, imported as `mavsdk_grpc`: the classic `System().connect()`
API with its bundled `mavsdk_server`) against a real sitl-quad on loopback.

`mavsdk-grpc` rather than `mavsdk` 4.x: since 4.0 the `mavsdk` package is a native binding with a
different API (`Mavsdk(Configuration)`, `add_any_connection`, `first_autopilot`) and no
mavsdk_server; `mavsdk-grpc` keeps the API of every MAVSDK-Python example (docs/connect.md).

Each test starts its own sitl-quad, and `System(port=<free TCP port>)` starts its own
mavsdk_server; both are killed by PID afterwards. Every await has a timeout.

Needs the 'interop' extra; skipped when mavsdk_grpc is not installed.
"""

from __future__ import annotations

import asyncio
import math
import socket
import time

import pytest

import interop_helpers as ih

pytestmark = [pytest.mark.interop,
              # mavsdk_grpc's own use of importlib.resources.path (its System._start_mavsdk_server)
              pytest.mark.filterwarnings("ignore:path is deprecated:DeprecationWarning")]

pytest.importorskip("mavsdk_grpc", exc_type=ImportError,
                    reason="MAVSDK-Python (mavsdk-grpc) is not installed/importable: pip install -e '.[interop]'")
from mavsdk_grpc import System  # noqa: E402
from mavsdk_grpc.offboard import PositionNedYaw  # noqa: E402
from mavsdk_grpc.telemetry import FlightMode  # noqa: E402

CONNECT_TIMEOUT_S = 20.0
STEP_TIMEOUT_S = 15.0
EARTH_RADIUS_M = 6378137.0


async def first(agen, pred=lambda x: True, timeout: float = STEP_TIMEOUT_S, what: str = "telemetry"):
    """The first item of an async telemetry stream with pred(item), within timeout seconds."""
    async def run():
        async for item in agen:
            if pred(item):
                return item
        raise AssertionError(f"{what}: the stream ended")
    try:
        return await asyncio.wait_for(run(), timeout)
    except asyncio.TimeoutError:
        raise AssertionError(f"{what}: nothing matching within {timeout} s") from None


def ned_from(lat: float, lon: float, alt: float, home) -> tuple[float, float, float]:
    north = math.radians(lat - home.latitude_deg) * EARTH_RADIUS_M
    east = math.radians(lon - home.longitude_deg) * EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg))
    return north, east, -(alt - home.absolute_altitude_m)


def settled_at(pv, target, tol_m: float = 0.1, still_m_s: float = 0.05) -> bool:
    """A PositionVelocityNed within tol_m of target (N, E, D) and moving slower than still_m_s."""
    p, v = pv.position, pv.velocity
    return (math.dist((p.north_m, p.east_m, p.down_m), target) < tol_m
            and math.hypot(v.north_m_s, v.east_m_s, v.down_m_s) < still_m_s)


@pytest.fixture
def vehicle_port():
    port = ih.free_port()
    sitl = ih.Sitl(udp=[port])
    try:
        yield port
    finally:
        sitl.stop()


@pytest.fixture
def drone_factory():
    """System objects made here; their mavsdk_server is killed by PID at teardown."""
    made: list[System] = []

    def make() -> System:
        d = System(port=ih.free_port(socket.SOCK_STREAM))
        made.append(d)
        return d

    yield make
    for d in made:
        server = getattr(d, "_server_process", None)
        if server is not None and server.poll() is None:
            server.kill()  # Popen.kill: SIGKILL to that PID only
            try:
                server.wait(timeout=5)
            except Exception:
                pass


async def connect(drone: System, port: int) -> float:
    t0 = time.monotonic()
    await asyncio.wait_for(drone.connect(system_address=f"udpin://127.0.0.1:{port}"), CONNECT_TIMEOUT_S)
    await first(drone.core.connection_state(), lambda s: s.is_connected, CONNECT_TIMEOUT_S, "connection_state")
    return time.monotonic() - t0


def run(coro, timeout: float = 120.0):
    return asyncio.run(asyncio.wait_for(coro, timeout))


def test_mavsdk_connects_and_reads_telemetry(vehicle_port, drone_factory):
    async def go():
        drone = drone_factory()
        t_conn = await connect(drone, vehicle_port)
        health = await first(drone.telemetry.health(),
                             lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable,
                             what="health ok (global position, home, armable)")
        t_health = time.monotonic()
        pos = await first(drone.telemetry.position(), what="position")
        gt = await first(drone.telemetry.ground_truth(), what="ground_truth")
        home = await first(drone.telemetry.home(), what="home")
        mode = await first(drone.telemetry.flight_mode(), what="flight_mode")
        armed = await first(drone.telemetry.armed(), what="armed")
        info = await asyncio.wait_for(drone.info.get_version(), STEP_TIMEOUT_S)
        alt = await asyncio.wait_for(drone.action.get_takeoff_altitude(), STEP_TIMEOUT_S)
        return t_conn, t_health, health, pos, gt, home, mode, armed, info, alt

    t0 = time.monotonic()
    t_conn, t_health, health, pos, gt, home, mode, armed, info, alt = run(go())
    print(f"\nMAVSDK: connected {t_conn:.2f} s after connect(), health ok after {t_health - t0:.2f} s")
    print(f"  {pos}\n  {gt}\n  {home}\n  flight mode {mode}, armed {armed}, {info}")
    assert armed is False
    assert mode == FlightMode.HOLD  # a disarmed PX4 on the ground reports Hold (AUTO.LOITER)
    assert health.is_local_position_ok
    # on the ground at home, estimate and truth agree with home to well under a metre
    assert ned_from(pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m, home) == pytest.approx(
        (0, 0, 0), abs=0.5)
    assert ned_from(gt.latitude_deg, gt.longitude_deg, gt.absolute_altitude_m, home) == pytest.approx(
        (0, 0, 0), abs=0.5)
    assert pos.relative_altitude_m == pytest.approx(0.0, abs=0.5)
    assert (info.flight_sw_major, info.flight_sw_minor) == (1, 14)  # PX4 1.14, as AUTOPILOT_VERSION says
    assert alt == pytest.approx(2.5)  # MIS_TAKEOFF_ALT, read through the param protocol


def test_mavsdk_arm_takeoff_offboard_land(vehicle_port, drone_factory):
    target = (2.0, 1.0, -3.0)

    async def go():
        drone = drone_factory()
        await connect(drone, vehicle_port)
        await first(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok,
                    what="health ok")
        home = await first(drone.telemetry.home(), what="home")

        await asyncio.wait_for(drone.action.set_takeoff_altitude(3.0), STEP_TIMEOUT_S)  # writes MIS_TAKEOFF_ALT
        await asyncio.wait_for(drone.action.arm(), STEP_TIMEOUT_S)
        await first(drone.telemetry.armed(), lambda a: a, what="armed")
        await asyncio.wait_for(drone.action.takeoff(), STEP_TIMEOUT_S)
        await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.TAKEOFF, what="mode TAKEOFF")
        await first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 2.8, 30.0, "climb to 3 m")
        await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, what="mode HOLD after takeoff")
        await first(drone.telemetry.in_air(), lambda a: a, what="in_air")

        # offboard: a setpoint first (starts MAVSDK's 20 Hz resend), then start, then the target
        await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
        await asyncio.wait_for(drone.offboard.start(), STEP_TIMEOUT_S)
        await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.OFFBOARD, what="mode OFFBOARD")
        await drone.offboard.set_position_ned(PositionNedYaw(*target, 90.0))
        pv = await first(drone.telemetry.position_velocity_ned(), lambda p: settled_at(p, target), 40.0,
                         "offboard position reached and settled")
        assert await asyncio.wait_for(drone.offboard.is_active(), STEP_TIMEOUT_S)
        # the heading follows the setpoint's yaw (90 deg: east)
        await first(drone.telemetry.heading(), lambda h: abs((h.heading_deg - 90.0 + 180) % 360 - 180) < 10.0,
                    20.0, "heading 90 deg")
        # the estimate (position) and the truth (ground_truth) both sit at the target
        pos = await first(drone.telemetry.position(), what="position")
        gt = await first(drone.telemetry.ground_truth(), what="ground_truth")
        await asyncio.wait_for(drone.offboard.stop(), STEP_TIMEOUT_S)
        await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, what="mode HOLD after offboard")

        await asyncio.wait_for(drone.action.land(), STEP_TIMEOUT_S)
        await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.LAND, what="mode LAND")
        await first(drone.telemetry.armed(), lambda a: not a, 40.0, "auto-disarm after landing")
        landed = await first(drone.telemetry.position(), what="position after landing")
        in_air = await first(drone.telemetry.in_air(), what="in_air after landing")
        return home, pv, pos, gt, landed, in_air

    t0 = time.monotonic()
    home, pv, pos, gt, landed, in_air = run(go(), 180.0)
    print(f"\nMAVSDK flight done in {time.monotonic() - t0:.1f} s\n  at target: {pv}\n  {pos}\n  {gt}\n"
          f"  landed: {landed}")
    assert ned_from(pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m, home) == pytest.approx(
        target, abs=0.2)
    assert ned_from(gt.latitude_deg, gt.longitude_deg, gt.absolute_altitude_m, home) == pytest.approx(
        target, abs=0.2)
    assert landed.relative_altitude_m == pytest.approx(0.0, abs=0.3)
    assert in_air is False


def test_mavsdk_offboard_start_without_setpoint_is_refused(vehicle_port, drone_factory):
    """MAVSDK itself refuses offboard.start() before a setpoint (NoSetpointSet): nothing reaches the
    vehicle, which stays in its mode."""
    from mavsdk_grpc.offboard import OffboardError

    async def go():
        drone = drone_factory()
        await connect(drone, vehicle_port)
        await asyncio.wait_for(drone.action.arm(), STEP_TIMEOUT_S)
        with pytest.raises(OffboardError) as err:
            await asyncio.wait_for(drone.offboard.start(), STEP_TIMEOUT_S)
        mode = await first(drone.telemetry.flight_mode(), what="flight_mode")
        await asyncio.wait_for(drone.action.disarm(), STEP_TIMEOUT_S)
        return err.value, mode

    err, mode = run(go())
    assert str(err).startswith("NO_SETPOINT_SET"), str(err)
    assert mode == FlightMode.HOLD


def test_mavsdk_reads_and_writes_px4_integer_parameters(vehicle_port, drone_factory):
    """MAVSDK checks the type the vehicle reports: PX4's integer parameters are INT32, bytewise."""
    async def go():
        drone = drone_factory()
        await connect(drone, vehicle_port)
        before = await asyncio.wait_for(drone.param.get_param_int("COM_RC_IN_MODE"), STEP_TIMEOUT_S)
        await asyncio.wait_for(drone.param.set_param_int("COM_RC_IN_MODE", 3), STEP_TIMEOUT_S)
        after = await asyncio.wait_for(drone.param.get_param_int("COM_RC_IN_MODE"), STEP_TIMEOUT_S)
        await asyncio.wait_for(drone.param.set_param_float("MIS_TAKEOFF_ALT", 3.5), STEP_TIMEOUT_S)
        alt = await asyncio.wait_for(drone.param.get_param_float("MIS_TAKEOFF_ALT"), STEP_TIMEOUT_S)
        every = await asyncio.wait_for(drone.param.get_all_params(), 30.0)
        return before, after, alt, every

    before, after, alt, every = run(go())
    assert (before, after) == (4, 3)
    assert alt == pytest.approx(3.5)
    ints = {p.name: p.value for p in every.int_params}
    floats = {p.name for p in every.float_params}
    assert ints["COM_OBL_RC_ACT"] == 5 and ints["COM_RC_IN_MODE"] == 3 and "SMC_FORM" in ints, ints
    assert "COM_OF_LOSS_T" in floats and not set(ints) & floats


def test_mavsdk_offboard_example_as_the_docs_write_it(vehicle_port, drone_factory):
    """MAVSDK-Python's examples/offboard_position_ned.py: arm on the ground, one setpoint at
    (0, 0, 0), offboard.start() at once, then the legs (waits for arrival instead of sleeps)."""
    from mavsdk_grpc.offboard import OffboardError

    legs = [(0.0, 0.0, -5.0, 0.0), (5.0, 0.0, -5.0, 90.0), (5.0, 10.0, -5.0, 90.0), (0.0, 0.0, -5.0, 0.0)]

    async def go():
        drone = drone_factory()
        await connect(drone, vehicle_port)
        await first(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok,
                    what="health ok")
        await asyncio.wait_for(drone.action.arm(), STEP_TIMEOUT_S)
        in_air_before = await first(drone.telemetry.in_air(), what="in_air before takeoff")
        await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        try:
            await asyncio.wait_for(drone.offboard.start(), STEP_TIMEOUT_S)
        except OffboardError as error:
            raise AssertionError(f"offboard.start() refused: {error._result.result}") from None
        for north, east, down, yaw in legs:
            await drone.offboard.set_position_ned(PositionNedYaw(north, east, down, yaw))
            await first(drone.telemetry.position_velocity_ned(),
                        lambda p, t=(north, east, down): settled_at(p, t, 0.2, 0.1), 40.0, f"leg {north, east, down}")
        await asyncio.wait_for(drone.offboard.stop(), STEP_TIMEOUT_S)
        mode = await first(drone.telemetry.flight_mode(), lambda m: m != FlightMode.OFFBOARD, what="left OFFBOARD")
        return in_air_before, mode

    in_air_before, mode = run(go(), 240.0)
    assert in_air_before is False
    assert mode == FlightMode.HOLD


MISSION_SPEEDUP = "5"
"""sitl-quad runs 5x real time for the mission (25 m climb, three legs, return and a 25 m descent)."""


def test_mavsdk_mission_example_flow(drone_factory):
    """MAVSDK-Python's examples/mission.py as it is written: three fly-through waypoints at 25 m and
    10 m/s, return to launch after the mission, upload, wait for health, arm, start_mission, print
    mission_progress until current == total, and wait until the vehicle is no longer in the air."""
    from mavsdk_grpc.mission import MissionItem, MissionPlan

    port = ih.free_port()
    sitl = ih.Sitl("--speed", MISSION_SPEEDUP, udp=[port])
    progress: list[tuple[int, int]] = []

    def item(lat, lon):
        return MissionItem(lat, lon, 25, 10, True, float("nan"), float("nan"), MissionItem.CameraAction.NONE,
                           float("nan"), float("nan"), float("nan"), float("nan"), float("nan"),
                           MissionItem.VehicleAction.NONE)

    async def go():
        drone = drone_factory()
        await connect(drone, port)
        mission_items = [item(47.398039859999997, 8.5455725400000002), item(47.398036222362471, 8.5450146439425509),
                         item(47.397825620791885, 8.5450092830163271)]
        await asyncio.wait_for(drone.mission.set_return_to_launch_after_mission(True), STEP_TIMEOUT_S)
        await asyncio.wait_for(drone.mission.upload_mission(MissionPlan(mission_items)), STEP_TIMEOUT_S)
        await first(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok,
                    what="health ok")
        await asyncio.wait_for(drone.action.arm(), STEP_TIMEOUT_S)
        await asyncio.wait_for(drone.mission.start_mission(), STEP_TIMEOUT_S)
        await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.MISSION, what="mode MISSION")
        await first(drone.telemetry.in_air(), lambda a: a, what="in the air")

        async def follow():
            async for p in drone.mission.mission_progress():
                progress.append((p.current, p.total))
                if p.current == p.total:
                    return
        await asyncio.wait_for(follow(), 90.0)
        assert await asyncio.wait_for(drone.mission.is_mission_finished(), STEP_TIMEOUT_S)
        await first(drone.telemetry.in_air(), lambda a: not a, 90.0, "landed after the return")
        await first(drone.telemetry.armed(), lambda a: not a, 30.0, "disarmed after landing")
        home = await first(drone.telemetry.home(), what="home")
        pos = await first(drone.telemetry.position(), what="position")
        return home, pos

    try:
        home, pos = run(go(), timeout=240.0)
    finally:
        sitl.stop()
    print(f"\nMAVSDK mission_progress: {progress}")
    assert progress[-1] == (3, 3)
    currents = [c for c, _ in progress]
    assert currents == sorted(currents) and {0, 1, 2} <= set(currents), progress
    north, east, _ = ned_from(pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m, home)
    assert math.hypot(north, east) < 1.0, "landed back at home"


def test_mavsdk_flies_the_offboard_example_on_vehicle_3_of_a_fleet(drone_factory):
    """`sitl-quad --count 5`: MAVSDK connects to vehicle 3's API port (as to PX4 instance 2) and flies
    the offboard example (arm, takeoff, offboard position, land); the other four never move."""
    import os

    os.environ["MAVLINK20"] = "1"
    from fleet_client import free_port_run
    from pymavlink import mavutil

    base, socks = free_port_run(5)
    for s in socks:
        s.close()  # MAVSDK binds vehicle 3's; nobody listens on the others (HEARTBEAT only)
    gcs_port = ih.free_port()
    sitl = ih.Sitl("--count", "5", "--api-port-base", str(base), udp=[gcs_port])
    target = (1.5, -1.0, -2.5)

    async def go():
        drone = drone_factory()
        await connect(drone, base + 2)
        await first(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok,
                    what="health ok")
        await asyncio.wait_for(drone.action.set_takeoff_altitude(2.5), STEP_TIMEOUT_S)
        await asyncio.wait_for(drone.action.arm(), STEP_TIMEOUT_S)
        await asyncio.wait_for(drone.action.takeoff(), STEP_TIMEOUT_S)
        await first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 2.3, 30.0, "climb")
        await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.5, 0.0))
        await asyncio.wait_for(drone.offboard.start(), STEP_TIMEOUT_S)
        await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.OFFBOARD, what="mode OFFBOARD")
        await drone.offboard.set_position_ned(PositionNedYaw(*target, 0.0))
        pv = await first(drone.telemetry.position_velocity_ned(), lambda p: settled_at(p, target, 0.15), 40.0,
                         "offboard position reached")
        await asyncio.wait_for(drone.offboard.stop(), STEP_TIMEOUT_S)
        await asyncio.wait_for(drone.action.land(), STEP_TIMEOUT_S)
        await first(drone.telemetry.armed(), lambda a: not a, 40.0, "auto-disarm after landing")
        return pv

    try:
        pv = run(go(), 180.0)
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255)
        seen: dict[int, object] = {}
        deadline = time.monotonic() + 10.0
        while len(seen) < 5 and time.monotonic() < deadline:
            m = gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1.0)
            if m is not None:
                seen[m.get_srcSystem()] = m
        gcs.close()
    finally:
        sitl.stop()
    print(f"\nMAVSDK on vehicle 3 of 5: at target {pv}")
    assert sorted(seen) == [1, 2, 3, 4, 5]
    lp3 = seen[3]
    assert math.hypot(lp3.x - target[0], lp3.y - target[1]) < 0.3 and abs(lp3.z) < 0.3  # landed below the target
    for sysid in (1, 2, 4, 5):
        lp = seen[sysid]
        assert math.hypot(lp.x, lp.y) < 0.3 and abs(lp.z) < 0.3, f"vehicle {sysid} moved: {lp}"
