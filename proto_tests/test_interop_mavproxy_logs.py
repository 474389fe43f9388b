"""MAVProxy's `log` module (the real `mavproxy.py`) against a real-time sitl-quad with --log-dir:
`log list` shows the ULog of an armed period, `log download` writes it byte for byte, `log erase`
deletes it. Needs the 'interop' extra (MAVProxy); skipped when MAVProxy is not installed."""

from __future__ import annotations

import time

import pytest

import interop_helpers as ih

pytestmark = pytest.mark.interop

pytest.importorskip("MAVProxy", exc_type=ImportError,
                    reason="MAVProxy is not installed/importable: pip install -e '.[interop]'")
if ih.script("mavproxy.py") is None:
    pytest.skip("the MAVProxy package is there but its mavproxy.py script is not", allow_module_level=True)

TIMEOUT_S = 15.0


def until(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def test_mavproxy_lists_downloads_and_erases_a_flight_log(tmp_path):
    logs = tmp_path / "logs"
    port = ih.free_port()
    started: list[ih.Proc] = []
    try:
        sitl = ih.Sitl("--log-dir", str(logs), udp=[port])
        started.append(sitl)
        mp = ih.MavProxy(f"udpin:127.0.0.1:{port}", tmp_path / "mavproxy")
        started.append(mp)
        mp.wait_for(r"Detected vehicle 1:1 on link 0", TIMEOUT_S)
        mp.wait_for(r"online system 1", TIMEOUT_S)
        mark = mp.send("arm throttle")
        mp.wait_for(r"^(?:\S+> )*ARMED$", TIMEOUT_S, since=mark)
        until(lambda: any(p.stat().st_size > 0 for p in logs.rglob("*.ulg")), TIMEOUT_S, "a flushed log")
        mark = mp.send("disarm")
        mp.wait_for(r"^(?:\S+> )*DISARMED$", TIMEOUT_S, since=mark)
        (path,) = logs.rglob("*.ulg")

        _, m = mp.command("log list", r"Log 0\s+numLogs 1 lastLog 0 size (\d+)", TIMEOUT_S)
        on_disk = path.read_bytes()
        assert int(m.group(1)) == len(on_disk) > 1000
        dest = tmp_path / "downloaded.ulg"
        _, m = mp.command(f"log download 0 {dest}", rf"Finished downloading {dest} \((\d+) bytes", 60.0)
        assert int(m.group(1)) == len(on_disk)
        assert dest.read_bytes() == on_disk

        mp.send("log erase")
        until(lambda: not path.exists(), TIMEOUT_S, "the erase")
        mp.command("log list", r"No logs", TIMEOUT_S)
        assert sitl.proc.poll() is None
    finally:
        for p in reversed(started):
            p.stop()
