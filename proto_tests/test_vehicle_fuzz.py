"""A hostile peer on the network: a seeded campaign of random but well-formed MAVLink 2 frames from
an unsigned UDP peer, every message type the vehicle handles among them (SETUP_SIGNING included),
with random field values. Afterwards the vehicle is alive, still unsigned, streaming, and its
operator's ground station can still command it."""

from __future__ import annotations

import random
import socket
import struct

from sitl.mav import handlers
from vehicle_client import mavlink

SEED = 20261218
FRAMES = 1500
PER_PERIOD = 15
"""Frames sent between two lock-step periods."""
HANDLED = sorted(handlers.HANDLERS)
OTHERS = sorted(name for name in (cls.msgname for cls in mavlink.mavlink_map.values()) if name not in HANDLED)


def _value(rng: random.Random, kind: str):
    """A random value of a pymavlink field type (extremes among them)."""
    if kind in ("float", "double"):
        return rng.choice([0.0, -1.0, 1.0, 1e38, -1e38, float("nan"), float("inf"), rng.uniform(-1e4, 1e4)])
    if kind == "char":
        return bytes(rng.randrange(32, 127) for _ in range(rng.randrange(0, 17)))
    bits = int("".join(ch for ch in kind if ch.isdigit()) or 8)
    if kind.startswith("u"):
        return rng.choice([0, 1, 2 ** bits - 1, rng.randrange(2 ** bits)])
    return rng.choice([0, -1, 2 ** (bits - 1) - 1, -(2 ** (bits - 1)), rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))])


def random_message(rng: random.Random, name: str):
    """One message of type name with random fields; targets mostly the vehicle (system 1, component 1)."""
    cls = next(c for c in mavlink.mavlink_map.values() if c.msgname == name)
    args = []
    for i, field in enumerate(cls.fieldnames):
        kind, length = cls.fieldtypes[i], cls.array_lengths[cls.orders[i]]
        if field in ("target_system", "target_component") and rng.random() < 0.9:
            args.append(1)
        elif kind == "char":
            args.append(_value(rng, kind)[:length] if length else _value(rng, kind))
        elif length:
            args.append([_value(rng, kind) for _ in range(length)])
        else:
            args.append(_value(rng, kind))
    return cls(*args)


def test_random_well_formed_frames_from_a_hostile_peer_leave_the_operator_in_command(vehicle):
    v = vehicle
    v.step(5)
    rng = random.Random(SEED)
    hostile = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    enc = mavlink.MAVLink(None, srcSystem=rng.randrange(1, 256), srcComponent=rng.randrange(256))
    enc.robust_parsing = True
    sent: dict[str, int] = {}
    try:
        for i in range(FRAMES):
            name = "SETUP_SIGNING" if i % 50 == 0 else rng.choice(HANDLED if rng.random() < 0.8 else OTHERS)
            msg = random_message(rng, name)
            try:
                buf = msg.pack(enc)
            except (struct.error, TypeError, ValueError, OverflowError):
                continue  # a random value that pymavlink's struct cannot pack: not a frame
            hostile.sendto(buf, v.vehicle_addr)
            sent[name] = sent.get(name, 0) + 1
            if i % PER_PERIOD == PER_PERIOD - 1:
                v.step(1)
                assert v.alive(), f"sitl-quad died after {i + 1} hostile frames:\n{v.stderr_tail()}"
    finally:
        hostile.close()
    assert sent.get("SETUP_SIGNING", 0) >= FRAMES // 50 and len(sent) > 100, sent
    v.step(20)
    assert v.alive(), v.stderr_tail()
    enabled = [t for t in v.texts() if "Signing enabled" in t]
    assert not enabled, f"an unsigned peer turned signing on: {enabled}"
    # the operator takes the vehicle back, unsigned: disarm (forced), reboot, arm, take off
    assert v.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == mavlink.MAV_RESULT_ACCEPTED
    v.wait_armed(False)
    assert v.ack(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    v.step(5)
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED, "the operator cannot arm after the campaign"
    assert v.arm(False) == mavlink.MAV_RESULT_ACCEPTED
    v.step(5)
    header = v.log[-1].msg.get_header()
    assert not header.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED, "the vehicle signs with a key nobody has"
