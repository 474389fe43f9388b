"""gcs-monitor against a hostile vehicle: non-finite and garbage telemetry over loopback UDP.

A fake vehicle (raw pymavlink, system 1, a PX4 quadrotor by its heartbeat) sends, for FUZZ_S seconds
and from a fixed seed: every message the model reads, with NaN, infinite, negative and extreme field
values; STATUSTEXT and parameter ids full of escape sequences, rich markup and non-ASCII bytes; frames
with a random byte changed; random datagrams. The monitor must survive, write a strict-JSON summary,
and show every vehicle string escaped in the summary and in its log.
"""

from __future__ import annotations

import json
import math
import random
import socket
import time

from gcs_helpers import free_port, processes, read_summary  # noqa: F401
from pymavlink import mavutil

SEED = 20260815
FUZZ_S = 4.0
SEND_PERIOD_S = 0.002
HOSTILE_TEXTS = (b"\x1b[2J\x1b[31mred alert", b"[red]markup[/red] [link=x]y[/link]",
                 b"\x1b]0;title\x07\x1b]52;c;aGk=\x07",
                 b"\xff\xfe\x80binary\x01\x02\x7f", b"tab\tnew\nline\rcr \x9b31m", b"\\x1b literal")
mavlink = mavutil.mavlink


def _weird_float(rng: random.Random) -> float:
    return rng.choice([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 3.4e38, 1e-45, rng.uniform(-1e3, 1e3)])


def _weird_int(rng: random.Random, bits: int, signed: bool) -> int:
    low, high = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2 ** bits - 1)
    return rng.choice([low, high, 0, rng.randint(low, high)])


def _messages(mav, rng: random.Random):
    """One message of each kind the model reads, with hostile values."""
    f = lambda: _weird_float(rng)  # noqa: E731
    i32 = lambda: _weird_int(rng, 32, True)  # noqa: E731
    u32 = lambda: _weird_int(rng, 32, False)  # noqa: E731
    u8 = lambda: _weird_int(rng, 8, False)  # noqa: E731
    q = [f() for _ in range(4)]
    yield mav.home_position_encode(i32(), i32(), i32(), f(), f(), f(), q, f(), f(), f(), _weird_int(rng, 64, False))
    yield mav.attitude_encode(u32(), f(), f(), f(), f(), f(), f())
    yield mav.local_position_ned_encode(u32(), f(), f(), f(), f(), f(), f())
    yield mav.odometry_encode(_weird_int(rng, 64, False), rng.choice([mavlink.MAV_FRAME_LOCAL_NED, u8()]), u8(),
                              f(), f(), f(), q, f(), f(), f(), f(), f(), f(), [f() for _ in range(21)],
                              [f() for _ in range(21)], u8(), u8(), _weird_int(rng, 8, True))
    yield mav.local_position_ned_cov_encode(_weird_int(rng, 64, False), u8(), *[f() for _ in range(9)],
                                            [f() for _ in range(45)])
    yield mav.hil_state_quaternion_encode(_weird_int(rng, 64, False), q, f(), f(), f(), i32(), i32(), i32(),
                                          *[_weird_int(rng, 16, True) for _ in range(3)],
                                          _weird_int(rng, 16, False), _weird_int(rng, 16, False),
                                          *[_weird_int(rng, 16, True) for _ in range(3)])
    yield mav.sim_state_encode(*[f() for _ in range(20)], f(), i32(), i32())
    yield mav.position_target_local_ned_encode(u32(), u8(), _weird_int(rng, 16, False), *[f() for _ in range(11)])
    yield mav.extended_sys_state_encode(u8(), u8())
    yield mav.statustext_encode(u8(), rng.choice(HOSTILE_TEXTS), _weird_int(rng, 16, False), u8())
    yield mav.param_value_encode(rng.choice(HOSTILE_TEXTS)[:16], f(), u8(), _weird_int(rng, 16, False),
                                 _weird_int(rng, 16, False))
    yield mav.command_ack_encode(_weird_int(rng, 16, False), u8(), u8(), i32(), rng.choice([0, 255, u8()]), u8())


def _frames(rng: random.Random):
    """Datagrams: a heartbeat now and then, hostile messages, mutated frames, random bytes."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    while True:
        yield mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                   base | rng.choice([0, 128]), _weird_int(rng, 32, False),
                                   rng.choice([mavlink.MAV_STATE_ACTIVE, 255])).pack(mav)
        for msg in _messages(mav, rng):
            frame = bytearray(msg.pack(mav))
            yield bytes(frame)
            if rng.random() < 0.3:
                frame[rng.randrange(len(frame))] = rng.randrange(256)
                yield bytes(frame)
        yield bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))


def _strict(text: str):
    def refuse(constant):
        raise ValueError(f"non-finite {constant} in the summary")
    return json.loads(text, parse_constant=refuse)


def test_non_finite_and_garbage_telemetry_leave_a_valid_summary(processes):
    port = free_port()
    summary_path, log_path = processes.directory / "fuzz.json", processes.directory / "fuzz.log"
    monitor = processes.monitor("--connect", f"udpin:127.0.0.1:{port}", "--duration", str(FUZZ_S + 2),
                                "--summary-json", str(summary_path), "--log", str(log_path))
    rng = random.Random(SEED)
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
        end_s = time.monotonic() + FUZZ_S
        for datagram in _frames(rng):
            if time.monotonic() >= end_s or monitor.proc.poll() is not None:
                break
            out.sendto(datagram, ("127.0.0.1", port))
            sent += 1
            if sent % 20 == 0:
                time.sleep(SEND_PERIOD_S * 20)
    code = monitor.wait_exit(30)
    output = monitor.output()
    assert "Traceback" not in output, output[-3000:]
    assert code in (0, 1), output[-3000:]
    summary = _strict(summary_path.read_text())
    assert summary == read_summary(summary_path)
    assert summary["vehicle"] is not None and summary["vehicle"]["system_id"] == 1
    assert summary["link"]["messages"] > 200 and summary["link"]["bad_frames"] > 20, (sent, summary["link"])
    texts = [t["text"] for t in summary["statustext"]]
    assert texts and all(all(" " <= c <= "~" for c in t) for t in texts), texts
    assert any("\\x1b[2J" in t for t in texts) or any("\\xff" in t for t in texts), texts
    logged = log_path.read_bytes()
    assert b"vehicle says" in logged
    assert b"\x1b" not in logged and all(b < 0x80 for b in logged), "raw control or non-ASCII bytes in the log"
