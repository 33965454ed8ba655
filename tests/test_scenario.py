"""Scenario loading: defaults, shipped files, and errors that name the key."""

import numpy as np
import pytest

from uam_drake.free_camera.diagram import RunFreeCamera
from uam_drake.model import ModelsDirectory, ResolveModelUrl
from uam_drake.analysis.station_response import StationSimulator
from uam_drake.plant.station import MakeUamStation
from uam_drake.scenario import (
    LoadScenario, Scenario, ScenarioError, ShippedScenarios)


def test_default_is_the_mission_and_the_free_camera_has_the_paper_settings():
    scenario = LoadScenario()
    assert isinstance(scenario, Scenario)
    assert scenario.vision.feature_source == "rendered"
    assert scenario.target.kind == "rig"
    free = LoadScenario("free_camera.yaml")
    assert free.servo.gain == 0.125
    assert free.FreeCameraPeriod() == 0.1


def test_text_overrides_only_given_keys():
    scenario = LoadScenario(text="servo: {gain: 0.5}")
    assert scenario.servo.gain == 0.5
    assert scenario.servo.method == Scenario().servo.method


@pytest.mark.parametrize("text, key", [
    ("servo: {gainz: 1}", "servo.gainz"),
    ("bogus: 3", "bogus"),
    ("servo: {filter: {gate: 2}}", "servo.filter.gate"),
    ("servo: {gain: -1}", "servo.gain"),
    ("servo: {gain: fast}", "servo.gain"),
    ("servo: {method: magic}", "servo.method"),
    ("servo: {refine: 3}", "servo.refine"),
    ("camera: {focal_length: 0}", "camera.focal_length"),
    ("camera: {principal_point: [1, 2, 3]}", "camera.principal_point"),
    ("target: {num_points: 5}", "target.num_points"),
    ("target: {kind: points, points: [[0, 0, 0]]}", "target.points"),
    ("free_camera: {initial_pose: {translation: [1, 2]}}",
     "free_camera.initial_pose.translation"),
    ("noise: {pixel_std: .nan}", "noise.pixel_std"),
    ("mission: {hold_duration: -1}", "mission.hold_duration"),
    ("mission: {hold_duration: .inf}", "mission.hold_duration"),
    ("mission: {hold_settle_fraction: 0}", "mission.hold_settle_fraction"),
    ("mission: {hold_settle_fraction: 1.5}", "mission.hold_settle_fraction"),
    ("mission: {hold_settle_timeout: .nan}", "mission.hold_settle_timeout"),
    ("servo: {adaptive_gain: {gain_at_infinity: 0}}",
     "servo.adaptive_gain.gain_at_infinity"),
    ("servo: {adaptive_gain: {gain_at_zero: 0.1, gain_at_infinity: 0.3}}",
     "servo.adaptive_gain.gain_at_zero"),
    ("servo: {adaptive_gain: {slope_at_zero: -0.01}}",
     "servo.adaptive_gain.slope_at_zero"),
    ("servo: {adaptive_gain: {gain_at_zero: .nan}}",
     "servo.adaptive_gain.gain_at_zero"),
    # A zero rate was divided by before it was checked.
    ("station: {camera_rate: 0}", "station.camera_rate"),
    ("seed: -1", "seed"),
    ("target: {kind: rig}\nvision: {feature_source: planar_marker, "
     "planar_marker_id: 99}", "vision.planar_marker_id"),
])
def test_bad_keys_and_values_name_the_key(text, key):
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")
                       .replace("[", r"\[")):
        LoadScenario(text=text)


def test_missing_file_names_it():
    with pytest.raises(ScenarioError, match="/nonexistent/scenario.yaml: "
                       "no such scenario file"):
        LoadScenario("/nonexistent/scenario.yaml")


def test_file_errors_name_the_file_and_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("servo: {gain: -1}\n")
    with pytest.raises(ScenarioError, match=r"bad\.yaml: 'servo\.gain'"):
        LoadScenario(bad)
    bad.write_text("servo: {gain: 0.5\n  x: [\n")
    with pytest.raises(ScenarioError, match=r"bad\.yaml: line \d+, column "
                       r"\d+: not valid YAML"):
        LoadScenario(bad)
    with pytest.raises(ScenarioError, match="is a folder"):
        LoadScenario(tmp_path)


def test_feature_source_takes_both_spellings():
    assert LoadScenario(text="vision: {feature_source: ground-truth}"
                        ).vision.feature_source == "ground_truth"


@pytest.mark.parametrize("path", ShippedScenarios(), ids=lambda p: p.name)
def test_shipped_scenarios_load_and_smoke(path):
    """Every shipped scenario runs a short free-camera servo and a short
    station simulation (with its own camera setting) without error."""
    scenario = LoadScenario(path)
    scenario.free_camera.duration = 2.0
    result = RunFreeCamera(scenario)
    assert result.time[-1] == pytest.approx(2.0)
    assert np.all(np.isfinite(result.twist))
    station = MakeUamStation(scenario)
    simulator, context = StationSimulator(station)
    simulator.AdvanceTo(0.2)
    for name in ("base_attitude", "base_position", "arm_position",
                 "obstacle_vectors"):
        assert np.all(np.isfinite(station.GetOutputPort(name).Eval(context)))
    station.GetOutputPort("camera.rgb_image").Eval(context)


def test_package_map_resolves_models():
    assert (ModelsDirectory() / "package.xml").is_file()
    assert ResolveModelUrl("package://uam_drake/package.xml").endswith(
        "package.xml")


@pytest.mark.parametrize("text, line, first", [
    ("servo:\n  method: classical\nservo:\n  gain: 0.2\n", 3, 1),
    ("servo:\n  gain: 0.1\n  refine: true\n  gain: 0.2\n", 4, 2),
])
def test_a_key_given_twice_is_refused_with_both_lines(text, line, first):
    """YAML lets a reader keep either of two equal keys; yaml_load_typed
    kept the last block whole, dropping the first block's keys."""
    with pytest.raises(ScenarioError) as error:
        LoadScenario(text=text)
    assert f"line {line}:" in str(error.value)
    assert f"first on line {first}" in str(error.value)
    # The same keys once each load.
    assert LoadScenario(text="servo:\n  method: classical\n  gain: 0.2\n"
                        ).servo.gain == 0.2


def test_a_feature_source_set_after_loading_is_checked():
    """WithFeatureSource (the command line's --features) checks the
    source against the rest of the scenario as a file would be."""
    from uam_drake.scenario import WithFeatureSource
    scenario = LoadScenario(text="vision: {planar_marker_id: 42}\n"
                                 "target: {kind: rig}")
    with pytest.raises(ScenarioError, match=r"'vision\.planar_marker_id'"):
        WithFeatureSource(scenario, "planar-marker")
    with pytest.raises(ScenarioError, match=r"'target\.kind'"):
        WithFeatureSource(LoadScenario(text=""), "rendered")
    assert WithFeatureSource(LoadScenario(), "planar-marker"
                             ).vision.feature_source == "planar_marker"
