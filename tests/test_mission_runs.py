"""Whole missions, from pixels (or ground truth) to rotors, and the faults
they must survive."""

from dataclasses import replace

import numpy as np
import pytest
import yaml

from uam_drake.control.mission import (
    HOLD, LAND, LANDED, PRECISION, SERVO, MissionState)
from uam_drake.mission.diagram import RunMission
from uam_drake.scenario import LoadScenario, ScenarioDirectory

GROUND_TRUTH = {"vision": {"feature_source": "ground_truth"},
                "station": {"render_camera": False}}


def mission(*patches):
    data = yaml.safe_load((ScenarioDirectory() / "default.yaml").read_text())
    for patch in patches:
        for key, value in patch.items():
            if isinstance(value, dict):
                data.setdefault(key, {}).update(value)
            else:
                data[key] = value
    return LoadScenario(text=yaml.safe_dump(data))


def check_success(result):
    summary = result.summary()
    assert summary["success"], summary
    assert summary["final_position_error"] < 0.05
    assert summary["final_orientation_error"] < 0.026
    assert summary["max_joint_limit_violation"] < 0.02
    assert summary["controller_faults"] == 0
    assert result.phase[-1] == LANDED
    assert np.all(np.isfinite(result.base_command))
    assert np.all(np.isfinite(result.arm_command))
    return summary


def test_short_ground_truth_mission_succeeds(capsys):
    result = RunMission(mission(GROUND_TRUTH, {"noise": {"pixel_std": 0.5}}),
                        progress=True)
    summary = check_success(result)
    # The progress bar (stderr) ends full at the simulated time, not at the
    # longest the mission could have lasted.
    last = capsys.readouterr().err.rstrip().split("\r")[-1]
    ended = float(last.split("| ")[1].split("/")[0])
    assert "100%" in last and f"{ended:.1f}/{ended:.1f} s" in last, last
    assert ended == pytest.approx(result.time[-1], abs=0.06)
    assert abs(summary["focal_length_estimate"] / 800.0 - 1) < 0.01
    check_precision_hold(result, summary, 5.0)


def check_precision_hold(result, summary, duration):
    """After convergence the precision hold (servo running) settles, holds
    for ``duration`` and only then lands; its metrics are the true error
    over the hold."""
    final = MissionState.from_vector(result.mission_state[-1])
    t, phase = result.time, result.phase
    precision = np.flatnonzero(phase == PRECISION)
    assert precision.size and np.all(np.diff(precision) == 1)
    # The hold phase follows the convergence (the time to target) and the
    # landing follows it.
    assert t[precision[0]] == pytest.approx(final.time_to_target, abs=0.06)
    assert summary["time_to_target"] == pytest.approx(
        final.time_to_target - summary["servo_start_time"])
    assert phase[precision[-1] + 1] == LAND
    assert final.hold_start >= final.time_to_target
    assert summary["hold_settle_time"] == pytest.approx(
        final.hold_start - final.time_to_target)
    # Landing began the hold's duration after its start (± one frame).
    assert t[precision[-1] + 1] - final.hold_start == pytest.approx(
        duration, abs=0.06)
    assert summary["hold_duration"] == pytest.approx(duration, abs=0.06)
    held = (phase == PRECISION) & (t >= final.hold_start)
    assert summary["hold_max_position_error"] == pytest.approx(
        result.position_error[held].max())
    assert summary["hold_rms_position_error"] <= summary[
        "hold_max_position_error"] < 0.05
    assert summary["hold_rms_orientation_error"] < 0.026
    # The servo, not the supervisor's own hold, flies the hold: the arm
    # moves (the supervisor holds it still in its own phases).
    assert np.abs(result.arm_command[precision]).max() > 1e-5
    assert summary["wind_speed_mean"] == 0.0          # still air
    # The mean wind speed covers the servo and the hold only: a 3 m/s wind
    # there (and 9 m/s elsewhere) reads 3 m/s.
    flying = np.isin(phase, (SERVO, HOLD, PRECISION))
    wind = np.zeros((len(t), 3))
    wind[:, 1] = np.where(flying, 3.0, 9.0)
    assert replace(result, wind_velocity=wind).summary()[
        "wind_speed_mean"] == pytest.approx(3.0)
    # A camera leaving the thresholds during the hold fails the mission.
    error = result.position_error.copy()
    error[precision[len(precision) // 2]] = 0.06
    assert not replace(result, position_error=error).summary()["success"]


def test_default_rendered_mission_succeeds():
    scenario = LoadScenario()
    assert scenario.vision.feature_source == "rendered"
    summary = check_success(RunMission(scenario))
    assert abs(summary["focal_length_estimate"] / 800.0 - 1) < 0.01


def test_occluded_marker_holds_and_resumes():
    result = RunMission(mission(GROUND_TRUTH, {"vision": {
        "occlusion_start": 7.0, "occlusion_duration": 2.0}}))
    check_success(result)
    held = result.phase == HOLD
    # The supervisor held for the 2 s (± one frame at each end)...
    assert abs(held.sum() * 0.05 - 2.0) <= 0.15
    # ...braking from the servo's speed and coming back to where the marker
    # was lost: the base ends the hold within 2 cm of that point, and never
    # strays more than 10 cm from it.
    p = result.state[held, 4:7]
    assert np.linalg.norm(p[-1] - p[0]) < 0.02
    assert np.linalg.norm(p - p[0], axis=1).max() < 0.10
    # and resumed servoing afterwards.
    after = result.time > result.time[np.flatnonzero(held)[-1]]
    assert np.any(result.phase[after] == SERVO)


def test_occlusion_beyond_the_timeout_aborts_and_lands():
    result = RunMission(mission(GROUND_TRUTH, {
        "vision": {"occlusion_start": 7.0, "occlusion_duration": 30.0},
        "mission": {"lost_timeout": 2.0}}))
    summary = result.summary()
    assert not summary["success"] and summary["aborted"]
    assert result.phase[-1] == LANDED


def test_zoom_step_mid_servo_still_converges():
    summary = check_success(RunMission(mission({"vision": {"zoom": {
        "profile": "step", "start_time": 7.0, "factor": 1.3}}})))
    assert abs(summary["focal_length_estimate"] / (1.3 * 800.0) - 1) < 0.01


def test_two_pixel_noise_converges():
    check_success(RunMission(mission(GROUND_TRUTH,
                                     {"noise": {"pixel_std": 2.0}})))


def test_the_camera_rate_sets_every_period():
    """One camera period: the feature source, estimator, controller,
    supervisor and loggers all run at 1/station.camera_rate, and the file
    keys that used to repeat it are refused with a pointer to it."""
    from uam_drake.mission.diagram import MakeMissionDiagram
    from uam_drake.scenario import ScenarioError
    scenario = LoadScenario()
    scenario.station.camera_rate = 25.0
    half = MakeMissionDiagram(scenario).half
    for system in (half.features, half.estimator, half.controller,
                   half.supervisor):
        timing = system.GetUniquePeriodicDiscreteUpdateAttribute()
        assert timing.period_sec() == 0.04, system.get_name()
    for key in ("servo.period", "controller.period", "mission.period"):
        section, name = key.split(".")
        with pytest.raises(ScenarioError,
                           match=f"'{key}'.*station.camera_rate"):
            LoadScenario(text=f"{section}: {{{name}: 0.05}}")
