"""sitl-quad --count past one MAVLink network: vehicle i in network i // --network-size, each
network on its own ground-station port with its own id space (raw pymavlink over loopback,
lock-step, --streams fleet)."""

from __future__ import annotations

import pytest

from fleet_client import Fleet
from vehicle_client import mavlink


def _assert_one_vehicle_per_id(f: Fleet, k: int) -> dict[int, int]:
    """Network k's telemetry: every system id's frames numbered 0, 1, 2, ... by one encoder (a
    second vehicle with that id on the network would interleave a second numbering); returns
    frames per system id."""
    seqs: dict[int, list[int]] = {}
    for r in f.net_log[k]:
        seqs.setdefault(r.msg.get_srcSystem(), []).append(r.msg.get_seq())
    for sysid, s in seqs.items():
        steps = {(b - a) % 256 for a, b in zip(s, s[1:])}
        assert steps <= {1}, f"network {k} system {sysid}: sequence numbers {s[:20]}..."
    return {sysid: len(s) for sysid, s in seqs.items()}


def _armed(f: Fleet, k: int, sysid: int) -> bool:
    return bool(f.on_network(k, sysid, "HEARTBEAT")[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def test_300_vehicles_in_two_networks_repeat_ids_across_and_a_command_moves_one(start_fleet):
    f = start_fleet(300, "--network-size", "150", "--streams", "fleet")
    assert f.network_lines == [(0, 1, 150, 150), (1, 1, 150, 150)]
    assert any(line.startswith("fleet 300 vehicles in 2 networks") for line in f.stdout_all), f.stdout_all
    f.step(60)  # every vehicle's first HEARTBEAT is due within PHASE_PERIODS = 50 periods
    for k in (0, 1):
        frames = _assert_one_vehicle_per_id(f, k)
        assert set(frames) == set(range(1, 151)), f"network {k} heard {sorted(set(range(1, 151)) - set(frames))} not"
        heard = {m.get_srcSystem() for m in (r.msg for r in f.net_log[k]) if m.get_type() == "HEARTBEAT"}
        assert heard == set(range(1, 151))
    lp0 = f.on_network(1, 5, "LOCAL_POSITION_NED")[-1]
    mark = [len(f.net_log[0]), len(f.net_log[1])]
    g = f.gcs(1).mav
    f.send_on(1, g.command_long_encode(5, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    f.send_on(1, g.command_long_encode(5, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, float("nan"),
                                       float("nan"), float("nan"), float("nan")))
    f.step(5)
    acks = [(k, r.msg.get_srcSystem(), r.msg.command, r.msg.result) for k in (0, 1) for r in f.net_log[k][mark[k]:]
            if r.type == "COMMAND_ACK"]
    assert acks == [(1, 5, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_ACCEPTED),
                    (1, 5, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_RESULT_ACCEPTED)], acks
    f.advance(4.0)
    assert _armed(f, 1, 5) and not _armed(f, 0, 5) and not _armed(f, 1, 6)
    climbed = f.on_network(1, 5, "LOCAL_POSITION_NED")[-1]
    assert climbed.z < lp0.z - 1.0, (lp0.z, climbed.z)
    for k, sysid in ((0, 5), (1, 4), (1, 6), (0, 150)):
        assert abs(f.on_network(k, sysid, "LOCAL_POSITION_NED")[-1].z) < 0.1, (k, sysid)
    assert _assert_one_vehicle_per_id(f, 0) and _assert_one_vehicle_per_id(f, 1)


def test_default_network_size_is_254_the_next_vehicle_starts_network_1(start_fleet):
    f = start_fleet(258, "--streams", "fleet")
    assert f.network_lines == [(0, 1, 254, 254), (1, 1, 4, 4)]
    f.step(55)
    assert set(_assert_one_vehicle_per_id(f, 0)) == set(range(1, 255))
    assert set(_assert_one_vehicle_per_id(f, 1)) == {1, 2, 3, 4}


@pytest.mark.parametrize("args, flag, allowed", [
    (["--count", "300", "--network-size", "0"], "--network-size", "[1, 254]"),
    (["--count", "300", "--network-size", "255"], "--network-size", "[1, 254]"),
    (["--count", "300", "--sysid", "2"], "--network-size", "[1, 253]"),
    (["--count", "600", "--api-port-base", "30000", "--udp", "14550,14560"], "--udp", "3 networks"),
    (["--count", "300", "--api-port-base", "30000", "--udp", "65535"], "--udp", "[1, 65534]"),
    (["--count", "300", "--api-port-base", "30000", "--udp", "14550,14550"], "--udp", "two networks"),
    (["--count", "300", "--api-port-base", "14300"], "--api-port-base", "14551"),  # network 1 on 14551
    (["--count", "10001"], "--count", "[1, 10000]"),
])
def test_bad_network_combinations_are_one_line_errors_naming_the_flag(args, flag, allowed):
    from vehicle_client import run_cli

    r = run_cli(args)
    errors = [line for line in r.stderr.splitlines() if line.startswith("sitl-quad: error:")]
    assert r.returncode == 2 and len(errors) == 1, r.stderr
    assert flag in errors[0] and allowed in errors[0], errors[0]


def test_the_listing_is_one_line_per_network_and_a_summary_without_verbose():
    from vehicle_client import free_port, run_cli

    r = run_cli(["--lockstep", "--count", "5", "--network-size", "2", "--udp", str(free_port()),
                 "--api-port-base", "30000"])
    lines = r.stdout.splitlines()
    assert r.returncode == 0, r.stderr
    assert [line.split(" udp ")[0] for line in lines if line.startswith("network ")] == \
        ["network 0", "network 1", "network 2"]
    assert [line.split(" systems ")[1] for line in lines if line.startswith("network ")] == \
        ["1..2 vehicles 2", "1..2 vehicles 2", "1..1 vehicles 1"]
    assert "fleet 5 vehicles in 3 networks, API ports 30000..30004, signing off" in lines
    assert not [line for line in lines if line.startswith("vehicle ")]
    assert lines[-1] == "ready"
