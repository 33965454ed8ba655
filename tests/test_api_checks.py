"""The Python API checks what a user changed in Python as a loaded file is
checked: a Scenario edited after loading, a run's duration and replay path,
a sweep's patches, the feature source's camera, and a run cut off during
the precision hold (found by a review from the installed wheel)."""

import math

import pytest

from uam_drake.analysis.sweep import (
    ApplyPatch, CheckCases, RunSweep, SweepCase)
from uam_drake.errors import ScenarioError
from uam_drake.scenario import LoadScenario, WithFeatureSource


def _ground_truth():
    return WithFeatureSource(LoadScenario(), "ground_truth")


@pytest.mark.parametrize("section, key, value, named", [
    ("mission", "takeoff_altitude", math.nan, "mission.takeoff_altitude"),
    ("camera", "focal_length", -800.0, "camera.focal_length"),
    ("servo", "gain", -1.0, "servo.gain"),
    ("station", "camera_rate", 0.0, "station.camera_rate"),
    ("mission", "waypoints", [[1.0, 2.0]], "mission.waypoints"),
])
def test_a_scenario_changed_in_python_is_validated_when_built(
        section, key, value, named):
    from uam_drake.mission.diagram import MakeMissionDiagram, RunMission
    from uam_drake.plant.station import MakeUamStation
    scenario = _ground_truth()
    setattr(getattr(scenario, section), key, value)
    for build in (MakeUamStation, MakeMissionDiagram, RunMission):
        with pytest.raises(ScenarioError, match=named.replace(".", r"\.")):
            build(scenario)


def test_the_free_camera_refuses_a_duration_it_cannot_run():
    from uam_drake.free_camera.diagram import RunFreeCamera
    for duration in (-3.0, 0.0, math.nan, math.inf):
        scenario = LoadScenario("free_camera.yaml")
        scenario.free_camera.duration = duration
        with pytest.raises(ScenarioError, match="free_camera.duration"):
            RunFreeCamera(scenario)


def test_run_mission_refuses_a_bad_duration_or_replay_folder(tmp_path):
    from uam_drake.mission.diagram import RunMission
    scenario = _ground_truth()
    for duration in (-1.0, 0.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="duration"):
            RunMission(scenario, duration=duration)
    with pytest.raises(FileNotFoundError, match="replay"):
        RunMission(scenario, duration=1.0,
                   replay_path=tmp_path / "missing" / "replay.html")


def test_sweep_patches_with_a_typo_or_a_bad_value_stop_the_sweep(
        monkeypatch):
    from uam_drake.analysis import sweep
    base = _ground_truth()
    with pytest.raises(ScenarioError, match=r"'servo\.gian'"):
        ApplyPatch(base, {"servo": {"gian": 0.9}})
    with pytest.raises(ScenarioError, match=r"'nonsense'"):
        ApplyPatch(base, {"nonsense": {"gain": 0.9}})
    patched = ApplyPatch(base, {"servo": {"gain": 0.9}})
    assert patched.servo.gain == 0.9 and base.servo.gain != 0.9

    def never(*args):
        raise AssertionError("a mission ran")
    monkeypatch.setattr(sweep, "RunCase", never)
    for patch, named in (({"servo": {"gian": 0.9}}, "servo.gian"),
                         ({"servo": {"gain": -0.3}}, "servo.gain")):
        cases = [SweepCase(1, "ok"), SweepCase(1, "bad", patch)]
        with pytest.raises(ScenarioError, match=rf"variant 'bad'.*{named}"):
            CheckCases(base, cases)
        with pytest.raises(ScenarioError, match="variant 'bad'"):
            RunSweep(base, cases, jobs=1, progress=False)


def test_an_image_feature_source_switches_the_camera_back_on():
    from uam_drake.mission.diagram import MakeMissionDiagram
    scenario = _ground_truth()
    assert scenario.station.render_camera is False
    WithFeatureSource(scenario, "rendered")
    assert scenario.station.render_camera is True
    scenario.station.render_camera = False
    with pytest.raises(ScenarioError, match="station.render_camera"):
        MakeMissionDiagram(scenario)


def test_a_run_cut_off_during_the_precision_hold_is_not_a_success():
    from uam_drake.control.mission import PRECISION
    from uam_drake.mission.diagram import RunMission
    from uam_drake.mission.outputs import FailureReasons
    scenario = _ground_truth()
    result = RunMission(scenario, duration=20.0)
    summary = result.summary()
    # The servo converged and the hold began, but the run ended in it.
    assert summary["supervisor_success"] and summary["final_phase"] == \
        PRECISION
    assert summary["final_position_error"] < (
        scenario.success.position_tolerance)
    assert summary["success"] is False
    reasons = FailureReasons(result, scenario, summary)
    assert len(reasons) == 1 and "during the precision hold" in reasons[0]


def test_load_and_validate_name_a_wrong_type():
    from uam_drake.scenario import ValidateScenario
    with pytest.raises(ScenarioError, match="file name or path"):
        LoadScenario(42)
    scenario = LoadScenario()
    for seed in ("abc", 1.5, -1, True):
        scenario.seed = seed
        with pytest.raises(ScenarioError, match="seed"):
            ValidateScenario(scenario)
    scenario.seed = 7
    assert ValidateScenario(scenario) is scenario
