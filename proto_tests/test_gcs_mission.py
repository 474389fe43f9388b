"""gcs-monitor --mission headless against a real sitl-quad: a QGC .plan and a QGC WPL 110 file are
uploaded, started and followed; the summary records every item reached with its time and miss
distance, and the miss distances agree with each item's acceptance radius."""

from __future__ import annotations

import json
import math

import pytest

from gcs_helpers import Processes, free_port, processes, read_summary  # noqa: F401

HOME = (47.397742, 8.545594)
M_PER_DEG_LAT = 6378137.0 * math.pi / 180.0


def _latlon(north: float, east: float) -> tuple[float, float]:
    return (HOME[0] + north / M_PER_DEG_LAT,
            HOME[1] + east / (M_PER_DEG_LAT * math.cos(math.radians(HOME[0]))))


def _plan(path, legs, radius=0.5):
    items = [{"type": "SimpleItem", "autoContinue": True, "command": 22, "doJumpId": 1, "frame": 3,
              "params": [0, 0, 0, None, HOME[0], HOME[1], 3]}]
    for n, e in legs:
        lat, lon = _latlon(n, e)
        items.append({"type": "SimpleItem", "autoContinue": True, "command": 16, "doJumpId": len(items) + 1,
                      "frame": 3, "params": [0, radius, 0, None, lat, lon, 3]})
    items.append({"type": "SimpleItem", "autoContinue": True, "command": 21, "doJumpId": len(items) + 1,
                  "frame": 3, "params": [0, 0, 0, None, HOME[0], HOME[1], 0]})
    path.write_text(json.dumps({"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
                                "mission": {"version": 2, "items": items, "plannedHomePosition": [*HOME, 488]},
                                "geoFence": {"version": 2, "polygons": [], "circles": []},
                                "rallyPoints": {"version": 2, "points": []}}))


def _wpl(path, legs):
    lines = ["QGC WPL 110", "0\t1\t3\t22\t0\t0\t0\t0\t0\t0\t3\t1"]
    for seq, (n, e) in enumerate(legs, start=1):
        lat, lon = _latlon(n, e)
        lines.append(f"{seq}\t0\t3\t16\t0\t0.5\t0\t0\t{lat:.8f}\t{lon:.8f}\t3\t1")
    lines.append(f"{len(legs) + 1}\t0\t2\t20\t0\t0\t0\t0\t0\t0\t0\t1")
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("kind", ["plan", "wpl"])
def test_mission_file_flown_and_recorded(processes, tmp_path, kind):
    legs = [(3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]
    mission = tmp_path / ("square.plan" if kind == "plan" else "square.waypoints")
    (_plan if kind == "plan" else _wpl)(mission, legs)
    port = free_port()
    processes.sitl(port, "--speed", "3")
    summary_path = tmp_path / "summary.json"
    monitor = processes.monitor("--connect", f"udpin:127.0.0.1:{port}", "--mission", str(mission),
                                "--duration", "14", "--summary-json", str(summary_path))
    assert monitor.wait_exit(60) == 0, monitor.output()
    summary = read_summary(summary_path)
    m = summary["mission"]
    assert m["upload"] == "accepted" and m["items"] == len(legs) + 2
    assert [c["command"] for c in summary["commands"]] == ["ARM", "SET_MODE MISSION"]
    assert m["state"] == "COMPLETE", m
    reached = m["reached"]
    assert [r["seq"] for r in reached] == list(range(len(legs) + 2))
    times = [r["time_s"] for r in reached]
    assert times == sorted(times) and times[0] > 0
    for r in reached[1:len(legs) + 1]:
        assert r["command"] == "NAV_WAYPOINT"
        assert r["miss_m"] is not None and r["miss_m"] < 0.5 + 0.8, r  # horizontal radius and NAV_MC_ALT_RAD
    if kind == "plan":
        assert reached[-1]["command"] == "NAV_LAND" and reached[-1]["miss_m"] < 0.5
        assert summary["vehicle"]["armed"] is False
    else:
        assert reached[-1]["command"] == "NAV_RETURN_TO_LAUNCH" and reached[-1]["miss_m"] is None


def test_mission_flag_errors_name_the_flag(processes, tmp_path):
    import subprocess
    from gcs_helpers import monitor_command, monitor_env
    bad = tmp_path / "bad.plan"
    bad.write_text('{"fileType": "Plan", "mission": {"items": [{"type": "ComplexItem", "complexItemType": "survey"}]}}')
    run = subprocess.run(monitor_command() + ["--mission", str(bad), "--duration", "1"], capture_output=True,
                         text=True, env=monitor_env(), timeout=30)
    assert run.returncode == 2
    assert "argument --mission" in run.stderr and "survey" in run.stderr, run.stderr
