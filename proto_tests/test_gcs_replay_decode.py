"""The replay's decoder (gcs.fastwire) against pymavlink on a real flight: a real sitl-quad at
--speed 10 with every default stream (ODOMETRY with its covariance, SIM_STATE, HIL_STATE_QUATERNION),
flown to a point by a real gcs-monitor that records the tlog; then every record decoded both ways, and
the summary of a real `gcs-monitor --replay --summary-json` process against a replay with every frame
decoded by pymavlink."""

import json

import pytest

from gcs_helpers import Processes, free_port

from tests.gcs.fastwire_reference import assert_same_records, pymavlink_everything, replay_summary

FLIGHT_S = 4.0
"""Wall-clock seconds of the flight (40 simulated seconds at --speed 10)."""


@pytest.fixture(scope="module")
def recorded_flight(tmp_path_factory):
    directory = tmp_path_factory.mktemp("replay-decode")
    procs = Processes(directory)
    try:
        port = free_port()
        procs.sitl(port, "--speed", "10")
        tlog_path = directory / "flight.tlog"
        monitor = procs.monitor("--connect", f"udpin:127.0.0.1:{port}", "--goto", "0.8", "0.8", "-0.8",
                                "--duration", str(FLIGHT_S), "--summary-json", str(directory / "live.json"),
                                "--tlog", str(tlog_path))
        assert monitor.wait_exit(FLIGHT_S + 60) == 0, monitor.output()[-2000:]
        yield tlog_path, procs
    finally:
        procs.stop_all()


def test_every_record_of_a_real_flight_decodes_as_pymavlink(recorded_flight):
    tlog_path, _ = recorded_flight
    kinds = assert_same_records(tlog_path)
    for name in ("ODOMETRY", "SIM_STATE", "HIL_STATE_QUATERNION", "ATTITUDE", "LOCAL_POSITION_NED",
                 "LOCAL_POSITION_NED_COV", "POSITION_TARGET_LOCAL_NED"):
        assert kinds[f"fast {name}"] > 20, name
    assert kinds["header only"] > 0 and kinds["fast HEARTBEAT"] > 0


def test_replay_process_summary_is_that_of_pymavlinks_decoding(recorded_flight, tmp_path):
    tlog_path, procs = recorded_flight
    replay_path = tmp_path / "replay.json"
    monitor = procs.monitor("--replay", str(tlog_path), "--summary-json", str(replay_path))
    assert monitor.wait_exit(60) == 0, monitor.output()[-2000:]
    reference = replay_summary(tlog_path, pymavlink_everything, tmp_path / "reference.json")
    assert replay_path.read_text() == reference
    summary = json.loads(reference)
    assert all(summary["error"][axis]["samples"] > 0 for axis in ("north", "east", "down", "roll", "pitch", "yaw"))
