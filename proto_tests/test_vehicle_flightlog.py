"""Flight logs: a lock-step sitl-quad with --log-dir flown (arm, takeoff, land, disarm) leaves one
ULog that pyulog reads, with the estimate near the truth; SDLOG_MODE 1 and 2 log from boot."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from vehicle_client import MODE_LAND, mavlink

pyulog = pytest.importorskip("pyulog")


def test_a_flight_leaves_one_ulog_with_the_estimate_near_the_truth(start_vehicle, tmp_path):
    v = start_vehicle("--log-dir", str(tmp_path), "--seed", "2")
    v.step(5)
    assert not list(tmp_path.rglob("*")), "a log before arming"
    v.takeoff_to(1.0)
    nan = math.nan
    assert v.ack(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan) == mavlink.MAV_RESULT_ACCEPTED
    v.wait_mode(MODE_LAND, 1.5)
    v.wait_armed(False, 15.0)
    v.advance(1.0)
    files = list(tmp_path.rglob("*.ulg"))
    assert len(files) == 1, files
    rel = files[0].relative_to(tmp_path).as_posix()
    assert re.fullmatch(r"\d{4}-\d\d-\d\d/\d\d_\d\d_\d\d\.ulg", rel), rel
    ulog = pyulog.ULog(str(files[0]))
    names = {d.name for d in ulog.data_list}
    assert names == {"vehicle_local_position", "vehicle_local_position_groundtruth", "vehicle_attitude",
                     "vehicle_attitude_groundtruth", "vehicle_status", "battery_status",
                     "vehicle_local_position_setpoint", "actuator_outputs", "estimator_okf"}
    est = ulog.get_dataset("vehicle_local_position").data
    truth = ulog.get_dataset("vehicle_local_position_groundtruth").data
    assert len(est["timestamp"]) == len(truth["timestamp"]) > 40  # every 100 ms
    assert np.array_equal(est["timestamp"], truth["timestamp"])
    err = np.hypot(np.hypot(est["x"] - truth["x"], est["y"] - truth["y"]), est["z"] - truth["z"])
    assert float(np.max(err)) < 0.5 and float(np.sqrt(np.mean(err ** 2))) < 0.2, (np.max(err), np.mean(err))
    assert float(np.min(truth["z"])) == pytest.approx(-1.0, abs=0.15)  # NED: 1 m up is z = -1
    status = ulog.get_dataset("vehicle_status").data
    assert status["arming_state"][0] == 2 and status["arming_state"][-1] == 1
    assert 17 in set(status["nav_state"]) and 18 in set(status["nav_state"])  # AUTO_TAKEOFF, AUTO_LAND
    assert ulog.initial_parameters["SIM_DT"] == pytest.approx(0.02)
    assert ulog.logged_messages, "no STATUSTEXT logged"
    q = ulog.get_dataset("vehicle_attitude").data
    norm = np.sqrt(sum(q[f"q[{i}]"] ** 2 for i in range(4)))
    np.testing.assert_allclose(norm, 1.0, atol=1e-4)
    sp = ulog.get_dataset("vehicle_local_position_setpoint").data
    assert float(np.min(sp["z"])) == pytest.approx(-1.0, abs=0.05)  # the takeoff's reference, NED
    okf = ulog.get_dataset("estimator_okf").data
    assert np.array_equal(okf["timestamp"], est["timestamp"])
    nis = np.array([okf[f"test_ratio[{j}]"] for j in range(3)])
    assert 0.3 < float(np.nanmean(nis)) < 3.0  # the position innovations about as large as S says


def _ulogs(folder):
    return sorted(folder.rglob("*.ulg"))


def test_sdlog_mode_1_logs_from_boot_before_arming(start_vehicle, tmp_path):
    v = start_vehicle("--log-dir", str(tmp_path), "--param", "SDLOG_MODE=1")
    v.step(5)
    files = _ulogs(tmp_path)
    assert len(files) == 1, "no file at boot with SDLOG_MODE 1"
    v.advance(1.5)  # past the first flush: the file holds the disarmed vehicle
    ulog = pyulog.ULog(str(files[0]))
    assert ulog.initial_parameters["SDLOG_MODE"] == 1
    assert set(ulog.get_dataset("vehicle_status").data["arming_state"].tolist()) == {1}
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED
    v.advance(1.0)
    assert v.arm(False) == mavlink.MAV_RESULT_ACCEPTED
    v.wait_armed(False, 5.0)
    v.advance(0.5)
    assert _ulogs(tmp_path) == files, "the boot file ends at the first disarming, no new file"
    status = pyulog.ULog(str(files[0])).get_dataset("vehicle_status").data
    assert status["arming_state"][0] == 1 and 2 in set(status["arming_state"].tolist()) \
        and status["arming_state"][-1] == 1


def test_sdlog_mode_2_keeps_one_file_across_arming_and_a_reboot_starts_the_next(start_vehicle, tmp_path):
    v = start_vehicle("--log-dir", str(tmp_path), "--param", "SDLOG_MODE=2")
    v.step(5)
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED
    v.advance(0.5)
    assert v.arm(False) == mavlink.MAV_RESULT_ACCEPTED
    v.wait_armed(False, 5.0)
    v.advance(0.5)
    assert len(_ulogs(tmp_path)) == 1
    assert v.ack(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    v.advance(1.5)
    first, second = _ulogs(tmp_path)
    status = pyulog.ULog(str(first)).get_dataset("vehicle_status").data
    assert status["arming_state"].tolist()[:1] == [1] and 2 in set(status["arming_state"].tolist())
    assert pyulog.ULog(str(second)).get_dataset("vehicle_local_position").data["timestamp"][0] \
        > status["timestamp"][-1], "the new boot's file starts after the old one ends"


def test_the_default_log_dir_is_log_in_the_working_directory_as_px4(start_vehicle, tmp_path):
    v = start_vehicle("--seed", "4", cwd=tmp_path, env={"SITL_QUAD_LOG_DIR": ""})  # no harness override
    v.step(5)
    assert not (tmp_path / "log").exists(), "a log before arming (SDLOG_MODE 0)"
    assert v.arm() == mavlink.MAV_RESULT_ACCEPTED
    v.advance(1.2)
    (path,) = _ulogs(tmp_path / "log")
    assert re.fullmatch(r"\d{4}-\d\d-\d\d/\d\d_\d\d_\d\d\.ulg", path.relative_to(tmp_path / "log").as_posix())
    assert pyulog.ULog(str(path)).get_dataset("vehicle_status").data["arming_state"][0] == 2


def test_a_fleet_logs_each_vehicle_in_its_own_folder(tmp_path):
    from fleet_client import Fleet

    f = Fleet(3, ["--log-dir", str(tmp_path), "--seed", "5"])
    try:
        f.step(2)
        f.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target_system=2)  # vehicle 1 only
        f.advance(1.5)
        f.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, target_system=2)
        f.advance(0.5)
    finally:
        f.close()
    files = _ulogs(tmp_path)
    assert [p.relative_to(tmp_path).parts[0] for p in files] == ["vehicle_1"], files
    ulog = pyulog.ULog(str(files[0]))
    status = ulog.get_dataset("vehicle_status").data
    assert set(status["system_id"].tolist()) == {2}
    assert status["arming_state"][0] == 2 and status["arming_state"][-1] == 1
    est = ulog.get_dataset("vehicle_local_position").data
    truth = ulog.get_dataset("vehicle_local_position_groundtruth").data
    assert len(est["timestamp"]) >= 15 and np.array_equal(est["timestamp"], truth["timestamp"])
    assert float(np.max(np.abs(est["x"] - truth["x"]))) < 0.5
