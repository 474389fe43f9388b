"""gcs-monitor against a signing sitl-quad: --signing-key flies it, without the key it cannot; the
battery and the signing counts reach the headless summary."""

from __future__ import annotations

from gcs_helpers import free_port, processes, read_summary  # noqa: F401

PASSPHRASE = "gcs signing test"
FLIGHT_S = 12.0


def _flight(processes, tmp_path, *monitor_args):
    port = free_port()
    processes.sitl(port, "--signing-key", PASSPHRASE, "--speed", "2", "--param", "SIM_BAT_MULT=20")
    summary_path = tmp_path / f"summary-{len(monitor_args)}.json"
    monitor = processes.monitor("--connect", f"udpin:127.0.0.1:{port}", "--goto", "0", "0", "-1",
                                "--duration", str(FLIGHT_S), "--summary-json", str(summary_path), *monitor_args)
    code = monitor.wait_exit(FLIGHT_S + 30)
    return code, read_summary(summary_path), monitor.output()


def test_the_key_flies_a_signing_vehicle_and_the_summary_shows_battery_and_signing(processes, tmp_path):
    code, summary, output = _flight(processes, tmp_path, "--signing-key", PASSPHRASE)
    assert code == 0, output
    assert all(c["result"] == "ACCEPTED" for c in summary["commands"]), summary["commands"]
    assert summary["vehicle"]["armed"] and summary["final"]["truth_distance_to_setpoint_m"] < 0.2
    link = summary["link"]
    assert link["signing"] and link["signed"] > 100 and link["unsigned_dropped"] == 0
    assert link["bad_signature_dropped"] == 0 and link["vehicle_dropped_frames"] == 0
    battery = summary["battery"]
    assert 14.0 < battery["voltage_v"] < 16.2 and battery["current_a"] > 5.0, battery
    assert 0 < battery["remaining_percent"] < 100 and battery["consumed_mah"] > 0
    assert battery["charge_state"] in ("OK", "LOW")


def test_without_the_key_nothing_is_accepted(processes, tmp_path):
    code, summary, output = _flight(processes, tmp_path)
    assert code == 1, output  # commands unanswered
    assert not summary["vehicle"]["armed"]
    assert all(c["result"] != "ACCEPTED" for c in summary["commands"]), summary["commands"]
    assert summary["link"]["vehicle_dropped_frames"] > 10, summary["link"]
    assert not summary["link"]["signing"]


def test_the_wrong_key_drops_the_vehicles_frames(processes, tmp_path):
    code, summary, output = _flight(processes, tmp_path, "--signing-key", "not the passphrase")
    assert code == 1, output
    assert summary["vehicle"] is None  # every vehicle frame failed our check
    assert summary["link"]["bad_signature_dropped"] > 10 and summary["link"]["signed"] == 0
