"""MAVLink 2 signing in a fleet (sitl-quad --count N --signing-key ...): one key for every vehicle,
a frame on a network's shared socket checked once and counted by the vehicle it was for, the
single vehicle's SETUP_SIGNING rules (raw pymavlink over loopback, lock-step; two networks of two)."""

from __future__ import annotations

import hashlib
import time

from fleet_client import Fleet
from vehicle_client import mavlink

PASSPHRASE = "a fleet's passphrase"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()
EPOCH_2015 = 1420070400


def now_ticks() -> int:
    return int((time.time() - EPOCH_2015) * 1e5)


def _arm(f: Fleet, k: int, sysid: int):
    return f.gcs(k).mav.command_long_encode(sysid, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)


def _acks(f: Fleet, mark: list[int]) -> list[tuple[int, int, int]]:
    """(network, system, result) of the ARM_DISARM acks since mark (one index per network)."""
    return [(k, r.msg.get_srcSystem(), r.msg.result) for k in range(f.network_count) for r in f.net_log[k][mark[k]:]
            if r.type == "COMMAND_ACK" and r.msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]


def _errors(f: Fleet, k: int, sysid: int) -> int:
    """errors_comm of the newest SYS_STATUS of (network k, sysid)."""
    return f.on_network(k, sysid, "SYS_STATUS")[-1].errors_comm


def _texts(f: Fleet, k: int, sysid: int, since: int) -> list[str]:
    return [r.msg.text for r in f.net_log[k][since:] if r.type == "STATUSTEXT" and r.msg.get_srcSystem() == sysid]


def _marks(f: Fleet) -> list[int]:
    return [len(log) for log in f.net_log]


def test_a_signed_fleet_drops_and_counts_per_vehicle_and_obeys_its_key(start_fleet):
    f = start_fleet(4, "--network-size", "2", "--signing-key", PASSPHRASE)
    assert "fleet 4 vehicles in 2 networks" in "\n".join(f.stdout_all) and \
        any(line.endswith("signing on") for line in f.stdout_all)
    for k in (0, 1):  # from now on every frame the GCS reads must carry a good signature (else BAD_DATA)
        f.gcs(k).setup_signing(KEY, sign_outgoing=False, link_id=1)
    f.step(60)
    for k in (0, 1):
        assert {r.msg.get_srcSystem() for r in f.net_log[k] if r.msg.get_signed()} == {1, 2}
        assert all(r.msg.get_signed() for r in f.net_log[k])
    mark = _marks(f)
    f.send_on(1, _arm(f, 1, 2))  # unsigned, to (network 1, system 2)
    f.step(60)
    assert _acks(f, mark) == []
    assert "Dropped unsigned msg 76 (1 so far)" in _texts(f, 1, 2, mark[1])
    assert (_errors(f, 1, 2), _errors(f, 1, 1), _errors(f, 0, 2)) == (1, 0, 0)
    f.gcs(1).mav.signing.sign_outgoing = True
    mark = _marks(f)
    arm = _arm(f, 1, 2)
    f.send_on(1, arm)
    captured = bytes(arm.get_msgbuf())
    f.step(5)
    assert _acks(f, mark) == [(1, 2, mavlink.MAV_RESULT_ACCEPTED)]
    f.send_on(1, f.gcs(1).mav.command_long_encode(2, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0))
    f.step(5)
    mark = _marks(f)
    f.gcs(1).port.sendto(captured, f.net_addr[1])  # the signed ARM again: a replay
    f.step(60)
    assert _acks(f, mark) == []
    assert any(t.startswith("Dropped replayed msg 76") for t in _texts(f, 1, 2, mark[1]))
    assert (_errors(f, 1, 2), _errors(f, 1, 1), _errors(f, 0, 2)) == (2, 0, 0)
    mark = _marks(f)
    f.gcs(0).mav.signing.sign_outgoing = True  # network 0's own stream table: its GCS is a new stream there
    f.send_on(0, _arm(f, 0, 2))
    f.step(5)
    assert _acks(f, mark) == [(0, 2, mavlink.MAV_RESULT_ACCEPTED)]
    hb = f.gcs(1).mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    f.gcs(1).mav.signing.sign_outgoing = False
    f.send_on(1, hb)  # unsigned, no target: every vehicle of network 1 counts it, none of network 0
    f.step(60)
    assert (_errors(f, 1, 2), _errors(f, 1, 1), _errors(f, 0, 1), _errors(f, 0, 2)) == (3, 1, 0, 0)


def test_unsigned_setup_signing_over_udp_is_refused_in_a_fleet(start_fleet):
    f = start_fleet(4, "--network-size", "2")
    f.step(5)
    mark = _marks(f)
    f.send_on(1, f.gcs(1).mav.setup_signing_encode(1, 1, list(KEY), now_ticks()))
    f.step(60)
    assert any(t.startswith("Signing setup refused") for t in _texts(f, 1, 1, mark[1]))
    assert (_errors(f, 1, 1), _errors(f, 1, 2), _errors(f, 0, 1)) == (1, 0, 0)
    assert not [r for k in (0, 1) for r in f.net_log[k][mark[k]:] if r.msg.get_msgbuf()[2] & 1]  # nobody signs
    f.send_on(1, _arm(f, 1, 1))
    f.step(5)
    assert _acks(f, mark) == [(1, 1, mavlink.MAV_RESULT_ACCEPTED)], "the unsigned operator is still obeyed"


def test_setup_signing_accepted_by_one_vehicle_keys_the_whole_fleet(start_fleet):
    f = start_fleet(4, "--network-size", "2", "--signing-setup", "any")
    f.step(5)
    mark = _marks(f)
    f.send_on(0, f.gcs(0).mav.setup_signing_encode(1, 1, list(KEY), now_ticks()))
    f.step(60)
    assert "Signing enabled" in _texts(f, 0, 1, mark[0])
    signed = {(k, r.msg.get_srcSystem()) for k in (0, 1) for r in f.net_log[k][mark[k]:] if r.msg.get_msgbuf()[2] & 1}
    assert signed == {(0, 1), (0, 2), (1, 1), (1, 2)}, "every vehicle of both networks signs with the new key"
    mark = _marks(f)
    f.send_on(1, _arm(f, 1, 2))  # unsigned: now dropped on the other network too
    f.step(60)
    assert _acks(f, mark) == [] and _errors(f, 1, 2) == 1
    f.gcs(1).setup_signing(KEY, sign_outgoing=True, link_id=1)
    f.send_on(1, _arm(f, 1, 2))
    f.step(5)
    assert _acks(f, mark) == [(1, 2, mavlink.MAV_RESULT_ACCEPTED)]
