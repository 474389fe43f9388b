"""sitl-quad --count N end to end: one process, N vehicles, one shared ground-station socket and
an API port per vehicle (raw pymavlink over loopback, lock-step). Several networks:
test_fleet_networks.py; signing: test_fleet_signing.py."""

from __future__ import annotations

import math

import pytest

import vehicle_client
from fleet_client import Fleet
from vehicle_client import MODE_OFFBOARD, mavlink, ned_from_geodetic, run_cli

TARGETS = {0: (2.0, 0.0, -1.5), 1: (0.0, 3.0, -2.0), 2: (-1.0, -1.0, -1.0), 3: (1.5, 1.5, -2.5)}
"""Vehicle index -> its own NED setpoint (m); vehicle 4 is given nothing."""


def _last_position(f: Fleet, sysid: int) -> tuple[float, float, float]:
    lp = f.from_system(sysid, "LOCAL_POSITION_NED")[-1]
    return lp.x, lp.y, lp.z


def test_each_vehicle_flies_to_its_own_setpoint_over_its_own_api_port(start_fleet):
    f = start_fleet(5)
    f.step(5)
    for api in f.api:  # before anyone spoke to it, an API port carries only HEARTBEAT
        assert api.log and {r.type for r in api.log} == {"HEARTBEAT"}
        assert {r.msg.get_srcSystem() for r in api.log} == {api.sysid}

    def stream():
        for i, (n, e, d) in TARGETS.items():
            f.api[i].setpoint(n, e, d)
    f.every(5, stream)
    f.step(50)
    for i in TARGETS:
        f.api[i].command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        f.api[i].command_long(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                              vehicle_client.protocol.PX4_MAIN_MODE_OFFBOARD)
    f.step(10)
    for i in TARGETS:
        api = f.api[i]
        assert [a.result for a in api.acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)] == [mavlink.MAV_RESULT_ACCEPTED]
        assert [a.result for a in api.acks(mavlink.MAV_CMD_DO_SET_MODE)] == [mavlink.MAV_RESULT_ACCEPTED]
        assert {r.msg.get_srcSystem() for r in api.log} == {api.sysid}
        assert api.last.get("LOCAL_POSITION_NED") is not None  # spoken to: the full streams
    assert not f.api[4].acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert {r.type for r in f.api[4].log} == {"HEARTBEAT"}  # still quiet
    f.advance(12.0)
    for i, target in TARGETS.items():
        sysid = f.api[i].sysid
        assert f.from_system(sysid, "HEARTBEAT")[-1].custom_mode == MODE_OFFBOARD
        pos = _last_position(f, sysid)
        assert vehicle_client.dist(pos, target) < 0.3, f"vehicle {sysid} at {pos}, its setpoint {target}"
    untouched = f.api[4].sysid
    assert all(not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for hb in f.from_system(untouched, "HEARTBEAT"))
    assert max(abs(lp.z) for lp in f.from_system(untouched, "LOCAL_POSITION_NED")) < 0.3
    assert all(v < 0.3 for v in _last_position(f, untouched)[0:2])


def test_shared_socket_routes_by_target_system_and_broadcasts_to_all(start_fleet):
    f = start_fleet(3, "--sysid", "7", "--spacing", "10")
    f.step(2)
    f.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION, target_system=0)
    f.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target_system=8)
    f.step(3)
    homes = {sysid: f.from_system(sysid, "HOME_POSITION") for sysid in (7, 8, 9)}
    assert all(homes.values()), homes
    acks = [r.msg for r in f.log if r.type == "COMMAND_ACK" and r.msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert [a.get_srcSystem() for a in acks] == [8]
    f.advance(1.5)
    armed = {s: bool(f.from_system(s, "HEARTBEAT")[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
             for s in (7, 8, 9)}
    assert armed == {7: False, 8: True, 9: False}
    h7 = homes[7][-1]
    for sysid, east in ((8, 10.0), (9, 0.0)):
        h = homes[sysid][-1]
        n, e, _ = ned_from_geodetic(h.latitude / 1e7, h.longitude / 1e7, h.altitude / 1e3,
                                    (h7.latitude / 1e7, h7.longitude / 1e7, h7.altitude / 1e3))
        assert math.hypot(n - (10.0 if sysid == 9 else 0.0), e - east) < 0.05, (sysid, n, e)


def _telemetry(f: Fleet, periods: int) -> dict[int, list[bytes]]:
    f.step(periods)
    out: dict[int, list[bytes]] = {}
    for r in f.log:
        out.setdefault(r.msg.get_srcSystem(), []).append(r.msg.get_msgbuf())
    return out


def test_lockstep_fleet_is_bit_identical_for_the_same_seed(start_fleet):
    runs = [_telemetry(start_fleet(3, "--seed", str(seed), "--param", "SIM_NOISE_ACC=0.5"), 120)
            for seed in (4, 4, 5)]
    assert set(runs[0]) == {1, 2, 3}
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_fleet_vehicle_equals_the_single_vehicle_with_its_seed(start_fleet, start_vehicle):
    """Vehicle 3 of a fleet with --seed 10 is the single vehicle with --seed 12: same estimate and
    truth at the same times (the fleet spreads its vehicles' streams, so times are matched)."""
    f = start_fleet(3, "--seed", "10")
    single = start_vehicle("--seed", "12")
    f.step(150)
    single.step(150)

    def by_time(msgs, *fields):
        return {m.time_boot_ms: tuple(getattr(m, x) for x in fields) for m in msgs}
    fleet_lp = by_time(f.from_system(3, "LOCAL_POSITION_NED"), "x", "y", "z", "vx", "vy", "vz")
    single_lp = by_time([r.msg for r in single.of_type("LOCAL_POSITION_NED")], "x", "y", "z", "vx", "vy", "vz")
    common = sorted(set(fleet_lp) & set(single_lp))
    assert len(common) > 30
    assert [fleet_lp[t] for t in common] == [single_lp[t] for t in common]
    other = by_time(f.from_system(1, "LOCAL_POSITION_NED"), "x", "y", "z")
    assert any(other[t] != fleet_lp[t][0:3] for t in set(other) & set(fleet_lp))


@pytest.mark.parametrize("args, flag", [
    (["--count", "10001"], "--count"),
    (["--count", "5", "--sysid", "251"], "--count"),
    (["--count", "20", "--api-port-base", "14540"], "--api-port-base"),
    (["--count", "3", "--tcp", "5760"], "--tcp"),
    (["--count", "0"], "--count"),
    (["--sysid", "255"], "--sysid"),
    (["--count", "3", "--signing-key", ""], "--signing-key"),
])
def test_a_fleet_that_cannot_be_numbered_is_a_cli_error_naming_the_flag(args, flag):
    r = run_cli(args)
    assert r.returncode == 2
    assert flag in r.stderr and "error" in r.stderr


def test_fleet_file_gives_each_vehicle_its_home(start_fleet, tmp_path):
    homes = [(47.1, 8.2, 400.0), (47.2, 8.3, 410.5)]
    path = tmp_path / "fleet.toml"
    path.write_text("".join(f'[[vehicle]]\nhome = "{lat},{lon},{alt}"\n' for lat, lon, alt in homes))
    f = start_fleet(2, "--fleet", str(path))
    f.step(2)
    f.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION, target_system=0)
    f.step(3)
    for sysid, (lat, lon, alt) in zip((1, 2), homes):
        h = f.from_system(sysid, "HOME_POSITION")[-1]
        assert (h.latitude, h.longitude, h.altitude) == (round(lat * 1e7), round(lon * 1e7), round(alt * 1e3))


@pytest.mark.parametrize("text, count, what", [
    ('[[vehicle]]\nhome = "47,8,400"\n[[vehicle]]\nhome = "47,8,400"\n', "3", "has 2 homes but --count is 3"),
    ('[[vehicle]]\nhome = "95,8,400"\n', None, "vehicle 0: home: latitude"),
    ("title = 1\n", None, "no [[vehicle]]"),
])
def test_a_bad_fleet_file_is_a_cli_error_naming_it(tmp_path, text, count, what):
    path = tmp_path / "fleet.toml"
    path.write_text(text)
    r = run_cli(["--fleet", str(path)] + (["--count", count] if count else []))
    assert r.returncode == 2 and "--fleet" in r.stderr and what in r.stderr, r.stderr


def test_fleet_stream_profile_and_set_message_interval_per_vehicle(start_fleet):
    f = start_fleet(2, "--streams", "fleet")
    f.step(100)
    expected = {"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "LOCAL_POSITION_NED", "SIM_STATE",
                "HIL_STATE_QUATERNION", "LOCAL_POSITION_NED_COV",
                "MISSION_CURRENT"}  # the last: the mission protocol's own, at 1 Hz
    for sysid in (1, 2):
        types = {r.type for r in f.log if r.msg.get_srcSystem() == sysid}
        assert types == expected, types
    k0 = f.k
    counts = vehicle_client.rate_counts([r for r in f.log if r.msg.get_srcSystem() == 1], 0, k0)
    assert counts["ATTITUDE"] == pytest.approx(10 * k0 * f.dt, abs=2) and counts["SIM_STATE"] <= 2 * k0 * f.dt + 1
    assert counts["LOCAL_POSITION_NED_COV"] == pytest.approx(k0 * f.dt, abs=1)
    f.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ODOMETRY, 40000, target_system=2)
    f.step(100)
    odometry = {r.msg.get_srcSystem() for r in f.log if r.type == "ODOMETRY" and r.k > k0}
    assert odometry == {2}
    assert 45 <= len([r for r in f.log if r.type == "ODOMETRY"]) <= 51  # 25 Hz for 2 s


def test_one_vehicle_of_a_fleet_flies_a_mission_the_others_report_none(start_fleet):
    import mission_client as mc

    f = start_fleet(3)
    f.step(5)
    f.sysid = 2  # the mission client addresses vehicle_client.Vehicle.sysid: here vehicle 2
    home = f.from_system(2, "HOME_POSITION")
    home = (home[-1].latitude / 1e7, home[-1].longitude / 1e7, home[-1].altitude / 1e3) if home else None
    if home is None:
        f.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        f.step(2)
        h = f.from_system(2, "HOME_POSITION")[-1]
        home = (h.latitude / 1e7, h.longitude / 1e7, h.altitude / 1e3)
    items = [mc.Item(mavlink.MAV_CMD_NAV_TAKEOFF, z=1.5), mc.waypoint_ned(home, 2.0, 0.0, 1.5),
             mc.waypoint_ned(home, 2.0, 2.0, 1.5)]
    ack, _ = mc.upload(f, items)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and ack.get_srcSystem() == 2
    assert f.arm() == mavlink.MAV_RESULT_ACCEPTED
    assert mc.start(f) == mavlink.MAV_RESULT_ACCEPTED
    f.advance(15.0)
    reached = [m.seq for m in f.from_system(2, "MISSION_ITEM_REACHED")]
    assert sorted(set(reached)) == [0, 1, 2]
    for sysid in (1, 3):
        current = f.from_system(sysid, "MISSION_CURRENT")
        assert len(current) >= 14 and all(m.total == 0xFFFF for m in current)  # 1 Hz, no mission
        assert not f.from_system(sysid, "MISSION_ITEM_REACHED")
        assert abs(f.from_system(sysid, "LOCAL_POSITION_NED")[-1].z) < 0.05
    lp = f.from_system(2, "LOCAL_POSITION_NED")[-1]
    assert math.hypot(lp.x - 2.0, lp.y - 2.0) < 0.5


def test_mission_float_or_int_mode_is_per_vehicle_and_per_link(start_fleet):
    """Vehicle 2's shared channel turned INT by an upload leaves vehicle 1 on the same socket, and
    vehicle 2's own API link, in float mode (each vehicle keeps one mode per link)."""
    import mission_client as mc

    f = start_fleet(2)
    f.step(5)
    items = [mc.Item(mavlink.MAV_CMD_NAV_TAKEOFF, z=1.5)] * 3
    f.sysid = 2
    ack, requests = mc.upload(f, items)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and ack.get_srcSystem() == 2
    assert requests == ["MISSION_REQUEST"] + ["MISSION_REQUEST_INT"] * 2
    assert mc.upload(f, items)[1] == ["MISSION_REQUEST_INT"] * 3
    f.sysid = 1
    assert mc.upload(f, items, float_items=True)[1] == ["MISSION_REQUEST"] * 3
    api = f.api[1]
    mark = len(api.log)
    api.send(api.mav.mission_count_encode(2, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION))
    f.step(3)
    got = [r.type for r in api.log[mark:] if r.type in mc.REQUESTS]
    assert got[:1] == ["MISSION_REQUEST"], got
