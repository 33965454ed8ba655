"""Whole missions, from pixels (or ground truth) to rotors, and the faults
they must survive."""

import numpy as np
import pytest
import yaml

from uam_drake.control.mission import HOLD, LANDED, SERVO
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


def test_short_ground_truth_mission_succeeds():
    result = RunMission(mission(GROUND_TRUTH, {"noise": {"pixel_std": 0.5}}))
    summary = check_success(result)
    assert abs(summary["focal_length_estimate"] / 800.0 - 1) < 0.01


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
